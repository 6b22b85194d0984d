"""LightGlue's training pairs: keypoints of both sides padded to k, labelled by ground truth.

A training pair is a row of the training pairs file (``benchmark.training_pairs``): the event view at
frame ``image0_index`` (or that frame itself, for an Image-Image matcher) and the image at ``image1_index``.
Each side's features come from a store (``evaluate.image_store``), already top-k by score; the first
``k`` are kept, and a side with fewer is padded with points drawn uniformly over the image with random
unit descriptors. Padding is labelled ``IGNORE`` and flagged invalid, so that it only ever acts as a
distractor. Labels of real keypoints come from ``gt_matches.ground_truth_matches`` with the depth of
both views and the ground-truth pose.

To bound the cost of the image side on a CPU (a full-resolution teacher takes 1 to 2 s a frame), pairs
are drawn only among frames on a ``frame_stride`` grid: both of their frames must be multiples of it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pandas as pd

from einexus.data.sequence import Sequence
from einexus.errors import EinexusError
from einexus.features import Features
from einexus.gt_matches import IGNORE, ground_truth_matches
from einexus.pairs_file import pair_pose


def select_training_pairs(pairs: pd.DataFrame, num_pairs: int, frame_stride: int, seed: int) -> pd.DataFrame:
    """A seeded sample of ``num_pairs`` pairs whose two frames lie on the ``frame_stride`` grid."""
    if frame_stride < 1:
        raise EinexusError(f"lightglue frame_stride must be >= 1, got {frame_stride}")
    on_grid = (pairs["image0_index"] % frame_stride == 0) & (pairs["image1_index"] % frame_stride == 0)
    eligible = pairs[on_grid & (pairs["image0_index"] != pairs["image1_index"])].reset_index(drop=True)
    if len(eligible) < num_pairs:
        raise EinexusError(
            f"only {len(eligible)} training pairs have both frames on a stride-{frame_stride} grid, "
            f"fewer than the {num_pairs} asked for; lower lightglue.frame_stride or the number of pairs"
        )
    pick = np.sort(np.random.default_rng([seed, 4]).choice(len(eligible), num_pairs, replace=False))
    return eligible.iloc[pick].reset_index(drop=True)


PAIR_ARRAYS = ("kpts0", "desc0", "valid0", "gt0", "kpts1", "desc1", "valid1", "gt1")  # PairSet's, in order


@dataclass(frozen=True)
class PairSet:
    """``P`` pairs as arrays: keypoints ``[P, k, 2]`` (pixel centres), descriptors ``[P, k, D]``,
    validity ``[P, k]`` (False for padding), labels ``[P, k]`` (``gt_matches`` convention); each side's
    image size (width, height), the same for every pair."""

    kpts0: np.ndarray
    desc0: np.ndarray
    valid0: np.ndarray
    gt0: np.ndarray
    kpts1: np.ndarray
    desc1: np.ndarray
    valid1: np.ndarray
    gt1: np.ndarray
    size0: tuple[int, int]
    size1: tuple[int, int]

    def __len__(self) -> int:
        return len(self.kpts0)

    def subset(self, index: np.ndarray) -> PairSet:
        arrays = {f: getattr(self, f)[index] for f in PAIR_ARRAYS}
        return PairSet(**arrays, size0=self.size0, size1=self.size1)


def pad_features(
    f: Features, k: int, width: int, height: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The first ``k`` keypoints and descriptors of ``f``, padded to ``k`` (module docstring); validity."""
    n = min(len(f), k)
    dim = f.descriptor_dim
    kpts = np.empty((k, 2), np.float32)
    desc = np.empty((k, dim), np.float32)
    kpts[:n] = f.keypoints[:n]
    desc[:n] = f.descriptors[:n]
    kpts[n:] = rng.uniform([0, 0], [width, height], (k - n, 2))
    noise = rng.normal(size=(k - n, dim))
    desc[n:] = noise / np.maximum(np.linalg.norm(noise, axis=1, keepdims=True), 1e-12)
    valid = np.arange(k) < n
    return kpts, desc, valid


@dataclass(frozen=True)
class View:
    """One side of a training pair: its features, depth map and intrinsics."""

    features: Features
    depth: np.ndarray
    K: np.ndarray

    @property
    def size(self) -> tuple[int, int]:
        return self.depth.shape[1], self.depth.shape[0]


def labelled_pair(view0: View, view1: View, T_0to1: np.ndarray, k: int, rng: np.random.Generator) -> tuple:
    """One pair's ``PAIR_ARRAYS``: both sides padded to ``k`` and labelled by ground truth."""
    k0, d0, v0 = pad_features(view0.features, k, *view0.size, rng)
    k1, d1, v1 = pad_features(view1.features, k, *view1.size, rng)
    gt = ground_truth_matches(
        np.floor(k0[v0]), np.floor(k1[v1]), view0.depth, view1.depth, view0.K, T_0to1, K1=view1.K
    )
    g0 = np.full(k, IGNORE, np.int64)
    g1 = np.full(k, IGNORE, np.int64)
    g0[v0] = gt.matches0
    g1[v1] = gt.matches1
    return k0, d0, v0, g0, k1, d1, v1, g1


def stack_pairs(pairs: list[tuple], size0: tuple[int, int], size1: tuple[int, int]) -> PairSet:
    """A ``PairSet`` of ``labelled_pair`` results."""
    if not pairs:
        raise EinexusError("no LightGlue training pairs")
    arrays = {f: np.stack([p[i] for p in pairs]) for i, f in enumerate(PAIR_ARRAYS)}
    return PairSet(**arrays, size0=size0, size1=size1)


def build_pair_set(
    pairs: pd.DataFrame,
    side0: Callable[[str, int], Features],
    side1: Callable[[str, int], Features],
    sequences: dict[str, Sequence],
    k: int,
    seed: int,
) -> PairSet:
    """Features of both sides (``side*(sequence, image_index)``), padded and labelled, for every pair of
    one camera's sequences."""
    rng = np.random.default_rng([seed, 5])
    labelled, size = [], (0, 0)
    for rec in pairs.to_dict("records"):
        seq = sequences[str(rec["sequence"])]
        size = (seq.width, seq.height)
        view0 = View(
            side0(str(rec["sequence"]), int(rec["image0_index"])), seq.depth(int(rec["view0"])), seq.K
        )
        view1 = View(
            side1(str(rec["sequence"]), int(rec["image1_index"])), seq.depth(int(rec["view1"])), seq.K
        )
        labelled.append(labelled_pair(view0, view1, pair_pose(rec), k, rng))
    return stack_pairs(labelled, size, size)
