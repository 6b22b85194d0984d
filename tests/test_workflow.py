"""The real Snakemake DAG on the smoke preset: outputs, MLflow runs, determinism, lint and bad config."""

from __future__ import annotations

import sqlite3
import subprocess
import sys

import numpy as np
import pandas as pd
from conftest import ROOT, run_snakemake, smoke_workdir

from einexus.benchmark import POSE_COLUMNS, read_pairs
from einexus.geometry import is_rotation


def test_pairs_file(smoke_run):
    pairs = read_pairs(smoke_run / "data/benchmarks/mvsec_rpe.csv")
    assert len(pairs) == 20  # the smoke preset's num_pairs
    assert pairs["overlap"].between(0.4, 0.8, inclusive="neither").all()
    assert (pairs["view1"] >= pairs["view0"]).all() and (pairs["view1"] - pairs["view0"] < 60).all()
    for T in pairs[POSE_COLUMNS].to_numpy().reshape(-1, 4, 4):
        assert is_rotation(T[:3, :3])
    header = [
        line
        for line in (smoke_run / "data/benchmarks/mvsec_rpe.csv").read_text().splitlines()
        if line.startswith("#")
    ]
    assert any("config_hash" in line for line in header) and any("seed" in line for line in header)
    train = pd.read_csv(smoke_run / "data/benchmarks/mvsec_train_pairs.csv", comment="#")
    assert len(train) > 0 and set(train["sequence"]) == {"indoor_flying1"}
    assert (smoke_run / "results/figure_benchmark_pairs.png").stat().st_size > 10_000


def test_mlflow_runs_recorded(smoke_run):
    run_ids = sorted(p.read_text().strip() for p in smoke_run.rglob("*.run_id"))
    assert len(run_ids) == 6  # calibration, 2 syntheses, 2 rectifications, benchmark
    with sqlite3.connect(smoke_run / "mlflow.db") as db:
        rows = db.execute(
            "select r.run_uuid, r.status, e.name from runs r join experiments e using (experiment_id)"
        ).fetchall()
        metric = db.execute(
            "select value from metrics where key = 'num_pairs' and run_uuid = ?",
            ((smoke_run / "data/benchmarks/mvsec_rpe.csv.run_id").read_text().strip(),),
        ).fetchone()
    by_id = {r[0]: r for r in rows}
    assert all(by_id[i][1] == "FINISHED" for i in run_ids)
    assert {by_id[i][2] for i in run_ids} == {"data", "benchmark"}
    assert metric == (20.0,)


def test_same_config_gives_identical_pairs(smoke_run, tmp_path):
    other = smoke_workdir(tmp_path / "again")
    proc = run_snakemake(other, "data/benchmarks/mvsec_rpe.csv", cores=1)
    assert proc.returncode == 0, proc.stderr[-4000:]
    for rel in ("data/benchmarks/mvsec_rpe.csv", "data/benchmarks/mvsec_train_pairs.csv"):
        assert (other / rel).read_bytes() == (smoke_run / rel).read_bytes(), rel


def test_bad_config_value_is_one_line(tmp_path):
    work = smoke_workdir(tmp_path)
    proc = run_snakemake(work, "data/benchmarks/mvsec_rpe.csv", flags=("-n",), config=("seed=-1",))
    assert proc.returncode != 0
    errors = [line for line in proc.stderr.splitlines() if "einexus" in line]
    assert errors == ["einexus: config: config key 'seed' is invalid: -1 is less than the minimum of 0"]
    assert not (work / "data").exists()


def test_lint_flags_only_missing_software_environments():
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "snakemake",
            "--lint",
            "--snakefile",
            str(ROOT / "Snakefile"),
            "--directory",
            str(ROOT),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    lints = [
        line.strip()
        for line in proc.stdout.splitlines() + proc.stderr.splitlines()
        if line.strip().startswith("* ")
    ]
    assert lints, "snakemake --lint printed no lint at all: has its output format changed?"
    assert set(lints) == {"* Specify a conda environment or container for each rule.:"}


def test_rectified_sequence_reads_back(smoke_run):
    from einexus.data.sequence import Sequence

    with Sequence.open(smoke_run / "data/rectified/mvsec/indoor_flying4.h5") as seq:
        assert seq.width == 96 and seq.height == 72
        t = seq.image_t[len(seq.image_t) // 2]
        window = seq.events_between(t - 0.4, t)
        assert len(window) > 1000
        assert window.t.min() >= t - 0.4 and window.t.max() < t
        assert set(np.unique(window.p)) <= {-1, 1}
        assert window.x.min() >= 0 and window.x.max() <= seq.width - 1
