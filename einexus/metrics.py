"""The EI-Nexus evaluation metrics as pure functions (numpy + OpenCV, no I/O).

Each function scores one image pair (or one list of per-pair errors) and returns plain numbers or
arrays, so that the evaluation scripts can log, average and tabulate them however they like.

Conventions, chosen to reproduce the authors' evaluation code (ZhonghuaYi/EI-Nexus_official,
``core/metrics/*.py``) rather than a paraphrase of it:

* Points are ``(N, 2)`` pixel coordinates ordered ``(x, y)``.
* "Within a threshold" means ``<=`` (repeatability, MMA, homography/pose ratios), as in the authors'
  code. This matters: with an identity ground truth and integer pixel positions, errors of exactly
  1 px are common.
* A failed estimate is an error of ``np.inf``; ``error_auc`` and ``error_ratio`` decide with their
  ``count_failures`` switch whether such pairs count.
* Values that are undefined for a pair (a descriptor distance without any pairs) are ``np.nan``;
  summaries should skip ``nan`` (the authors average with ``v[np.isfinite(v)]``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

__all__ = [
    "PoseEstimate",
    "descriptor_angle_deg",
    "descriptor_distance",
    "error_auc",
    "error_ratio",
    "estimate_homography",
    "estimate_relative_pose",
    "homography_corner_error",
    "inlier_ratio",
    "match_errors",
    "matching_ratio",
    "mean_matching_accuracy",
    "nearest_neighbour_pairs",
    "points_in_image",
    "pose_error_deg",
    "repeatability",
    "rotation_error_deg",
    "translation_error_deg",
    "warp_points_homography",
]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]
BoolArray = NDArray[np.bool_]


# ----------------------------------------------------------------------------------------------
# helpers


def _points(pts: ArrayLike, name: str) -> FloatArray:
    """Return ``pts`` as a float64 ``(N, 2)`` array; an empty input becomes ``(0, 2)``."""
    a = np.asarray(pts, dtype=np.float64)
    if a.size == 0:
        return a.reshape(0, 2)
    if a.ndim != 2 or a.shape[1] != 2:
        raise ValueError(f"{name} must have shape (N, 2), got {a.shape}")
    return a


def _matrix(m: ArrayLike, name: str, shape: tuple[int, int]) -> FloatArray:
    a = np.asarray(m, dtype=np.float64)
    if a.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {a.shape}")
    return a


def _same_length(a: np.ndarray, b: np.ndarray, what: str) -> None:
    if len(a) != len(b):
        raise ValueError(f"{what} must have the same length, got {len(a)} and {len(b)}")


def _on_one_line(p: FloatArray, tol_px: float) -> bool:
    """Whether the points lie within ``tol_px`` (RMS) of one line: a degenerate set from which neither an
    essential matrix nor a homography is determined, though OpenCV would still return one."""
    spread = np.linalg.svd(p - p.mean(axis=0), compute_uv=False)
    return float(spread[-1]) <= tol_px * np.sqrt(len(p))


def _error_array(errors: ArrayLike, count_failures: bool) -> FloatArray:
    """Flatten per-pair errors and apply the failure policy (non-finite = failed pair)."""
    e = np.asarray(errors, dtype=np.float64).ravel()
    finite = np.isfinite(e)
    if np.any(e[finite] < 0):
        raise ValueError("errors must be non-negative")
    if count_failures:
        return np.where(finite, e, np.inf)
    return e[finite]


def _trapezoid(y: FloatArray, x: FloatArray) -> float:
    # Written out because np.trapz is gone in numpy 2.x and np.trapezoid is missing in 1.26.
    return float(np.sum((x[1:] - x[:-1]) * (y[1:] + y[:-1])) / 2.0)


def _nn_distances(query: FloatArray, ref: FloatArray) -> tuple[FloatArray, IntArray]:
    """Distance to, and index of, the nearest ``ref`` point for each ``query`` point (both non-empty)."""
    dist, idx = cKDTree(ref).query(query, k=1)
    return np.asarray(dist, dtype=np.float64), np.asarray(idx, dtype=np.intp)


# ----------------------------------------------------------------------------------------------
# generic error summaries (pose and homography)


def error_auc(errors: ArrayLike, thresholds: Sequence[float], count_failures: bool = False) -> list[float]:
    """Area under the cumulative error curve up to each threshold, as a fraction in [0, 1].

    The SuperGlue / EI-Nexus algorithm: sort the errors, recall = (1..n)/n, prepend (0, 0), keep the
    points with error strictly below the threshold, close the curve at (thr, last recall) and
    divide the trapezoid area by thr. Used for both pose (degrees) and homography (pixels) AUC.

    Failures are non-finite errors. With ``count_failures=False`` (the authors' ``compute_auc``)
    they are dropped before the curve is built, so they do not lower the AUC; with ``True`` they stay
    in n as infinite errors (SuperGlue, glue-factory), which does. No usable errors (every item failed
    with ``count_failures=False``, or no items) gives NaN: an area over zero items is no measurement, where
    the authors' ``compute_auc`` would report 0.0 and so read as the worst possible result.
    """
    thr = [float(t) for t in thresholds]
    if any(not (t > 0 and np.isfinite(t)) for t in thr):
        raise ValueError(f"thresholds must be positive and finite, got {thresholds!r}")
    errs = np.sort(_error_array(errors, count_failures))
    n = errs.size
    if n == 0:
        return [float("nan")] * len(thr)
    recall = np.r_[0.0, np.arange(1, n + 1) / n]
    errs = np.r_[0.0, errs]
    aucs = []
    for t in thr:
        last = int(np.searchsorted(errs, t))  # >= 1 because errs[0] == 0 < t
        x = np.r_[errs[:last], t]
        y = np.r_[recall[:last], recall[last - 1]]
        aucs.append(_trapezoid(y, x) / t)
    return aucs


def error_ratio(errors: ArrayLike, threshold: float, count_failures: bool = True) -> float:
    """Fraction of pairs whose error is ``<= threshold`` (the paper's ``ratio@thr`` columns).

    The default differs from ``error_auc`` on purpose: the authors score a failed pair as an
    incorrect one (ratio 0.0, kept in the mean), i.e. ``count_failures=True``; ``False`` drops
    non-finite errors first. No usable errors gives NaN, as in ``error_auc``: a fraction of zero pairs.
    """
    errs = _error_array(errors, count_failures)
    if errs.size == 0:
        return float("nan")
    return float(np.mean(errs <= float(threshold)))


def inlier_ratio(num_inliers: int, num_matches: int) -> float:
    """Inliers over matches; 0.0 when there are no matches. ``he_inlier`` counts the homography's RANSAC
    inliers, ``rpe_inlier`` the pose's after the cheirality check (``PoseEstimate.pose_inliers``)."""
    if num_matches <= 0:
        return 0.0
    return float(num_inliers) / float(num_matches)


# ----------------------------------------------------------------------------------------------
# relative pose


@dataclass(frozen=True, eq=False)
class PoseEstimate:
    """A relative pose from matches: ``x1 = R @ x0 + t`` with ``t`` of unit norm (scale is unknown).

    Two masks over the input matches, because two readers need different ones:

    * ``pose_inliers``: the matches that survive ``cv2.recoverPose``'s cheirality check for the chosen
      pose (RANSAC's inliers whose triangulated point lies in front of both cameras). This is what the
      authors' ``RelativePoseEstimation`` and SuperGlue's ``estimate_pose`` return as the inlier mask, and
      so the reference definition of the pose inlier ratio (``rpe_inlier``);
    * ``inliers`` (count ``num_inliers``): RANSAC's mask before that check, a superset, which the
      benchmark's reliability check on ground-truth matches reads.
    """

    R: FloatArray
    t: FloatArray
    inliers: BoolArray
    num_inliers: int
    pose_inliers: BoolArray

    @property
    def num_pose_inliers(self) -> int:
        return int(self.pose_inliers.sum())


def estimate_relative_pose(
    kpts0: ArrayLike,
    kpts1: ArrayLike,
    K0: ArrayLike,
    K1: ArrayLike,
    threshold_px: float = 1.0,
    confidence: float = 0.999,
) -> PoseEstimate | None:
    """Essential-matrix RANSAC + cheirality on matched pixels; ``None`` whenever it cannot succeed.

    Points are normalised with ``K^-1`` so that one threshold serves both cameras; the pixel threshold
    becomes ``threshold_px / mean(fx0, fy1)``, the reference's normalisation exactly: the authors' and
    SuperGlue's ``mean([K0[0, 0], K1[1, 1], K0[0, 0], K1[1, 1]])``, which pairs camera 0's fx with camera
    1's fy. It is kept for reproduction, asymmetry and all: where both sides are one sensor (MVSEC, EC) it
    is the mean of all four focal lengths; it differs only where the intrinsics differ (the rig).
    ``cv2.recoverPose`` runs with its default distance threshold (50), as the reference's does: its
    ``1e9`` argument, passed positionally, selects the overload without ``distanceThresh`` in OpenCV's
    Python bindings (checked with OpenCV 4.14: the same count as the default; ``distanceThresh=1e9``
    gives another).

    OpenCV may return several stacked 3x3 candidates; the one with the most cheirality-consistent inliers
    wins, each checked against RANSAC's mask (a deviation from the reference, which passes one
    mask through all candidates, so that a later candidate sees the earlier ones' narrowing). Fewer than 5
    matches, fewer than 5 distinct points in either image (OpenCV would otherwise "succeed" on identical
    points), points on one line (within the threshold) in either image, non-finite input, no candidate
    with a positive inlier count, and any ``cv2.error`` all give ``None``:
    a failed pair, never a crash, nor an arbitrary pose.
    """
    p0 = _points(kpts0, "kpts0")
    p1 = _points(kpts1, "kpts1")
    _same_length(p0, p1, "kpts0 and kpts1")
    K0 = _matrix(K0, "K0", (3, 3))
    K1 = _matrix(K1, "K1", (3, 3))
    if len(p0) < 5 or not (np.isfinite(p0).all() and np.isfinite(p1).all()):
        return None
    if len(np.unique(p0, axis=0)) < 5 or len(np.unique(p1, axis=0)) < 5:
        return None
    if _on_one_line(p0, threshold_px) or _on_one_line(p1, threshold_px):
        return None

    def normalise(p: FloatArray, K: FloatArray) -> FloatArray:
        h = np.c_[p, np.ones(len(p))] @ np.linalg.inv(K).T
        return np.ascontiguousarray(h[:, :2] / h[:, 2:])

    n0 = normalise(p0, K0)
    n1 = normalise(p1, K1)
    mean_focal = float(np.mean([K0[0, 0], K1[1, 1]]))  # the reference's mean(fx0, fy1, fx0, fy1)
    try:
        E, mask = cv2.findEssentialMat(
            n0, n1, np.eye(3), threshold=threshold_px / mean_focal, prob=confidence, method=cv2.RANSAC
        )
        if E is None or mask is None:
            return None
        E = np.asarray(E, dtype=np.float64)
        if E.ndim != 2 or E.shape[1] != 3 or E.shape[0] == 0 or E.shape[0] % 3 != 0:
            return None
        best: tuple[FloatArray, FloatArray, np.ndarray] | None = None
        best_n = 0
        for cand in np.split(E, E.shape[0] // 3):
            if not np.isfinite(cand).all():
                continue
            # recoverPose narrows the mask it is given; pass a copy so every candidate sees RANSAC's.
            n, R, t, checked = cv2.recoverPose(cand, n0, n1, np.eye(3), mask=mask.copy())
            if n > best_n:
                best_n, best = int(n), (R, t, checked)
    except cv2.error:
        return None
    if best is None:
        return None
    R, t = np.asarray(best[0], dtype=np.float64), np.asarray(best[1], dtype=np.float64).ravel()
    norm = float(np.linalg.norm(t))
    if not (np.isfinite(R).all() and np.isfinite(t).all()) or norm == 0.0:
        return None
    inliers = np.asarray(mask).ravel() > 0
    pose_inliers = np.asarray(best[2]).ravel() > 0  # recoverPose's output: RANSAC's mask, narrowed
    return PoseEstimate(
        R=R, t=t / norm, inliers=inliers, num_inliers=int(inliers.sum()), pose_inliers=pose_inliers
    )


def rotation_error_deg(R: ArrayLike, R_gt: ArrayLike) -> float:
    """Angle of the residual rotation ``R^T R_gt`` in degrees (cosine clipped against round-off)."""
    R = _matrix(R, "R", (3, 3))
    R_gt = _matrix(R_gt, "R_gt", (3, 3))
    cos = (np.trace(R.T @ R_gt) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))


def translation_error_deg(t: ArrayLike, t_gt: ArrayLike, min_gt_norm: float = 1e-6) -> float:
    """Angle between ``t`` and ``t_gt`` in degrees, folded to ``min(e, 180 - e)``.

    Folding is needed because an essential matrix fixes t only up to sign. If ``||t_gt|| <
    min_gt_norm`` (pure rotation) the direction is undefined and the error is 0.0, so the pose error
    reduces to the rotation error: SuperGlue's ``ignore_gt_t_thr`` rule, and what the authors' code
    ends up with (its ``t_err`` is then nan and ``pose_err`` falls back to ``R_err``). An estimate
    with zero norm carries no direction and gets the worst folded error, 90.0.
    """
    t = np.asarray(t, dtype=np.float64).ravel()
    t_gt = np.asarray(t_gt, dtype=np.float64).ravel()
    if t.shape != (3,) or t_gt.shape != (3,):
        raise ValueError(f"t and t_gt must have 3 elements, got {t.shape} and {t_gt.shape}")
    n_gt = float(np.linalg.norm(t_gt))
    if n_gt < min_gt_norm:
        return 0.0
    n = float(np.linalg.norm(t))
    if n == 0.0:
        return 90.0
    e = float(np.degrees(np.arccos(np.clip(np.dot(t, t_gt) / (n * n_gt), -1.0, 1.0))))
    return min(e, 180.0 - e)


def pose_error_deg(R: ArrayLike, t: ArrayLike, T_gt: ArrayLike) -> tuple[float, float, float]:
    """``(rotation error, translation error, max of both)`` in degrees against a GT ``T_0to1``.

    ``T_gt`` is 4x4 (or 3x4) and maps camera-0 coordinates to camera 1, the convention of
    ``cv2.recoverPose`` and of ``PoseEstimate``. The max is the paper's pose error for AUC/ratios.
    """
    T = np.asarray(T_gt, dtype=np.float64)
    if T.shape not in ((4, 4), (3, 4)):
        raise ValueError(f"T_gt must have shape (4, 4) or (3, 4), got {T.shape}")
    err_R = rotation_error_deg(R, T[:3, :3])
    err_t = translation_error_deg(t, T[:3, 3])
    return err_R, err_t, max(err_R, err_t)


def epipolar_distance_px(
    pts0: ArrayLike, pts1: ArrayLike, K0: ArrayLike, K1: ArrayLike, T_gt: ArrayLike
) -> FloatArray:
    """Per match, the larger of its two point-to-epipolar-line distances in pixels under the pose ``T_gt``
    (camera 0 to 1): how far a match is from being geometrically possible, whatever RANSAC then keeps.
    NaN for every match when ``T_gt`` has no translation (no epipolar geometry)."""
    p0, p1 = _points(pts0, "pts0"), _points(pts1, "pts1")
    _same_length(p0, p1, "pts0 and pts1")
    T = np.asarray(T_gt, dtype=np.float64)
    R, t = T[:3, :3], T[:3, 3]
    if len(p0) == 0 or np.linalg.norm(t) < 1e-9:
        return np.full(len(p0), np.nan)
    tx = np.array([[0.0, -t[2], t[1]], [t[2], 0.0, -t[0]], [-t[1], t[0], 0.0]])
    F = np.linalg.inv(_matrix(K1, "K1", (3, 3))).T @ tx @ R @ np.linalg.inv(_matrix(K0, "K0", (3, 3)))
    # OpenCV's epipolar lines come normalised (a^2 + b^2 = 1): a point's distance is |line . (x, y, 1)|
    lines1 = cv2.computeCorrespondEpilines(p0.reshape(-1, 1, 2), 1, F).reshape(-1, 3)
    lines0 = cv2.computeCorrespondEpilines(p1.reshape(-1, 1, 2), 2, F).reshape(-1, 3)
    d1 = np.abs(np.sum(lines1[:, :2] * p1, axis=1) + lines1[:, 2])
    d0 = np.abs(np.sum(lines0[:, :2] * p0, axis=1) + lines0[:, 2])
    return np.maximum(d0, d1)


# ----------------------------------------------------------------------------------------------
# keypoints and descriptors


def points_in_image(pts: ArrayLike, width: int, height: int) -> BoolArray:
    """Mask of points inside a ``width`` x ``height`` image (``0 <= x < W``, ``0 <= y < H``).

    With ``warp_points_homography`` this restricts repeatability/VDD to the shared view, as the
    authors' ``keep_true_points`` does before comparing two point sets.
    """
    p = _points(pts, "pts")
    return (p[:, 0] >= 0) & (p[:, 0] < width) & (p[:, 1] >= 0) & (p[:, 1] < height)


def repeatability(kpts0: ArrayLike, kpts1: ArrayLike, eps: float) -> float:
    """Share of keypoints, over both sets, whose nearest neighbour in the other set is ``<= eps`` px.

    ``(valid0 + valid1) / (|kpts0| + |kpts1|)``, the supplement's definition; both sets must be in
    the same image frame (warp and filter first). 0.0 when either set is empty.
    """
    p0 = _points(kpts0, "kpts0")
    p1 = _points(kpts1, "kpts1")
    if len(p0) == 0 or len(p1) == 0:
        return 0.0
    d0, _ = _nn_distances(p0, p1)
    d1, _ = _nn_distances(p1, p0)
    return float((np.count_nonzero(d0 <= eps) + np.count_nonzero(d1 <= eps)) / (len(p0) + len(p1)))


def nearest_neighbour_pairs(kpts0: ArrayLike, kpts1: ArrayLike, eps: float) -> tuple[IntArray, IntArray]:
    """Indices ``(i, j)``: point ``i`` of set 0 whose nearest neighbour ``j`` in set 1 is ``<= eps`` px.

    These are the "valid" (repeated) keypoints whose descriptors VDD/VDA compare. The authors pool
    both directions: concatenate ``nearest_neighbour_pairs(a, b)`` with the swapped result of
    ``nearest_neighbour_pairs(b, a)`` to reproduce their numbers.
    """
    p0 = _points(kpts0, "kpts0")
    p1 = _points(kpts1, "kpts1")
    if len(p0) == 0 or len(p1) == 0:
        return np.zeros(0, dtype=np.intp), np.zeros(0, dtype=np.intp)
    d, j = _nn_distances(p0, p1)
    keep = d <= eps
    return np.flatnonzero(keep).astype(np.intp), j[keep]


def _paired_descriptors(desc0: ArrayLike, desc1: ArrayLike) -> tuple[FloatArray, FloatArray]:
    d0 = np.asarray(desc0, dtype=np.float64)
    d1 = np.asarray(desc1, dtype=np.float64)
    if d0.size == 0 and d1.size == 0:
        return d0.reshape(0, 0), d1.reshape(0, 0)
    if d0.ndim != 2 or d0.shape != d1.shape:
        raise ValueError(f"desc0 and desc1 must be paired (N, D) arrays, got {d0.shape} and {d1.shape}")
    return d0, d1


def descriptor_distance(desc0: ArrayLike, desc1: ArrayLike) -> float:
    """VDD: mean L2 distance between paired descriptor rows; ``nan`` when there are no pairs.

    Rows are used as given (callers pass the L2-normalised descriptors), because renormalising
    would hide a network whose descriptors are not unit length. ``nan`` lets summaries skip pairs
    without repeated keypoints instead of counting them as a perfect 0.
    """
    d0, d1 = _paired_descriptors(desc0, desc1)
    if len(d0) == 0:
        return float("nan")
    return float(np.mean(np.linalg.norm(d0 - d1, axis=1)))


def descriptor_angle_deg(desc0: ArrayLike, desc1: ArrayLike) -> float:
    """VDA: mean angle in degrees between paired descriptor rows; ``nan`` when there are no pairs.

    ``arccos`` of the clipped cosine similarity, which is what the authors' code computes (the
    formula printed in the paper is a typo). A zero-norm row has no angle and makes the result nan.
    """
    d0, d1 = _paired_descriptors(desc0, desc1)
    if len(d0) == 0:
        return float("nan")
    with np.errstate(invalid="ignore", divide="ignore"):
        cos = np.sum(d0 * d1, axis=1) / (np.linalg.norm(d0, axis=1) * np.linalg.norm(d1, axis=1))
    return float(np.mean(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))))


# ----------------------------------------------------------------------------------------------
# matches and homographies


def warp_points_homography(pts: ArrayLike, H: ArrayLike) -> FloatArray:
    """Map ``(N, 2)`` points through a 3x3 homography; points sent to infinity come back non-finite."""
    p = _points(pts, "pts")
    H = _matrix(H, "H", (3, 3))
    h = np.c_[p, np.ones(len(p))] @ H.T
    with np.errstate(divide="ignore", invalid="ignore"):
        return h[:, :2] / h[:, 2:]


def match_errors(pts0: ArrayLike, pts1: ArrayLike, H_gt: ArrayLike | None = None) -> FloatArray:
    """Per-match reprojection error: distance from ``pts1`` to the GT location of ``pts0`` in image 1.

    ``H_gt`` maps image 0 to image 1; ``None`` means the same frame (identity), as for the paper's
    same-time event/image pairs.
    """
    p0 = _points(pts0, "pts0")
    p1 = _points(pts1, "pts1")
    _same_length(p0, p1, "pts0 and pts1")
    if H_gt is not None:
        p0 = warp_points_homography(p0, H_gt)
    return np.linalg.norm(p0 - p1, axis=1)


def mean_matching_accuracy(errors: ArrayLike, thresholds: Sequence[float]) -> list[float]:
    """MMA@thr: fraction of a pair's matches with reprojection error ``<= thr`` (see ``match_errors``).

    A pair without matches scores 0.0 at every threshold, as the authors' per-pair metric does; a
    non-finite error counts as a wrong match.
    """
    e = np.asarray(errors, dtype=np.float64).ravel()
    if e.size == 0:
        return [0.0 for _ in thresholds]
    return [float(np.mean(e <= float(t))) for t in thresholds]


def matching_ratio(num_matches: int, num_kpts0: int, num_kpts1: int) -> float:
    """MR: matches over the smaller keypoint count, ``num_matches / min(num_kpts0, num_kpts1)``.

    This is the authors' ``MatchingRatio`` (``core/metrics/matching_metrics.py`` in
    ZhonghuaYi/EI-Nexus_official, logged as "MR"): it counts every returned match, correct or not,
    and needs no ground truth. 0.0 when either image has no keypoints.
    """
    smaller = min(num_kpts0, num_kpts1)
    if smaller <= 0:
        return 0.0
    return float(num_matches) / float(smaller)


def estimate_homography(
    pts0: ArrayLike, pts1: ArrayLike, threshold_px: float = 3.0
) -> tuple[FloatArray, BoolArray] | None:
    """RANSAC homography from matches: ``(H, inlier mask)``, or ``None`` when it cannot be estimated.

    Fewer than 4 matches, points on one line (within the threshold) on either side, OpenCV returning no
    model, a non-finite model, or a ``cv2.error`` all give ``None`` so that the pair is scored as a failure
    (corner error ``inf``).
    """
    p0 = _points(pts0, "pts0")
    p1 = _points(pts1, "pts1")
    _same_length(p0, p1, "pts0 and pts1")
    if len(p0) < 4 or not (np.isfinite(p0).all() and np.isfinite(p1).all()):
        return None
    if _on_one_line(p0, threshold_px) or _on_one_line(p1, threshold_px):
        return None
    try:
        H, mask = cv2.findHomography(p0, p1, method=cv2.RANSAC, ransacReprojThreshold=threshold_px)
    except cv2.error:
        return None
    if H is None or mask is None:
        return None
    H = np.asarray(H, dtype=np.float64)
    if H.shape != (3, 3) or not np.isfinite(H).all():
        return None
    return H, np.asarray(mask).ravel() > 0


def homography_corner_error(H_est: ArrayLike | None, H_gt: ArrayLike, width: int, height: int) -> float:
    """Mean distance between the image corners warped by ``H_est`` and by ``H_gt`` (pixels).

    The corners are the corner pixel centres ``(0, 0), (W-1, 0), (0, H-1), (W-1, H-1)``, as in the
    authors' code. A missing estimate, or one that sends a corner to infinity, gives ``inf``.
    """
    if H_est is None:
        return float("inf")
    w, h = float(width) - 1.0, float(height) - 1.0
    corners = np.array([[0.0, 0.0], [w, 0.0], [0.0, h], [w, h]])
    diff = warp_points_homography(corners, H_est) - warp_points_homography(corners, H_gt)
    err = float(np.mean(np.linalg.norm(diff, axis=1)))
    return err if np.isfinite(err) else float("inf")
