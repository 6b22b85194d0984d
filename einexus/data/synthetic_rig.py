"""A synthetic EVIMO2-like rig: one room and flight seen by an event camera and, beside it, a
higher-resolution RGB camera with known extrinsics, written directly as two normalized sequences.

Why synthetic and pinhole: EVIMO2's files are not offline. Both cameras are ideal pinholes (the rig's
sequences are already "rectified"), so the only geometry between them is the extrinsics and the two
intrinsics, which is what the experiment tests. The event camera is the synthetic MVSEC camera's size with
its focal length (``MVSEC_K``); its events come from ``synthetic.render_recording`` exactly as the MVSEC
synthesizer makes them. Its own rendered frames are kept in its file as ground truth only (EVIMO2's event
camera has none; the reconstruction baseline is scored against them). The RGB camera renders the same
scene at the same frame times from the mounted pose ``T_w_event @ T_event_rgb``; both files hold z-depth.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from einexus.data.camera import PinholeCamera
from einexus.data.render import Renderer, to_frame
from einexus.data.rig import CAMERA_ATTR, EXTRINSICS_ATTR
from einexus.data.sequence import SequenceWriter
from einexus.data.simulator import EventBatch
from einexus.data.synthetic import MVSEC_K, SequenceSpec, render_recording
from einexus.data.trajectory import Flight
from einexus.geometry import invert_pose
from einexus.io import atomic_h5

DATASET = "evimo2"


@dataclass(frozen=True)
class RigCameraSpec:
    """The RGB camera beside an event camera of ``width`` x ``height``: ``scale`` times its resolution, its
    own horizontal field of view and principal point (offset from the image centre, in image widths and
    heights), and its mount ``T_event_rgb`` (``rig.mount_pose``)."""

    width: int
    height: int
    scale: float = 1.5
    hfov_deg: float = 80.0
    principal_offset: tuple[float, float] = (0.0, 0.0)
    T_event_rgb: np.ndarray = field(default_factory=lambda: np.eye(4))


def event_camera(width: int, height: int) -> PinholeCamera:
    """The synthetic MVSEC camera's intrinsics (``MVSEC_K``, scaled to the size) as an ideal pinhole."""
    fx, fy, cx, cy = MVSEC_K
    s = width / 346.0
    K = np.array([[fx * s, 0.0, cx * s], [0.0, fy * s, cy * height / 260.0], [0.0, 0.0, 1.0]])
    return PinholeCamera(K=K, width=width, height=height)


def rgb_camera(spec: RigCameraSpec) -> PinholeCamera:
    """The RGB camera: square pixels, focal length from the field of view, pixel centres at integers."""
    width, height = round(spec.scale * spec.width), round(spec.scale * spec.height)
    f = (width / 2.0) / np.tan(np.deg2rad(spec.hfov_deg) / 2.0)
    cx = (width - 1) / 2.0 + spec.principal_offset[0] * width
    cy = (height - 1) / 2.0 + spec.principal_offset[1] * height
    return PinholeCamera(
        K=np.array([[f, 0.0, cx], [0.0, f, cy], [0.0, 0.0, 1.0]]), width=width, height=height
    )


@dataclass(frozen=True)
class MountedFlight:
    """A camera rigidly mounted on a flying one: ``pose(t) = base.pose(t) @ T_base_cam``."""

    base: Flight
    T_base_cam: np.ndarray

    def pose(self, t: np.ndarray) -> np.ndarray:
        return self.base.pose(t) @ self.T_base_cam


def rgb_renderer(event: Renderer, rgb: PinholeCamera, T_event_rgb: np.ndarray) -> Renderer:
    """The RGB camera's renderer: the event camera's scene, from the mounted pose (no rectification)."""
    return Renderer(event.scene, rgb, rgb, np.eye(3), MountedFlight(event.flight, T_event_rgb))


def _write(
    path: Path,
    camera: PinholeCamera,
    attrs: dict,
    frames: np.ndarray,
    frame_t: np.ndarray,
    depth: np.ndarray,
    poses: np.ndarray,
    pose_t: np.ndarray,
    events: EventBatch | None = None,
) -> None:
    """One camera's normalized sequence (depth at the frame times), written atomically."""
    with atomic_h5(path) as f:
        writer = SequenceWriter(f, camera.K, camera.width, camera.height, attrs)
        if events is not None:
            writer.append_events(events.x.astype(np.float32), events.y.astype(np.float32), events.t, events.p)
        writer.finish(frames, frame_t, depth, frame_t, poses, pose_t)


def synthesize_rig_sequence(
    spec: SequenceSpec,
    rig: RigCameraSpec,
    sequence: str,
    event_path: Path,
    rgb_path: Path,
    provenance: dict,
) -> dict:
    """Render one rig recording (``spec``: the scene, flight and sensors; ``rig``: the RGB camera beside the
    event camera) and write the event camera's and the RGB camera's sequence files."""
    event_cam = event_camera(rig.width, rig.height)
    rec = render_recording(spec, spec.scene, event_cam, event_cam, np.eye(3))
    rgb_cam = rgb_camera(rig)
    rgb = rgb_renderer(rec.renderer, rgb_cam, rig.T_event_rgb)
    rng = np.random.default_rng([spec.seed, 4])
    rgb_frames = np.stack(
        [
            to_frame(rgb.irradiance(t), spec.exposure, spec.gamma, spec.frame_noise, rng)
            for t in tqdm(rec.frame_t, desc="rgb frames", mininterval=10)
        ]
    )
    event_depth = np.stack([rec.renderer.depth(t) for t in tqdm(rec.frame_t, desc="depth", mininterval=10)])
    rgb_depth = np.stack([rgb.depth(t) for t in tqdm(rec.frame_t, desc="rgb depth", mininterval=10)])
    attrs = {"dataset": DATASET, "sequence": sequence, "source": "synthetic", **provenance}
    event_attrs = {**attrs, CAMERA_ATTR: "event"}
    frame_t, pose_t = rec.frame_t, rec.pose_t
    _write(
        event_path, event_cam, event_attrs, rec.frames, frame_t, event_depth, rec.poses, pose_t, rec.events
    )
    rgb_attrs = {**attrs, CAMERA_ATTR: "rgb", EXTRINSICS_ATTR: invert_pose(rig.T_event_rgb)}
    rgb_poses = rec.poses @ rig.T_event_rgb
    _write(rgb_path, rgb_cam, rgb_attrs, rgb_frames, frame_t, rgb_depth, rgb_poses, pose_t)
    return {**rec.figures(), "rgb_width": rgb_cam.width, "rgb_height": rgb_cam.height}
