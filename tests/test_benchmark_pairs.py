"""MVSEC-RPE pair selection on small synthetic sequences written with SequenceWriter.

Scene: a camera at 30 Hz looking down +z at a surface around z = 3 m, K with f = 50 px on a 64 x 48
image. The translating sequence moves 6 cm along x per frame (1 px of disparity per frame at 3 m).
Its surface is corrugated, z = 3 + 0.3 sin(2 X): on an exact plane the essential matrix has a twofold
ambiguity, so RANSAC on perfect matches of a plane recovers a wrong pose for many pairs and the
reliability filter (rightly) rejects them; a non-planar surface makes the ground truth well posed.
"""

from __future__ import annotations

import h5py
import numpy as np
import pandas as pd
import pytest
from scipy.spatial.transform import Rotation

from einexus.benchmark import (
    PairParams,
    Reliability,
    SequenceViews,
    benchmark_pairs,
    candidates,
    reliability_check,
    training_pairs,
)
from einexus.data.sequence import Sequence, SequenceWriter
from einexus.errors import DataError
from einexus.geometry import make_pose
from einexus.pairs_file import POSE_COLUMNS, read_pairs, write_pairs

W, H = 64, 48
K = np.array([[50.0, 0.0, 31.5], [0.0, 50.0, 23.5], [0.0, 0.0, 1.0]])
N = 40
T0 = 1.5e9
EVENTS_FROM = 0.21  # s after the first frame
EVENT_DT_MS = 100  # lfd.dt_ms: a view needs events from image_t - 0.1 s: frames k / 30 >= 0.31, i.e. k >= 10
EVENT_DT = EVENT_DT_MS / 1000.0
FIRST_EVENT_VIEW = 10


def render_depth(T_w_c: np.ndarray, amplitude: float) -> np.ndarray:
    """z-depth of the surface Z = 3 + amplitude * sin(2 X), by fixed-point ray casting."""
    v, u = np.mgrid[0:H, 0:W].astype(np.float64)
    rays = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], axis=-1)
    d = rays @ T_w_c[:3, :3].T
    c = T_w_c[:3, 3]
    s = (3.0 - c[2]) / d[..., 2]
    for _ in range(60):  # contraction factor <= 0.3 * 2 * 0.64 < 0.4
        s = (3.0 + amplitude * np.sin(2.0 * (c[0] + s * d[..., 0])) - c[2]) / d[..., 2]
    return s  # the ray's z component is 1, so the ray parameter is the z-depth


def write_sequence(path, T_w_c: np.ndarray, name: str, amplitude: float = 0.3) -> None:
    t = T0 + np.arange(N) / 30.0
    # poses sampled at the frames and once more 50 ms before and after, so every depth frame is inside
    pose_t = np.r_[t[0] - 0.05, t, t[-1] + 0.05]
    poses = np.concatenate([T_w_c[:1], T_w_c, T_w_c[-1:]])
    depth = np.stack([render_depth(T, amplitude) for T in T_w_c])
    with h5py.File(path, "w") as f:
        w = SequenceWriter(f, K, W, H, {"dataset": "synthetic", "sequence": name, "source": "unit test"})
        et = T0 + EVENTS_FROM + np.arange(0, t[-1] - T0 - EVENTS_FROM, 0.002)
        xy = np.arange(len(et)) % W
        w.append_events(xy.astype(np.float32), (xy % H).astype(np.float32), et, np.ones(len(et), np.int8))
        w.finish(np.zeros((N, H, W), np.uint8), t, depth, t, poses, pose_t)


@pytest.fixture(scope="module")
def views(tmp_path_factory):
    path = tmp_path_factory.mktemp("bench") / "translate.h5"
    write_sequence(
        path, np.stack([make_pose(np.eye(3), [0.06 * k, 0.0, 0.0]) for k in range(N)]), "translate"
    )
    seq = Sequence.open(path)
    yield SequenceViews(seq, EVENT_DT)
    seq.close()


@pytest.fixture(scope="module")
def rotation_views(tmp_path_factory):
    """A camera turning about its y axis by 0.5 degrees per frame, without moving: zero baseline."""
    path = tmp_path_factory.mktemp("bench") / "rotate.h5"
    R = Rotation.from_euler("y", 0.5 * np.arange(N)[:, None], degrees=True).as_matrix()
    write_sequence(path, np.stack([make_pose(r, [0.0, 0.0, 0.0]) for r in R]), "rotate", amplitude=0.0)
    seq = Sequence.open(path)
    yield SequenceViews(seq, EVENT_DT)
    seq.close()


def params(**kw) -> PairParams:
    base = dict(num_pairs=6, max_offset=N, event_dt_s=EVENT_DT, overlap_min=0.4, overlap_max=0.8)
    return PairParams(**{**base, **kw})


# ---------------------------------------------------------------------------------------------
# views and candidates


def test_views_cover_the_frames_inside_the_pose_range(views):
    assert views.index.tolist() == list(range(N))
    assert views.image_index.tolist() == list(range(N))
    assert np.flatnonzero(views.has_event_window).tolist() == list(range(FIRST_EVENT_VIEW, N))
    # frame 20 is 1.2 m along x from frame 0: camera-0 points are 1.2 m further left in camera 20
    assert np.allclose(views.T_0to1(0, 20)[:3, 3], [-1.2, 0.0, 0.0], atol=1e-6)


def test_candidates_respect_offset_stride_and_event_window(views):
    # stride 5 visits views 0, 5, 10, ...; 0 and 5 lack an event window; max_offset 3 allows j - i < 3
    expected = [(i, j) for i in (10, 15, 20, 25, 30, 35) for j in (i, i + 1, i + 2)]
    assert candidates(views, max_offset=3, stride=5) == expected
    # near the end of the sequence j stops at the last view
    tail = candidates(views, max_offset=2, stride=1)[-5:]
    assert tail == [(37, 37), (37, 38), (38, 38), (38, 39), (39, 39)]
    assert len(candidates(views, max_offset=1, stride=1)) == N - FIRST_EVENT_VIEW
    # stride 4 from view 0: 12, 16, ..., 36 are the first views with an event window
    assert sorted({i for i, _ in candidates(views, max_offset=N, stride=4)}) == list(range(12, N, 4))


# ---------------------------------------------------------------------------------------------
# reliability_check


@pytest.mark.parametrize("j", [10, 20, 30])
def test_reliability_passes_with_baseline_and_exact_depth(views, j):
    ok, err_r, err_t, ratio = reliability_check(views, 0, j, Reliability(), np.random.default_rng(0))
    assert ok
    assert err_r < 1.0 and err_t < 1.0
    assert ratio > 0.9


def test_reliability_rejects_a_pair_without_visible_matches(views):
    # 39 frames apart (39 px of disparity, 2.34 m baseline) passes; with no depth in view 0 there are no
    # ground-truth matches, and the pair fails without an estimate
    ok, *_ = reliability_check(views, 0, 39, Reliability(), np.random.default_rng(0))
    assert ok
    saved = views.depth[0].copy()
    try:
        views.depth[0] = np.nan
        result = reliability_check(views, 0, 39, Reliability(), np.random.default_rng(0))
        assert result == (False, np.inf, np.inf, 0.0)
    finally:
        views.depth[0] = saved


def test_reliability_rejects_pure_rotation_of_several_degrees(rotation_views):
    # 3 degrees about y, no translation: the translation error is 0 by convention (||t_gt|| = 0), so
    # only the rotation error can reject; RANSAC on a zero-baseline essential matrix gets it > 1 degree
    assert np.allclose(rotation_views.T_0to1(0, 6)[:3, 3], 0.0)
    for seed in range(3):
        ok, err_r, err_t, _ = reliability_check(
            rotation_views, 0, 6, Reliability(), np.random.default_rng(seed)
        )
        assert not ok
        assert err_t == 0.0 and err_r > 1.0


def test_reliability_rejects_small_pure_rotation(rotation_views):
    ok, *_ = reliability_check(rotation_views, 0, 2, Reliability(), np.random.default_rng(0))
    assert not ok


# ---------------------------------------------------------------------------------------------
# benchmark_pairs, training_pairs


def test_benchmark_pairs_overlap_range_and_statistics(views):
    p = params()
    df, stats = benchmark_pairs([views], p, seed=0)
    assert len(df) == p.num_pairs == stats["num_pairs"]
    assert ((df["overlap"] > p.overlap_min) & (df["overlap"] < p.overlap_max)).all()
    assert (df["sequence"] == "translate").all()
    assert (df["view0"] >= FIRST_EVENT_VIEW).all() and (df["view1"] > df["view0"]).all()
    assert ((df["view1"] - df["view0"]) < p.max_offset).all()
    assert stats["num_candidates"] == len(candidates(views, p.max_offset, p.candidate_stride))
    assert 0 < stats["num_in_overlap_range"] < stats["num_candidates"]
    assert stats["num_reliability_checked"] - stats["num_reliability_rejected"] == p.num_pairs
    # the rows carry the views' times and the ground-truth pose
    assert np.array_equal(df["event_t"], views.seq.image_t[df["image0_index"]])
    assert np.array_equal(df["image_t"], views.seq.image_t[df["image1_index"]])
    for _, row in df.iterrows():
        T = row[POSE_COLUMNS].to_numpy(float).reshape(4, 4)
        assert np.array_equal(T, views.T_0to1(int(row["view0"]), int(row["view1"])))
    assert list(df.sort_values(["sequence", "view0", "view1"]).index) == list(df.index)


def test_benchmark_pairs_seeded(views):
    p = params()
    a, stats_a = benchmark_pairs([views], p, seed=11)
    b, stats_b = benchmark_pairs([views], p, seed=11)
    pd.testing.assert_frame_equal(a, b)
    assert stats_a == stats_b
    c, _ = benchmark_pairs([views], p, seed=12)
    assert stats_a["num_in_overlap_range"] > 10 * p.num_pairs  # enough candidates to differ
    assert not a[["view0", "view1"]].equals(c[["view0", "view1"]])


def test_benchmark_pairs_narrow_range_takes_what_there_is(views):
    # the motion is along x and the depth depends on the column only, so with the stride 4 grid
    # (16 columns) every overlap is a multiple of 1/16: (0.57, 0.6) lies between 9/16 and 10/16
    df, stats = benchmark_pairs([views], params(overlap_min=0.57, overlap_max=0.6), seed=0)
    assert len(df) == 0 and stats["num_in_overlap_range"] == 0
    head = ["sequence", "view0", "view1", "event_t", "image_t", "image0_index", "image1_index", "overlap"]
    assert list(df.columns) == head + POSE_COLUMNS  # an empty result keeps the full schema


def test_training_pairs(views):
    p = params(train_pairs=15, train_overlap_min=0.3)
    df = training_pairs([views], p, seed=0)
    assert len(df) == 15
    assert (df["overlap"] >= 0.3).all() and (df["overlap"] < 1.0).all()
    assert (df["view0"] != df["view1"]).all()
    pd.testing.assert_frame_equal(df, training_pairs([views], p, seed=0))


# ---------------------------------------------------------------------------------------------
# write_pairs / read_pairs


def test_write_read_pairs_round_trip_exact(views, tmp_path):
    df, _ = benchmark_pairs([views], params(), seed=0)
    rng = np.random.default_rng(5)
    # awkward float64 values: timestamps near 1.5e9 with sub-microsecond parts, tiny and huge numbers
    df["event_t"] = 1.5e9 + rng.random(len(df))
    df["image_t"] = np.nextafter(df["event_t"].to_numpy(), np.inf)
    df["T_0to1_01"] = rng.standard_normal(len(df)) * 1e-17
    df["T_0to1_02"] = 1.0 / 3.0 + rng.standard_normal(len(df))
    header = {"seed": "0", "source": "unit test: a value with spaces", "git": "abc123"}
    path = tmp_path / "out" / "pairs.csv"
    write_pairs(df, path, header)
    lines = path.read_text().splitlines()
    assert lines[:3] == ["# seed: 0", "# source: unit test: a value with spaces", "# git: abc123"]
    assert lines[3].startswith("sequence,view0,view1,event_t")
    back = read_pairs(path)
    assert list(back.columns) == list(df.columns)
    for col in df.columns:
        if df[col].dtype.kind == "f":
            assert np.array_equal(back[col].to_numpy(), df[col].to_numpy()), col  # bit-exact
        else:
            assert back[col].tolist() == df[col].tolist(), col
    assert sorted(p.name for p in path.parent.iterdir()) == ["pairs.csv"]  # no temporary file left


def test_write_pairs_failure_leaves_no_file(tmp_path):
    class Broken:
        def to_csv(self, *args, **kwargs):
            raise RuntimeError("disk full")

    path = tmp_path / "pairs.csv"
    path.write_text("old\n")
    with pytest.raises(RuntimeError, match="disk full"):
        write_pairs(Broken(), path, {"seed": "0"})
    assert path.read_text() == "old\n"  # the old file is untouched, not half overwritten
    assert [p.name for p in tmp_path.iterdir()] == ["pairs.csv"]


@pytest.mark.parametrize(
    ("text", "problem"),
    [
        ("", "is empty (0 bytes): not a pairs file"),
        ("# rule: ec_benchmark\n# seed: 0\n", "holds no pairs and no header line, only comments"),
        ("# seed: 0\nsequence,view0,view1,event_t,image_t\n", "holds a header line but no pairs"),
    ],
    ids=["0 bytes", "comments only", "header only"],
)
def test_a_pairs_file_without_pairs_is_one_line_naming_it(tmp_path, text, problem):
    path = tmp_path / "pairs.csv"
    path.write_text(text)
    with pytest.raises(DataError) as caught:
        read_pairs(path)
    assert str(caught.value) == f"{path}: {problem}"


def test_a_missing_pairs_file_is_one_line_naming_it(tmp_path):
    with pytest.raises(DataError, match="pairs.csv: not a readable pairs file \\(FileNotFoundError\\)"):
        read_pairs(tmp_path / "pairs.csv")


def test_the_mvsec_benchmark_step_refuses_to_write_zero_pairs(views, tmp_path, monkeypatch):
    """An overlap range that no candidate reaches: one line saying why, and no pairs file."""
    import mlflow
    import yaml
    from conftest import ROOT

    from einexus import tracking
    from einexus.errors import EinexusError
    from einexus.steps.benchmark import mvsec_benchmark_step

    previous = mlflow.get_tracking_uri()
    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{tmp_path / 'mlflow.db'}")
    tracking.init_tracking(tmp_path / "artifacts", stages=("benchmark",))
    base = yaml.safe_load((ROOT / "config.yaml").read_text())["benchmark"]["mvsec"]
    mvsec = {**base, "overlap_min": 0.98, "overlap_max": 0.99}
    out = tmp_path / "mvsec_rpe.csv"
    path = views.seq.path
    why = r"0 test pairs drawn from translate \(\d+ candidates, 0 in the overlap range"
    params = {"seed": 0, "benchmark": {"mvsec": mvsec}, "lfd": {"dt_ms": EVENT_DT_MS}}
    try:
        with pytest.raises(EinexusError, match=why):
            mvsec_benchmark_step(params, [path], [path], out, tmp_path / "train.csv", tmp_path / "run_id")
    finally:
        mlflow.set_tracking_uri(previous)
    assert not out.exists()
