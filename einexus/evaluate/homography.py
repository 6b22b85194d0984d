"""Homography evaluation of local features: MMA, keypoints, matches and corner error on synthetic pairs.

Why: the workflow trains its own SuperPoint and SiLK weights, so it must show how good they are before the
event extractors learn from them. Each held-out image gives a pair of views related by a seeded random
homography (``homographies.sample_view_pair``, plus photometric noise on each view); every method sees the
same pairs, so the rows of one report are directly comparable:

- an einexus image extractor: ``keypoints.detect`` (top ``k``, ``border``, ``nms_radius``) on its score
  map, ``keypoints.sample_descriptors`` at the keypoints, mutual nearest neighbours on cosine similarity;
- OpenCV's SIFT / ORB (``nfeatures = k``), matched by ``cv2.BFMatcher`` with ``crossCheck`` (L2 / Hamming),
  i.e. mutual nearest neighbours as well. OpenCV keypoints are pixel-centre based and get +0.5 to the
  einexus convention.

Per pair: MMA at each threshold (``metrics.match_errors`` / ``mean_matching_accuracy``; a pair without
matches scores 0), the keypoint count (mean of both views), the match count, and the corner error of a
RANSAC homography from the matches (``metrics.estimate_homography`` / ``homography_corner_error``; ``inf``
when it fails). A method's row averages the per-pair MMA and counts, gives the median corner error and the
fraction of pairs whose corner error is within each threshold.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import cv2
import numpy as np
import pandas as pd
import torch

from einexus.data.homographies import (
    HomographyRanges,
    PhotometricNoise,
    ViewPair,
    photometric_noise,
    sample_view_pair,
)
from einexus.metrics import (
    estimate_homography,
    homography_corner_error,
    match_errors,
    mean_matching_accuracy,
)
from einexus.models.checkpoints import ImageExtractor
from einexus.models.keypoints import detect, sample_descriptors
from einexus.models.matchers import mutual_nearest_neighbours
from einexus.models.scores import detection_scores

OPENCV_METHODS = ("sift", "orb")


@dataclass(frozen=True)
class EvalConfig:
    """``extractors.homography_eval``: pairs, view size, detection and metric thresholds."""

    num_pairs: int
    height: int
    width: int
    k: int
    border: int
    nms_radius: int
    thresholds: tuple[float, ...]
    ransac_threshold_px: float
    random_init: bool
    homography: HomographyRanges
    photometric: PhotometricNoise

    @classmethod
    def from_config(cls, cfg: Mapping) -> EvalConfig:
        return cls(
            num_pairs=int(cfg["num_pairs"]),
            height=int(cfg["height"]),
            width=int(cfg["width"]),
            k=int(cfg["k"]),
            border=int(cfg["border"]),
            nms_radius=int(cfg["nms_radius"]),
            thresholds=tuple(float(t) for t in cfg["thresholds"]),
            ransac_threshold_px=float(cfg["ransac_threshold_px"]),
            random_init=bool(cfg["random_init"]),
            homography=HomographyRanges.from_config(cfg["homography"]),
            photometric=PhotometricNoise.from_config(cfg["photometric"]),
        )


@dataclass(frozen=True)
class Matches:
    """Matched points of one pair (``[K, 2]`` each, einexus convention) and both views' keypoint counts."""

    points0: np.ndarray
    points1: np.ndarray
    num_keypoints0: int
    num_keypoints1: int


@dataclass(frozen=True)
class Method:
    """A named way to match two float ``[h, w]`` views in ``[0, 1]``, and where its weights came from."""

    name: str
    weights_source: str
    match: Callable[[np.ndarray, np.ndarray], Matches]


def evaluation_pairs(images: Sequence[np.ndarray], config: EvalConfig, seed: int) -> list[ViewPair]:
    """``num_pairs`` seeded pairs cycling through ``images``; the same seed gives the same pairs."""
    if not images:
        raise ValueError("no evaluation images")
    rng = np.random.default_rng([seed, 1])
    pairs = []
    for index in range(config.num_pairs):
        pair = sample_view_pair(
            images[index % len(images)], config.height, config.width, config.homography, rng
        )
        pairs.append(
            ViewPair(
                view0=photometric_noise(pair.view0, rng, config.photometric),
                view1=photometric_noise(pair.view1, rng, config.photometric),
                H=pair.H,
            )
        )
    return pairs


def extractor_method(name: str, model: ImageExtractor, config: EvalConfig) -> Method:
    """Detect, describe and mutual-NN-match with an einexus image extractor (module docstring)."""
    device = next(model.parameters()).device

    def match(view0: np.ndarray, view1: np.ndarray) -> Matches:
        images = torch.from_numpy(np.stack([view0, view1]))[:, None].to(device)
        with torch.no_grad():
            out = model(images)
            ranking = detection_scores(out["score_logits"], model.stride, *out["scores"].shape[-2:])
            found = detect(ranking, config.k, border=config.border, nms_radius=config.nms_radius)
            desc = sample_descriptors(out["descriptors"], found.keypoints, model.stride)
            kpts = [found.keypoints[i][found.mask[i]] for i in range(2)]
            descs = [desc[i][found.mask[i]] for i in range(2)]
            pairs = mutual_nearest_neighbours(descs[0], descs[1])["matches"]
        k0, k1 = (k.cpu().double().numpy() for k in kpts)
        index = pairs.cpu().numpy()
        return Matches(k0[index[:, 0]], k1[index[:, 1]], len(k0), len(k1))

    return Method(name, model.weights_source, match)


def opencv_method(name: str, k: int) -> Method:
    """OpenCV ``sift`` or ``orb`` with ``k`` features, cross-checked brute-force matching."""
    if name not in OPENCV_METHODS:
        raise ValueError(f"unknown OpenCV method {name!r}; expected one of {', '.join(OPENCV_METHODS)}")
    if name == "sift":
        detector, norm = cv2.SIFT_create(nfeatures=k), cv2.NORM_L2
    else:
        detector, norm = cv2.ORB_create(nfeatures=k), cv2.NORM_HAMMING
    matcher = cv2.BFMatcher(norm, crossCheck=True)

    def match(view0: np.ndarray, view1: np.ndarray) -> Matches:
        found = [
            detector.detectAndCompute(np.round(v * 255.0).astype(np.uint8), None) for v in (view0, view1)
        ]
        (kp0, d0), (kp1, d1) = found
        pairs = matcher.match(d0, d1) if d0 is not None and d1 is not None else []
        p0 = np.array([kp0[m.queryIdx].pt for m in pairs], dtype=np.float64).reshape(-1, 2) + 0.5
        p1 = np.array([kp1[m.trainIdx].pt for m in pairs], dtype=np.float64).reshape(-1, 2) + 0.5
        return Matches(p0, p1, len(kp0), len(kp1))

    return Method(name, f"opencv {cv2.__version__}", match)


def _threshold_key(prefix: str, threshold: float) -> str:
    return f"{prefix}_{threshold:g}px"


def pair_metrics(matches: Matches, pair: ViewPair, config: EvalConfig) -> dict[str, float]:
    """MMA per threshold, keypoint and match counts and the homography corner error of one pair."""
    errors = match_errors(matches.points0, matches.points1, pair.H)
    out = {
        _threshold_key("mma", t): v
        for t, v in zip(config.thresholds, mean_matching_accuracy(errors, config.thresholds), strict=True)
    }
    estimate = estimate_homography(matches.points0, matches.points1, config.ransac_threshold_px)
    height, width = pair.view0.shape
    out["corner_error_px"] = homography_corner_error(
        None if estimate is None else estimate[0], pair.H, width, height
    )
    out["num_keypoints"] = 0.5 * (matches.num_keypoints0 + matches.num_keypoints1)
    out["num_matches"] = float(len(matches.points0))
    return out


def homography_report(
    methods: Sequence[Method], pairs: Sequence[ViewPair], config: EvalConfig
) -> pd.DataFrame:
    """One row per method (module docstring): ``method``, ``weights_source``, ``num_pairs``, ``mma_<t>px``,
    ``num_keypoints``, ``num_matches``, ``corner_error_median_px``, ``homography_acc_<t>px``."""
    rows = []
    for method in methods:
        per_pair = pd.DataFrame([pair_metrics(method.match(p.view0, p.view1), p, config) for p in pairs])
        row: dict[str, object] = {
            "method": method.name,
            "weights_source": method.weights_source,
            "num_pairs": len(pairs),
        }
        for t in config.thresholds:
            key = _threshold_key("mma", t)
            row[key] = float(per_pair[key].mean())
        row["num_keypoints"] = float(per_pair["num_keypoints"].mean())
        row["num_matches"] = float(per_pair["num_matches"].mean())
        corner = per_pair["corner_error_px"].to_numpy()
        row["corner_error_median_px"] = float(np.median(corner))
        for t in config.thresholds:
            row[_threshold_key("homography_acc", t)] = float(np.mean(corner <= t))
        rows.append(row)
    return pd.DataFrame(rows)
