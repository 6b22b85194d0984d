"""Raw MVSEC files -> the normalized sequence: frames through OpenCV's fisheye maps, events through the
dataset's rectification maps, poses moved into the rectified camera."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from einexus.data import mvsec
from einexus.data.h5 import check_sorted, open_h5, read, require
from einexus.data.sequence import SequenceWriter
from einexus.errors import DataError
from einexus.geometry import is_rotation
from einexus.io import atomic_h5

CHUNK = 1 << 20


@dataclass(frozen=True)
class Crop:
    """Per-sequence crop: a time range relative to the first frame, image rows/columns cut away, and how
    many seconds of events before the first kept frame are kept (the longest event window a stage uses)."""

    t_start: float = 0.0
    t_end: float | None = None
    top: int = 0
    bottom: int = 0
    left: int = 0
    right: int = 0
    event_margin: float = 1.0

    @classmethod
    def from_config(cls, cfg: dict | None) -> Crop:
        return cls(**(cfg or {}))


def rectification_maps(calib: mvsec.Calibration) -> tuple[np.ndarray, np.ndarray]:
    """OpenCV's inverse maps from rectified pixels to raw pixels, for ``cv2.remap`` of frames."""
    cam = calib.camera
    return cv2.fisheye.initUndistortRectifyMap(
        cam.K, cam.D, calib.R_rect, calib.P[:3, :3], (cam.width, cam.height), cv2.CV_32FC1
    )


def on_sensor(x: np.ndarray, y: np.ndarray, width: int, height: int) -> np.ndarray:
    """Raw coordinates that name a sensor pixel. Others (NaN, negative, past the edge) are corrupt: they are
    dropped and counted as ``events_off_sensor``, never truncated onto pixel 0."""
    return (x >= 0) & (x < width) & (y >= 0) & (y < height)


def rectify_events(
    x: np.ndarray, y: np.ndarray, calib: mvsec.Calibration, width: int, height: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rectified coordinates from the dataset's maps, and the mask of those inside the output image."""
    raw_ok = on_sensor(x, y, calib.camera.width, calib.camera.height)
    xi = x[raw_ok].astype(np.int64)
    yi = y[raw_ok].astype(np.int64)
    xr = np.full(len(x), -1.0, dtype=np.float32)
    yr = np.full(len(x), -1.0, dtype=np.float32)
    xr[raw_ok] = calib.x_map[yi, xi]
    yr[raw_ok] = calib.y_map[yi, xi]
    keep = raw_ok & (xr >= 0) & (xr <= width - 1) & (yr >= 0) & (yr <= height - 1)
    return xr, yr, keep


def rectify_mvsec(
    data_path: Path,
    gt_path: Path,
    calib_files: mvsec.CalibrationFiles,
    sequence: str,
    out_path: Path,
    crop: Crop,
    source: str,
    provenance: dict,
) -> dict:
    """Write the normalized sequence for one MVSEC recording; returns counts for logging."""
    calib = mvsec.read_calibration(calib_files)
    cam = calib.camera
    with open_h5(data_path) as data, open_h5(gt_path) as gt:
        events = require(data, mvsec.EVENTS, ndim=2, kind="f", trailing=(4,))
        images = require(data, mvsec.IMAGES, ndim=3, kind="u", trailing=(cam.height, cam.width))
        image_t = read(require(data, mvsec.IMAGES_TS, ndim=1, kind="f"))
        depth = require(gt, mvsec.DEPTH, ndim=3, kind="f", trailing=(cam.height, cam.width))
        depth_t = read(require(gt, mvsec.DEPTH_TS, ndim=1, kind="f"))
        poses = read(require(gt, mvsec.POSE, ndim=3, kind="f", trailing=(4, 4)))
        pose_t = read(require(gt, mvsec.POSE_TS, ndim=1, kind="f"))
        for path, key, values, n in (
            (data_path, mvsec.IMAGES_TS, image_t, images.shape[0]),
            (gt_path, mvsec.DEPTH_TS, depth_t, depth.shape[0]),
            (gt_path, mvsec.POSE_TS, pose_t, len(poses)),
        ):
            check_sorted(values, str(path), key, strict=key == mvsec.POSE_TS)
            if len(values) and values[0] < 0:
                raise DataError(path, f"dataset '{key}' has negative timestamps (ROS time is unsigned)")
            if len(values) != n:
                raise DataError(path, f"'{key}' has {len(values)} entries for {n} samples")
        bad = [i for i, T in enumerate(poses) if not is_rotation(T[:3, :3])]
        if bad:
            raise DataError(gt_path, f"'{mvsec.POSE}[{bad[0]}]' is not a rotation")
        if len(image_t) == 0:
            raise DataError(data_path, f"'{mvsec.IMAGES}' holds no frames")

        t_lo = image_t[0] + crop.t_start
        t_hi = image_t[-1] if crop.t_end is None else image_t[0] + crop.t_end
        keep_img = np.flatnonzero((image_t >= t_lo) & (image_t <= t_hi))
        keep_depth = np.flatnonzero((depth_t >= t_lo) & (depth_t <= t_hi))
        if len(keep_img) == 0 or len(keep_depth) == 0:
            raise DataError(
                data_path, f"the crop [{crop.t_start}, {crop.t_end}] s leaves no frames or no depth"
            )
        rows = slice(crop.top, cam.height - crop.bottom)
        cols = slice(crop.left, cam.width - crop.right)
        out_h, out_w = rows.stop - rows.start, cols.stop - cols.start
        K = calib.P[:3, :3].copy()
        K[0, 2] -= crop.left
        K[1, 2] -= crop.top

        map_x, map_y = rectification_maps(calib)
        frames = np.stack(
            [
                cv2.remap(
                    read(images, int(i)), map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT
                )[rows, cols]
                for i in keep_img
            ]
        )
        depth_rect = np.stack([read(depth, int(i))[rows, cols] for i in keep_depth]).astype(np.float32)
        depth_rect[~(np.isfinite(depth_rect) & (depth_rect > 0))] = np.nan  # NaN: no depth, as MVSEC marks it
        # poses of the rectified camera: p_raw = R^T p_rect
        to_rect = np.eye(4)
        to_rect[:3, :3] = calib.R_rect.T
        T_w_rect = poses @ to_rect

        counts = {"events_in": 0, "events_kept": 0, "events_off_sensor": 0}
        with atomic_h5(out_path) as out:
            writer = SequenceWriter(
                out,
                K,
                out_w,
                out_h,
                {
                    "dataset": "mvsec",
                    "sequence": sequence,
                    "source": source,
                    **provenance,
                },
            )
            last_t = -np.inf
            for start in tqdm(range(0, events.shape[0], CHUNK), desc=f"rectify {sequence}", mininterval=10):
                chunk = read(events, slice(start, start + CHUNK))
                t = chunk[:, 2]
                if not np.all(np.isfinite(t)) or (len(t) and t.min() < 0):
                    raise DataError(data_path, f"'{mvsec.EVENTS}' timestamps are negative or not finite")
                if len(t) and (t[0] < last_t or np.any(np.diff(t) < 0)):
                    raise DataError(data_path, f"'{mvsec.EVENTS}' timestamps are not sorted")
                if not np.all(np.isin(chunk[:, 3], (-1.0, 1.0))):
                    raise DataError(data_path, f"'{mvsec.EVENTS}' polarity is not in {{-1, +1}}")
                last_t = t[-1] if len(t) else last_t
                xr, yr, keep = rectify_events(chunk[:, 0], chunk[:, 1], calib, cam.width, cam.height)
                xr -= crop.left
                yr -= crop.top
                keep &= (
                    (t >= t_lo - crop.event_margin)
                    & (t <= t_hi)
                    & (xr >= 0)
                    & (xr <= out_w - 1)
                    & (yr >= 0)
                    & (yr <= out_h - 1)
                )
                counts["events_in"] += len(t)
                counts["events_kept"] += int(keep.sum())
                off = ~on_sensor(chunk[:, 0], chunk[:, 1], cam.width, cam.height)
                counts["events_off_sensor"] += int(off.sum())
                writer.append_events(xr[keep], yr[keep], t[keep], chunk[keep, 3].astype(np.int8))
            writer.finish(frames, image_t[keep_img], depth_rect, depth_t[keep_depth], T_w_rect, pose_t)
        counts.update(frames=len(keep_img), depth_frames=len(keep_depth))
        return counts
