"""The embedded synthetic MVSEC: rendered rooms, smooth flights and simulated events, written in MVSEC's
own file layout so that the real reader and rectifier process them."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import cv2
import h5py
import numpy as np
from tqdm import tqdm

from einexus.data import mvsec
from einexus.data.camera import FisheyeCamera, PinholeCamera, RadialTangentialCamera
from einexus.data.render import Renderer, to_frame
from einexus.data.scene import random_scene
from einexus.data.simulator import EventBatch, SimulationStats, SimulatorParams, simulate_events
from einexus.data.trajectory import random_flight
from einexus.io import atomic_h5

# Left DAVIS346 of MVSEC's indoor_flying calibration, the order of magnitude the synthetic camera copies.
MVSEC_K = (226.38, 226.15, 173.65, 133.73)
MVSEC_D = (-0.048, 0.0113, -0.0554, 0.0215)
MVSEC_EPOCH = 1_504_645_177.0  # ROS time of an MVSEC recording: keeps float64 time handling honest


@dataclass(frozen=True)
class CameraSpec:
    width: int = 346
    height: int = 260
    rectification_deg: tuple[float, float, float] = (0.3, -0.4, 0.1)


@dataclass(frozen=True)
class SequenceSpec:
    seed: int
    scene: str = "indoor"
    duration_s: float = 10.0
    frame_rate: float = 30.0
    pose_rate: float = 100.0
    speed: float = 0.6
    rotation_dps: float = 30.0
    num_boxes: int = 10
    exposure: float = 1.0
    gamma: float = 2.2
    frame_noise: float = 2.0
    simulator: SimulatorParams = field(default_factory=SimulatorParams)


def synthetic_calibration(spec: CameraSpec) -> mvsec.Calibration:
    """A DAVIS346-like equidistant camera, a small stereo rectification rotation, and its event maps."""
    s = spec.width / 346.0
    fx, fy, cx, cy = MVSEC_K
    K = np.array([[fx * s, 0, cx * s], [0, fy * s, cy * spec.height / 260.0], [0, 0, 1.0]])
    D = np.array(MVSEC_D)
    R = cv2.Rodrigues(np.deg2rad(np.array(spec.rectification_deg)))[0]
    size = (spec.width, spec.height)
    P3 = cv2.fisheye.estimateNewCameraMatrixForUndistortRectify(K, D, size, R, balance=0.0)
    camera = FisheyeCamera(K=K, D=D, width=spec.width, height=spec.height)
    rect = camera.undistort_to_normalized(camera.pixel_grid(), R=R)
    px = rect @ P3[:2, :2].T + P3[:2, 2]
    return mvsec.Calibration(
        camera=camera,
        R_rect=R,
        P=np.hstack([P3, np.zeros((3, 1))]),
        x_map=px[:, 0].reshape(spec.height, spec.width).astype(np.float32),
        y_map=px[:, 1].reshape(spec.height, spec.width).astype(np.float32),
    )


class RecordingSpec(Protocol):
    """What rendering a flight needs from a sequence spec (``SequenceSpec``, ``ECSequenceSpec``)."""

    seed: int
    duration_s: float
    frame_rate: float
    pose_rate: float
    speed: float
    rotation_dps: float
    num_boxes: int
    exposure: float
    gamma: float
    frame_noise: float
    simulator: SimulatorParams


@dataclass(frozen=True)
class Recording:
    """One rendered flight: its renderer (for depth), frames, poses and simulated events, times from 0."""

    renderer: Renderer
    frame_t: np.ndarray
    frames: np.ndarray
    pose_t: np.ndarray
    poses: np.ndarray
    events: EventBatch
    stats: SimulationStats

    def figures(self) -> dict:
        return recording_figures(self.events, self.stats, self.frame_t)


def render_recording(
    spec: RecordingSpec,
    scene_kind: str,
    camera: FisheyeCamera | RadialTangentialCamera,
    rect: PinholeCamera | None = None,
    R_rect: np.ndarray | None = None,
) -> Recording:
    """Render a seeded room and flight through ``camera``: frames, poses and events, as every dataset writer
    needs them. Each random stream has its own seed, so one writer's extras (depth) change no other output."""
    scene = random_scene(np.random.default_rng([spec.seed, 1]), scene_kind, spec.num_boxes)
    flight = random_flight(
        np.random.default_rng([spec.seed, 2]), scene.safe_lo, scene.safe_hi, spec.speed, spec.rotation_dps
    )
    renderer = Renderer(scene, camera, rect, R_rect, flight)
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
    return Recording(renderer, frame_t, frames, pose_t, flight.pose(pose_t), events, stats)


def synthesize_sequence(spec: SequenceSpec, calib: mvsec.Calibration, data_path: Path, gt_path: Path) -> dict:
    """Render one flight and write ``{seq}_data.hdf5`` and ``{seq}_gt.hdf5``; returns figures for logging."""
    rect = PinholeCamera(K=calib.P[:3, :3], width=calib.camera.width, height=calib.camera.height)
    rec = render_recording(spec, spec.scene, calib.camera, rect, calib.R_rect)
    frame_t, frames, events = rec.frame_t, rec.frames, rec.events
    depth = np.stack([rec.renderer.depth(t) for t in tqdm(frame_t, desc="depth", mininterval=10)])

    rows = np.empty((len(events), 4), dtype=np.float64)
    rows[:, 0] = events.x
    rows[:, 1] = events.y
    rows[:, 2] = events.t + MVSEC_EPOCH
    rows[:, 3] = events.p
    with atomic_h5(data_path) as f:
        f.create_dataset(mvsec.EVENTS, data=rows, chunks=(min(max(len(rows), 1), 1 << 16), 4))
        f.create_dataset(mvsec.IMAGES, data=frames, chunks=(1, *frames.shape[1:]))
        f.create_dataset(mvsec.IMAGES_TS, data=frame_t + MVSEC_EPOCH)
    with atomic_h5(gt_path) as f:
        f.create_dataset(mvsec.DEPTH, data=depth, chunks=(1, *depth.shape[1:]))
        f.create_dataset(mvsec.DEPTH_TS, data=frame_t + MVSEC_EPOCH)
        f.create_dataset(mvsec.POSE, data=rec.poses)
        f.create_dataset(mvsec.POSE_TS, data=rec.pose_t + MVSEC_EPOCH)
    return rec.figures()


def recording_figures(events: EventBatch, stats: SimulationStats, frame_t: np.ndarray) -> dict:
    """What a synthetic recording holds and what simulating it cost, for logging."""
    duration = float(frame_t[-1]) if len(frame_t) > 1 else 1.0
    return {
        "num_events": len(events),
        "events_per_second": len(events) / duration,
        "num_frames": len(frame_t),
        "num_renders": stats.num_renders,
        "rejected_steps": stats.num_rejected_steps,
        "max_step_fraction": stats.max_step_fraction_seen,
        "noise_events": stats.num_noise_events,
    }


def middle_frame(data_path: Path) -> np.ndarray:
    """The raw frame halfway through a recording, as a preview of what was rendered."""
    with h5py.File(data_path, "r") as f:
        images = f[mvsec.IMAGES]
        return images[len(images) // 2]
