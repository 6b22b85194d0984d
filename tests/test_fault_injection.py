"""Faults injected past test_bad_inputs: dtypes, timestamps, off-sensor events, bad depth, degenerate
evaluation items, config types and unknown keys, a full disk and a read-only output folder.

Each case ends in one of two sane outcomes (docs/reliability.md): a one-line error naming the file (or key)
and the problem with nothing left behind, or a documented, counted treatment (dropped events, NaN depth, a
failure status).
"""

from __future__ import annotations

import contextlib
import copy
import errno
import json
import math
import os
import shutil
import subprocess
import sys
from collections.abc import Callable, Iterator
from pathlib import Path

import h5py
import numpy as np
import pandas as pd
import pytest
import yaml
from conftest import ROOT

from einexus import cli
from einexus.config import resolve
from einexus.data import mvsec
from einexus.data.rectify import Crop, rectify_mvsec
from einexus.data.sequence import Sequence
from einexus.data.simulator import SimulatorParams
from einexus.data.synthetic import CameraSpec, SequenceSpec, synthesize_sequence, synthetic_calibration
from einexus.errors import ConfigError, DataError, OutputError
from einexus.evaluate import pose, similarity
from einexus.evaluate.summary import summarize
from einexus.features import Features, MatcherConfig
from einexus.geometry import make_pose
from einexus.io import atomic_h5, write_text_atomic

SEQ = "indoor_flying1"
DATA = f"{SEQ}_data.hdf5"
GT = f"{SEQ}_gt.hdf5"
W, H = 64, 48


# ---------------------------------------------------------------- rectify inputs


@pytest.fixture(scope="module")
def good(tmp_path_factory) -> Path:
    """A valid small MVSEC input set (calibration, data and ground truth)."""
    d = tmp_path_factory.mktemp("good")
    files = mvsec.CalibrationFiles.in_dir(d, "indoor_flying")
    mvsec.write_calibration(files, synthetic_calibration(CameraSpec(width=W, height=H)))
    sim = SimulatorParams(step_quantile=0.995, min_step_s=1e-4, contrast_pos=0.3, contrast_neg=0.3)
    synthesize_sequence(
        SequenceSpec(seed=0, duration_s=1.0, simulator=sim), mvsec.read_calibration(files), d / DATA, d / GT
    )
    return d


def _case(good: Path, dest: Path) -> Path:
    """A copy of the good inputs in ``dest``, for one fault."""
    dest.mkdir(exist_ok=True)
    for path in good.iterdir():
        shutil.copy(path, dest / path.name)
    return dest


def _edit(path: Path, key: str, change: Callable[[np.ndarray], np.ndarray]) -> None:
    """Replace dataset ``key`` of ``path`` by ``change`` of its values (any dtype or shape)."""
    with h5py.File(path, "r+") as f:
        value = change(f[key][()])
        del f[key]
        f.create_dataset(key, data=value)


def _rectify(case: Path) -> dict:
    files = mvsec.CalibrationFiles.in_dir(case, "indoor_flying")
    return rectify_mvsec(case / DATA, case / GT, files, SEQ, case / "out.h5", Crop(), "synthetic", {})


def _column(col: int, change: Callable[[np.ndarray], np.ndarray]) -> Callable[[np.ndarray], np.ndarray]:
    def edit(ev: np.ndarray) -> np.ndarray:
        ev = ev.copy()
        ev[:, col] = change(ev[:, col])
        return ev

    return edit


def _nan_at(i: int) -> Callable[[np.ndarray], np.ndarray]:
    def edit(t: np.ndarray) -> np.ndarray:
        t = t.copy()
        t[i] = np.nan
        return t

    return edit


# name -> (file, dataset, change, what the one line must also name)
RECTIFY_FAULTS = {
    "events_int_dtype": (
        DATA,
        mvsec.EVENTS,
        lambda ev: ev.astype(np.int64),
        "has dtype int64, expected kind 'f'",
    ),
    "images_float_dtype": (
        DATA,
        mvsec.IMAGES,
        lambda im: im.astype(np.float32),
        "has dtype float32, expected kind 'u'",
    ),
    "depth_int_dtype": (GT, mvsec.DEPTH, lambda d: np.nan_to_num(d).astype(np.int16), "expected kind 'f'"),
    "events_negative_t": (
        DATA,
        mvsec.EVENTS,
        _column(2, lambda t: t - t[-1] - 1.0),
        "negative or not finite",
    ),
    "events_nan_t": (DATA, mvsec.EVENTS, _column(2, _nan_at(10)), "negative or not finite"),
    "image_ts_negative": (DATA, mvsec.IMAGES_TS, lambda t: t - t[-1] - 1.0, "has negative timestamps"),
    "pose_ts_nan": (GT, mvsec.POSE_TS, _nan_at(2), "non-finite timestamps"),
}


@pytest.mark.parametrize("fault", list(RECTIFY_FAULTS))
def test_bad_rectify_input_is_one_line(good, tmp_path, fault):
    filename, key, change, detail = RECTIFY_FAULTS[fault]
    case = _case(good, tmp_path)
    _edit(case / filename, key, change)
    with pytest.raises(DataError) as err:
        _rectify(case)
    text = str(err.value)
    assert "\n" not in text and text.startswith(f"{case / filename}: ") and f"'{key}'" in text, text
    assert detail in text, text
    assert sorted(p.name for p in case.iterdir()) == sorted(p.name for p in good.iterdir())  # no output


def test_events_off_the_sensor_are_dropped_and_counted(good, tmp_path):
    reference = _rectify(_case(good, tmp_path / "reference"))
    case = _case(good, tmp_path / "case")
    with h5py.File(case / DATA, "r") as f:
        raw = f[mvsec.EVENTS][()]
    bad = np.random.default_rng(1).choice(len(raw), 180, replace=False)
    # past the edge, negative, NaN, and -0.5 (which truncation would have put on pixel 0)
    for rows, col, value in (
        (bad[:100], 0, W + 5),
        (bad[100:150], 1, -3),
        (bad[150:160], 0, np.nan),
        (bad[160:], 0, -0.5),
    ):
        raw[rows, col] = value
    _edit(case / DATA, mvsec.EVENTS, lambda _: raw)
    counts = _rectify(case)
    assert reference["events_off_sensor"] == 0 and counts["events_off_sensor"] == 180
    assert counts["events_in"] == reference["events_in"]
    assert reference["events_kept"] - 180 <= counts["events_kept"] < reference["events_kept"]
    with h5py.File(case / "out.h5", "r") as f:
        x, y = f["events/x"][()], f["events/y"][()]
    assert len(x) == counts["events_kept"]
    assert np.all((x >= 0) & (x <= W - 1) & (y >= 0) & (y <= H - 1))


def test_nan_negative_zero_and_infinite_depth_are_no_depth(good, tmp_path):
    case = _case(good, tmp_path)

    def spoil(d: np.ndarray) -> np.ndarray:
        d = d.copy()
        for k, value in enumerate((np.nan, -1.0, 0.0, np.inf)):
            d[:, 4 * k : 4 * k + 4, :8] = value
        return d

    with h5py.File(case / GT, "r") as f:
        before = f[mvsec.DEPTH][()]
    assert np.all(np.isfinite(before[:, :16, :8]) & (before[:, :16, :8] > 0))  # the region had depth
    _edit(case / GT, mvsec.DEPTH, spoil)
    _rectify(case)
    with Sequence.open(case / "out.h5") as seq:
        stored = seq._h5["depth/data"][()]
        depth = seq.depth(0)
    assert np.all(np.isnan(stored[:, :16, :8])) and np.all(np.isnan(depth[:16, :8]))
    assert np.all(np.isfinite(depth[16:, :]) & (depth[16:, :] > 0))  # the rest untouched


# ---------------------------------------------------------------- evaluation items

K = np.array([[220.0, 0.0, 172.3], [0.0, 221.0, 128.9], [0.0, 0.0, 1.0]])
T = make_pose(np.eye(3), [0.3, -0.05, 0.1])
MATCHER = MatcherConfig()
D = 32


def _features(pixels: np.ndarray, seed: int = 0) -> Features:
    """Features at ``pixels`` (pixel centres at integers) with distinct unit descriptors, same per seed."""
    desc = np.random.default_rng(seed).normal(size=(len(pixels), D)).astype(np.float32)
    desc /= np.linalg.norm(desc, axis=1, keepdims=True)
    return Features((pixels + 0.5).astype(np.float32), np.ones(len(pixels), np.float32), desc)


def _pair(n: int = 60) -> tuple[Features, Features]:
    rng = np.random.default_rng(0)
    X = np.c_[rng.uniform(-2, 2, n), rng.uniform(-1.5, 1.5, n), rng.uniform(3, 8, n)]

    def project(P: np.ndarray) -> np.ndarray:
        p = P @ K.T
        return p[:, :2] / p[:, 2:]

    return _features(project(X)), _features(project(X @ T[:3, :3].T + T[:3, 3]))


def _line(n: int, start, end) -> np.ndarray:
    s = np.linspace(0.0, 1.0, n)[:, None]
    return np.asarray(start, float) + s * (np.asarray(end, float) - np.asarray(start, float))


def _rpe(f0: Features, f1: Features, num_events: int | None = 100) -> dict:
    return pose.evaluate_pair(f0, f1, K, K, T, MATCHER, num_events=num_events)


def _sim(f0: Features, f1: Features, num_events: int | None = 100) -> dict:
    return similarity.evaluate_frame(f0, f1, 346, 260, MATCHER, num_events=num_events)


def test_degenerate_items_are_counted_failures():
    f0, f1 = _pair()
    empty = Features.empty(D)
    few0, few1 = _features(f0.pixels[:4]), _features(f1.pixels[:4])
    on_line0 = _features(_line(20, (20, 30), (320, 230)))
    on_line1 = _features(_line(20, (25, 40), (315, 220)))  # same descriptors: 20 matches, both on lines
    cases = {
        "no_events": (empty, f1, 0),  # an empty event window
        "no_keypoints": (f0, empty, 100),  # an image without texture
        "too_few_matches": (few0, few1, 100),  # four matches: below the five-point minimum
    }
    rows = {"rpe": [], "similarity": []}
    for status, (a, b, n) in cases.items():
        for task, evaluate in (("rpe", _rpe), ("similarity", _sim)):
            row = evaluate(a, b, n)
            assert row["status"] == status, (task, status, row["status"])
            assert row["pose_error" if task == "rpe" else "he_error"] == math.inf
            rows[task].append(row)
    row = _rpe(on_line0, on_line1)
    assert row["status"] == "ransac_failed" and row["num_matches"] == 20 and row["pose_error"] == math.inf
    rows["rpe"].append(row)
    row = _sim(on_line0, on_line1)
    assert row["status"] == "homography_failed" and row["num_matches"] == 20 and row["he_error"] == math.inf
    rows["similarity"].append(row)
    assert _rpe(f0, f1)["status"] == "ok" and _sim(f0, f0)["status"] == "ok"  # the same path succeeds
    for task, failed in rows.items():
        s = summarize(pd.DataFrame(failed), task, {}, count_failures=True).iloc[0]
        assert s["num_items"] == 4 and s["num_ok"] == 0
        assert sorted(s["failures"].split(";")) == sorted(f"{r['status']}:1" for r in failed)


# ---------------------------------------------------------------- config


@pytest.fixture(scope="module")
def base_config() -> dict:
    config = yaml.safe_load((ROOT / "config.yaml").read_text())
    config["preset"] = "quick"
    return config


@pytest.mark.parametrize(
    ("edit", "line"),
    [
        (
            lambda c: c["synthetic"]["camera"].update(width="64"),
            "'synthetic.camera.width' is invalid: '64' is not of type",
        ),
        (lambda c: c["mvsec"].update(source=3), "'mvsec.source' is invalid: 3 is not of type"),
        (lambda c: c["evaluation"].update(k_max=1), "'evaluation.k_max' is not a known key"),
        (lambda c: c.update(sedd=1), "'sedd' is not a known key"),
    ],
)
def test_config_type_and_unknown_key_are_one_line(base_config, edit, line):
    schema = ROOT / "workflow/schemas/config.schema.yaml"
    config = copy.deepcopy(base_config)
    edit(config)
    with pytest.raises(ConfigError) as err:
        resolve(config, schema, source="config.yaml")
    text = str(err.value)
    assert "\n" not in text and text.startswith("config.yaml: config key ") and line in text, text


# ---------------------------------------------------------------- full disk, read-only folder


@contextlib.contextmanager
def _tmpfs(path: Path, options: str) -> Iterator[Path]:
    """A small tmpfs at ``path``, or a skip saying why it cannot be mounted (mounting needs root)."""
    path.mkdir()
    if shutil.which("mount") is None:
        pytest.skip("no mount command: cannot make a small or read-only file system")
    proc = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(path)], capture_output=True, text=True
    )
    if proc.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs (needs root): {proc.stderr.strip()}")
    try:
        yield path
    finally:
        subprocess.run(["umount", str(path)], check=True)


@pytest.fixture
def full_disk(tmp_path) -> Iterator[Path]:
    """A 16 MiB tmpfs already filled but for 4 KiB."""
    with _tmpfs(tmp_path / "full", "size=16m") as d:
        (d / "filler").write_bytes(b"\0" * ((16 << 20) - (4 << 10)))
        yield d


@pytest.fixture
def read_only(tmp_path) -> Iterator[Path]:
    with _tmpfs(tmp_path / "ro", "ro,size=1m") as d:
        yield d


@pytest.mark.parametrize(
    ("where", "problem"), [("full_disk", "No space left on device"), ("read_only", "Read-only file system")]
)
def test_unwritable_output_is_one_line(request, where, problem):
    d = request.getfixturevalue(where)
    before = sorted(os.listdir(d))
    out = d / "result.txt"
    with pytest.raises(OutputError) as err:
        write_text_atomic(out, "x" * (64 << 10))
    assert str(err.value) == f"{out}: cannot be written: {problem}"
    assert sorted(os.listdir(d)) == before  # no partial file, no temporary


@pytest.fixture(scope="module")
def store(tmp_path_factory) -> Iterator[str]:
    """A sqlite MLflow store with the workflow's experiments, as ``einexus mlflow-init`` makes it."""
    import mlflow

    root = tmp_path_factory.mktemp("mlflow")
    uri = f"sqlite:///{root / 'mlflow.db'}"
    previous = mlflow.get_tracking_uri()
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("MLFLOW_TRACKING_URI", uri)
        assert cli.main(["mlflow-init", "--artifact-root", str(root / "artifacts")]) == 0
    mlflow.set_tracking_uri(previous)
    return uri


def _rectify_argv(good: Path, out: Path) -> list[str]:
    params = json.dumps({"seed": 0, "mvsec": {"source": "synthetic", "crop": {}}})
    argv = ["rectify", "--params", params, "--sequence", SEQ, "--data", str(good / DATA)]
    return argv + [
        "--gt",
        str(good / GT),
        "--calib-dir",
        str(good),
        "--out",
        str(out),
        "--run-id",
        f"{out}.run_id",
    ]


def test_rectify_into_a_read_only_folder_is_one_line(read_only, good, store, monkeypatch, capsys):
    monkeypatch.setenv("MLFLOW_TRACKING_URI", store)
    out = read_only / "out.h5"
    assert cli.main(_rectify_argv(good, out)) == 2
    lines = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert lines[-1] == f"einexus rectify: error: {out}: cannot be written: Read-only file system", lines[-1]
    assert os.listdir(read_only) == []


def test_rectify_onto_a_full_disk_is_one_line(full_disk, good, store):
    """In its own process, because libhdf5 crashes when it closes a file whose writes failed unless every
    HDF5 output goes through ``io.atomic_h5``: one line, exit 2, no result and no temporary; then, with
    space again, the same command succeeds."""
    env = {**os.environ, "MLFLOW_TRACKING_URI": store}
    out = full_disk / "out.h5"
    cmd = [sys.executable, "-m", "einexus", *_rectify_argv(good, out)]
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300)
    assert proc.returncode == 2, f"exit status {proc.returncode}: {proc.stderr[-2000:]}"
    line = proc.stderr.strip().splitlines()[-1]
    assert line == f"einexus rectify: error: {out}: cannot be written: No space left on device", line
    assert sorted(os.listdir(full_disk)) == ["filler"]
    (full_disk / "filler").write_bytes(b"")  # space again
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert sorted(os.listdir(full_disk)) == ["filler", "out.h5", "out.h5.run_id"]


@pytest.mark.parametrize("free_kib", [4, 512])
def test_hdf5_output_on_a_full_disk_is_an_output_error(full_disk, free_kib):
    """The disk fills at the file's first write, or in the middle of its chunked datasets."""
    (full_disk / "filler").write_bytes(b"\0" * ((16 << 20) - (free_kib << 10)))
    out = full_disk / "store.h5"
    with pytest.raises(OutputError) as err, atomic_h5(out) as h5:
        events = h5.create_dataset("t", (0,), np.float64, maxshape=(None,), chunks=(1 << 14,))
        for _ in range(64):
            n = events.shape[0]
            events.resize((n + 20_000,))
            events[n:] = np.arange(20_000)
    assert str(err.value) == f"{out}: cannot be written: No space left on device"
    assert sorted(os.listdir(full_disk)) == ["filler"]


def test_atomic_h5_writes_what_h5py_reads(tmp_path):
    out = tmp_path / "store.h5"
    with atomic_h5(out) as h5:
        h5.create_dataset(
            "images", data=np.arange(3 * 40 * 50, dtype=np.uint8).reshape(3, 40, 50), chunks=(1, 40, 50)
        )
        h5.attrs["format"] = "test"
    with h5py.File(out, "r") as h5:
        assert h5.attrs["format"] == "test"
        np.testing.assert_array_equal(
            h5["images"][2], np.arange(3 * 40 * 50, dtype=np.uint8).reshape(3, 40, 50)[2]
        )
    assert sorted(os.listdir(tmp_path)) == ["store.h5"]


def test_cli_turns_an_unwritable_os_error_into_one_line(monkeypatch, capsys, tmp_path):
    from einexus import tracking

    def refuse(artifact_root):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(tmp_path / "mlflow.db"))

    monkeypatch.setattr(tracking, "init_tracking", refuse)
    assert cli.main(["mlflow-init"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"einexus mlflow-init: error: {tmp_path / 'mlflow.db'}: No space left on device"

    def bug(artifact_root):
        raise FileNotFoundError(errno.ENOENT, "No such file or directory", "somewhere")

    monkeypatch.setattr(tracking, "init_tracking", bug)
    with pytest.raises(FileNotFoundError):  # not the machine refusing a write: the traceback is kept
        cli.main(["mlflow-init"])
