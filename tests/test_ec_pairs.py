"""EC-RPE pairs on small depth-free sequences: which frames serve, offsets, poses, seeding, the file."""

from __future__ import annotations

import dataclasses

import h5py
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from einexus.data.sequence import Sequence, SequenceWriter
from einexus.ec_pairs import ECPairParams, candidates, ec_pairs, usable_frames
from einexus.errors import EinexusError
from einexus.geometry import relative_pose
from einexus.pairs_file import PAIR_FILE_COLUMNS, pair_pose, read_pairs, write_pairs

N = 120  # frames at 24 Hz from t = 0
FRAME_T = np.arange(N) / 24.0
POSE_T = np.arange(0.5, 4.6, 0.005)  # the trajectory covers frames 12 .. 110 (t = 0.5 .. 4.595 s)
EVENTS_FROM = 1.0  # a 0.04 s window needs a frame at t >= 1.04: frames 25 on


def write_ec_like(path, name, seed):
    """A depth-free sequence: frames, events from EVENTS_FROM, a camera turning about y and moving along x."""
    rng = np.random.default_rng(seed)
    T_w_c = np.tile(np.eye(4), (len(POSE_T), 1, 1))
    T_w_c[:, :3, :3] = Rotation.from_rotvec(np.outer(0.3 * POSE_T + rng.uniform(0, 1), [0, 1, 0])).as_matrix()
    T_w_c[:, 0, 3] = 0.2 * POSE_T
    with h5py.File(path, "w") as f:
        w = SequenceWriter(f, np.eye(3), 8, 6, {"dataset": "ec", "sequence": name, "source": "test"})
        t = np.arange(EVENTS_FROM, FRAME_T[-1], 0.001)
        w.append_events(
            np.zeros(len(t), np.float32), np.zeros(len(t), np.float32), t, np.ones(len(t), np.int8)
        )
        w.finish(np.zeros((N, 6, 8), np.uint8), FRAME_T, None, None, T_w_c, POSE_T)
    return path


@pytest.fixture
def seqs(tmp_path):
    paths = [
        write_ec_like(tmp_path / f"{n}.h5", n, k) for k, n in enumerate(("boxes_rotation", "shapes_6dof"))
    ]
    opened = [Sequence.open(p) for p in paths]
    yield opened
    for s in opened:
        s.close()


def test_candidates_hand_computed():
    assert candidates(5, 1, 3).tolist() == [[0, 1], [0, 2], [1, 2], [1, 3], [2, 3], [2, 4], [3, 4]]
    assert len(candidates(5, 10, 60)) == 0


def test_usable_frames_need_poses_a_full_event_window_and_leave_the_edges(seqs):
    assert usable_frames(seqs[0], 0.04, 0).tolist() == list(range(25, 111))
    assert usable_frames(seqs[0], 0.04, 5).tolist() == list(range(30, 106))
    assert len(usable_frames(seqs[0], 0.04, 50)) == 0


def test_pairs_are_seeded_offsets_with_the_trajectorys_relative_pose(seqs, tmp_path):
    params = ECPairParams(num_pairs=40, offset_min=10, offset_max=20, edge_frames=3, event_dt_s=0.04)
    pairs, stats = ec_pairs(seqs, params, seed=3)
    assert len(pairs) == stats["num_pairs"] == 40
    assert stats["num_candidates"] == 2 * len(candidates(111 - 25 - 6, 10, 20))
    assert stats["pairs_boxes_rotation"] + stats["pairs_shapes_6dof"] == 40
    assert min(stats["pairs_boxes_rotation"], stats["pairs_shapes_6dof"]) > 5  # pooled over both
    offset = pairs["view1"] - pairs["view0"]
    assert offset.min() >= 10 and offset.max() < 20
    assert pairs["view0"].min() >= 28 and pairs["view1"].max() <= 107
    assert (pairs["view0"] == pairs["image0_index"]).all() and (pairs["view1"] == pairs["image1_index"]).all()
    assert pairs["overlap"].isna().all()  # no depth, no overlap score
    assert not pairs.duplicated(["sequence", "view0", "view1"]).any()
    by_name = {s.name: s for s in seqs}
    for row in pairs.to_dict("records"):
        seq = by_name[row["sequence"]]
        assert row["event_t"] == seq.image_t[row["view0"]] and row["image_t"] == seq.image_t[row["view1"]]
        T = seq.pose_at(np.array([row["event_t"], row["image_t"]]))
        np.testing.assert_allclose(pair_pose(row), relative_pose(T[0], T[1]), atol=1e-12)
    again, _ = ec_pairs(seqs, params, seed=3)
    other, _ = ec_pairs(seqs, params, seed=4)
    assert again.equals(pairs) and not other.equals(pairs)
    write_pairs(pairs, tmp_path / "ec_rpe.csv", {"rule": "test"})
    back = read_pairs(tmp_path / "ec_rpe.csv")
    assert list(back.columns) == PAIR_FILE_COLUMNS and back["overlap"].isna().all()
    np.testing.assert_allclose(back["T_0to1_03"], pairs["T_0to1_03"])


def test_fewer_candidates_than_pairs_gives_every_candidate_once(seqs):
    params = ECPairParams(num_pairs=198, offset_min=10, offset_max=12, edge_frames=35, event_dt_s=0.04)
    pairs, stats = ec_pairs(seqs, params, seed=0)
    assert len(pairs) == stats["num_candidates"] == 2 * len(candidates(16, 10, 12)) == 22


def test_config_offset_is_half_open():
    cfg = {"num_pairs": 198, "offset": [10, 60], "edge_frames": 100}
    assert ECPairParams.from_config(cfg, 0.04) == ECPairParams()


def test_no_pair_to_draw_is_one_line_naming_the_sequences(seqs):
    # 86 usable frames each before the edges; 38 off each end leaves 10, one short of an offset of 10's 11
    params = ECPairParams(num_pairs=20, offset_min=10, offset_max=12, edge_frames=38, event_dt_s=0.04)
    with pytest.raises(EinexusError) as caught:
        ec_pairs(seqs, params, seed=0)
    message = str(caught.value)
    assert "\n" not in message and message.startswith(
        "benchmark.ec: 0 EC-RPE pairs drawn, too few usable frames"
    )
    assert "a pair needs 11 in one sequence" in message
    assert message.endswith("usable frames: boxes_rotation 10, shapes_6dof 10")
    one_more = dataclasses.replace(params, edge_frames=37)  # 12 usable frames: pairs again
    assert len(ec_pairs(seqs, one_more, seed=0)[0]) == 2 * len(candidates(12, 10, 12))


@pytest.fixture
def store(tmp_path, monkeypatch):
    """An MLflow store of its own; the process's tracking URI is given back afterwards."""
    import mlflow

    from einexus import tracking

    previous = mlflow.get_tracking_uri()
    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{tmp_path / 'mlflow.db'}")
    tracking.init_tracking(tmp_path / "artifacts", stages=("benchmark",))
    yield
    mlflow.set_tracking_uri(previous)


def test_the_ec_benchmark_step_writes_no_pairs_file_when_none_can_be_drawn(seqs, tmp_path, store):
    from einexus.steps.benchmark import ec_benchmark_step

    params = {
        "seed": 0,
        "benchmark": {"ec": {"num_pairs": 20, "offset": [10, 60], "edge_frames": 40}},
        "ec": {"dt_ms": 40},
    }
    out, run_id = tmp_path / "ec_rpe.csv", tmp_path / "ec_rpe.csv.run_id"
    with pytest.raises(EinexusError, match="0 EC-RPE pairs drawn.*boxes_rotation 6, shapes_6dof 6$"):
        ec_benchmark_step(params, [s.path for s in seqs], out, run_id)
    assert not out.exists() and not run_id.exists()
