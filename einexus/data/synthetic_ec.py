"""The embedded synthetic EC: rendered rooms seen by a DAVIS240C-like camera, written in EC's own text layout
(``ec.write_*``) with poses but no depth, so that the real reader and rectifier process them.

The renderer images the distorted sensor itself: each raw pixel casts the exact ray of the radial-tangential
model (``RadialTangentialCamera.rays``), and frames and events both come from that pixel grid. Events thus sit
at integer pixels of the distorted sensor, as EC's do, and frames are sampled once. Rendering a pinhole image
and distorting afterwards would instead put events at fractional distorted positions, to be rounded (moving
them by up to half a pixel against the frames), and would resample every frame twice. Rectification then
undistorts both exactly as it undistorts real EC files.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from einexus.data import ec
from einexus.data.camera import RadialTangentialCamera
from einexus.data.simulator import SimulatorParams
from einexus.data.synthetic import render_recording

DAVIS240C_SIZE = (240, 180)


@dataclass(frozen=True)
class ECSequenceSpec:
    """One synthetic EC recording. ``intrinsics`` (fx fy cx cy) are those of a 240x180 sensor and are scaled
    to ``width`` x ``height``; the distortion coefficients (k1 k2 p1 p2 k3) act on normalised coordinates and
    carry over unchanged."""

    seed: int
    intrinsics: tuple[float, float, float, float]
    distortion: tuple[float, float, float, float, float]
    width: int = 240
    height: int = 180
    duration_s: float = 8.0
    frame_rate: float = 24.0
    pose_rate: float = 200.0
    speed: float = 0.3
    rotation_dps: float = 60.0
    num_boxes: int = 10
    exposure: float = 1.0
    gamma: float = 2.2
    frame_noise: float = 2.0
    simulator: SimulatorParams = field(default_factory=SimulatorParams)


def synthetic_ec_calibration(spec: ECSequenceSpec) -> ec.ECCalibration:
    """The spec's camera in EC's calibration terms."""
    sx, sy = spec.width / DAVIS240C_SIZE[0], spec.height / DAVIS240C_SIZE[1]
    fx, fy, cx, cy = spec.intrinsics
    K = np.array([[fx * sx, 0.0, cx * sx], [0.0, fy * sy, cy * sy], [0.0, 0.0, 1.0]])
    return ec.ECCalibration(K=K, distortion=np.asarray(spec.distortion, dtype=np.float64))


def synthesize_ec_sequence(spec: ECSequenceSpec, folder: str | Path) -> dict:
    """Render one recording into ``folder`` (events.txt, images.txt, images/, groundtruth.txt, calib.txt);
    returns figures for logging."""
    folder = Path(folder)
    calib = synthetic_ec_calibration(spec)
    camera = RadialTangentialCamera(calib.K, calib.distortion, spec.width, spec.height)
    rec = render_recording(spec, "indoor", camera)
    events = rec.events
    ec.write_calibration(folder / "calib.txt", calib)
    ec.write_groundtruth(folder / "groundtruth.txt", rec.pose_t, rec.poses)
    ec.write_events(folder / "events.txt", events.t, events.x, events.y, events.p)
    ec.write_frames(folder, rec.frame_t, rec.frames)
    return rec.figures()
