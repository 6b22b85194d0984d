"""Hand-computed checks of einexus.metrics (every expected value is worked out in a comment)."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from einexus import metrics as m


def rot_z(deg: float) -> np.ndarray:
    a = math.radians(deg)
    return np.array([[math.cos(a), -math.sin(a), 0.0], [math.sin(a), math.cos(a), 0.0], [0.0, 0.0, 1.0]])


def pose_matrix(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


# ---------------------------------------------------------------------------------------------
# error_auc / error_ratio / inlier_ratio


def test_error_auc_hand_computed():
    # curve (0,0) (1,1/3) (2,2/3) (3,1) closed at (4,1): areas 1/6 + 1/2 + 5/6 + 1 = 2.5 -> /4
    assert m.error_auc([1, 2, 3], [4]) == pytest.approx([0.625])
    # thr 2 keeps errors < 2: (0,0) (1,1/3) closed at (2,1/3): 1/6 + 1/3 = 0.5 -> /2
    # thr 10: 1.5 up to error 3, then 7 * 1 -> 8.5 / 10
    # thr 1: only (0,0) is below 1, closed at (1,0): area 0
    assert m.error_auc([3, 1, 2], [2, 10, 1]) == pytest.approx([0.25, 0.85, 0.0])


def test_error_auc_failure_switch():
    errs = [1, 2, 3, np.inf]
    # dropped (the authors' default): same as [1, 2, 3]
    assert m.error_auc(errs, [4]) == pytest.approx([0.625])
    assert m.error_auc([1, 2, 3, np.nan], [4], count_failures=False) == pytest.approx([0.625])
    # kept in n: recall steps of 1/4: 1/8 + 3/8 + 5/8 + 3/4 = 1.875 -> /4
    assert m.error_auc(errs, [4], count_failures=True) == pytest.approx([0.46875])
    assert m.error_auc([1, 2, 3, np.nan], [4], count_failures=True) == pytest.approx([0.46875])


def test_error_auc_edge_cases():
    # an area over zero items is no measurement: NaN, not the 0.0 of the authors' compute_auc
    assert all(math.isnan(a) for a in m.error_auc([], [5, 10]))
    assert math.isnan(m.error_auc([np.inf, np.nan], [5])[0])
    # counted, every failure is a miss over a real item: a measured 0
    assert m.error_auc([np.inf], [5], count_failures=True) == [0.0]
    assert math.isnan(m.error_auc([], [5], count_failures=True)[0])  # no items at all
    assert m.error_auc([0.0, 0.0], [5]) == pytest.approx([1.0])
    with pytest.raises(ValueError):
        m.error_auc([1.0, -1.0], [5])
    with pytest.raises(ValueError):
        m.error_auc([1.0], [0])


def test_error_ratio():
    errs = [1.0, 5.0, 10.0, np.inf]
    # 1 and 5 are <= 5 (boundary included, as in the authors' code)
    assert m.error_ratio(errs, 5) == pytest.approx(0.5)  # failure counted as wrong (default)
    assert m.error_ratio(errs, 5, count_failures=False) == pytest.approx(2 / 3)
    assert m.error_ratio([1.0, np.nan], 5) == pytest.approx(0.5)
    assert m.error_ratio(errs, 0.5) == 0.0
    assert math.isnan(m.error_ratio([], 5))
    assert math.isnan(m.error_ratio([np.inf], 5, count_failures=False))
    assert m.error_ratio([np.inf], 5) == 0.0  # one pair, missed


def test_inlier_ratio():
    assert m.inlier_ratio(30, 40) == pytest.approx(0.75)
    assert m.inlier_ratio(0, 0) == 0.0


# ---------------------------------------------------------------------------------------------
# pose errors


def test_rotation_error_known_angle():
    assert m.rotation_error_deg(rot_z(10), np.eye(3)) == pytest.approx(10.0)
    assert m.rotation_error_deg(np.eye(3), rot_z(10)) == pytest.approx(10.0)
    assert m.rotation_error_deg(rot_z(25), rot_z(-5)) == pytest.approx(30.0)
    assert m.rotation_error_deg(rot_z(180), np.eye(3)) == pytest.approx(180.0)
    R, _ = cv2.Rodrigues(np.array([0.3, -0.2, 0.7]))
    assert m.rotation_error_deg(R, R) == pytest.approx(0.0, abs=1e-6)  # no nan from round-off


def test_translation_error_sign_ambiguity_and_angles():
    t = np.array([0.3, -0.4, 0.5])
    assert m.translation_error_deg(t, -t) == pytest.approx(0.0, abs=1e-5)  # arccos round-off
    assert m.translation_error_deg(t, 7 * t) == pytest.approx(0.0, abs=1e-5)
    assert m.translation_error_deg([1, 0, 0], [0, 1, 0]) == pytest.approx(90.0)
    c, s = math.cos(math.radians(30)), math.sin(math.radians(30))
    assert m.translation_error_deg([1, 0, 0], [5 * c, 5 * s, 0]) == pytest.approx(30.0)
    assert m.translation_error_deg([-1, 0, 0], [c, s, 0]) == pytest.approx(30.0)  # 150 folds to 30


def test_translation_error_degenerate_norms():
    assert m.translation_error_deg([1, 0, 0], [0, 0, 0]) == 0.0  # pure rotation: ignored
    assert m.translation_error_deg([0, 0, 0], [1, 0, 0]) == 90.0  # no direction: worst folded
    with pytest.raises(ValueError):
        m.translation_error_deg([1, 0], [1, 0, 0])


def test_pose_error_deg():
    a = math.radians(20)
    T = pose_matrix(rot_z(10), np.array([0.0, 0.0, 2.0]))
    err_R, err_t, err = m.pose_error_deg(np.eye(3), [0.0, math.sin(a), math.cos(a)], T)
    assert (err_R, err_t, err) == pytest.approx((10.0, 20.0, 20.0))
    assert m.pose_error_deg(np.eye(3), [0, 0, 1], T[:3]) == pytest.approx((10.0, 0.0, 10.0))
    with pytest.raises(ValueError):
        m.pose_error_deg(np.eye(3), [0, 0, 1], np.eye(3))


# ---------------------------------------------------------------------------------------------
# relative pose estimation


K0 = np.array([[500.0, 0.0, 320.0], [0.0, 510.0, 240.0], [0.0, 0.0, 1.0]])
K1 = np.array([[480.0, 0.0, 330.0], [0.0, 470.0, 235.0], [0.0, 0.0, 1.0]])


def synthetic_matches(n: int = 200, seed: int = 0):
    rng = np.random.default_rng(seed)
    X0 = np.c_[rng.uniform(-2, 2, n), rng.uniform(-1.5, 1.5, n), rng.uniform(4, 8, n)]
    R, _ = cv2.Rodrigues(np.array([0.05, 0.15, -0.08]))  # about 10 degrees
    t = np.array([0.6, -0.1, 0.15])
    X1 = X0 @ R.T + t
    assert (X1[:, 2] > 0).all()

    def project(X, K):
        x = X @ K.T
        return x[:, :2] / x[:, 2:]

    return project(X0, K0), project(X1, K1), R, t


def test_estimate_relative_pose_recovers_synthetic_pose():
    p0, p1, R, t = synthetic_matches()
    est = m.estimate_relative_pose(p0, p1, K0, K1)
    assert est is not None
    assert m.rotation_error_deg(est.R, R) < 0.1
    assert m.translation_error_deg(est.t, t) < 0.5
    assert np.linalg.norm(est.t) == pytest.approx(1.0)
    assert est.inliers.dtype == bool and est.inliers.shape == (len(p0),)
    assert est.num_inliers == int(est.inliers.sum()) >= 0.95 * len(p0)
    assert max(m.pose_error_deg(est.R, est.t, pose_matrix(R, t))) < 0.5


def test_estimate_relative_pose_normalises_threshold(monkeypatch):
    seen = {}
    real = cv2.findEssentialMat

    def spy(*args, **kwargs):
        seen.update(kwargs)
        return real(*args, **kwargs)

    monkeypatch.setattr(cv2, "findEssentialMat", spy)
    p0, p1, _, _ = synthetic_matches(50)
    assert m.estimate_relative_pose(p0, p1, K0, K1, threshold_px=2.0, confidence=0.99) is not None
    # the reference's mean(fx0, fy1, fx0, fy1): camera 0's fx with camera 1's fy, not all four
    assert seen["threshold"] == pytest.approx(2.0 / np.mean([500, 470]))
    assert seen["threshold"] != pytest.approx(2.0 / np.mean([500, 510, 480, 470]))
    assert seen["prob"] == 0.99


def test_estimate_relative_pose_failures_return_none():
    p0, p1, _, _ = synthetic_matches()
    assert m.estimate_relative_pose(p0[:4], p1[:4], K0, K1) is None
    same = np.tile([[100.0, 120.0]], (30, 1))
    assert m.estimate_relative_pose(same, same, K0, K1) is None
    assert m.estimate_relative_pose(same, p1[:30], K0, K1) is None
    bad = p0.copy()
    bad[3] = np.nan
    assert m.estimate_relative_pose(bad, p1, K0, K1) is None
    assert m.estimate_relative_pose(np.zeros((0, 2)), np.zeros((0, 2)), K0, K1) is None
    with pytest.raises(ValueError):
        m.estimate_relative_pose(p0, p1[:-1], K0, K1)


def test_estimate_relative_pose_cv2_error_is_a_failure(monkeypatch):
    def boom(*args, **kwargs):
        raise cv2.error("synthetic failure")

    p0, p1, _, _ = synthetic_matches(50)
    monkeypatch.setattr(cv2, "findEssentialMat", boom)
    assert m.estimate_relative_pose(p0, p1, K0, K1) is None


def test_estimate_relative_pose_none_essential_is_a_failure(monkeypatch):
    p0, p1, _, _ = synthetic_matches(50)
    monkeypatch.setattr(cv2, "findEssentialMat", lambda *a, **k: (None, None))
    assert m.estimate_relative_pose(p0, p1, K0, K1) is None


def test_estimate_relative_pose_keeps_candidate_with_most_inliers(monkeypatch):
    p0, p1, _, _ = synthetic_matches(20)
    n = len(p0)
    stacked = np.vstack([1.0 * np.eye(3), 2.0 * np.eye(3), 3.0 * np.eye(3)])
    counts = {1: 3, 2: 7, 3: 5}  # candidate 2 has the most cheirality inliers
    incoming = []

    def fake_find(*args, **kwargs):
        mask = np.ones((n, 1), np.uint8)
        mask[0] = 0
        return stacked, mask

    def fake_recover(E, pts0, pts1, K, mask):
        k = round(E[0, 0])
        incoming.append(int(mask.sum()))
        checked = np.zeros_like(mask)
        checked[1 : 1 + counts[k]] = 1  # the first counts[k] of RANSAC's inliers pass the cheirality check
        mask[:] = 0  # mimic recoverPose narrowing the mask; must not leak to the next candidate
        return counts[k], rot_z(10 * k), np.array([[0.0], [0.0], [float(k)]]), checked

    monkeypatch.setattr(cv2, "findEssentialMat", fake_find)
    monkeypatch.setattr(cv2, "recoverPose", fake_recover)
    est = m.estimate_relative_pose(p0, p1, K0, K1)
    assert est is not None
    assert m.rotation_error_deg(est.R, rot_z(20)) == pytest.approx(0.0, abs=1e-6)
    np.testing.assert_allclose(est.t, [0.0, 0.0, 1.0])
    assert incoming == [n - 1] * 3
    assert est.num_inliers == n - 1 and not est.inliers[0]
    assert est.num_pose_inliers == 7 and est.pose_inliers[1:8].all()  # candidate 2's checked mask


def test_pose_inliers_are_those_in_front_of_both_cameras_ransacs_are_not():
    """Points behind both cameras satisfy the epipolar constraint exactly, so RANSAC keeps them; the
    cheirality check of the recovered pose drops them. The reference's inlier mask is the latter."""
    p0, p1, R, t = synthetic_matches(40)
    X0 = np.c_[np.linspace(-1.5, 1.5, 10), np.linspace(1.0, -1.0, 10), np.linspace(-4.0, -7.0, 10)]
    X1 = X0 @ R.T + t
    assert (X1[:, 2] < 0).all()  # behind camera 1 too

    def project(X, K):
        x = X @ K.T
        return x[:, :2] / x[:, 2:]

    est = m.estimate_relative_pose(np.r_[p0, project(X0, K0)], np.r_[p1, project(X1, K1)], K0, K1)
    assert est is not None and m.rotation_error_deg(est.R, R) < 0.1
    assert est.num_inliers == 50 and est.inliers.all()  # RANSAC: all fifty fit the essential matrix
    assert est.num_pose_inliers == 40 and est.pose_inliers[:40].all() and not est.pose_inliers[40:].any()


# ---------------------------------------------------------------------------------------------
# keypoints and descriptors


def test_epipolar_distance_of_a_sideways_baseline_is_the_vertical_offset():
    """With R = I and t along x, epipolar lines are image rows: a match moved along its row lies on its
    line (0 px), one moved 3 px down lies 3 px off it, seen from either image."""
    K = np.array([[200.0, 0.0, 170.0], [0.0, 200.0, 130.0], [0.0, 0.0, 1.0]])
    T = np.eye(4)
    T[:3, 3] = [1.0, 0.0, 0.0]
    p0 = np.array([[50.0, 40.0], [120.0, 200.0]])
    p1 = p0 + np.array([[17.0, 0.0], [-4.0, 3.0]])
    np.testing.assert_allclose(m.epipolar_distance_px(p0, p1, K, K, T), [0.0, 3.0], atol=1e-9)


def test_epipolar_distance_needs_a_baseline():
    K = np.eye(3)
    assert np.isnan(m.epipolar_distance_px([[1.0, 2.0]], [[1.0, 2.0]], K, K, np.eye(4))).all()
    T = np.eye(4)
    T[0, 3] = 1.0
    assert m.epipolar_distance_px(np.zeros((0, 2)), np.zeros((0, 2)), K, K, T).shape == (0,)


def test_points_in_image():
    pts = [(0, 0), (639.5, 479.9), (640, 0), (-0.1, 5), (3, 480)]
    assert m.points_in_image(pts, 640, 480).tolist() == [True, True, False, False, False]


def test_repeatability_crafted():
    k0 = [(0, 0), (10, 0), (20, 0)]
    k1 = [(0.5, 0), (10, 2.5), (100, 100)]
    # eps 1: (0,0)<->(0.5,0) only, in both directions -> (1 + 1) / 6
    assert m.repeatability(k0, k1, 1.0) == pytest.approx(2 / 6)
    # eps 3: (10,0)<->(10,2.5) joins -> (2 + 2) / 6
    assert m.repeatability(k0, k1, 3.0) == pytest.approx(4 / 6)
    # one point of set 0 is the neighbour of two points of set 1: (1 + 2) / 4
    assert m.repeatability([(0, 0)], [(0, 0.5), (0, -0.5), (50, 50)], 1.0) == pytest.approx(3 / 4)
    assert m.repeatability([(0, 0)], [(1, 0)], 1.0) == 1.0  # distance == eps counts
    assert m.repeatability([(0, 0)], [(1.01, 0)], 1.0) == 0.0


def test_repeatability_empty():
    assert m.repeatability(np.zeros((0, 2)), np.zeros((0, 2)), 3.0) == 0.0
    assert m.repeatability([(0, 0)], np.zeros((0, 2)), 3.0) == 0.0
    with pytest.raises(ValueError):
        m.repeatability([(0, 0, 0)], [(0, 0, 0)], 3.0)


def test_nearest_neighbour_pairs():
    i, j = m.nearest_neighbour_pairs([(0, 0), (10, 0), (20, 0)], [(10.5, 0), (0, 0.2)], 1.0)
    assert i.tolist() == [0, 1] and j.tolist() == [1, 0]
    i, j = m.nearest_neighbour_pairs([(0, 0)], np.zeros((0, 2)), 1.0)
    assert i.size == 0 and j.size == 0


def test_descriptor_distance_and_angle_crafted():
    e1, e2 = np.array([[1.0, 0.0, 0.0]]), np.array([[0.0, 1.0, 0.0]])
    assert m.descriptor_distance(e1, e2) == pytest.approx(math.sqrt(2))
    assert m.descriptor_angle_deg(e1, e2) == pytest.approx(90.0)
    assert m.descriptor_distance(e1, e1) == 0.0
    assert m.descriptor_angle_deg(e1, e1) == pytest.approx(0.0, abs=1e-6)
    # mean over pairs: (0 + sqrt2) / 2 and (0 + 90) / 2
    d0, d1 = np.vstack([e1, e1]), np.vstack([e1, e2])
    assert m.descriptor_distance(d0, d1) == pytest.approx(math.sqrt(2) / 2)
    assert m.descriptor_angle_deg(d0, d1) == pytest.approx(45.0)
    # unit vectors 60 degrees apart: chord 2 sin(30) = 1
    c, s = math.cos(math.radians(60)), math.sin(math.radians(60))
    assert m.descriptor_distance([[1, 0]], [[c, s]]) == pytest.approx(1.0)
    assert m.descriptor_angle_deg([[1, 0]], [[c, s]]) == pytest.approx(60.0)


def test_descriptor_metrics_do_not_renormalise_and_handle_empty():
    assert m.descriptor_distance([[2.0, 0.0]], [[1.0, 0.0]]) == pytest.approx(1.0)
    assert m.descriptor_angle_deg([[2.0, 0.0]], [[1.0, 0.0]]) == pytest.approx(0.0, abs=1e-6)
    assert math.isnan(m.descriptor_distance(np.zeros((0, 4)), np.zeros((0, 4))))
    assert math.isnan(m.descriptor_angle_deg([], []))
    with pytest.raises(ValueError):
        m.descriptor_distance(np.zeros((2, 4)), np.zeros((3, 4)))


# ---------------------------------------------------------------------------------------------
# matches and homographies


def test_warp_points_homography():
    shift = np.array([[1.0, 0, 2], [0, 1, -1], [0, 0, 1]])
    np.testing.assert_allclose(m.warp_points_homography([(0, 0), (3, 4)], shift), [(2, -1), (5, 3)])
    halve = np.diag([1.0, 1.0, 2.0])
    np.testing.assert_allclose(m.warp_points_homography([(4, 6)], halve), [(2, 3)])
    assert m.warp_points_homography(np.zeros((0, 2)), shift).shape == (0, 2)


def test_match_errors_and_mma():
    shift = np.array([[1.0, 0, 2], [0, 1, 0], [0, 0, 1]])
    # (0,0)->(2,0) hits exactly; (1,1)->(3,1) vs (4,5): sqrt(1 + 16)
    errs = m.match_errors([(0, 0), (1, 1)], [(2, 0), (4, 5)], shift)
    np.testing.assert_allclose(errs, [0.0, math.sqrt(17)])
    np.testing.assert_allclose(m.match_errors([(0, 0), (1, 1)], [(0, 1), (1, 1)]), [1.0, 0.0])
    # 0.5 and 1.0 are <= 1; 0.5, 1.0 and 2.0 are <= 3
    assert m.mean_matching_accuracy([0.5, 1.0, 2.0, 4.0], [1, 3]) == pytest.approx([0.5, 0.75])
    assert m.mean_matching_accuracy([0.5, np.inf], [1]) == pytest.approx([0.5])
    assert m.mean_matching_accuracy([], [1, 3]) == [0.0, 0.0]


def test_matching_ratio():
    assert m.matching_ratio(50, 200, 100) == pytest.approx(0.5)
    assert m.matching_ratio(100, 100, 100) == pytest.approx(1.0)
    assert m.matching_ratio(0, 0, 10) == 0.0
    assert m.matching_ratio(3, 10, 0) == 0.0


def test_homography_corner_error():
    shift = np.array([[1.0, 0, 3], [0, 1, 4], [0, 0, 1]])
    assert m.homography_corner_error(np.eye(3), np.eye(3), 640, 480) == 0.0
    assert m.homography_corner_error(shift, np.eye(3), 640, 480) == pytest.approx(5.0)
    # corners (0,0) (2,0) (0,2) (2,2) of a 3x3 image, scaled by 2: offsets 0, 2, 2, 2*sqrt2
    scale = np.diag([2.0, 2.0, 1.0])
    assert m.homography_corner_error(scale, np.eye(3), 3, 3) == pytest.approx(1 + math.sqrt(2) / 2)
    assert m.homography_corner_error(None, np.eye(3), 640, 480) == math.inf
    to_infinity = np.array([[1.0, 0, 0], [0, 1, 0], [0, 0, 0]])
    assert m.homography_corner_error(to_infinity, np.eye(3), 640, 480) == math.inf


def test_estimate_homography_recovers_known_h():
    rng = np.random.default_rng(1)
    H = np.array([[1.05, 0.02, 12.0], [-0.03, 0.98, -7.0], [1e-5, -2e-5, 1.0]])
    p0 = rng.uniform([0, 0], [640, 480], size=(40, 2))
    p1 = m.warp_points_homography(p0, H)
    p1[:5] += 50.0  # outliers
    out = m.estimate_homography(p0, p1)
    assert out is not None
    H_est, inliers = out
    assert m.homography_corner_error(H_est, H, 640, 480) < 1e-3
    assert inliers.dtype == bool and inliers.tolist() == [False] * 5 + [True] * 35


def test_estimate_homography_failures(monkeypatch):
    p = np.array([(0.0, 0.0), (1.0, 0.0), (0.0, 1.0)])
    assert m.estimate_homography(p, p) is None  # < 4 matches
    same = np.tile([[5.0, 5.0]], (10, 1))
    assert m.estimate_homography(same, same) is None  # OpenCV returns no model

    def boom(*args, **kwargs):
        raise cv2.error("synthetic failure")

    monkeypatch.setattr(cv2, "findHomography", boom)
    q = np.array([(0.0, 0.0), (100.0, 0.0), (0.0, 100.0), (100.0, 100.0), (200.0, 300.0)])
    assert m.estimate_homography(q, q) is None
