"""Exact per-pixel ray casting of a scene through the raw (distorted) camera and the rectified pinhole."""

from __future__ import annotations

import numpy as np

from einexus.data.camera import FisheyeCamera, PinholeCamera, RadialTangentialCamera
from einexus.data.scene import Scene, trace_rays
from einexus.data.trajectory import Flight


class Renderer:
    """Renders linear irradiance on the raw (distorted) pixel grid and z-depth on the rectified grid (when a
    rectified camera is given: EC recordings have no depth)."""

    def __init__(
        self,
        scene: Scene,
        raw: FisheyeCamera | RadialTangentialCamera,
        rect: PinholeCamera | None,
        R_rect: np.ndarray | None,
        flight: Flight,
    ):
        self.scene = scene
        self.flight = flight
        self.raw = raw
        self.rect = rect
        self._raw_rays = raw.rays()
        # a rectified ray d_rect (unit z) seen in the raw frame is R^T d_rect; its ray parameter is z_rect
        self._rect_rays = None if rect is None else rect.rays() @ R_rect

    def _trace(self, t: float, rays: np.ndarray, with_texture: bool) -> tuple[np.ndarray, np.ndarray]:
        T = self.flight.pose(np.array([t]))[0]
        return trace_rays(self.scene, T[:3, 3], rays @ T[:3, :3].T, with_texture)

    def irradiance(self, t: float) -> np.ndarray:
        """Linear irradiance in (0, 1) at time ``t`` on the raw pixel grid, (H, W) float32."""
        return self._trace(t, self._raw_rays, True)[1].reshape(self.raw.height, self.raw.width)

    def depth(self, t: float) -> np.ndarray:
        """Metric z-depth in the rectified camera at time ``t``, (H, W) float32; NaN where nothing is hit."""
        if self._rect_rays is None:
            raise ValueError("this renderer has no rectified camera to render depth for")
        depth = self._trace(t, self._rect_rays, False)[0]
        depth = depth.astype(np.float32).reshape(self.rect.height, self.rect.width)
        depth[~np.isfinite(depth)] = np.nan
        return depth


def to_frame(
    irradiance: np.ndarray, exposure: float, gamma: float, noise_std: float, rng: np.random.Generator
) -> np.ndarray:
    """An 8-bit APS frame: exposure, gamma and read noise, like a DAVIS frame."""
    value = np.clip(irradiance * exposure, 0.0, 1.0) ** (1.0 / gamma) * 255.0
    value = value + rng.normal(0.0, noise_std, value.shape)
    return np.clip(np.rint(value), 0, 255).astype(np.uint8)
