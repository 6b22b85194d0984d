"""MLflow tracking against a throw-away sqlite store (one store for the module: creating it takes seconds)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import mlflow
import pytest

from einexus import tracking


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    """MLFLOW_TRACKING_URI -> a fresh sqlite file; experiments for two stages created once."""
    root = tmp_path_factory.mktemp("mlflow")
    previous = mlflow.get_tracking_uri()
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{root / 'mlflow.db'}")
        mp.chdir(root)  # anything MLflow writes relative to the working directory stays in tmp
        ids = tracking.init_tracking(root / "artifacts", stages=("data", "benchmark"))
        yield root, ids
    mlflow.set_tracking_uri(previous)  # init_tracking sets the process-wide URI


def client() -> mlflow.MlflowClient:
    return mlflow.MlflowClient(tracking_uri=tracking.tracking_uri())


def test_init_tracking_creates_experiments_once(store):
    root, ids = store
    assert tracking.tracking_uri() == f"sqlite:///{root / 'mlflow.db'}"
    assert set(ids) == {"data", "benchmark"} and ids["data"] != ids["benchmark"]
    again = tracking.init_tracking(root / "artifacts", stages=("data", "benchmark"))
    assert again == ids
    c = client()
    for stage, exp_id in ids.items():
        exp = c.get_experiment_by_name(stage)
        assert exp.experiment_id == exp_id
        assert exp.artifact_location == (root / "artifacts" / stage).resolve().as_uri()
    names = [e.name for e in c.search_experiments()]
    assert names.count("data") == 1 and names.count("benchmark") == 1


def test_job_run_finished_writes_run_id_and_logs(store):
    root, ids = store
    run_id_path = root / "out" / "pairs.run_id"
    params = {"seed": 3, "pairs": {"num_pairs": 10, "overlap": {"min": 0.4}}}
    with tracking.job_run("benchmark", "pairs", params, {"preset": "unit"}, run_id_path) as run:
        assert not run_id_path.exists()  # written only once the run has finished
        run.log_series("overlap", [0.5, 0.25, 0.75] * 400)  # 1200 values: two batches
        run.log_metrics({"num_pairs": 10, "mean": 0.5}, step=2)
    assert run_id_path.read_text() == run.run_id + "\n"
    assert [p.name for p in run_id_path.parent.iterdir()] == ["pairs.run_id"]  # no temporary file left
    r = client().get_run(run.run_id)
    assert r.info.status == "FINISHED"
    assert r.info.experiment_id == ids["benchmark"]
    assert r.info.run_name == str(root / "out" / "pairs")  # the output: unique, and it names the dataset
    assert r.data.tags["stage"] == "benchmark" and r.data.tags["preset"] == "unit"
    identity = {"job": "pairs", "dataset": "mvsec", "preset": "none"}  # no preset outside a Snakemake run
    assert r.data.params == {"seed": "3", "pairs.num_pairs": "10", "pairs.overlap.min": "0.4", **identity}
    assert r.data.metrics["num_pairs"] == 10.0
    history = sorted(client().get_metric_history(run.run_id, "overlap"), key=lambda m: m.step)
    assert [m.step for m in history] == list(range(1200))
    assert [m.value for m in history] == [0.5, 0.25, 0.75] * 400


def test_job_run_failure_marks_failed_and_writes_no_run_id(store):
    root, ids = store
    run_id_path = root / "failed" / "out.run_id"
    seen: dict[str, str] = {}
    with pytest.raises(ValueError, match="boom"):
        # "lfd" has no experiment yet: a job started outside Snakemake creates it
        with tracking.job_run("lfd", "broken", {}, {}, run_id_path) as run:
            seen["run_id"] = run.run_id
            raise ValueError("boom")
    assert not Path(run_id_path).exists()
    r = client().get_run(seen["run_id"])
    assert r.info.status == "FAILED"
    assert client().get_experiment_by_name("lfd").experiment_id == r.info.experiment_id
    assert r.info.experiment_id not in ids.values()


def test_a_job_stopped_by_sigterm_marks_its_run_failed(store):
    """Snakemake stops jobs with SIGTERM: the run must end FAILED, not stay RUNNING, and write no run id."""
    root, _ = store
    started, run_id_path = root / "started.txt", root / "terminated" / "out.run_id"
    script = (
        "import sys, time\n"
        "from einexus import tracking\n"
        f"with tracking.job_run('data', 'sleeper', {{}}, {{}}, {str(run_id_path)!r}) as run:\n"
        f"    open({str(started)!r}, 'w').write(run.run_id)\n"
        "    time.sleep(60)\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", script], env=os.environ.copy())
    deadline = time.monotonic() + 60
    while not started.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.1)
    time.sleep(0.2)  # the run id is written; let the file close
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=60) == 128 + signal.SIGTERM
    r = client().get_run(started.read_text())
    assert r.info.status == "FAILED" and not run_id_path.exists()


def test_retry_only_on_lock_errors(monkeypatch):
    monkeypatch.setattr(tracking.time, "sleep", lambda s: None)
    calls = []

    def flaky():
        calls.append(1)
        if len(calls) < 3:
            raise RuntimeError("(sqlite3.OperationalError) database is locked")
        return "ok"

    assert tracking.retry(flaky) == "ok" and len(calls) == 3

    def broken():
        calls.append(1)
        raise RuntimeError("no such table")

    calls.clear()
    with pytest.raises(RuntimeError, match="no such table"):
        tracking.retry(broken)
    assert len(calls) == 1

    def always_busy():
        calls.append(1)
        raise RuntimeError("database is busy")

    calls.clear()
    with pytest.raises(RuntimeError, match="busy"):
        tracking.retry(always_busy, attempts=4)
    assert len(calls) == 4  # gives up after the last attempt and re-raises


def test_experiments_open_on_their_runs_table_and_say_what_they_hold(store):
    """MLflow 3 opens an experiment without a kind on its GenAI onboarding page, not on the runs."""
    _, ids = store
    for stage, exp_id in ids.items():
        tags = client().get_experiment(exp_id).tags
        assert tags["mlflow.experimentKind"] == "custom_model_development"
        assert tags["mlflow.note.content"] == tracking.DESCRIPTIONS[stage]


def test_a_rerun_of_the_same_output_marks_the_run_it_replaces(store):
    root, _ = store
    out = root / "results" / "eval" / "ec" / "rpe.csv.run_id"
    with tracking.job_run("benchmark", "ec_rpe", {}, {}, out) as first:
        pass
    with tracking.job_run("benchmark", "ec_rpe", {}, {}, out) as second:
        pass
    old, new = client().get_run(first.run_id), client().get_run(second.run_id)
    assert old.info.run_name == new.info.run_name == str(out).removesuffix(".run_id")
    assert (
        old.data.tags["einexus.superseded_by"] == second.run_id
        and old.data.tags["einexus.current"] == "false"
    )
    assert new.data.tags["einexus.current"] == "true" and "einexus.superseded_by" not in new.data.tags
    assert new.data.params["dataset"] == "ec" and new.data.params["job"] == "ec_rpe"


def test_a_stages_compared_names_are_on_every_run_none_where_they_do_not_apply(tmp_path, monkeypatch):
    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{tmp_path / 'mlflow.db'}")
    monkeypatch.chdir(tmp_path)
    previous = mlflow.get_tracking_uri()
    tracking.init_tracking(tmp_path / "artifacts", stages=("evaluate",))
    try:
        with tracking.job_run(
            "evaluate", "inference_time", {"task": "timing", "k": None}, {}, "t.run_id"
        ) as run:
            pass
    finally:
        mlflow.set_tracking_uri(previous)
    params = (
        mlflow.MlflowClient(tracking_uri=f"sqlite:///{tmp_path / 'mlflow.db'}")
        .get_run(run.run_id)
        .data.params
    )
    assert params["task"] == "timing" and params["k"] == "none"
    assert {key: params[key] for key in ("representation", "dt_ms", "infer_dt_ms")} == dict.fromkeys(
        ("representation", "dt_ms", "infer_dt_ms"), "none"
    )
