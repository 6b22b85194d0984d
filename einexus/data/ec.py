"""The Event Camera Dataset's text layout (Mueggler et al., IJRR 2017), read, written and undistorted.

A sequence folder holds ``events.txt`` (``t x y p`` per line, t in seconds, p in {0, 1}), ``images.txt``
(``t images/frame_XXXXXXXX.png``), ``images/``, ``groundtruth.txt`` (``t px py pz qx qy qz qw``) and
``calib.txt`` (``fx fy cx cy k1 k2 p1 p2 k3``, the radial-tangential model, in OpenCV's coefficient order).
Polarity 0 is an OFF event; it becomes -1 here, as in the rest of the package.

Undistortion keeps the camera matrix: frames are remapped with ``cv2.initUndistortRectifyMap`` and events
moved with ``cv2.undistortPoints(..., P=K)``, so events and frames share one pinhole camera ``K``. Every
malformed line or missing file is one ``DataError`` naming the file (and the line). Events can be read in
chunks, since a real recording's ``events.txt`` holds tens of millions of lines. The writers produce the same
layout (used by the synthetic EC source), each file atomically.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
from scipy.spatial.transform import Rotation

from einexus.errors import DataError
from einexus.io import atomic_path

EVENT_CHUNK_LINES = 1 << 21


@dataclass(frozen=True)
class ECCalibration:
    K: np.ndarray  # 3x3
    distortion: np.ndarray  # (5,) k1 k2 p1 p2 k3


@dataclass(frozen=True)
class ECEvents:
    t: np.ndarray  # float64 seconds
    x: np.ndarray  # float32 pixels
    y: np.ndarray
    p: np.ndarray  # int8, +1 ON / -1 OFF

    def __len__(self) -> int:
        return len(self.t)


def _table_chunks(
    path: Path, columns: int, what: str, chunk_lines: int | None = None
) -> Iterator[tuple[int, np.ndarray]]:
    """A whitespace-separated numeric table with ``columns`` columns, as (rows before, values) chunks
    (one chunk if ``chunk_lines`` is None); anything malformed is one DataError line."""
    if not path.is_file():
        raise DataError(path, f"missing {what}")
    start = 0
    try:
        reader = pd.read_csv(
            path, sep=r"\s+", header=None, comment="#", engine="c", dtype=np.float64, chunksize=chunk_lines
        )
        for df in [reader] if chunk_lines is None else reader:
            if df.shape[1] != columns:
                raise DataError(path, f"{what} has {df.shape[1]} columns per line, expected {columns}")
            values = df.to_numpy()
            bad = np.flatnonzero(~np.isfinite(values).all(axis=1))
            if len(bad):
                raise DataError(path, f"line {start + bad[0] + 1} of the {what} is not numeric")
            yield start, values
            start += len(values)
    except (ValueError, pd.errors.ParserError) as error:
        first = str(error).splitlines()[0]
        raise DataError(path, f"not a {what} table ({first})") from None
    except pd.errors.EmptyDataError:
        raise DataError(path, f"empty {what}") from None


def _table(path: Path, columns: int, what: str) -> np.ndarray:
    """The whole table at once."""
    return next(_table_chunks(path, columns, what))[1]


def read_calibration(path: str | Path) -> ECCalibration:
    """``calib.txt``: one line ``fx fy cx cy k1 k2 p1 p2 k3``."""
    path = Path(path)
    values = _table(path, 9, "calibration")
    if len(values) != 1:
        raise DataError(path, f"calibration has {len(values)} lines, expected 1")
    fx, fy, cx, cy, *dist = values[0]
    if fx <= 0 or fy <= 0:
        raise DataError(path, f"focal lengths must be positive, got fx={fx}, fy={fy}")
    K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    return ECCalibration(K=K, distortion=np.asarray(dist, dtype=np.float64))


def read_event_chunks(
    path: str | Path, width: int, height: int, chunk_lines: int = EVENT_CHUNK_LINES
) -> Iterator[ECEvents]:
    """``events.txt`` in time order, chunk by chunk, checked: time-sorted (across chunks too), inside the
    sensor, polarity 0 or 1."""
    path = Path(path)
    last_t = -np.inf
    for start, values in _table_chunks(path, 4, "event list", chunk_lines):
        t, x, y, p = values.T
        steps = np.diff(np.concatenate([[last_t], t]))
        if np.any(steps < 0):
            line = start + int(np.flatnonzero(steps < 0)[0]) + 1
            raise DataError(path, f"line {line}: events are not sorted by time")
        outside = (x < 0) | (x >= width) | (y < 0) | (y >= height) | (x != np.round(x)) | (y != np.round(y))
        if outside.any():
            line = start + int(np.flatnonzero(outside)[0]) + 1
            raise DataError(path, f"line {line}: not a pixel of the {width}x{height} sensor")
        if not np.isin(p, (0, 1)).all():
            line = start + int(np.flatnonzero(~np.isin(p, (0, 1)))[0]) + 1
            raise DataError(path, f"line {line}: polarity is not 0 or 1")
        last_t = t[-1] if len(t) else last_t
        yield ECEvents(
            t=t, x=x.astype(np.float32), y=y.astype(np.float32), p=np.where(p > 0, 1, -1).astype(np.int8)
        )


def read_events(path: str | Path, width: int, height: int) -> ECEvents:
    """All of ``events.txt`` at once (see ``read_event_chunks``)."""
    chunks = list(read_event_chunks(path, width, height))
    return ECEvents(*(np.concatenate([getattr(c, k) for c in chunks]) for k in ("t", "x", "y", "p")))


def read_groundtruth(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """``groundtruth.txt`` as times and camera-to-world poses ``T_w_c`` (quaternions are x y z w)."""
    path = Path(path)
    values = _table(path, 8, "ground-truth trajectory")
    t, position, quaternion = values[:, 0], values[:, 1:4], values[:, 4:8]
    norms = np.linalg.norm(quaternion, axis=1)
    if np.any(norms < 1e-9):
        raise DataError(path, f"line {int(np.flatnonzero(norms < 1e-9)[0]) + 1}: zero quaternion")
    poses = np.tile(np.eye(4), (len(t), 1, 1))
    poses[:, :3, :3] = Rotation.from_quat(quaternion / norms[:, None]).as_matrix()
    poses[:, :3, 3] = position
    return t, poses


def read_image_list(path: str | Path) -> tuple[np.ndarray, list[Path]]:
    """``images.txt``: frame times and the frames' paths (relative to the sequence folder)."""
    path = Path(path)
    if not path.is_file():
        raise DataError(path, "missing image list")
    times, files = [], []
    for number, line in enumerate(path.read_text().splitlines(), start=1):
        if not line.strip() or line.startswith("#"):
            continue
        parts = line.split()
        try:
            if len(parts) != 2:
                raise ValueError
            times.append(float(parts[0]))
        except ValueError:
            raise DataError(path, f"line {number}: expected 't images/<name>.png'") from None
        files.append(path.parent / parts[1])
    return np.asarray(times), files


def read_frame(path: str | Path) -> np.ndarray:
    """One frame of ``images/`` as 8-bit grey (a colour PNG is converted)."""
    path = Path(path)
    if not path.is_file():
        raise DataError(path, "missing frame")
    frame = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if frame is None:
        raise DataError(path, "not a readable image")
    if frame.dtype != np.uint8:
        raise DataError(path, f"frame has dtype {frame.dtype}, expected 8-bit")
    if frame.ndim == 3:
        frame = cv2.cvtColor(frame, cv2.COLOR_BGRA2GRAY if frame.shape[2] == 4 else cv2.COLOR_BGR2GRAY)
    return frame


def undistort_events(events: ECEvents, calibration: ECCalibration) -> tuple[np.ndarray, np.ndarray]:
    """Event positions in the undistorted camera with the same ``K`` (float32 x, y)."""
    points = np.stack([events.x, events.y], axis=1).astype(np.float64)[:, None, :]
    moved = cv2.undistortPoints(points, calibration.K, calibration.distortion, P=calibration.K)[:, 0, :]
    return moved[:, 0].astype(np.float32), moved[:, 1].astype(np.float32)


def undistort_frame(frame: np.ndarray, calibration: ECCalibration) -> np.ndarray:
    """A frame remapped into the undistorted camera with the same ``K`` (bilinear)."""
    h, w = frame.shape[:2]
    map_x, map_y = cv2.initUndistortRectifyMap(
        calibration.K, calibration.distortion, None, calibration.K, (w, h), cv2.CV_32FC1
    )
    return cv2.remap(frame, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)


def write_calibration(path: str | Path, calibration: ECCalibration) -> None:
    """``calib.txt``: ``fx fy cx cy k1 k2 p1 p2 k3`` on one line."""
    K = calibration.K
    values = [K[0, 0], K[1, 1], K[0, 2], K[1, 2], *calibration.distortion]
    with atomic_path(path) as tmp:
        tmp.write_text(" ".join(f"{v:.12g}" for v in values) + "\n")


def write_events(path: str | Path, t: np.ndarray, x: np.ndarray, y: np.ndarray, p: np.ndarray) -> None:
    """``events.txt``: ``t x y p`` lines with integer pixels and p in {0, 1} (p <= 0 is written as 0)."""
    table = pd.DataFrame({"t": t, "x": x.astype(np.int64), "y": y.astype(np.int64), "p": (p > 0).astype(int)})
    with atomic_path(path) as tmp:
        table.to_csv(tmp, sep=" ", header=False, index=False, float_format="%.9f")


def write_groundtruth(path: str | Path, t: np.ndarray, T_w_c: np.ndarray) -> None:
    """``groundtruth.txt``: ``t px py pz qx qy qz qw`` lines, camera-to-world."""
    quaternion = Rotation.from_matrix(T_w_c[:, :3, :3]).as_quat()  # scipy's order is x y z w
    table = np.column_stack([t, T_w_c[:, :3, 3], quaternion])
    with atomic_path(path) as tmp:
        np.savetxt(tmp, table, fmt="%.9f", header="timestamp px py pz qx qy qz qw")


def write_frames(folder: str | Path, t: np.ndarray, frames: np.ndarray) -> None:
    """``images/frame_XXXXXXXX.png`` (8-bit grey) and ``images.txt``, which is written last."""
    folder = Path(folder)
    lines = []
    for k, (tk, frame) in enumerate(zip(t, frames, strict=True)):
        name = f"images/frame_{k:08d}.png"
        ok, png = cv2.imencode(".png", frame)
        if not ok:
            raise DataError(folder / name, "cannot encode the frame as PNG")
        with atomic_path(folder / name) as tmp:
            tmp.write_bytes(png.tobytes())
        lines.append(f"{tk:.9f} {name}\n")
    with atomic_path(folder / "images.txt") as tmp:
        tmp.write_text("".join(lines))
