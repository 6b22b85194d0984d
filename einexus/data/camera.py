"""Camera models: the raw DAVIS cameras (equidistant fisheye as in MVSEC, radial-tangential as in EC) and the
rectified pinhole."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


def pixel_grid(width: int, height: int) -> np.ndarray:
    """Pixel centres (integer coordinates) of every pixel, row-major, as an (H*W, 2) float64 array."""
    xs, ys = np.meshgrid(np.arange(width), np.arange(height))
    return np.stack([xs.ravel(), ys.ravel()], axis=1).astype(np.float64)


@dataclass(frozen=True)
class FisheyeCamera:
    """An equidistant (Kannala-Brandt) camera in OpenCV's ``cv2.fisheye`` convention."""

    K: np.ndarray  # 3x3 intrinsics
    D: np.ndarray  # 4 equidistant coefficients k1..k4
    width: int
    height: int

    def pixel_grid(self) -> np.ndarray:
        """This camera's pixel centres (see ``pixel_grid``)."""
        return pixel_grid(self.width, self.height)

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
class RadialTangentialCamera:
    """A camera with OpenCV's radial-tangential distortion ``k1 k2 p1 p2 k3`` (EC's DAVIS240C model)."""

    K: np.ndarray
    distortion: np.ndarray  # (5,)
    width: int
    height: int

    def rays(self) -> np.ndarray:
        """Unit-z ray directions of every raw pixel centre, row-major, (H*W, 3).

        The distortion is inverted to machine precision (``cv2.undistortPointsIter``), so that distorting the
        rays again (``cv2.initUndistortRectifyMap``, ``cv2.projectPoints``) lands on the pixel centres;
        ``cv2.undistortPoints``' five default iterations miss by up to 0.03 px at DAVIS240C's corners.
        """
        pixels = pixel_grid(self.width, self.height)[:, None, :]
        criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-14)
        xy = cv2.undistortPointsIter(pixels, self.K, self.distortion, None, None, criteria)[:, 0, :]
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
