"""Camera models: the raw DAVIS camera (equidistant fisheye, as in MVSEC) and its rectified pinhole."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class FisheyeCamera:
    """An equidistant (Kannala-Brandt) camera in OpenCV's ``cv2.fisheye`` convention."""

    K: np.ndarray  # 3x3 intrinsics
    D: np.ndarray  # 4 equidistant coefficients k1..k4
    width: int
    height: int

    def pixel_grid(self) -> np.ndarray:
        """Pixel centres (integer coordinates) of every pixel, row-major, as an (H*W, 2) float64 array."""
        xs, ys = np.meshgrid(np.arange(self.width), np.arange(self.height))
        return np.stack([xs.ravel(), ys.ravel()], axis=1).astype(np.float64)

    def undistort_to_normalized(self, pixels: np.ndarray, R: np.ndarray | None = None) -> np.ndarray:
        """Raw pixels -> normalised image coordinates (x/z, y/z), optionally rotated by R (rectification)."""
        pts = np.ascontiguousarray(pixels, dtype=np.float64).reshape(-1, 1, 2)
        R = np.eye(3) if R is None else R
        out = cv2.fisheye.undistortPoints(pts, self.K, self.D, R=R)
        return out.reshape(-1, 2)

    def rays(self) -> np.ndarray:
        """Unit-z ray directions (x/z, y/z, 1) in the camera frame for every raw pixel centre, (H*W, 3)."""
        xy = self.undistort_to_normalized(self.pixel_grid())
        return np.concatenate([xy, np.ones((len(xy), 1))], axis=1)


@dataclass(frozen=True)
class PinholeCamera:
    """The rectified camera: an ideal pinhole with intrinsics K."""

    K: np.ndarray
    width: int
    height: int

    def rays(self) -> np.ndarray:
        """Unit-z ray directions for every pixel centre, row-major, (H*W, 3)."""
        xs, ys = np.meshgrid(
            np.arange(self.width, dtype=np.float64), np.arange(self.height, dtype=np.float64)
        )
        pix = np.stack([xs.ravel(), ys.ravel(), np.ones(xs.size)], axis=1)
        return pix @ np.linalg.inv(self.K).T
