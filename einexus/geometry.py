"""Poses, projection, ground-truth correspondences from depth and pose, and the pair overlap score."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation, Slerp


def invert_pose(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid 4x4 transform (or a stack of them)."""
    R = T[..., :3, :3]
    t = T[..., :3, 3:]
    out = np.zeros_like(T)
    Rt = np.swapaxes(R, -1, -2)
    out[..., :3, :3] = Rt
    out[..., :3, 3:] = -Rt @ t
    out[..., 3, 3] = 1.0
    return out


def relative_pose(T_w_c0: np.ndarray, T_w_c1: np.ndarray) -> np.ndarray:
    """T_0to1: maps points from camera 0's frame into camera 1's frame."""
    return invert_pose(T_w_c1) @ T_w_c0


def make_pose(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """4x4 rigid transform from a rotation and a translation."""
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = np.asarray(t).ravel()
    return T


def is_rotation(R: np.ndarray, atol: float = 1e-4) -> bool:
    """True where R is orthonormal with determinant +1."""
    return bool(np.allclose(R @ R.T, np.eye(3), atol=atol) and abs(np.linalg.det(R) - 1.0) < atol)


def interpolate_poses(times: np.ndarray, poses: np.ndarray, query: np.ndarray) -> np.ndarray:
    """Poses at ``query`` times: linear in translation, slerp in rotation, clamped to the sampled range."""
    query = np.clip(np.atleast_1d(np.asarray(query, dtype=np.float64)), times[0], times[-1])
    slerp = Slerp(times, Rotation.from_matrix(poses[:, :3, :3]))
    out = np.tile(np.eye(4), (len(query), 1, 1))
    out[:, :3, :3] = slerp(query).as_matrix()
    for k in range(3):
        out[:, k, 3] = np.interp(query, times, poses[:, k, 3])
    return out


def unproject(depth: np.ndarray, K: np.ndarray, pixels: np.ndarray) -> np.ndarray:
    """3-D points in the camera frame for integer ``pixels`` (N, 2) of a z-depth map; NaN depth stays NaN."""
    u = pixels[:, 0]
    v = pixels[:, 1]
    z = depth[v.astype(int), u.astype(int)]
    x = (u - K[0, 2]) / K[0, 0] * z
    y = (v - K[1, 2]) / K[1, 1] * z
    return np.stack([x, y, z], axis=1)


def project(points: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pinhole projection of (N, 3) camera-frame points: pixels (N, 2) and their z."""
    z = points[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = K[0, 0] * points[:, 0] / z + K[0, 2]
        v = K[1, 1] * points[:, 1] / z + K[1, 2]
    return np.stack([u, v], axis=1), z


def transform(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply a 4x4 rigid transform to (N, 3) points."""
    return points @ T[:3, :3].T + T[:3, 3]


@dataclass(frozen=True)
class Warp:
    """Where pixels of view 0 land in view 1, and whether it is visible there (in bounds, not occluded)."""

    pixels0: np.ndarray  # (N, 2) integer pixels of view 0
    pixels1: np.ndarray  # (N, 2) their float positions in view 1
    visible: np.ndarray  # (N,) bool
    has_depth: np.ndarray  # (N,) bool: view 0 knew the depth


def warp_with_depth(
    depth0: np.ndarray,
    depth1: np.ndarray,
    K: np.ndarray,
    T_0to1: np.ndarray,
    pixels0: np.ndarray,
    occlusion_tol: float = 0.05,
    K1: np.ndarray | None = None,
) -> Warp:
    """Carry ``pixels0`` into view 1 with view 0's depth; visible: in bounds and consistent with depth1.

    ``K`` is view 0's intrinsics, ``K1`` view 1's (default ``K``: one camera at two times; another for two
    cameras, as the depth-aware rig's event and RGB cameras)."""
    h, w = depth1.shape
    pts0 = unproject(depth0, K, pixels0)
    has_depth = np.isfinite(pts0[:, 2]) & (pts0[:, 2] > 0)
    pts1 = transform(T_0to1, pts0)
    px1, z1 = project(pts1, K if K1 is None else K1)
    with np.errstate(invalid="ignore"):
        in_bounds = (
            has_depth
            & (z1 > 0)
            & (px1[:, 0] >= 0)
            & (px1[:, 0] <= w - 1)
            & (px1[:, 1] >= 0)
            & (px1[:, 1] <= h - 1)
        )
    visible = np.zeros(len(pixels0), dtype=bool)
    idx = np.flatnonzero(in_bounds)
    if len(idx):
        ui = np.rint(px1[idx, 0]).astype(int)
        vi = np.rint(px1[idx, 1]).astype(int)
        d1 = depth1[vi, ui]
        with np.errstate(invalid="ignore"):
            visible[idx] = np.isfinite(d1) & (np.abs(d1 - z1[idx]) <= occlusion_tol * z1[idx])
    return Warp(pixels0=pixels0, pixels1=px1, visible=visible, has_depth=has_depth)


def grid_pixels(height: int, width: int, stride: int = 1) -> np.ndarray:
    """Integer pixel coordinates on a regular grid, (N, 2) as (x, y)."""
    ys, xs = np.mgrid[0:height:stride, 0:width:stride]
    return np.stack([xs.ravel(), ys.ravel()], axis=1)


def overlap_score(
    depth0: np.ndarray, depth1: np.ndarray, K: np.ndarray, T_0to1: np.ndarray, stride: int = 4
) -> float:
    """Fraction of pixels with a ground-truth match, over the smaller count of pixels with depth.

    Symmetric: the matched count is the smaller of the two directions, so that a small view inside a
    large one does not score 1.
    """
    h, w = depth0.shape
    grid = grid_pixels(h, w, stride)
    fwd = warp_with_depth(depth0, depth1, K, T_0to1, grid)
    bwd = warp_with_depth(depth1, depth0, K, invert_pose(T_0to1), grid)
    valid = min(int(fwd.has_depth.sum()), int(bwd.has_depth.sum()))
    if valid == 0:
        return 0.0
    return min(int(fwd.visible.sum()), int(bwd.visible.sum())) / valid
