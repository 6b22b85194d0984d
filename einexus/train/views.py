"""Augmented training views for distillation: one random crop, rotation and flip per view.

A view is an affine map ``A`` (2x3) from frame pixels to crop pixels. The same ``A`` warps the image (which
the frozen teacher then sees), the full-frame event tensor and the event mask, so teacher target and student
input always show the same scene, and the event tensor keeps the normalisation it has at evaluation time
(it is built on the full frame, then warped). The crop is placed so that its rotated corners stay inside the
frame: no view contains padding.

Pixel convention: pixel ``(c, r)`` covers ``[c, c + 1) x [r, r + 1)``, its centre is ``(c + 0.5, r + 0.5)``;
OpenCV's ``warpAffine`` maps pixel indices, so ``A`` is built for indices and applied with
``WARP_INVERSE_MAP`` off (``dst(A p) = src(p)``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from einexus.errors import EinexusError


@dataclass(frozen=True)
class ViewParams:
    crop: int  # side of the square crop, pixels
    rotation_deg: float  # rotations are uniform in [-rotation_deg, +rotation_deg]
    flips: bool  # horizontal and vertical flips, each with probability 1/2


def _rotation_extent(crop: int, angle: float) -> float:
    """Half-size of the axis-aligned box around a ``crop`` square rotated by ``angle`` radians."""
    return 0.5 * crop * (abs(math.cos(angle)) + abs(math.sin(angle)))


def sample_view(rng: np.random.Generator, width: int, height: int, params: ViewParams) -> np.ndarray:
    """A random view ``A`` (2x3, float64) of a ``width x height`` frame; EinexusError if no crop fits."""
    max_angle = math.radians(params.rotation_deg)
    if 2 * _rotation_extent(params.crop, max_angle) > min(width, height):
        raise EinexusError(
            f"a {params.crop}px crop rotated by up to {params.rotation_deg} deg does not fit a "
            f"{width}x{height} frame; lower lfd.crop"
        )
    angle = rng.uniform(-max_angle, max_angle)
    half = _rotation_extent(params.crop, angle)
    cx = rng.uniform(half, width - half)
    cy = rng.uniform(half, height - half)
    flip_x, flip_y = (rng.random(2) < 0.5) if params.flips else (False, False)
    c, s = math.cos(angle), math.sin(angle)
    rotation = np.array([[c, -s], [s, c]])
    flip = np.diag([-1.0 if flip_x else 1.0, -1.0 if flip_y else 1.0])
    linear = flip @ rotation
    centre_out = np.full(2, params.crop / 2.0)
    # the frame point (cx, cy) lands on the crop's centre; both in continuous pixel coordinates
    offset = centre_out - linear @ np.array([cx, cy])
    return np.hstack([linear, offset[:, None]])


def _index_affine(A: np.ndarray) -> np.ndarray:
    """``A`` for pixel *indices* (OpenCV): continuous coordinates are indices + 0.5 on both sides."""
    linear, offset = A[:, :2], A[:, 2]
    return np.hstack([linear, (offset + linear @ np.full(2, 0.5) - 0.5)[:, None]])


def warp_image(image: np.ndarray, A: np.ndarray, crop: int) -> np.ndarray:
    """The view of an ``(H, W)`` image (any dtype OpenCV warps), bilinear."""
    return cv2.warpAffine(
        image, _index_affine(A), (crop, crop), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT_101
    )


def warp_tensor(tensor: np.ndarray, A: np.ndarray, crop: int) -> np.ndarray:
    """The view of a ``(C, H, W)`` float tensor, channel by channel, bilinear."""
    return np.stack([warp_image(channel, A, crop) for channel in tensor]).astype(np.float32, copy=False)


def warp_mask(mask: np.ndarray, A: np.ndarray, crop: int) -> np.ndarray:
    """The view of a bool ``(H, W)`` mask, nearest neighbour, so a view never invents event pixels."""
    out = cv2.warpAffine(
        mask.astype(np.uint8),
        _index_affine(A),
        (crop, crop),
        flags=cv2.INTER_NEAREST,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=0,
    )
    return out.astype(bool)


def apply_to_points(A: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Continuous frame coordinates ``(N, 2)`` into view coordinates."""
    return points @ A[:, :2].T + A[:, 2]
