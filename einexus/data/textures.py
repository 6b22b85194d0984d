"""Surface textures: real photographs shipped by scikit-image, mixed with procedural patterns, in one atlas.

One atlas lets a whole frame be textured by a single ``cv2.remap`` call, whatever surface each pixel hits.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy import ndimage
from skimage import color, data

# Photographs bundled inside scikit-image's wheel (no download needed).
PHOTOS = ("camera", "astronaut", "brick", "coffee", "chelsea", "rocket", "moon", "coins", "text", "page")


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


def _procedural(kind: int, size: int, rng: np.random.Generator) -> np.ndarray:
    """Checkerboards, stripes and smoothed noise blobs: high-contrast, corner-rich surfaces."""
    yy, xx = np.mgrid[0:size, 0:size].astype(np.float32) / size
    if kind == 0:
        n = int(rng.integers(4, 10))
        img = ((np.floor(xx * n) + np.floor(yy * n)) % 2).astype(np.float32)
    elif kind == 1:
        n = int(rng.integers(2, 6))
        angle = rng.uniform(0, np.pi)
        img = (np.sin(2 * np.pi * n * (xx * np.cos(angle) + yy * np.sin(angle))) > 0).astype(np.float32)
    else:
        img = rng.standard_normal((size // 16, size // 16)).astype(np.float32)
        img = cv2.resize(img, (size, size), interpolation=cv2.INTER_CUBIC)
        img = (img - img.min()) / max(float(np.ptp(img)), 1e-6)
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
    """Pack ``count`` textures: a third plain painted surfaces (faint blotches), a third photographs, a third
    patterns, each at its own contrast. Plain walls keep the event rate near a real room's (MVSEC's
    indoor_flying sees a few hundred thousand events per second); blur stands in for the lens."""
    pad = 4
    tiles = []
    for k in range(count):
        kind = k % 3
        if kind == 0:
            img = _procedural(2, tile, rng)
            contrast = rng.uniform(0.05, 0.15)
        elif kind == 1:
            img = _photo(PHOTOS[int(rng.integers(len(PHOTOS)))], tile)
            if rng.random() < 0.5:
                img = img[:, ::-1]
            contrast = rng.uniform(0.4, 0.7)
        else:
            img = _procedural(int(rng.integers(2)), tile, rng)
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
