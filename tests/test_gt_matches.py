"""Ground-truth matches from depth and pose on cases whose answer is known."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from einexus.geometry import make_pose
from einexus.gt_matches import IGNORE, UNMATCHED, ground_truth_matches

H, W = 120, 160
K = np.array([[200.0, 0.0, 80.0], [0.0, 200.0, 60.0], [0.0, 0.0, 1.0]])


def plane(depth: float = 2.0) -> np.ndarray:
    return np.full((H, W), depth)


def grid(step: int = 12, margin: int = 20) -> np.ndarray:
    ys, xs = np.mgrid[margin : H - margin : step, margin : W - margin : step]
    return np.stack([xs.ravel(), ys.ravel()], 1).astype(np.float64)


def test_pure_rotation_matches_every_point_to_its_rotated_twin():
    R = Rotation.from_euler("y", 3.0, degrees=True).as_matrix()
    T = make_pose(R, np.zeros(3))
    p0 = grid()
    rays = np.c_[p0, np.ones(len(p0))] @ np.linalg.inv(K).T
    q = (rays @ R.T) @ K.T
    p1 = np.rint(q[:, :2] / q[:, 2:])  # rounding: at most 0.71 px off
    order = np.random.default_rng(0).permutation(len(p1))
    gt = ground_truth_matches(p0, p1[order], plane(3.0), plane(3.0), K, T)
    inverse = np.argsort(order)
    inside = (p1[:, 0] >= 0) & (p1[:, 0] <= W - 1)
    assert inside.all()
    np.testing.assert_array_equal(gt.matches0, inverse)
    np.testing.assert_array_equal(gt.matches1[inverse], np.arange(len(p0)))
    assert len(gt.pairs) == len(p0)


def test_plane_seen_from_a_known_baseline():
    # the camera moves 0.2 m to the right in front of a plane 2 m away: everything shifts 20 px left
    T = make_pose(np.eye(3), np.array([-0.2, 0.0, 0.0]))
    p0 = grid()
    p1 = np.concatenate([p0 + [-20, 0], [[150.0, 10.0]]])  # plus one keypoint with no counterpart
    p1[0] += [4, 0]  # 4 px off: between the radii, ignored on both sides
    gt = ground_truth_matches(p0, p1, plane(), plane(), K, T)
    assert gt.matches0[0] == IGNORE and gt.matches1[0] == IGNORE
    np.testing.assert_array_equal(gt.matches0[1:], np.arange(1, len(p0)))
    assert gt.matches1[-1] == UNMATCHED
    # a point whose counterpart is 2 px off is still positive; 6 px off is unmatched
    gt = ground_truth_matches(p0[:1], p0[:1] + [-18, 0], plane(), plane(), K, T)
    assert gt.matches0[0] == 0
    gt = ground_truth_matches(p0[:1], p0[:1] + [-14, 0], plane(), plane(), K, T)
    assert gt.matches0[0] == UNMATCHED and gt.matches1[0] == UNMATCHED


def test_two_cameras_with_their_own_intrinsics():
    # the depth-aware rig: a second camera of 1.5x the resolution, 0.1 m to the right, in front of a plane
    # 2 m away; a point (x, y) of camera 0 lands at 1.5 * (x - 80 - 10, y - 60) + (120, 90) in camera 1
    K1 = np.array([[300.0, 0.0, 120.0], [0.0, 300.0, 90.0], [0.0, 0.0, 1.0]])
    T = make_pose(np.eye(3), np.array([-0.1, 0.0, 0.0]))
    p0 = grid()
    p1 = (p0 - [90.0, 60.0]) * 1.5 + [120.0, 90.0]
    gt = ground_truth_matches(p0, p1, plane(), np.full((180, 240), 2.0), K, T, K1=K1)
    np.testing.assert_array_equal(gt.matches0, np.arange(len(p0)))
    np.testing.assert_array_equal(gt.matches1, np.arange(len(p0)))
    # with camera 0's intrinsics for both, as for one camera, the same points do not match
    assert len(ground_truth_matches(p0, p1, plane(), np.full((180, 240), 2.0), K, T).pairs) < len(p0) // 4


def test_points_carried_out_of_view_are_unmatched():
    T = make_pose(np.eye(3), np.array([-0.2, 0.0, 0.0]))
    p0 = np.array([[10.0, 60.0], [100.0, 60.0]])  # the first lands at x = -10
    p1 = np.array([[3.0, 60.0], [80.0, 60.0]])
    gt = ground_truth_matches(p0, p1, plane(), plane(), K, T)
    np.testing.assert_array_equal(gt.matches0, [UNMATCHED, 1])
    np.testing.assert_array_equal(gt.matches1, [UNMATCHED, 1])


def test_points_without_depth_are_ignored():
    T = make_pose(np.eye(3), np.array([-0.2, 0.0, 0.0]))
    depth0 = plane()
    depth0[:, :60] = np.nan
    p0 = np.array([[30.0, 60.0], [100.0, 60.0]])
    gt = ground_truth_matches(p0, p0 - [20, 0], depth0, plane(), K, T)
    assert gt.matches0[0] == IGNORE and gt.matches0[1] == 1
    assert gt.matches1[0] == UNMATCHED  # it has depth in view 1, but its twin in view 0 has none


def test_occluded_points_are_unmatched_and_empty_sets_work():
    T = make_pose(np.eye(3), np.array([-0.2, 0.0, 0.0]))
    depth1 = plane()
    depth1[:, 70:90] = 1.0  # an occluder in view 1 in front of where (100, 60) lands (x = 80)
    p0 = np.array([[100.0, 60.0]])
    gt = ground_truth_matches(p0, np.array([[80.0, 60.0]]), plane(), depth1, K, T)
    assert gt.matches0[0] == UNMATCHED
    gt = ground_truth_matches(p0, np.zeros((0, 2)), plane(), plane(), K, T)
    assert gt.matches0.tolist() == [UNMATCHED] and gt.matches1.shape == (0,) and gt.pairs.shape == (0, 2)
    with pytest.raises(ValueError, match="positive_px"):
        ground_truth_matches(p0, p0, plane(), plane(), K, T, positive_px=6.0)
