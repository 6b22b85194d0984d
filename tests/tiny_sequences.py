"""A tiny rectified sequence for unit tests: bright squares sliding over a dark floor, events from 1.25 s."""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
import pandas as pd
import torch

from einexus.data.sequence import Sequence, SequenceWriter
from einexus.geometry import make_pose, relative_pose
from einexus.models.event_extractor import EventExtractor
from einexus.models.registry import new_image_extractor, save_image_extractor
from einexus.models.student_io import StudentInfo, save_student
from einexus.pairs_file import POSE_COLUMNS, write_pairs

W, H = 64, 48
K = np.array([[50.0, 0.0, 31.5], [0.0, 50.0, 23.5], [0.0, 0.0, 1.0]])
FRAME_T = 1.0 + np.arange(12) * 0.1  # frames at 1.0 .. 2.1 s
EVENTS_FROM = 1.25  # no events before: the first windows are empty


def write_tiny_sequence(path: Path, name: str, seed: int) -> Path:
    """Moving bright squares on a dark background; events where the frame changes, from 1.25 s on."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:H, 0:W]
    centres = rng.uniform([8, 8], [W - 8, H - 8], size=(6, 2))

    def frame(t: float) -> np.ndarray:
        img = np.full((H, W), 30.0)
        for k, (cx, cy) in enumerate(centres):
            cx = (cx + 12 * t * (1 if k % 2 else -1)) % W
            img[(np.abs(xx - cx) < 4) & (np.abs(yy - cy) < 3)] = 200 + 5 * k
        return img.astype(np.uint8)

    frames = np.stack([frame(t) for t in FRAME_T])
    xs, ys, ts, ps = [], [], [], []
    for t in np.arange(EVENTS_FROM, FRAME_T[-1] + 0.01, 0.01):
        diff = frame(t).astype(int) - frame(t - 0.01).astype(int)
        r, c = np.nonzero(diff)
        xs.append(c + rng.uniform(-0.3, 0.3, len(c)))
        ys.append(r + rng.uniform(-0.3, 0.3, len(r)))
        ts.append(t - 0.01 + np.sort(rng.uniform(0, 0.01, len(c))))
        ps.append(np.sign(diff[r, c]))
    t_all = np.concatenate(ts)
    order = np.argsort(t_all, kind="stable")
    T_w_c = np.stack([make_pose(np.eye(3), [0.05 * k, 0.01 * k, 0.0]) for k in range(len(FRAME_T))])
    with h5py.File(path, "w") as f:
        w = SequenceWriter(f, K, W, H, {"dataset": "mvsec", "sequence": name, "source": "test"})
        w.append_events(
            np.concatenate(xs)[order].astype(np.float32),
            np.concatenate(ys)[order].astype(np.float32),
            t_all[order],
            np.concatenate(ps)[order].astype(np.int8),
        )
        depth = np.full((len(FRAME_T), H, W), 3.0, np.float32)
        w.finish(frames, FRAME_T, depth, FRAME_T, T_w_c, FRAME_T)
    return path


def write_tiny_pairs(path: Path, seqs: list[Path], index_pairs: list[tuple[int, int]]) -> Path:
    """A pairs file (``pairs_file.write_pairs`` layout) with the frame pairs ``(i, j)`` of every sequence."""
    rows = []
    for p in seqs:
        with Sequence.open(p) as seq:
            for i, j in index_pairs:
                T = relative_pose(seq.T_w_c[i], seq.T_w_c[j])
                row = {
                    "sequence": p.stem,
                    "view0": i,
                    "view1": j,
                    "event_t": seq.image_t[i],
                    "image_t": seq.image_t[j],
                    "image0_index": i,
                    "image1_index": j,
                    "overlap": 0.5,
                }
                rows.append(row | dict(zip(POSE_COLUMNS, T.ravel().tolist(), strict=True)))
    write_pairs(pd.DataFrame(rows), path, {"rule": "test"})
    return path


def save_tiny_models(root: Path, num_bins: int) -> StudentInfo:
    """A randomly initialised SuperPoint teacher (``root/superpoint.pt``, weights 'test:superpoint') and a
    narrow student of it (``root/student.pt``, trained 'trained:unit test'); returns the student's info."""
    torch.manual_seed(0)
    teacher = new_image_extractor("superpoint")
    teacher.weights_source = "test:superpoint"
    save_image_extractor(teacher, "superpoint", root / "superpoint.pt")
    student = EventExtractor.for_teacher(
        teacher, in_channels=num_bins, stage_channels=(8, 8, 16), detector_channels=16
    )
    info = StudentInfo(
        extractor="superpoint",
        teacher_source="test:superpoint",
        student_source="trained:unit test",
        representation="voxel",
        num_bins=num_bins,
        dt_ms=100,
        losses=("feats", "score", "desc"),
        stride=student.stride,
        descriptor_dim=student.descriptor_dim,
        feat_channels=student.feat_channels,
        detector_channels=16,
        stage_channels=(8, 8, 16),
        dilations=student.dilations,
    )
    save_student(student, info, root / "student.pt")
    return info


def write_mvsec_like(rectified: Path, raw_gt: Path, name: str, num_raw: int, first_kept: int) -> None:
    """A long, cheap MVSEC-like recording: a raw ``_gt.hdf5`` with ``num_raw`` depth timestamps at 20 Hz and
    poses from 1.5 frames after the first to 1.5 before the last (so raw depth frames 2 .. num_raw - 3 lie
    inside the pose range), and its rectified sequence holding 8x6 depth frames ``first_kept ..`` only, with
    a frame 10 ms after each and a camera sliding along x and turning about y."""
    from einexus.data import mvsec

    t0 = 1.5e9
    depth_t = t0 + np.arange(num_raw) / 20.0
    pose_t = np.arange(depth_t[0] + 0.075, depth_t[-1] - 0.07, 0.05)
    angle = 0.002 * (pose_t - t0)
    T_w_c = np.tile(np.eye(4), (len(pose_t), 1, 1))
    T_w_c[:, 0, 0] = T_w_c[:, 2, 2] = np.cos(angle)
    T_w_c[:, 0, 2], T_w_c[:, 2, 0] = np.sin(angle), -np.sin(angle)
    T_w_c[:, 0, 3] = 0.01 * (pose_t - t0)
    with h5py.File(raw_gt, "w") as f:
        f.create_dataset(mvsec.DEPTH_TS, data=depth_t)
        f.create_dataset(mvsec.POSE_TS, data=pose_t)
        f.create_dataset(mvsec.POSE, data=T_w_c)
    kept = depth_t[first_kept:]
    small_K = np.array([[6.0, 0.0, 3.5], [0.0, 6.0, 2.5], [0.0, 0.0, 1.0]])
    with h5py.File(rectified, "w") as f:
        w = SequenceWriter(f, small_K, 8, 6, {"dataset": "mvsec", "sequence": name, "source": "test"})
        w.append_events(np.zeros(1, np.float32), np.zeros(1, np.float32), kept[:1], np.ones(1, np.int8))
        n = len(kept)
        w.finish(np.zeros((n, 6, 8), np.uint8), kept + 0.01, np.full((n, 6, 8), 4.0), kept, T_w_c, pose_t)


def tiny_lfd_section(epochs: int = 2) -> dict:
    """The ``lfd`` config section of the distillation tests: tiny crops, views and widths."""
    return {
        "representation": "voxel",
        "num_bins": 3,
        "dt_ms": 200,
        "losses": "feats+score+desc",
        "crop": {"pooled": 24, "full_resolution": 16},
        "views": {"pooled": 24, "full_resolution": 12},
        "rotation_deg": 10,
        "flips": True,
        "frame_teacher": {},
        "val_frames_per_sequence": 1,
        "teacher_batch": 8,
        "epochs": epochs,
        "batch": 4,
        "lr": 1e-3,
        "weight_decay": 1e-2,
        "checkpoint_every": 2,
        "precision": "float32",
        "student": {
            "init": "random",
            "finetune_lr": 1e-4,
            "pooled": {"stage_channels": [8, 8, 16], "detector_channels": 16},
            "full_resolution": {"stage_channels": [4, 4, 8], "detector_channels": 8},
            "dilations": {"disk": [[1, 1], [1, 1], [2, 4], [8, 2]]},
        },
        "ablations": {
            "extractor": "superpoint",
            "representations": ["voxel"],
            "losses": ["feats+score+desc"],
            "dt_ms": [100, 200],
        },
    }
