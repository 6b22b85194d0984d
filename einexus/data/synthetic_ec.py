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
from tqdm import tqdm

from einexus.data import ec
from einexus.data.camera import RadialTangentialCamera
from einexus.data.render import Renderer, to_frame
from einexus.data.scene import random_scene
from einexus.data.simulator import SimulatorParams, simulate_events
from einexus.data.synthetic import recording_figures
from einexus.data.trajectory import random_flight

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
    scene = random_scene(np.random.default_rng([spec.seed, 1]), "indoor", spec.num_boxes)
    flight = random_flight(
        np.random.default_rng([spec.seed, 2]), scene.safe_lo, scene.safe_hi, spec.speed, spec.rotation_dps
    )
    calib = synthetic_ec_calibration(spec)
    camera = RadialTangentialCamera(calib.K, calib.distortion, spec.width, spec.height)
    renderer = Renderer(scene, camera, None, None, flight)

    rng = np.random.default_rng(spec.seed)
    frame_t = np.arange(0.0, spec.duration_s, 1.0 / spec.frame_rate)
    pose_t = np.arange(0.0, spec.duration_s + 1.0 / spec.pose_rate, 1.0 / spec.pose_rate)
    frames = np.stack(
        [
            to_frame(renderer.irradiance(t), spec.exposure, spec.gamma, spec.frame_noise, rng)
            for t in tqdm(frame_t, desc="frames", mininterval=10)
        ]
    )
    events, stats = simulate_events(
        renderer.irradiance,
        0.0,
        float(frame_t[-1]),
        spec.simulator,
        np.random.default_rng([spec.seed, 3]),
        progress=True,
    )
    ec.write_calibration(folder / "calib.txt", calib)
    ec.write_groundtruth(folder / "groundtruth.txt", pose_t, flight.pose(pose_t))
    ec.write_events(folder / "events.txt", events.t, events.x, events.y, events.p)
    ec.write_frames(folder, frame_t, frames)
    return recording_figures(events, stats, frame_t)
