"""Augmented training views for distillation: one random crop, rotation and flip per view.

A view is an affine map ``A`` (2x3) from frame pixels to crop pixels. The same ``A`` warps the image (which
the frozen teacher then sees), the full-frame event tensor and the event mask, so teacher target and student
input always show the same scene, and the event tensor keeps the normalisation it has at evaluation time
(it is built on the full frame, then warped). The crop is placed so that its rotated corners stay inside the
frame, so a view has no padding, except on an axis where the rotated crop is wider than the frame (the paper's
256 px crops rotated by up to 10 deg on MVSEC's 260 rows). There the crop is centred and its corners outside
the frame are padding: reflected in the image and the event tensor, and without events in the mask, so that
the masked losses ignore them.

Frame views (``sample_frame_views``) are for teachers whose outputs depend on the whole image (DISK, whose
U-Net normalises over the image, and SuperPoint: both see wider than a crop). The whole frame is rotated and
flipped onto a canvas, the teacher sees that canvas, and several crops are cut from it at whole-pixel
offsets. Each crop's ``A`` is the canvas map shifted by its offset, so the crop is exactly the canvas's
pixels there and the cached target is what the teacher outputs at those pixels given the full frame, as
at evaluation.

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


def _check_fits(width: int, height: int, crop: int) -> None:
    """EinexusError unless the crop fits the frame unrotated: rotating may pad a view, not a larger crop."""
    if crop > min(width, height):
        raise EinexusError(f"a {crop}px crop does not fit a {width}x{height} frame; lower lfd.crop")


def _centres(
    rng: np.random.Generator, half: float, side: int, count: int | None = None
) -> np.ndarray | float:
    """Random centres on one frame axis, ``half`` px inside it; the axis's middle if it is narrower."""
    if 2 * half > side:
        return side / 2.0 if count is None else np.full(count, side / 2.0)
    return rng.uniform(half, side - half, count)


def _flip_rotation(angle: float, flip_x: bool, flip_y: bool) -> np.ndarray:
    """The 2x2 linear part of a view: rotate by ``angle`` radians, then flip."""
    c, s = math.cos(angle), math.sin(angle)
    flip = np.diag([-1.0 if flip_x else 1.0, -1.0 if flip_y else 1.0])
    return flip @ np.array([[c, -s], [s, c]])


def sample_view(rng: np.random.Generator, width: int, height: int, params: ViewParams) -> np.ndarray:
    """A random view ``A`` (2x3, float64) of a ``width x height`` frame; EinexusError if no crop fits."""
    _check_fits(width, height, params.crop)
    max_angle = math.radians(params.rotation_deg)
    angle = rng.uniform(-max_angle, max_angle)
    half = _rotation_extent(params.crop, angle)
    cx = _centres(rng, half, width)
    cy = _centres(rng, half, height)
    flip_x, flip_y = (rng.random(2) < 0.5) if params.flips else (False, False)
    linear = _flip_rotation(angle, flip_x, flip_y)
    centre_out = np.full(2, params.crop / 2.0)
    # the frame point (cx, cy) lands on the crop's centre; both in continuous pixel coordinates
    offset = centre_out - linear @ np.array([cx, cy])
    return np.hstack([linear, offset[:, None]])


def sample_frame_views(
    rng: np.random.Generator, width: int, height: int, params: ViewParams, count: int, stride: int
) -> tuple[np.ndarray, tuple[int, int], np.ndarray, np.ndarray]:
    """One rotated, flipped frame and ``count`` crops of it (module docstring).

    Returns ``(canvas, (canvas_width, canvas_height), views, offsets)``: the canvas map (2x3) from frame to
    canvas pixels, the canvas size (the rotated frame's bounding box, rounded up to a multiple of ``stride``
    so that a strided teacher's maps divide it), the crops' maps (``count x 2 x 3``) and their top-left
    canvas pixels (``count x 2``, ``x, y``, multiples of ``stride``).
    """
    _check_fits(width, height, params.crop)
    max_angle = math.radians(params.rotation_deg)
    angle = rng.uniform(-max_angle, max_angle)
    flip_x, flip_y = (rng.random(2) < 0.5) if params.flips else (False, False)
    linear = _flip_rotation(angle, flip_x, flip_y)
    cos, sin = abs(math.cos(angle)), abs(math.sin(angle))
    size = np.array([width * cos + height * sin, width * sin + height * cos])
    size = (np.ceil(size / stride) * stride).astype(int)
    offset = size / 2.0 - linear @ np.array([width / 2.0, height / 2.0])
    canvas = np.hstack([linear, offset[:, None]])
    # rounding a crop's offset moves it by up to stride / 2 px per canvas axis, so by at most
    # stride / 2 * (|cos| + |sin|) < stride px per frame axis: a margin of one stride keeps it inside
    half = _rotation_extent(params.crop, angle) + stride
    centres = np.column_stack([_centres(rng, half, width, count), _centres(rng, half, height, count)])
    corners = (centres @ linear.T + offset - params.crop / 2.0) / stride
    offsets = (np.round(corners) * stride).astype(int)
    views = np.stack([np.hstack([linear, (offset - xy)[:, None]]) for xy in offsets])
    return canvas, (int(size[0]), int(size[1])), views, offsets


def _index_affine(A: np.ndarray) -> np.ndarray:
    """``A`` for pixel *indices* (OpenCV): continuous coordinates are indices + 0.5 on both sides."""
    linear, offset = A[:, :2], A[:, 2]
    return np.hstack([linear, (offset + linear @ np.full(2, 0.5) - 0.5)[:, None]])


def warp_image(image: np.ndarray, A: np.ndarray, crop: int | tuple[int, int]) -> np.ndarray:
    """The view of an ``(H, W)`` image (any OpenCV dtype), bilinear; ``crop``: a side or (width, height)."""
    size = (crop, crop) if isinstance(crop, int) else crop
    return cv2.warpAffine(
        image, _index_affine(A), size, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT_101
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
