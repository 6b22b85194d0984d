"""A tiny rectified sequence for unit tests: bright squares sliding over a dark floor, events from 1.25 s."""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np

from einexus.data.sequence import SequenceWriter
from einexus.geometry import make_pose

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
        w = SequenceWriter(f, K, W, H, {"dataset": "unit", "sequence": name, "source": "test"})
        w.append_events(
            np.concatenate(xs)[order].astype(np.float32),
            np.concatenate(ys)[order].astype(np.float32),
            t_all[order],
            np.concatenate(ps)[order].astype(np.int8),
        )
        depth = np.full((len(FRAME_T), H, W), 3.0, np.float32)
        w.finish(frames, FRAME_T, depth, FRAME_T, T_w_c, FRAME_T)
    return path
