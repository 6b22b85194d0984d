"""Hand-computed checks of einexus.geometry: poses, interpolation, depth warps and the overlap score.

Conventions under test: T_w_c maps camera coordinates to world coordinates, and
T_0to1 = inv(T_w_c1) @ T_w_c0 maps camera-0 coordinates into camera 1.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from einexus.geometry import (
    grid_pixels,
    interpolate_poses,
    invert_pose,
    make_pose,
    overlap_score,
    relative_pose,
    transform,
    warp_with_depth,
)

W, H = 64, 48
FX = 50.0
K = np.array([[FX, 0.0, 31.5], [0.0, FX, 23.5], [0.0, 0.0, 1.0]])


def rot_z(deg: float) -> np.ndarray:
    a = math.radians(deg)
    return np.array([[math.cos(a), -math.sin(a), 0.0], [math.sin(a), math.cos(a), 0.0], [0.0, 0.0, 1.0]])


def plane(z: float) -> np.ndarray:
    return np.full((H, W), z)


def shift_x(tx: float) -> np.ndarray:
    """T_0to1 for camera 1 placed at +tx along camera 0's x axis (no rotation)."""
    return relative_pose(np.eye(4), make_pose(np.eye(3), [tx, 0.0, 0.0]))


# ---------------------------------------------------------------------------------------------
# poses


def test_invert_pose_round_trip_single_and_stack():
    T = make_pose(Rotation.from_euler("xyz", [10, -20, 35], degrees=True).as_matrix(), [0.3, -1.2, 2.5])
    assert np.allclose(invert_pose(T) @ T, np.eye(4), atol=1e-12)
    assert np.allclose(T @ invert_pose(T), np.eye(4), atol=1e-12)
    assert np.allclose(invert_pose(invert_pose(T)), T, atol=1e-12)
    # hand value: inverse of (Rz(90), t=(1,2,3)) is (Rz(-90), -Rz(-90) t) = (Rz(-90), (-2, 1, -3))
    inv = invert_pose(make_pose(rot_z(90), [1.0, 2.0, 3.0]))
    assert np.allclose(inv[:3, :3], rot_z(-90), atol=1e-12)
    assert np.allclose(inv[:3, 3], [-2.0, 1.0, -3.0], atol=1e-12)
    assert np.array_equal(inv[3], [0.0, 0.0, 0.0, 1.0])
    stack = np.stack([T, make_pose(rot_z(30), [1.0, 0.0, 0.0])])
    assert np.allclose(invert_pose(stack) @ stack, np.eye(4), atol=1e-12)


def test_relative_pose_maps_world_point_between_cameras():
    # camera 0 at (1, 0, 0) unrotated; camera 1 at (0, 1, 0) rotated by Rz(90)
    T_w_c0 = make_pose(np.eye(3), [1.0, 0.0, 0.0])
    T_w_c1 = make_pose(rot_z(90), [0.0, 1.0, 0.0])
    # world point (1, 1, 5): in camera 0 it is (1,1,5) - (1,0,0) = (0, 1, 5);
    # in camera 1 it is Rz(90)^T ((1,1,5) - (0,1,0)) = Rz(-90) (1, 0, 5) = (0, -1, 5)
    p0 = np.array([[0.0, 1.0, 5.0]])
    T_0to1 = relative_pose(T_w_c0, T_w_c1)
    assert np.allclose(transform(T_0to1, p0), [[0.0, -1.0, 5.0]], atol=1e-12)
    # and the reverse direction is the inverse
    assert np.allclose(relative_pose(T_w_c1, T_w_c0), invert_pose(T_0to1), atol=1e-12)


def test_interpolate_poses_returns_samples_at_sample_times():
    times = np.array([0.0, 1.0, 3.0])
    poses = np.stack(
        [
            make_pose(rot_z(0), [0.0, 0.0, 0.0]),
            make_pose(Rotation.from_euler("xyz", [5, 10, 20], degrees=True).as_matrix(), [1.0, 2.0, 3.0]),
            make_pose(rot_z(-40), [-1.0, 0.5, 2.0]),
        ]
    )
    assert np.allclose(interpolate_poses(times, poses, times), poses, atol=1e-12)


def test_interpolate_poses_halfway_between_yaws_and_clamped():
    times = np.array([10.0, 12.0])
    poses = np.stack([make_pose(rot_z(10), [0.0, 0.0, 0.0]), make_pose(rot_z(50), [2.0, -4.0, 1.0])])
    mid = interpolate_poses(times, poses, 11.0)
    assert mid.shape == (1, 4, 4)
    assert np.allclose(mid[0, :3, :3], rot_z(30), atol=1e-12)  # slerp halfway: yaw (10 + 50) / 2
    assert np.allclose(mid[0, :3, 3], [1.0, -2.0, 0.5], atol=1e-12)  # linear halfway
    assert np.array_equal(mid[0, 3], [0.0, 0.0, 0.0, 1.0])
    quarter = interpolate_poses(times, poses, 10.5)
    assert np.allclose(quarter[0, :3, :3], rot_z(20), atol=1e-12)
    assert np.allclose(quarter[0, :3, 3], [0.5, -1.0, 0.25], atol=1e-12)
    # outside the sampled range the end poses are returned
    out = interpolate_poses(times, poses, np.array([-100.0, 9.999, 12.001, 1e9]))
    assert np.allclose(out[0], poses[0], atol=1e-12) and np.allclose(out[1], poses[0], atol=1e-12)
    assert np.allclose(out[2], poses[1], atol=1e-12) and np.allclose(out[3], poses[1], atol=1e-12)


# ---------------------------------------------------------------------------------------------
# warp_with_depth


def test_grid_pixels_order_and_stride():
    g = grid_pixels(3, 4, 2)
    assert g.tolist() == [[0, 0], [2, 0], [0, 2], [2, 2]]  # (x, y), rows of y
    assert len(grid_pixels(H, W)) == H * W


def test_warp_identity_constant_depth_is_identity_and_visible():
    px = grid_pixels(H, W)
    warp = warp_with_depth(plane(2.0), plane(2.0), K, np.eye(4), px)
    assert np.allclose(warp.pixels1, px, atol=1e-9)
    assert warp.visible.all() and warp.has_depth.all()


def test_warp_translation_shifts_pixels_by_disparity():
    # camera 1 at +0.1 m in x: a point at x in camera 0 is at x - 0.1 in camera 1, so it moves by
    # -fx * 0.1 / z = -50 * 0.1 / 2 = -2.5 px; depth in camera 1 is still 2 m
    px = grid_pixels(H, W)
    warp = warp_with_depth(plane(2.0), plane(2.0), K, shift_x(0.1), px)
    assert np.allclose(warp.pixels1[:, 0], px[:, 0] - 2.5, atol=1e-9)
    assert np.allclose(warp.pixels1[:, 1], px[:, 1], atol=1e-9)
    # x = 0, 1, 2 land at -2.5, -1.5, -0.5 (outside); every other column is visible
    assert np.array_equal(warp.visible, px[:, 0] >= 3)
    assert warp.has_depth.all()


def test_warp_points_leaving_the_image_are_not_visible():
    # +0.41 m at 2 m: shift -10.25 px, so columns 0..10 leave on the left; -0.41 m: +10.25 px, columns
    # 53..63 leave on the right (53 + 10.25 = 63.25 > 63)
    px = grid_pixels(H, W)
    left = warp_with_depth(plane(2.0), plane(2.0), K, shift_x(0.41), px)
    assert np.array_equal(left.visible, px[:, 0] >= 11)
    right = warp_with_depth(plane(2.0), plane(2.0), K, shift_x(-0.41), px)
    assert np.array_equal(right.visible, px[:, 0] <= 52)
    # a point behind camera 1 is not visible either (camera 1 moved 5 m forward past the plane)
    behind = relative_pose(np.eye(4), make_pose(np.eye(3), [0.0, 0.0, 5.0]))
    assert not warp_with_depth(plane(2.0), plane(2.0), K, behind, px).visible.any()


def test_warp_missing_depth_has_no_depth_and_is_not_visible():
    depth0 = plane(2.0)
    depth0[10, 20] = np.nan
    depth0[11, 21] = 0.0
    depth0[12, 22] = -1.0
    depth1 = plane(2.0)
    depth1[30, 40] = np.nan  # unknown depth at the target: no ground truth there
    px = grid_pixels(H, W)
    warp = warp_with_depth(depth0, depth1, K, np.eye(4), px)
    missing = np.zeros((H, W), bool)
    missing[10, 20] = missing[11, 21] = missing[12, 22] = True
    assert np.array_equal(warp.has_depth, ~missing.ravel())
    target_unknown = np.zeros((H, W), bool)
    target_unknown[30, 40] = True
    assert np.array_equal(warp.visible, ~(missing | target_unknown).ravel())


def test_warp_occlusion_by_depth_consistency():
    px = grid_pixels(H, W)
    occluded = warp_with_depth(plane(2.0), plane(1.0), K, np.eye(4), px)
    assert occluded.has_depth.all() and not occluded.visible.any()
    # the tolerance is 5 % of the projected depth 2 m (0.1 m): 4 % off is consistent, 6 % is not
    assert warp_with_depth(plane(2.0), plane(2.08), K, np.eye(4), px).visible.all()
    assert not warp_with_depth(plane(2.0), plane(2.12), K, np.eye(4), px).visible.any()
    assert not warp_with_depth(plane(2.0), plane(1.88), K, np.eye(4), px).visible.any()


# ---------------------------------------------------------------------------------------------
# overlap_score


def test_overlap_identity_is_one():
    assert overlap_score(plane(3.0), plane(3.0), K, np.eye(4)) == 1.0


def test_overlap_half_image_shift_is_half():
    # shift by -30 px (tx = 30 * 2 / 50 = 1.2 m at 2 m); grid x = 0, 4, ..., 60 (16 columns).
    # forward: x - 30 >= 0 keeps x = 32..60 (8 columns); backward: x + 30 <= 63 keeps x = 0..32 (9)
    # -> min(8, 9) / 16 = 0.5 of the rows
    T = shift_x(1.2)
    assert overlap_score(plane(2.0), plane(2.0), K, T, stride=4) == pytest.approx(0.5, abs=1e-12)
    assert overlap_score(plane(2.0), plane(2.0), K, invert_pose(T), stride=4) == pytest.approx(0.5)
    # stride 1, shift -30.25 px (1.21 m): forward keeps x = 31..63 (33), backward x = 0..32 (33) of 64
    assert overlap_score(plane(2.0), plane(2.0), K, shift_x(1.21), stride=1) == pytest.approx(33 / 64)


def test_overlap_without_depth_is_zero():
    nan = np.full((H, W), np.nan)
    assert overlap_score(nan, nan, K, np.eye(4)) == 0.0
    assert overlap_score(nan, plane(2.0), K, np.eye(4)) == 0.0
    assert overlap_score(plane(2.0), nan, K, np.eye(4)) == 0.0
