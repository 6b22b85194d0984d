"""Raw EC folders -> the normalized sequence: frames and events undistorted into the pinhole camera with the
same ``K`` (``ec.undistort_frame``, ``ec.undistort_events``), poses as EC gives them, no depth.

EC's ``groundtruth.txt`` is the motion-capture pose of the camera in the world, i.e. ``T_w_c`` (camera to
world), the sequence file's convention. Undistortion keeps the camera frame (no rectifying rotation), so the
poses are written unchanged, at their own times; readers interpolate them (``Sequence.pose_at``), as they do
MVSEC's. Crops work as for MVSEC (``rectify.Crop``).

A frame outside the span of the recording's events (first to last event of ``events.txt``) or of its poses
is dropped: it has no events before it, or only a pose clamped to the trajectory's end, so a pair drawn on
it has an empty event window or a wrong ground truth. The frames kept are written in order, so frame
indices count the kept frames only. How many were dropped for each reason (a frame outside both counts for
both) goes into the file's attributes ``frames_dropped_outside_events`` and ``frames_dropped_outside_poses``,
the returned counts, and one log line.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
from tqdm import tqdm

from einexus.data import ec
from einexus.data.rectify import Crop
from einexus.data.sequence import SequenceWriter
from einexus.errors import DataError
from einexus.io import atomic_h5

log = logging.getLogger(__name__)


def _frames(files: list[Path]) -> np.ndarray:
    """The listed frames, all of one size."""
    frames = [ec.read_frame(f) for f in files]
    for f, frame in zip(files, frames, strict=True):
        if frame.shape != frames[0].shape:
            h, w = frames[0].shape
            raise DataError(f, f"frame is {frame.shape[1]}x{frame.shape[0]}, the first frame is {w}x{h}")
    return np.stack(frames)


def _trajectory(path: Path) -> tuple[np.ndarray, np.ndarray]:
    pose_t, T_w_c = ec.read_groundtruth(path)
    if len(pose_t) < 2 or np.any(np.diff(pose_t) <= 0):
        raise DataError(path, "needs at least 2 poses, at strictly increasing times")
    return pose_t, T_w_c


def _span(first: float, last: float) -> str:
    return f"[{first:.6f}, {last:.6f}] s" if first <= last else "(none)"


def rectify_ec(
    folder: str | Path,
    sequence: str,
    out_path: str | Path,
    crop: Crop,
    source: str,
    provenance: dict,
    chunk_lines: int = ec.EVENT_CHUNK_LINES,
) -> dict:
    """Write the normalized sequence of one EC folder; returns counts for logging."""
    folder = Path(folder)
    calib = ec.read_calibration(folder / "calib.txt")
    images_txt = folder / "images.txt"
    image_t, files = ec.read_image_list(images_txt)
    if len(image_t) == 0:
        raise DataError(images_txt, "lists no frames")
    if np.any(np.diff(image_t) < 0):
        raise DataError(images_txt, "frame times are not sorted")
    pose_t, T_w_c = _trajectory(folder / "groundtruth.txt")

    t_lo = image_t[0] + crop.t_start
    t_hi = image_t[-1] if crop.t_end is None else image_t[0] + crop.t_end
    keep_img = np.flatnonzero((image_t >= t_lo) & (image_t <= t_hi))
    if len(keep_img) == 0:
        raise DataError(images_txt, f"the crop [{crop.t_start}, {crop.t_end}] s leaves no frames")
    raw = _frames([files[k] for k in keep_img])
    height, width = raw.shape[1:]
    rows = slice(crop.top, height - crop.bottom)
    cols = slice(crop.left, width - crop.right)
    out_h, out_w = rows.stop - rows.start, cols.stop - cols.start
    frames = np.stack([ec.undistort_frame(frame, calib)[rows, cols] for frame in raw])
    K = calib.K.copy()
    K[0, 2] -= crop.left
    K[1, 2] -= crop.top

    frame_t = image_t[keep_img]
    outside_poses = (frame_t < pose_t[0]) | (frame_t > pose_t[-1])
    counts = {"events_in": 0, "events_kept": 0}
    first, last = np.inf, -np.inf  # the recording's event span, before any crop
    attrs = {"dataset": "ec", "sequence": sequence, "source": source, **provenance}
    with atomic_h5(out_path) as out:
        writer = SequenceWriter(out, K, out_w, out_h, attrs)
        chunks = ec.read_event_chunks(folder / "events.txt", width, height, chunk_lines)
        for events in tqdm(chunks, desc=f"rectify {sequence}", unit="chunk", mininterval=10):
            x, y = ec.undistort_events(events, calib)
            x -= crop.left
            y -= crop.top
            keep = (
                (events.t >= t_lo - crop.event_margin)
                & (events.t <= t_hi)
                & (x >= 0)
                & (x <= out_w - 1)
                & (y >= 0)
                & (y <= out_h - 1)
            )
            if len(events):
                first, last = min(first, events.t[0]), events.t[-1]  # read_event_chunks checks the order
            counts["events_in"] += len(events)
            counts["events_kept"] += int(keep.sum())
            writer.append_events(x[keep], y[keep], events.t[keep], events.p[keep])
        outside_events = (frame_t < first) | (frame_t > last)
        inside = ~(outside_events | outside_poses)
        spans = f"the events {_span(first, last)}", f"the poses {_span(pose_t[0], pose_t[-1])}"
        if not inside.any():
            raise DataError(images_txt, f"no frame lies inside both {spans[0]} and {spans[1]}")
        writer.finish(frames[inside], frame_t[inside], None, None, T_w_c, pose_t)
        dropped = {
            "frames_dropped_outside_events": int(outside_events.sum()),
            "frames_dropped_outside_poses": int(outside_poses.sum()),
        }
        out.attrs.update(dropped)
    if not inside.all():
        log.warning(
            "rectify ec %s: dropped %d of %d frames: %d outside %s, %d outside %s",
            sequence, int((~inside).sum()), len(inside), dropped["frames_dropped_outside_events"], spans[0],
            dropped["frames_dropped_outside_poses"], spans[1],
        )  # fmt: skip
    counts.update(frames=int(inside.sum()), poses=len(pose_t), **dropped)
    return counts
