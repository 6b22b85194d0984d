"""Relative pose estimation (MVSEC-RPE) of one pair: matches -> essential matrix -> pose errors.

Side 0 is the event side at ``event_t`` (camera 0), side 1 the image at ``image_t`` (camera 1); for the
Image-Image baseline side 0 is the image at ``event_t``. ``T_0to1`` maps camera-0 coordinates into camera 1.

``num_inliers`` and ``inlier_ratio`` count the matches that survive the cheirality check of the chosen
pose (``PoseEstimate.pose_inliers``), the authors' and SuperGlue's inlier mask, not RANSAC's larger one.
``num_correct`` counts the matches within ``ransac_threshold_px`` of their epipolar lines under the
ground-truth pose (``metrics.epipolar_distance_px``), and ``match_precision`` is their share of the matches:
whether a pair failed for too few matches or for wrong ones, whatever RANSAC made of them.
``num_correct_3px`` loosens that to ``LOOSE_CORRECT_PX`` (LightGlue's positive radius, ``gt_matches``): a
match correct at 3 px but not at 1 px is the right point, poorly localised.

Status of a pair: ``ok``, ``no_events`` (empty event window), ``no_keypoints`` (either side has none),
``too_few_matches`` (fewer than ``min_matches``) or ``ransac_failed`` (``estimate_relative_pose`` gave no
pose). A failed pair is a counted failure: its errors are ``inf``, never an exception.
"""

from __future__ import annotations

import math

import numpy as np

from einexus.features import Features, MatcherConfig
from einexus.metrics import epipolar_distance_px, estimate_relative_pose, inlier_ratio, pose_error_deg

RANSAC_THRESHOLD_PX = 1.0
LOOSE_CORRECT_PX = 3.0

METRIC_COLUMNS = [
    "status",
    "num_events",
    "num_kpts0",
    "num_kpts1",
    "num_matches",
    "num_correct",
    "num_correct_3px",
    "match_precision",
    "num_inliers",
    "inlier_ratio",
    "err_R",
    "err_t",
    "pose_error",
]


def _row(status: str, num_events: int | None, n0: int | None = None, n1: int | None = None) -> dict:
    nan, inf = math.nan, math.inf
    return {
        "status": status,
        "num_events": nan if num_events is None else int(num_events),
        "num_kpts0": nan if n0 is None else int(n0),
        "num_kpts1": nan if n1 is None else int(n1),
        "num_matches": nan,
        "num_correct": nan,
        "num_correct_3px": nan,
        "match_precision": nan,
        "num_inliers": nan,
        "inlier_ratio": nan,
        "err_R": inf,
        "err_t": inf,
        "pose_error": inf,
    }


def evaluate_pair(
    f0: Features,
    f1: Features,
    K0: np.ndarray,
    K1: np.ndarray,
    T_0to1: np.ndarray,
    matcher: MatcherConfig,
    min_matches: int = 5,
    num_events: int | None = None,
    ransac_threshold_px: float = RANSAC_THRESHOLD_PX,
) -> dict:
    """The RPE row of one pair (``num_events == 0``: empty window; ``None``: not event-based)."""
    if num_events == 0:
        return _row("no_events", 0)
    n0, n1 = len(f0), len(f1)
    row = _row("ok", num_events, n0, n1)
    if n0 == 0 or n1 == 0:
        row["status"] = "no_keypoints"
        return row
    matches = matcher.match(f0, f1)
    pts0 = f0.pixels[matches[:, 0]]
    pts1 = f1.pixels[matches[:, 1]]
    distance = epipolar_distance_px(pts0, pts1, K0, K1, T_0to1)  # NaN without a baseline
    row["num_matches"] = len(matches)
    if len(matches) and not np.isnan(distance).any():
        row["num_correct"] = int((distance < ransac_threshold_px).sum())
        row["num_correct_3px"] = int((distance < LOOSE_CORRECT_PX).sum())
        row["match_precision"] = row["num_correct"] / len(matches)
    if len(matches) < max(min_matches, 5):  # the 5-point algorithm needs at least five
        row["status"] = "too_few_matches"
        return row
    est = estimate_relative_pose(pts0, pts1, K0, K1, threshold_px=ransac_threshold_px)
    if est is None:
        row["status"] = "ransac_failed"
        return row
    err_R, err_t, err = pose_error_deg(est.R, est.t, T_0to1)
    row.update(
        num_inliers=est.num_pose_inliers,
        inlier_ratio=inlier_ratio(est.num_pose_inliers, len(matches)),
        err_R=err_R,
        err_t=err_t,
        pose_error=err,
    )
    return row
