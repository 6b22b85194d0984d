"""MVSEC-RPE: (events at view i, image at view j) pairs with a known relative pose.

Candidates are j in [i, i + max_offset) over the depth frames inside the pose time range. A pair is kept if
its overlap score lies in (overlap_min, overlap_max) and if RANSAC on its own ground-truth matches recovers
the ground-truth pose (rotation and translation errors under the limits, inlier ratio above the limit): the
reliability filter that the authors describe but never enforced.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
from tqdm import tqdm

from einexus.data.sequence import Sequence
from einexus.errors import DataError
from einexus.geometry import grid_pixels, overlap_score, relative_pose, warp_with_depth
from einexus.metrics import estimate_relative_pose, pose_error_deg
from einexus.pairs_file import pair_row, pairs_table

MIN_BASELINE_M = 1e-6


@dataclass(frozen=True)
class Reliability:
    max_rotation_deg: float = 1.0
    max_translation_deg: float = 1.0
    min_inlier_ratio: float = 0.9
    num_matches: int = 500


@dataclass(frozen=True)
class PairParams:
    num_pairs: int
    max_offset: int = 60
    candidate_stride: int = 1
    overlap_min: float = 0.4
    overlap_max: float = 0.8
    overlap_stride: int = 4
    event_dt_s: float = 0.4
    reliability: Reliability = Reliability()
    train_pairs: int = 0
    train_overlap_min: float = 0.3
    pairs: str = "generated"  # or "authors": the authors' published indices (einexus.authors_pairs)

    @classmethod
    def from_config(cls, cfg: dict, event_dt_s: float) -> PairParams:
        """``benchmark.mvsec`` and the MVSEC event window (``lfd.dt_ms``, in seconds)."""
        cfg = dict(cfg)
        return cls(reliability=Reliability(**cfg.pop("reliability")), event_dt_s=event_dt_s, **cfg)


class SequenceViews:
    """The depth views of one sequence usable for pairs, depth in memory, poses at depth times."""

    def __init__(self, seq: Sequence, event_dt_s: float):
        if not seq.has_depth:
            raise DataError(seq.path, "has no depth: MVSEC-RPE pairs need depth for the overlap score")
        self.seq = seq
        inside = (seq.depth_t > seq.pose_t[0]) & (seq.depth_t < seq.pose_t[-1])
        self.index = np.flatnonzero(inside)  # views index depth frames, as the authors' pair files do
        self.t = seq.depth_t[self.index]
        self.T_w_c = seq.pose_at(self.t)
        self.depth = (
            np.stack([seq.depth(int(k)) for k in self.index]) if len(self.index) else np.zeros((0, 1, 1))
        )
        self.image_index = np.array([seq.nearest_image(t) for t in self.t], dtype=int)
        # an event view needs a full window of events before its image time
        self.has_event_window = seq.image_t[self.image_index] - event_dt_s >= seq.first_event_t

    def T_0to1(self, i: int, j: int) -> np.ndarray:
        return relative_pose(self.T_w_c[i], self.T_w_c[j])


def candidates(views: SequenceViews, max_offset: int, stride: int) -> list[tuple[int, int]]:
    n = len(views.index)
    return [
        (i, j)
        for i in range(0, n, stride)
        if views.has_event_window[i]
        for j in range(i, min(i + max_offset, n))
    ]


def score(views: SequenceViews, pairs: list[tuple[int, int]], stride: int, desc: str) -> np.ndarray:
    K = views.seq.K
    return np.array(
        [
            overlap_score(views.depth[i], views.depth[j], K, views.T_0to1(i, j), stride)
            for i, j in tqdm(pairs, desc=desc, mininterval=10)
        ]
    )


def reliability_check(
    views: SequenceViews, i: int, j: int, rel: Reliability, rng: np.random.Generator
) -> tuple[bool, float, float, float]:
    """RANSAC on ground-truth matches: (passes, rotation error, translation error, inlier ratio)."""
    T = views.T_0to1(i, j)
    h, w = views.depth.shape[1:]
    warp = warp_with_depth(views.depth[i], views.depth[j], views.seq.K, T, grid_pixels(h, w, 2))
    idx = np.flatnonzero(warp.visible)
    if len(idx) < 8:
        return False, np.inf, np.inf, 0.0
    idx = rng.choice(idx, size=min(rel.num_matches, len(idx)), replace=False)
    pts0 = warp.pixels0[idx].astype(np.float64)
    est = estimate_relative_pose(pts0, warp.pixels1[idx], views.seq.K, views.seq.K)
    if est is None:
        return False, np.inf, np.inf, 0.0
    err_r, err_t, _ = pose_error_deg(est.R, est.t, T)
    ratio = est.num_inliers / len(idx)
    # without a baseline the translation direction is undefined, and its error (scored 0) checks nothing
    has_baseline = bool(np.linalg.norm(T[:3, 3]) > MIN_BASELINE_M)
    ok = has_baseline and err_r < rel.max_rotation_deg and err_t < rel.max_translation_deg
    return ok and ratio > rel.min_inlier_ratio, err_r, err_t, ratio


def _row(views: SequenceViews, i: int, j: int, overlap: float) -> dict:
    ii, jj = views.image_index[i], views.image_index[j]
    return pair_row(views.seq, views.index[i], views.index[j], ii, jj, overlap, views.T_0to1(i, j))


def benchmark_pairs(test: list[SequenceViews], params: PairParams, seed: int) -> tuple[pd.DataFrame, dict]:
    """Seeded sample of reliable pairs with overlap in range, pooled over the test sequences."""
    rng = np.random.default_rng(seed)
    pool = []
    overlaps = []
    for s, views in enumerate(test):
        pairs = candidates(views, params.max_offset, params.candidate_stride)
        scores = score(views, pairs, params.overlap_stride, f"overlap {views.seq.name}")
        overlaps.append(scores)
        keep = (scores > params.overlap_min) & (scores < params.overlap_max)
        pool += [(s, i, j, o) for (i, j), o, k in zip(pairs, scores, keep, strict=True) if k]
    order = rng.permutation(len(pool))
    rows, checked, rejected = [], 0, 0
    gt_stats = []
    for k in order:
        if len(rows) == params.num_pairs:
            break
        s, i, j, o = pool[k]
        ok, err_r, err_t, ratio = reliability_check(test[s], i, j, params.reliability, rng)
        checked += 1
        if not ok:
            rejected += 1
            continue
        rows.append(_row(test[s], i, j, o))
        gt_stats.append((err_r, err_t, ratio))
    df = pairs_table(rows)
    all_overlaps = np.concatenate(overlaps) if overlaps else np.zeros(0)
    gt = np.array(gt_stats).reshape(-1, 3)
    stats = {
        "num_candidates": len(all_overlaps),
        "num_in_overlap_range": len(pool),
        "num_reliability_checked": checked,
        "num_reliability_rejected": rejected,
        "num_pairs": len(df),
        "overlap_mean": float(df["overlap"].mean()) if len(df) else 0.0,
        "gt_ransac_rotation_deg_max": float(gt[:, 0].max()) if len(gt) else 0.0,
        "gt_ransac_translation_deg_max": float(gt[:, 1].max()) if len(gt) else 0.0,
        "gt_ransac_inlier_ratio_min": float(gt[:, 2].min()) if len(gt) else 0.0,
    }
    for q in (10, 50, 90):
        stats[f"candidate_overlap_p{q}"] = float(np.percentile(all_overlaps, q)) if len(all_overlaps) else 0.0
    return df, stats


def training_pairs(train: list[SequenceViews], params: PairParams, seed: int) -> pd.DataFrame:
    """Pairs for training matchers: overlap at least ``train_overlap_min``, no reliability filter."""
    rng = np.random.default_rng([seed, 1])
    rows = []
    for views in train:
        pairs = candidates(views, params.max_offset, params.candidate_stride)
        scores = score(views, pairs, params.overlap_stride, f"overlap {views.seq.name}")
        rows += [
            _row(views, i, j, o)
            for (i, j), o in zip(pairs, scores, strict=True)
            if params.train_overlap_min <= o < 1.0 and i != j
        ]
    if params.train_pairs < len(rows):
        rows = [rows[k] for k in sorted(rng.choice(len(rows), params.train_pairs, replace=False))]
    return pd.DataFrame(rows)
