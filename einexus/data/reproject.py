"""The rig's LFD training data: RGB frames reprojected into the event camera with the event camera's depth.

Why: distillation needs image and events on one pixel grid, and the rig's two cameras differ in pose and
intrinsics. Each event-camera pixel with depth is lifted to 3-D, carried into the RGB camera by the
extrinsics and projected; ``cv2.remap`` samples the RGB frame there (bilinear). A pixel is 0 where the event
camera has no depth, where the point falls behind or outside the RGB camera, or where the RGB camera's own
depth shows that something nearer hides it (occlusion, relative tolerance ``occlusion_tol``).
The result is a normalized sequence in the event camera's geometry: its events, poses and depth, and the
reprojected frames as its images, so that the LFD rules run on it unchanged.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from einexus.data.rig import CAMERA_ATTR, rig_geometry
from einexus.data.sequence import Sequence, SequenceWriter
from einexus.errors import DataError
from einexus.geometry import grid_pixels, project, transform, unproject
from einexus.io import atomic_h5


def reprojection_maps(
    depth_event: np.ndarray,
    K_event: np.ndarray,
    K_rgb: np.ndarray,
    T_rgb_event: np.ndarray,
    rgb_size: tuple[int, int],
    depth_rgb: np.ndarray | None = None,
    occlusion_tol: float = 0.05,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(map_x, map_y, valid)`` on the event camera's grid: where each pixel lies in the RGB frame
    (float32, for ``cv2.remap``) and whether it may be sampled there (module docstring)."""
    h, w = depth_event.shape
    width, height = rgb_size
    pts = transform(T_rgb_event, unproject(depth_event, K_event, grid_pixels(h, w)))
    px, z = project(pts, K_rgb)
    with np.errstate(invalid="ignore"):
        valid = (
            (z > 0) & (px[:, 0] >= 0) & (px[:, 0] <= width - 1) & (px[:, 1] >= 0) & (px[:, 1] <= height - 1)
        )
    if depth_rgb is not None:
        idx = np.flatnonzero(valid)
        seen = depth_rgb[np.rint(px[idx, 1]).astype(int), np.rint(px[idx, 0]).astype(int)]
        with np.errstate(invalid="ignore"):
            valid[idx] = np.isfinite(seen) & (seen >= z[idx] * (1.0 - occlusion_tol))
    px[~valid] = -1.0
    maps = px.astype(np.float32).reshape(h, w, 2)
    return maps[..., 0], maps[..., 1], valid.reshape(h, w)


def reproject_frame(rgb: np.ndarray, map_x: np.ndarray, map_y: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """The RGB frame sampled on the event camera's grid, 0 where ``valid`` is False."""
    out = cv2.remap(rgb, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    out[~valid] = 0
    return out


def write_reprojected(event_path: Path, rgb_path: Path, out: Path, provenance: dict) -> dict:
    """The reprojected training sequence of one rig recording (module docstring); returns counts to log."""
    with Sequence.open(event_path) as event, Sequence.open(rgb_path) as rgb:
        geometry = rig_geometry(event, rgb)
        for seq in (event, rgb):
            if not (seq.has_depth and np.array_equal(seq.depth_t, seq.image_t)):
                raise DataError(seq.path, "needs one depth map per frame (depth/t equal to images/t)")
        frames = np.empty((len(event.image_t), event.height, event.width), np.uint8)
        valid_share = np.empty(len(frames))
        for i in tqdm(range(len(frames)), desc="reproject", mininterval=10):
            maps = reprojection_maps(
                event.depth(i), geometry.K_event, geometry.K_rgb, geometry.T_rgb_event,
                (rgb.width, rgb.height), rgb.depth(i),
            )  # fmt: skip
            frames[i] = reproject_frame(rgb.image(i), *maps)
            valid_share[i] = maps[2].mean()
        attrs = {
            "dataset": event.dataset,
            "sequence": event.name,
            "source": "synthetic",
            CAMERA_ATTR: "event",
            "images_from": f"rgb reprojected with event depth ({Path(rgb_path).name})",
            **provenance,
        }
        events = event.events_between(-np.inf, np.inf)  # a synthetic recording's events fit in memory
        depth = np.stack([event.depth(i) for i in range(len(event.depth_t))])
        with atomic_h5(out) as f:
            writer = SequenceWriter(f, event.K, event.width, event.height, attrs)
            writer.append_events(events.x, events.y, events.t, events.p)
            writer.finish(frames, event.image_t, depth, event.depth_t, event.T_w_c, event.pose_t)
    return {"frames": len(frames), "valid_fraction": float(valid_share.mean()), "events": len(events)}
