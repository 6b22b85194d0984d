"""Similarity of event and image features at the same time and camera (ground truth: the identity).

Per frame, side 0 is the event side (the student on the event tensor, or the teacher on the count image)
and side 1 the image extractor on the frame at the window's end:

* ``repeatability@{1,3}``: ``metrics.repeatability`` of the two keypoint sets;
* ``vdd@{1,3}`` / ``vda@{1,3}``: descriptor distance / angle over the *mutual* nearest-neighbour keypoint
  pairs within epsilon (pairs ``(i, j)`` found by ``metrics.nearest_neighbour_pairs`` in both directions);
  ``nan`` when no pair is that close;
* matches of the configured matcher: ``mma@{1,3}`` (reprojection error with the identity), ``mr``
  (matches over the smaller keypoint count);
* RANSAC homography on the matches (3 px): ``he_inlier`` (inlier ratio) and ``he_error`` (mean corner
  error against the identity, ``inf`` when it fails).

Every frame gives one row with a ``status``: ``ok``, ``no_events`` (empty window), ``no_keypoints`` (either
side has none), ``too_few_matches`` (fewer than ``max(min_matches, 4)``) or ``homography_failed``. Metrics
that could still be computed are kept in a failed row (for inspection); summaries use the ok rows for
means and count failed rows as an infinite corner error.
"""

from __future__ import annotations

import math

import numpy as np

from einexus.features import Features, MatcherConfig
from einexus.metrics import (
    descriptor_angle_deg,
    descriptor_distance,
    estimate_homography,
    homography_corner_error,
    inlier_ratio,
    match_errors,
    matching_ratio,
    mean_matching_accuracy,
    nearest_neighbour_pairs,
    repeatability,
)

EPSILONS = (1, 3)
HOMOGRAPHY_THRESHOLD_PX = 3.0
MIN_HOMOGRAPHY_MATCHES = 4

METRIC_COLUMNS = [
    "status",
    "num_events",
    "num_kpts0",
    "num_kpts1",
    *(f"repeatability@{e}" for e in EPSILONS),
    *(f"vdd@{e}" for e in EPSILONS),
    *(f"vda@{e}" for e in EPSILONS),
    "num_matches",
    *(f"mma@{e}" for e in EPSILONS),
    "mr",
    "num_inliers",
    "he_inlier",
    "he_error",
]


def mutual_pairs(kpts0: np.ndarray, kpts1: np.ndarray, eps: float) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs ``(i, j)``: ``j`` is the nearest of set 1 to ``i``, ``i`` the nearest of set 0 to ``j``,
    and they lie within ``eps`` px (``<=``)."""
    i01, j01 = nearest_neighbour_pairs(kpts0, kpts1, eps)
    i10, j10 = nearest_neighbour_pairs(kpts1, kpts0, eps)
    back = np.full(len(kpts1), -1, dtype=np.intp)
    back[i10] = j10
    keep = back[j01] == i01
    return i01[keep], j01[keep]


def _row(status: str, num_events: int | None, n0: int | None = None, n1: int | None = None) -> dict:
    nan = math.nan
    row: dict = {c: nan for c in METRIC_COLUMNS}
    row.update(
        status=status,
        num_events=nan if num_events is None else int(num_events),
        num_kpts0=nan if n0 is None else int(n0),
        num_kpts1=nan if n1 is None else int(n1),
        he_error=math.inf,
    )
    return row


def evaluate_frame(
    f0: Features,
    f1: Features,
    width: int,
    height: int,
    matcher: MatcherConfig,
    min_matches: int = 5,
    num_events: int | None = None,
) -> dict:
    """The similarity row of one frame: event-side features ``f0`` against image features ``f1``.

    ``num_events == 0`` marks an empty window (status ``no_events``); ``None`` means not event-based.
    Never raises for degenerate input: it reports a status instead.
    """
    if num_events == 0:
        return _row("no_events", 0)
    n0, n1 = len(f0), len(f1)
    row = _row("ok", num_events, n0, n1)
    if n0 == 0 or n1 == 0:
        row["status"] = "no_keypoints"
        return row
    k0, k1 = f0.pixels, f1.pixels
    for e in EPSILONS:
        row[f"repeatability@{e}"] = repeatability(k0, k1, e)
        i, j = mutual_pairs(k0, k1, e)
        row[f"vdd@{e}"] = descriptor_distance(f0.descriptors[i], f1.descriptors[j])
        row[f"vda@{e}"] = descriptor_angle_deg(f0.descriptors[i], f1.descriptors[j])
    matches = matcher.match(f0, f1)
    pts0, pts1 = k0[matches[:, 0]], k1[matches[:, 1]]
    row["num_matches"] = len(matches)
    errors = match_errors(pts0, pts1)
    for e, mma in zip(EPSILONS, mean_matching_accuracy(errors, EPSILONS), strict=True):
        row[f"mma@{e}"] = mma
    row["mr"] = matching_ratio(len(matches), n0, n1)
    if len(matches) < max(min_matches, MIN_HOMOGRAPHY_MATCHES):
        row["status"] = "too_few_matches"
        return row
    est = estimate_homography(pts0, pts1, HOMOGRAPHY_THRESHOLD_PX)
    if est is None:
        row["status"] = "homography_failed"
        return row
    H, inliers = est
    row["num_inliers"] = int(inliers.sum())
    row["he_inlier"] = inlier_ratio(int(inliers.sum()), len(matches))
    row["he_error"] = homography_corner_error(H, np.eye(3), width, height)
    if not math.isfinite(row["he_error"]):
        row["status"] = "homography_failed"
    return row
