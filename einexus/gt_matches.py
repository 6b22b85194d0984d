"""Ground-truth correspondences between two keypoint sets, from depth and relative pose.

What LightGlue is trained on and what a figure colours as correct: each keypoint is carried into the
other view with its own depth (``geometry.warp_with_depth``, occlusion-checked against the other view's
depth), and a pair's distance is the larger of its two squared reprojection distances, so that both
directions must agree. Then, as in SuperGlue and the EI-Nexus code:

* **positive**: ``i`` and ``j`` are each other's nearest under that distance and it is below
  ``positive_px**2`` (3 px);
* **unmatched**: a keypoint with valid depth whose nearest distance exceeds ``negative_px**2`` (5 px),
  which includes points carried out of view or onto an occluder;
* **ignored** (``IGNORE``): the rest, between the two radii or without depth. Training leaves them out.

Keypoints are integer pixels ``(x, y)`` (``Features.pixels``), the convention of the depth maps and of K.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from einexus.geometry import invert_pose, warp_with_depth

UNMATCHED = -1
IGNORE = -2


@dataclass(frozen=True)
class GroundTruthMatches:
    """Per keypoint, the index of its true match in the other set, ``UNMATCHED`` or ``IGNORE``."""

    matches0: np.ndarray  # (N,) int64
    matches1: np.ndarray  # (M,) int64

    @property
    def pairs(self) -> np.ndarray:
        """The positive pairs ``(i, j)``, (P, 2)."""
        i = np.flatnonzero(self.matches0 >= 0)
        return np.stack([i, self.matches0[i]], axis=1).astype(np.int64).reshape(-1, 2)


def _squared_reprojection(warp_pixels: np.ndarray, visible: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """(N, M) squared distances from carried points to the other view's keypoints; inf where not visible."""
    d = ((warp_pixels[:, None, :] - targets[None, :, :]) ** 2).sum(-1)
    d[~visible] = np.inf
    return d


def ground_truth_matches(
    pixels0: np.ndarray,
    pixels1: np.ndarray,
    depth0: np.ndarray,
    depth1: np.ndarray,
    K: np.ndarray,
    T_0to1: np.ndarray,
    positive_px: float = 3.0,
    negative_px: float = 5.0,
    K1: np.ndarray | None = None,
) -> GroundTruthMatches:
    """Label every keypoint of both views (module docstring); ``K`` is view 0's intrinsics, ``K1`` view 1's
    (default ``K``, one camera)."""
    if not 0 < positive_px <= negative_px:
        raise ValueError(f"need 0 < positive_px <= negative_px, got {positive_px} and {negative_px}")
    p0 = np.asarray(pixels0, dtype=np.float64).reshape(-1, 2)
    p1 = np.asarray(pixels1, dtype=np.float64).reshape(-1, 2)
    n, m = len(p0), len(p1)
    matches0 = np.full(n, UNMATCHED, dtype=np.int64)
    matches1 = np.full(m, UNMATCHED, dtype=np.int64)
    K1 = K if K1 is None else K1
    w01 = warp_with_depth(depth0, depth1, K, T_0to1, p0, K1=K1)
    w10 = warp_with_depth(depth1, depth0, K1, invert_pose(T_0to1), p1, K1=K)
    matches0[~w01.has_depth] = IGNORE
    matches1[~w10.has_depth] = IGNORE
    if n == 0 or m == 0:
        return GroundTruthMatches(matches0, matches1)
    distance = np.maximum(
        _squared_reprojection(w01.pixels1, w01.visible, p1),
        _squared_reprojection(w10.pixels1, w10.visible, p0).T,
    )
    nearest1 = distance.argmin(axis=1)  # for each i, its nearest j
    nearest0 = distance.argmin(axis=0)  # for each j, its nearest i
    best0 = distance[np.arange(n), nearest1]
    best1 = distance[nearest0, np.arange(m)]
    # unmatched needs valid depth and nothing within the negative radius; the ring between is ignored
    matches0[w01.has_depth & (best0 <= negative_px**2)] = IGNORE
    matches1[w10.has_depth & (best1 <= negative_px**2)] = IGNORE
    i = np.arange(n)
    mutual = (nearest0[nearest1] == i) & (best0 < positive_px**2)
    matches0[i[mutual]] = nearest1[mutual]
    matches1[nearest1[mutual]] = i[mutual]
    return GroundTruthMatches(matches0, matches1)
