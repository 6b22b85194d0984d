"""Two views of one image related by a known random homography, and photometric noise on a view.

Self-supervised training of the image extractors and the synthetic homography evaluation both need pairs
of views whose dense correspondence is known exactly; a homography gives it for free on any photograph.

Coordinates are ``(x, y)`` with the pixel-edge convention of ``einexus.models.keypoints``: pixel
``(row, col)`` covers ``[col, col + 1) x [row, row + 1)``, its centre is ``(col + 0.5, row + 0.5)``. Every
homography here maps points of one view to the other in that convention, so keypoints from
``keypoints.detect`` can be warped with it directly; ``warp_view`` converts to OpenCV's pixel-centre
convention internally.

A pair is built as follows: ``sample_homography`` draws ``H`` (view 0 -> view 1) about the view centre;
view 0 is an axis-aligned window of the image and view 1 is the window ``H`` sends it to. The window's
position is drawn among those where both views' footprints lie inside the image, so that neither view is
made of border padding. When no such position exists for a drawn ``H`` (an image hardly larger than the
view), ``H`` is redrawn up to ``max_tries`` times, and the last one is kept, centred, with OpenCV's
reflected border filling what falls outside: the views then stay *mostly* inside the image.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import cv2
import numpy as np

from einexus.errors import EinexusError

# pixel-edge (+0.5) coordinates <-> OpenCV's pixel-centre coordinates
_EDGE_FROM_CV = np.array([[1.0, 0.0, 0.5], [0.0, 1.0, 0.5], [0.0, 0.0, 1.0]])
_CV_FROM_EDGE = np.linalg.inv(_EDGE_FROM_CV)


@dataclass(frozen=True)
class HomographyRanges:
    """How far view 1 may depart from view 0.

    ``max_rotation_deg``: rotation drawn uniformly in ``[-max, max]``; ``scale``: ``(min, max)`` zoom of view
    1, drawn log-uniformly; ``max_perspective``: the projective terms, in units of the view's half size, so
    that the local scale varies by up to ``+-max_perspective`` across the view; ``max_translation``: shift
    drawn uniformly up to this fraction of the view size on each axis.
    """

    max_rotation_deg: float
    scale: tuple[float, float]
    max_perspective: float
    max_translation: float

    def __post_init__(self) -> None:
        low, high = self.scale
        if not 0 < low <= high:
            raise EinexusError(f"homography scale range must satisfy 0 < min <= max, got {list(self.scale)}")
        if not 0 <= self.max_perspective < 1:
            raise EinexusError(f"homography max_perspective must be in [0, 1), got {self.max_perspective}")
        if self.max_rotation_deg < 0 or self.max_translation < 0:
            raise EinexusError("homography max_rotation_deg and max_translation must be >= 0")

    @classmethod
    def from_config(cls, cfg: Mapping) -> HomographyRanges:
        return cls(
            max_rotation_deg=float(cfg["max_rotation_deg"]),
            scale=(float(cfg["scale"][0]), float(cfg["scale"][1])),
            max_perspective=float(cfg["max_perspective"]),
            max_translation=float(cfg["max_translation"]),
        )


@dataclass(frozen=True)
class PhotometricNoise:
    """Per-view appearance change: brightness shift ``U(-b, b)``, contrast factor ``exp(U(-c, c))`` about
    the view's mean, then Gaussian noise of standard deviation ``U(0, noise_std)`` (images in ``[0, 1]``)."""

    brightness: float
    contrast: float
    noise_std: float

    @classmethod
    def from_config(cls, cfg: Mapping) -> PhotometricNoise:
        return cls(float(cfg["brightness"]), float(cfg["contrast"]), float(cfg["noise_std"]))


@dataclass(frozen=True)
class ViewPair:
    """``view0``/``view1``: float32 ``[h, w]`` in ``[0, 1]``; ``H`` maps view-0 points to view 1."""

    view0: np.ndarray
    view1: np.ndarray
    H: np.ndarray


def _translation(tx: float, ty: float) -> np.ndarray:
    return np.array([[1.0, 0.0, tx], [0.0, 1.0, ty], [0.0, 0.0, 1.0]])


def sample_homography(
    rng: np.random.Generator, height: int, width: int, ranges: HomographyRanges
) -> np.ndarray:
    """A random ``H`` (view 0 -> view 1) of an ``height x width`` view, composed about the view centre.

    ``H = T(centre + shift) P R S T(-centre)``: scale, then rotation, then perspective, then translation;
    ``R`` and ``S`` keep the centre fixed, so the views overlap for any draw within the ranges.
    """
    half = np.array([width, height], dtype=np.float64) / 2.0
    angle = np.deg2rad(rng.uniform(-ranges.max_rotation_deg, ranges.max_rotation_deg))
    scale = float(np.exp(rng.uniform(np.log(ranges.scale[0]), np.log(ranges.scale[1]))))
    perspective = rng.uniform(-ranges.max_perspective, ranges.max_perspective, size=2) / half
    shift = rng.uniform(-ranges.max_translation, ranges.max_translation, size=2) * 2.0 * half
    cos, sin = np.cos(angle), np.sin(angle)
    rotation_scale = np.array(
        [[scale * cos, -scale * sin, 0.0], [scale * sin, scale * cos, 0.0], [0, 0, 1.0]]
    )
    projective = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [perspective[0], perspective[1], 1.0]])
    centred = _translation(*shift) @ projective @ rotation_scale
    H = _translation(*half) @ centred @ _translation(*-half)
    return H / H[2, 2]


def _corners(height: int, width: int) -> np.ndarray:
    return np.array([[0.0, 0.0], [width, 0.0], [0.0, height], [width, height]])


def _apply(H: np.ndarray, points: np.ndarray) -> np.ndarray:
    h = np.c_[points, np.ones(len(points))] @ H.T
    return h[:, :2] / h[:, 2:]


def warp_view(image: np.ndarray, view_to_image: np.ndarray, height: int, width: int) -> np.ndarray:
    """The ``height x width`` view whose point ``p`` shows image point ``view_to_image @ p`` (float32).

    Bilinear interpolation, reflected border; ``image`` is uint8 (scaled to ``[0, 1]``) or float.
    """
    src = image.astype(np.float32) / 255.0 if image.dtype == np.uint8 else image.astype(np.float32)
    M = _CV_FROM_EDGE @ view_to_image @ _EDGE_FROM_CV
    return cv2.warpPerspective(
        src,
        M,
        (width, height),
        flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
        borderMode=cv2.BORDER_REFLECT_101,
    )


def _footprint_box(H: np.ndarray, height: int, width: int) -> tuple[np.ndarray, np.ndarray]:
    """Bounding box ``(low, high)``, in view-0 coordinates, of both views' footprints."""
    footprint = np.r_[_corners(height, width), _apply(np.linalg.inv(H), _corners(height, width))]
    return footprint.min(axis=0), footprint.max(axis=0)


def place_views(
    H: np.ndarray, height: int, width: int, image_shape: tuple[int, int], rng: np.random.Generator
) -> np.ndarray | None:
    """``view0_to_image`` (a translation) putting both views' footprints inside the image, or ``None``.

    The position is uniform among those that fit; ``None`` when the footprints' bounding box is larger than
    the image.
    """
    low, high = _footprint_box(H, height, width)
    room = np.array([image_shape[1], image_shape[0]], dtype=np.float64) - (high - low)
    if np.any(room < 0):
        return None
    return _translation(*(rng.uniform(0.0, 1.0, size=2) * room - low))


def centred_views(H: np.ndarray, height: int, width: int, image_shape: tuple[int, int]) -> np.ndarray:
    """``view0_to_image`` centring both views' footprints on the image (``sample_view_pair``'s fallback)."""
    low, high = _footprint_box(H, height, width)
    centre = (low + high) / 2.0
    return _translation(*(np.array([image_shape[1], image_shape[0]], dtype=np.float64) / 2.0 - centre))


def sample_view_pair(
    image: np.ndarray,
    height: int,
    width: int,
    ranges: HomographyRanges,
    rng: np.random.Generator,
    max_tries: int = 20,
) -> ViewPair:
    """Two ``height x width`` views of a grey ``image`` related by a random homography (module docstring)."""
    if image.ndim != 2:
        raise EinexusError(f"expected a grey image [H, W], got shape {list(image.shape)}")
    if max_tries < 1:
        raise EinexusError(f"max_tries must be >= 1, got {max_tries}")
    for _ in range(max_tries):
        H = sample_homography(rng, height, width, ranges)
        view0_to_image = place_views(H, height, width, image.shape, rng)
        if view0_to_image is not None:
            break
    else:
        view0_to_image = centred_views(H, height, width, image.shape)
    view1_to_image = view0_to_image @ np.linalg.inv(H)
    return ViewPair(
        view0=warp_view(image, view0_to_image, height, width),
        view1=warp_view(image, view1_to_image, height, width),
        H=H,
    )


def photometric_noise(view: np.ndarray, rng: np.random.Generator, noise: PhotometricNoise) -> np.ndarray:
    """``view`` (float in ``[0, 1]``) with a random appearance change (``PhotometricNoise``), clipped."""
    brightness = rng.uniform(-noise.brightness, noise.brightness)
    contrast = np.exp(rng.uniform(-noise.contrast, noise.contrast))
    sigma = rng.uniform(0.0, noise.noise_std)
    mean = float(view.mean())
    out = (view - mean) * contrast + mean + brightness + sigma * rng.standard_normal(view.shape)
    return np.clip(out, 0.0, 1.0).astype(np.float32)
