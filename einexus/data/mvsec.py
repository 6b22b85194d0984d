"""MVSEC's own files: ``{seq}_data.hdf5``, ``{seq}_gt.hdf5``, the camchain YAML and the event maps.

Conventions (as MVSEC publishes them):
- ``davis/left/events``: (N, 4) float64 rows ``x, y, t, p`` with raw integer pixel coordinates,
  t in seconds (ROS epoch) and p in {-1, +1};
- ``davis/left/image_raw``: (N, H, W) uint8 raw (distorted) frames, ``image_raw_ts`` their times;
- ``davis/left/depth_image_rect``: (N, H, W) metric z-depth in the *rectified* left camera, NaN where unknown;
- ``davis/left/pose``: (M, 4, 4) T_world_cam of the raw left camera (it maps camera coordinates, x right,
  y down, z forward, into the world frame), ``pose_ts`` their times;
- ``{scene}_left_{x,y}_map.txt``: for raw pixel (x, y), its rectified coordinates at ``map[y, x]``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from einexus.data.camera import FisheyeCamera
from einexus.errors import DataError

EVENTS = "davis/left/events"
IMAGES = "davis/left/image_raw"
IMAGES_TS = "davis/left/image_raw_ts"
DEPTH = "davis/left/depth_image_rect"
DEPTH_TS = "davis/left/depth_image_rect_ts"
POSE = "davis/left/pose"
POSE_TS = "davis/left/pose_ts"


@dataclass(frozen=True)
class CalibrationFiles:
    camchain: Path
    x_map: Path
    y_map: Path

    @classmethod
    def in_dir(cls, directory: str | Path, scene: str) -> CalibrationFiles:
        d = Path(directory)
        return cls(
            d / f"camchain-imucam-{scene}.yaml", d / f"{scene}_left_x_map.txt", d / f"{scene}_left_y_map.txt"
        )


@dataclass(frozen=True)
class Calibration:
    """The left DAVIS camera: raw fisheye, rectifying rotation, rectified projection, event maps."""

    camera: FisheyeCamera
    R_rect: np.ndarray  # rotates raw-camera coordinates into the rectified camera
    P: np.ndarray  # 3x4 rectified projection
    x_map: np.ndarray  # (H, W) rectified x of each raw pixel
    y_map: np.ndarray


def _field(cam: dict, key: str, path: Path, shape: tuple[int, ...]) -> np.ndarray:
    if key not in cam:
        raise DataError(path, f"missing field 'cam0.{key}'")
    try:
        value = np.asarray(cam[key], dtype=np.float64)
    except (TypeError, ValueError):
        raise DataError(path, f"field 'cam0.{key}' is not numeric") from None
    if value.shape != shape:
        raise DataError(path, f"field 'cam0.{key}' has shape {value.shape}, expected {shape}")
    if not np.all(np.isfinite(value)):
        raise DataError(path, f"field 'cam0.{key}' has non-finite values")
    return value


def read_calibration(files: CalibrationFiles) -> Calibration:
    """Parse and check cam0 of a camchain file and load the two event rectification maps."""
    path = files.camchain
    if not path.is_file():
        raise DataError(path, "file not found")
    try:
        doc = yaml.safe_load(path.read_text())
    except yaml.YAMLError as err:
        raise DataError(path, f"not valid YAML: {str(err).splitlines()[0]}") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("cam0"), dict):
        raise DataError(path, "missing field 'cam0'")
    cam = doc["cam0"]
    model = cam.get("distortion_model")
    if model != "equidistant":
        raise DataError(path, f"field 'cam0.distortion_model' is {model!r}, expected 'equidistant'")
    fx, fy, cx, cy = _field(cam, "intrinsics", path, (4,))
    width, height = (int(v) for v in _field(cam, "resolution", path, (2,)))
    if fx <= 0 or fy <= 0 or width <= 0 or height <= 0:
        raise DataError(path, "field 'cam0.intrinsics' or 'cam0.resolution' is not positive")
    camera = FisheyeCamera(
        K=np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]]),
        D=_field(cam, "distortion_coeffs", path, (4,)),
        width=width,
        height=height,
    )
    R = _field(cam, "rectification_matrix", path, (3, 3))
    P = _field(cam, "projection_matrix", path, (3, 4))
    maps = [_read_map(p, height, width) for p in (files.x_map, files.y_map)]
    return Calibration(camera=camera, R_rect=R, P=P, x_map=maps[0], y_map=maps[1])


def _read_map(path: Path, height: int, width: int) -> np.ndarray:
    if not path.is_file():
        raise DataError(path, "file not found")
    try:
        values = np.loadtxt(path, dtype=np.float32, ndmin=2)
    except ValueError as err:
        raise DataError(path, f"not a numeric text map: {str(err).splitlines()[0]}") from None
    if values.shape != (height, width):
        raise DataError(
            path, f"map has shape {values.shape}, expected {(height, width)} from the camchain file"
        )
    return values


def write_calibration(files: CalibrationFiles, calib: Calibration) -> None:
    """Write cam0 in MVSEC's camchain layout and the two maps as MVSEC's space-separated text."""
    from einexus.io import atomic_path, write_text_atomic

    K = calib.camera.K
    doc = {
        "cam0": {
            "T_cam_imu": np.eye(4).tolist(),
            "cam_overlaps": [1],
            "camera_model": "pinhole",
            "distortion_coeffs": calib.camera.D.tolist(),
            "distortion_model": "equidistant",
            "intrinsics": [float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2])],
            "resolution": [calib.camera.width, calib.camera.height],
            "rectification_matrix": calib.R_rect.tolist(),
            "projection_matrix": calib.P.tolist(),
            "rostopic": "/davis/left/image_raw",
        }
    }
    write_text_atomic(files.camchain, yaml.safe_dump(doc, sort_keys=False))
    for path, values in ((files.x_map, calib.x_map), (files.y_map, calib.y_map)):
        with atomic_path(path) as tmp:
            np.savetxt(tmp, values, fmt="%.6f")
