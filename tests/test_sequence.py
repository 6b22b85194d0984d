"""The normalized sequence file: millisecond index, event windows, checks on open, depth handling."""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
import pytest

from einexus.data.sequence import Sequence, SequenceWriter, ms_to_idx
from einexus.errors import DataError
from einexus.geometry import make_pose

W, H = 8, 6
K = np.array([[5.0, 0.0, 3.5], [0.0, 5.0, 2.5], [0.0, 0.0, 1.0]])


def write_sequence(
    path: Path,
    event_t: np.ndarray,
    image_t: np.ndarray | None = None,
    depth: np.ndarray | None = None,
    T_w_c: np.ndarray | None = None,
    pose_t: np.ndarray | None = None,
    chunks: int = 1,
) -> Path:
    """A small sequence; event k has x = k (to identify it), y = 2k and polarity (-1)^k."""
    event_t = np.asarray(event_t, dtype=np.float64)
    t0 = float(event_t[0]) if len(event_t) else 100.0
    image_t = np.array([t0, t0 + 0.05, t0 + 0.1]) if image_t is None else np.asarray(image_t, float)
    n = len(image_t)
    depth = np.full((n, H, W), 2.0, np.float32) if depth is None else depth
    if T_w_c is None:
        T_w_c = np.stack([make_pose(np.eye(3), [0.1 * k, 0.0, 0.0]) for k in range(n)])
    with h5py.File(path, "w") as f:
        w = SequenceWriter(f, K, W, H, {"dataset": "unit", "sequence": "unit_seq", "source": "test"})
        k = np.arange(len(event_t))
        for part in np.array_split(k, chunks):  # events arrive in time-ordered chunks
            w.append_events(
                part.astype(np.float32),
                (2 * part).astype(np.float32),
                event_t[part],
                np.where(part % 2 == 0, 1, -1).astype(np.int8),
            )
        pose_t = image_t if pose_t is None else np.asarray(pose_t, float)
        w.finish(np.zeros((n, H, W), np.uint8), image_t, depth, image_t, T_w_c, pose_t)
    return path


# ---------------------------------------------------------------------------------------------
# ms_to_idx


def test_ms_to_idx_hand_computed():
    # thresholds 10.000, 10.001, ..., 10.005; first event at or after each
    t = np.array([10.0, 10.0004, 10.0012, 10.0025, 10.0031])
    assert ms_to_idx(t, 10.0).tolist() == [0, 2, 3, 4, 5, 5]
    # t0 before the first event: thresholds 9.998 .. 10.003
    assert ms_to_idx(np.array([10.0005, 10.0015]), 9.998).tolist() == [0, 0, 0, 1, 2, 2]
    # equal timestamps: the first of them is the index
    assert ms_to_idx(np.array([5.0, 5.0, 5.0, 5.0015]), 5.0).tolist() == [0, 3, 4, 4]
    assert ms_to_idx(np.zeros(0), 3.0).tolist() == [0]


def test_ms_to_idx_last_entry_lies_past_the_final_event():
    rng = np.random.default_rng(3)
    for t0 in (0.0, 1.5e9):
        t = t0 + np.sort(rng.uniform(0, 0.2, 500))
        idx = ms_to_idx(t, float(t[0]))
        assert idx[-1] == len(t) and idx[0] == 0
        assert np.all(np.diff(idx) >= 0)


# ---------------------------------------------------------------------------------------------
# events_between


def event_times(t0: float, rng: np.random.Generator) -> np.ndarray:
    """Bursts, equal timestamps, a 20 ms gap, and events exactly on the millisecond grid."""
    offsets = np.concatenate(
        [
            np.zeros(1),  # the first event is t0, which becomes the index origin
            rng.uniform(0.0, 0.01, 300),
            np.full(5, 0.0042),
            rng.uniform(0.03, 0.035, 100),
            np.arange(4) / 1000.0 + 0.031,
        ]
    )
    t = np.sort(t0 + offsets)
    grid = t0 + np.array([5.0, 7.0, 33.0]) / 1000.0  # computed as ms_to_idx computes its thresholds
    return np.sort(np.concatenate([t, grid]))


@pytest.mark.parametrize("t0", [0.0, 1000.0, 1.5e9])
def test_events_between_matches_brute_force(tmp_path, t0):
    rng = np.random.default_rng(7)
    t = event_times(t0, rng)
    path = write_sequence(tmp_path / "s.h5", t, chunks=3)
    first, last = float(t[0]), float(t[-1])
    bounds = [
        *t[rng.choice(len(t), 40, replace=False)],  # event times themselves (inclusive start, exclusive end)
        *(first + np.arange(-3, 40) / 1000.0),  # millisecond grid
        *np.nextafter(t[::37], np.inf),
        *np.nextafter(t[::41], -np.inf),
        first - 10.0,  # before the first event
        last + 10.0,  # after the last event
        first + 0.02,  # inside the gap
        first + 0.021,
    ]
    windows = [(a, b) for a in bounds[::4] for b in bounds[1::5]]
    windows += [(first - 5.0, first - 1.0), (last + 1.0, last + 5.0), (first, first), (last, last)]
    windows += [(first - 5.0, last + 5.0), (first, last), (first + 0.015, first + 0.025)]
    with Sequence.open(path) as seq:
        assert seq.num_events == len(t) and seq.first_event_t == first
        for a, b in windows:
            win = seq.events_between(a, b)
            want = np.flatnonzero((t >= a) & (t < b))
            assert len(win) == len(want), (a, b)
            assert np.array_equal(win.x, want.astype(np.float32)), (a, b)
            assert np.array_equal(win.t, t[want]), (a, b)
            assert np.array_equal(win.y, (2 * want).astype(np.float32))
            assert np.array_equal(win.p, np.where(want % 2 == 0, 1, -1).astype(np.int8))


def test_events_between_hand_windows_large_times(tmp_path):
    t0 = 1.5e9
    t = t0 + np.array([0.0, 0.25, 0.5, 0.5, 0.75, 2.0])  # exact binary fractions of a second
    with Sequence.open(write_sequence(tmp_path / "s.h5", t)) as seq:

        def ids(a: float, b: float) -> list[int]:
            return seq.events_between(t0 + a, t0 + b).x.astype(int).tolist()

        assert ids(0.0, 0.5) == [0, 1]  # start inclusive, end exclusive
        assert ids(0.5, 0.75) == [2, 3]
        assert ids(0.25, 0.2500005) == [1]  # 0.5 us: above the 0.24 us spacing of floats near 1.5e9
        assert ids(0.26, 0.49) == []  # empty window between events
        assert ids(0.8, 1.9) == []  # inside a gap of more than a second
        assert ids(-5.0, -1.0) == []  # before the first event
        assert ids(-5.0, 0.0) == []
        assert ids(2.0, 3.0) == [5]
        assert ids(2.0000005, 9.0) == []  # after the last event
        assert ids(-1.0, 9.0) == [0, 1, 2, 3, 4, 5]


def test_events_between_without_events(tmp_path):
    with Sequence.open(write_sequence(tmp_path / "s.h5", np.zeros(0))) as seq:
        assert seq.num_events == 0 and seq.first_event_t == np.inf
        assert len(seq.events_between(99.0, 101.0)) == 0


# ---------------------------------------------------------------------------------------------
# checks on open, depth


def test_open_rejects_pose_that_is_not_a_rotation(tmp_path):
    T = np.stack([make_pose(np.eye(3), [0.0, 0.0, 0.0]) for _ in range(3)])
    T[1, :3, :3] *= 1.1  # a scaled matrix is not a rotation
    path = write_sequence(tmp_path / "bad_pose.h5", np.array([100.0, 100.01]), T_w_c=T)
    with pytest.raises(DataError, match=r"poses/T_w_c\[1\] is not a rotation") as info:
        Sequence.open(path)
    assert info.value.path == str(path)


def test_open_rejects_reflection(tmp_path):
    T = np.stack([np.eye(4) for _ in range(3)])
    T[2, 0, 0] = -1.0  # orthonormal, determinant -1
    path = write_sequence(tmp_path / "mirror.h5", np.array([100.0]), T_w_c=T)
    with pytest.raises(DataError, match=r"poses/T_w_c\[2\]"):
        Sequence.open(path)


def test_open_rejects_unsorted_image_timestamps(tmp_path):
    image_t = np.array([100.0, 100.1, 100.05])
    path = write_sequence(tmp_path / "unsorted.h5", np.array([100.0]), image_t=image_t)
    with pytest.raises(DataError, match=r"images/t.*not sorted") as info:
        Sequence.open(path)
    assert str(path) in str(info.value)


def test_depth_zero_and_negative_become_nan(tmp_path):
    depth = np.full((3, H, W), 2.5, np.float32)
    depth[1, 0, 0] = 0.0
    depth[1, 2, 3] = -1.0
    depth[1, 5, 7] = np.nan
    depth[1, 4, 4] = 1e-3
    with Sequence.open(write_sequence(tmp_path / "s.h5", np.array([100.0]), depth=depth)) as seq:
        d = seq.depth(1)
        assert d.dtype == np.float32 and d.shape == (H, W)
        unknown = np.zeros((H, W), bool)
        unknown[0, 0] = unknown[2, 3] = unknown[5, 7] = True
        assert np.array_equal(np.isnan(d), unknown)
        assert d[4, 4] == np.float32(1e-3)
        assert np.all(d[~unknown & (d != np.float32(1e-3))] == 2.5)
        assert not np.isnan(seq.depth(0)).any()


def test_pose_at_interpolates_and_clamps(tmp_path):
    # poses at 100.0, 100.05, 100.1 with x = 0, 0.1, 0.2
    with Sequence.open(write_sequence(tmp_path / "s.h5", np.array([100.0]))) as seq:
        T = seq.pose_at(np.array([99.0, 100.025, 100.075, 200.0]))
        assert np.allclose(T[:, 0, 3], [0.0, 0.05, 0.15, 0.2], atol=1e-9)
        assert np.allclose(T[:, :3, :3], np.eye(3), atol=1e-12)


def test_repeated_pose_timestamps_are_a_data_error(tmp_path):
    path = write_sequence(tmp_path / "s.h5", np.array([100.0]), pose_t=np.array([100.0, 100.05, 100.05]))
    with pytest.raises(DataError, match="poses/t"):
        with Sequence.open(path) as seq:
            seq.pose_at(100.02)
