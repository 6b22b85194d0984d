"""Surface textures: photographs shipped by scikit-image and non-periodic procedural ones, in one atlas.

One atlas lets a whole frame be textured by a single ``cv2.remap`` call, whatever surface each pixel hits.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy import ndimage
from skimage import color, data

# Photographs bundled inside scikit-image's wheel (no download needed). Periodic ones (coins, text, page,
# brick) are left out: a surface that repeats itself makes MNN matches ambiguous and the pose ill-posed.
PHOTOS = (
    "camera",
    "astronaut",
    "coffee",
    "chelsea",
    "rocket",
    "moon",
    "gravel",
    "grass",
    "hubble_deep_field",
    "immunohistochemistry",
    "cat",
)


def _photo(name: str, size: int) -> np.ndarray:
    img = getattr(data, name)()
    if img.ndim == 3:
        img = color.rgb2gray(img[..., :3])
    img = img.astype(np.float32)
    if img.max() > 1.0:
        img /= 255.0
    h, w = img.shape
    s = min(h, w)
    img = img[(h - s) // 2 : (h - s) // 2 + s, (w - s) // 2 : (w - s) // 2 + s]
    return cv2.resize(img, (size, size), interpolation=cv2.INTER_AREA)


def _fractal_noise(size: int, rng: np.random.Generator) -> np.ndarray:
    """Multi-scale smoothed noise (octaves of halving amplitude): the blotches of a painted wall or floor."""
    img = np.zeros((size, size), np.float32)
    for octave, cells in enumerate((4, 8, 16, 32)):
        grid = rng.standard_normal((cells, cells)).astype(np.float32)
        img += cv2.resize(grid, (size, size), interpolation=cv2.INTER_CUBIC) * 0.5**octave
    return (img - img.min()) / max(float(np.ptp(img)), 1e-6)


def _random_shapes(size: int, rng: np.random.Generator) -> np.ndarray:
    """Polygons, ellipses and strokes at random places and greys over noise, like posters and clutter.

    Nothing in it repeats, unlike checkerboards or stripes, so every corner has one true match.
    """
    img = 0.3 + 0.4 * _fractal_noise(size, rng)
    for _ in range(int(rng.integers(25, 45))):
        grey = float(rng.uniform(0.0, 1.0))
        kind = int(rng.integers(3))
        centre = rng.uniform(0, size, 2)
        radius = rng.uniform(0.03, 0.15) * size
        if kind == 0:
            n = int(rng.integers(3, 7))
            angles = np.sort(rng.uniform(0, 2 * np.pi, n))
            pts = centre + radius * rng.uniform(0.5, 1.0, (n, 1)) * np.c_[np.cos(angles), np.sin(angles)]
            cv2.fillPoly(img, [np.round(pts).astype(np.int32)], grey)
        elif kind == 1:
            axes = (int(radius), int(radius * rng.uniform(0.3, 1.0)))
            cv2.ellipse(
                img, tuple(np.round(centre).astype(int)), axes, float(rng.uniform(0, 180)), 0, 360, grey, -1
            )
        else:
            end = centre + rng.uniform(-2, 2, 2) * radius
            thickness = int(rng.integers(2, 8))
            cv2.line(
                img, tuple(np.round(centre).astype(int)), tuple(np.round(end).astype(int)), grey, thickness
            )
    return img


@dataclass(frozen=True)
class TextureAtlas:
    """Square tiles of size ``tile`` laid in a row, each padded by ``pad`` pixels of its own wrap-around."""

    image: np.ndarray  # float32 albedo in [0.1, 0.9]
    tile: int
    pad: int
    count: int


def build_atlas(
    rng: np.random.Generator, count: int, tile: int = 256, blur_sigma: float = 2.0
) -> TextureAtlas:
    """Pack ``count`` textures: a third painted surfaces (faint blotches), a third photographs, a third
    random shapes, each at its own contrast. None is periodic. Faint walls keep the event rate near a real
    room's (MVSEC's indoor_flying sees a few hundred thousand events per second); blur stands in for the
    lens."""
    pad = 4
    tiles = []
    for k in range(count):
        kind = k % 3
        if kind == 0:
            img = _fractal_noise(tile, rng)
            contrast = rng.uniform(0.1, 0.25)
        elif kind == 1:
            img = _photo(PHOTOS[int(rng.integers(len(PHOTOS)))], tile)
            if rng.random() < 0.5:
                img = img[:, ::-1]
            contrast = rng.uniform(0.4, 0.7)
        else:
            img = _random_shapes(tile, rng)
            contrast = rng.uniform(0.3, 0.6)
        lo, hi = float(img.min()), float(img.max())
        mean = rng.uniform(0.35, 0.65)
        img = mean + ((img - lo) / max(hi - lo, 1e-6) - 0.5) * contrast  # albedo within [0.1, 0.9]
        if blur_sigma > 0:
            img = ndimage.gaussian_filter(img, blur_sigma, mode="wrap")
        tiles.append(np.pad(img, pad, mode="wrap"))
    return TextureAtlas(
        image=np.ascontiguousarray(np.concatenate(tiles, axis=1)), tile=tile, pad=pad, count=count
    )
