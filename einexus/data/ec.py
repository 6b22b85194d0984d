"""The Event Camera Dataset's text layout (Mueggler et al., IJRR 2017), read and undistorted.

A sequence folder holds ``events.txt`` (``t x y p`` per line, t in seconds, p in {0, 1}), ``images.txt``
(``t images/frame_XXXXXXXX.png``), ``images/``, ``groundtruth.txt`` (``t px py pz qx qy qz qw``) and
``calib.txt`` (``fx fy cx cy k1 k2 p1 p2 k3``, the radial-tangential model, in OpenCV's coefficient order).
Polarity 0 is an OFF event; it becomes -1 here, as in the rest of the package.

Undistortion keeps the camera matrix: frames are remapped with ``cv2.initUndistortRectifyMap`` and events
moved with ``cv2.undistortPoints(..., P=K)``, so events and frames share one pinhole camera ``K``. Every
malformed line or missing file is one ``DataError`` naming the file (and the line).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
from scipy.spatial.transform import Rotation

from einexus.errors import DataError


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


def _table(path: Path, columns: int, what: str) -> pd.DataFrame:
    """A whitespace-separated numeric table with ``columns`` columns, or one DataError line."""
    if not path.is_file():
        raise DataError(path, f"missing {what}")
    try:
        df = pd.read_csv(path, sep=r"\s+", header=None, comment="#", engine="c", dtype=np.float64)
    except (ValueError, pd.errors.ParserError) as error:
        first = str(error).splitlines()[0]
        raise DataError(path, f"not a {what} table ({first})") from None
    except pd.errors.EmptyDataError:
        raise DataError(path, f"empty {what}") from None
    if df.shape[1] != columns:
        raise DataError(path, f"{what} has {df.shape[1]} columns per line, expected {columns}")
    bad = np.flatnonzero(~np.isfinite(df.to_numpy()).all(axis=1))
    if len(bad):
        raise DataError(path, f"line {bad[0] + 1} of the {what} is not numeric")
    return df


def read_calibration(path: str | Path) -> ECCalibration:
    """``calib.txt``: one line ``fx fy cx cy k1 k2 p1 p2 k3``."""
    path = Path(path)
    values = _table(path, 9, "calibration").to_numpy()
    if len(values) != 1:
        raise DataError(path, f"calibration has {len(values)} lines, expected 1")
    fx, fy, cx, cy, *dist = values[0]
    if fx <= 0 or fy <= 0:
        raise DataError(path, f"focal lengths must be positive, got fx={fx}, fy={fy}")
    K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    return ECCalibration(K=K, distortion=np.asarray(dist, dtype=np.float64))


def read_events(path: str | Path, width: int, height: int) -> ECEvents:
    """``events.txt``, checked: time-sorted, inside the sensor, polarity 0 or 1."""
    path = Path(path)
    values = _table(path, 4, "event list").to_numpy()
    t, x, y, p = values.T
    if np.any(np.diff(t) < 0):
        line = int(np.flatnonzero(np.diff(t) < 0)[0]) + 2
        raise DataError(path, f"line {line}: events are not sorted by time")
    outside = (x < 0) | (x >= width) | (y < 0) | (y >= height) | (x != np.round(x)) | (y != np.round(y))
    if outside.any():
        raise DataError(
            path, f"line {int(np.flatnonzero(outside)[0]) + 1}: not a pixel of the {width}x{height} sensor"
        )
    if not np.isin(p, (0, 1)).all():
        raise DataError(
            path, f"line {int(np.flatnonzero(~np.isin(p, (0, 1)))[0]) + 1}: polarity is not 0 or 1"
        )
    return ECEvents(
        t=t, x=x.astype(np.float32), y=y.astype(np.float32), p=np.where(p > 0, 1, -1).astype(np.int8)
    )


def read_groundtruth(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """``groundtruth.txt`` as times and camera-to-world poses ``T_w_c`` (quaternions are x y z w)."""
    path = Path(path)
    values = _table(path, 8, "ground-truth trajectory").to_numpy()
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
