"""The depth-aware rig (the supplement's EVIMO2 experiment): an event camera and an RGB camera, mounted
rigidly.

Each camera has its own normalized sequence file (``data.sequence``), both with ``dataset = "evimo2"`` and
the attribute ``camera`` (``event`` or ``rgb``). The extrinsics live on the RGB file as the attribute
``T_rgb_event``: the 4x4 rigid transform that maps event-camera coordinates into RGB-camera coordinates,
i.e. ``T_0to1`` of a pair whose side 0 is the event camera (the project's convention), so
``T_w_rgb = T_w_event @ inv(T_rgb_event)`` at every time.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from einexus.data.h5 import open_h5
from einexus.data.sequence import Sequence
from einexus.errors import DataError
from einexus.geometry import invert_pose, is_rotation, make_pose

EXTRINSICS_ATTR = "T_rgb_event"
CAMERA_ATTR = "camera"


def mount_pose(
    position_m: tuple[float, float, float], rotation_deg: tuple[float, float, float]
) -> np.ndarray:
    """``T_event_rgb``: the RGB camera's pose in the event camera's frame, from its centre (metres) and its
    orientation as a Rodrigues vector (degrees), both in event-camera coordinates (x right, y down, z
    forward)."""
    R = cv2.Rodrigues(np.deg2rad(np.asarray(rotation_deg, dtype=np.float64)))[0]
    return make_pose(R, np.asarray(position_m, dtype=np.float64))


@dataclass(frozen=True)
class RigGeometry:
    """What relative pose estimation between the two cameras needs: both intrinsics and the extrinsics."""

    K_event: np.ndarray
    K_rgb: np.ndarray
    T_rgb_event: np.ndarray  # event-camera coordinates -> RGB-camera coordinates (the GT T_0to1)

    @property
    def T_event_rgb(self) -> np.ndarray:
        return invert_pose(self.T_rgb_event)


def read_extrinsics(rgb_path: str | Path) -> np.ndarray:
    """``T_rgb_event`` of an RGB sequence file; a one-line DataError if it is missing or not rigid."""
    with open_h5(rgb_path) as f:
        if f.attrs.get(CAMERA_ATTR) != "rgb" or EXTRINSICS_ATTR not in f.attrs:
            raise DataError(rgb_path, f"not a rig RGB sequence (no attribute '{EXTRINSICS_ATTR}')")
        T = np.asarray(f.attrs[EXTRINSICS_ATTR], dtype=np.float64)
    if T.shape != (4, 4) or not is_rotation(T[:3, :3]) or not np.allclose(T[3], [0, 0, 0, 1]):
        raise DataError(rgb_path, f"attribute '{EXTRINSICS_ATTR}' is not a rigid 4x4 transform")
    return T


def rig_geometry(event: Sequence, rgb: Sequence) -> RigGeometry:
    """The rig of two open sequences, checked to be one recording: the same sequence and frame times."""
    if (event.name, event.dataset) != (rgb.name, rgb.dataset):
        raise DataError(
            rgb.path, f"is {rgb.dataset}/{rgb.name}, but its event side is {event.dataset}/{event.name}"
        )
    if len(event.image_t) != len(rgb.image_t) or not np.allclose(
        event.image_t, rgb.image_t, rtol=0, atol=1e-6
    ):
        raise DataError(rgb.path, f"its frame times differ from those of {event.path}")
    return RigGeometry(event.K, rgb.K, read_extrinsics(rgb.path))
