"""MLflow under load: parallel jobs log to one sqlite store through einexus.tracking, one of them crashing.

Every run must be recorded, end FINISHED or FAILED (none stuck RUNNING), and keep every metric it logged.
A job killed by SIGKILL cannot mark its run: that run stays RUNNING (docs/reliability.md).
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import sqlite3
from collections import Counter
from pathlib import Path

import mlflow
import pytest

from einexus import tracking

WORKERS = 4
RUNS = 5
KEYS = 50  # scalar metrics at step 0, plus two curves of STEPS steps
STEPS = 75
PER_RUN = KEYS + 2 * STEPS
CRASH = (0, 2)  # (worker, run) that raises inside its job


def _job(worker: int, run: int, out: Path) -> None:
    name = f"load {worker}-{run}"
    with tracking.job_run(
        "lfd", name, {"worker": worker, "run": run}, {"load": "1"}, out / f"{name}.run_id"
    ) as r:
        r.log_metrics({f"m{k}": worker * 1000 + k for k in range(KEYS)})
        r.log_steps((s, {"loss": 1.0 / (s + 1), "mma@3": s / STEPS}) for s in range(STEPS))
        if (worker, run) == CRASH:
            raise RuntimeError("crash on purpose")


def _worker(worker: int, uri: str, out: str) -> None:
    os.environ["MLFLOW_TRACKING_URI"] = uri
    for run in range(RUNS):
        try:
            _job(worker, run, Path(out))
        except RuntimeError:
            pass  # the crash was meant; the job's run is FAILED and the worker goes on


def _killed(uri: str, out: str) -> None:
    os.environ["MLFLOW_TRACKING_URI"] = uri
    with tracking.job_run("lfd", "killed", {}, {"load": "1"}, Path(out) / "killed.run_id") as r:
        r.log_metrics({"before_kill": 1.0})
        os.kill(os.getpid(), signal.SIGKILL)


@pytest.fixture
def store(tmp_path) -> str:
    """A sqlite store with the experiments made first, as ``einexus mlflow-init`` makes them."""
    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    previous = mlflow.get_tracking_uri()
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("MLFLOW_TRACKING_URI", uri)
        tracking.init_tracking(tmp_path / "artifacts", stages=("lfd",))
    mlflow.set_tracking_uri(previous)
    return uri


def _runs(uri: str) -> list:
    client = mlflow.MlflowClient(tracking_uri=uri)
    exp = client.get_experiment_by_name("lfd")
    return client.search_runs([exp.experiment_id], max_results=1000)


def _metric_rows(db: Path) -> Counter:
    """Metric values stored per run id, read from the store's own table (one query, not one per key)."""
    with sqlite3.connect(db) as con:
        return Counter(
            dict(con.execute("SELECT run_uuid, COUNT(*) FROM metrics GROUP BY run_uuid").fetchall())
        )


def test_parallel_jobs_lose_nothing(store, tmp_path):
    ctx = multiprocessing.get_context("spawn")  # a fresh interpreter per job, as Snakemake starts them
    procs = [ctx.Process(target=_worker, args=(w, store, str(tmp_path))) for w in range(WORKERS)]
    for p in procs:
        p.start()
    for p in procs:
        p.join(timeout=600)
    assert [p.exitcode for p in procs] == [0] * WORKERS

    runs = _runs(store)
    names = Counter(r.data.params["job"] for r in runs)  # the run names are the outputs' paths
    status = Counter(r.info.status for r in runs)
    expected = {f"load {w}-{r}" for w in range(WORKERS) for r in range(RUNS)}
    stored = _metric_rows(tmp_path / "mlflow.db")
    short = [r.data.params["job"] for r in runs if stored[r.info.run_id] != PER_RUN]
    counts = {
        "expected": len(expected),
        "recorded": len(runs),
        "FINISHED": status["FINISHED"],
        "FAILED": status["FAILED"],
        "RUNNING": status["RUNNING"],
        "lost": len(expected - set(names)),
        "duplicated": sum(n - 1 for n in names.values()),
        "metrics expected": len(expected) * PER_RUN,
        "metrics recorded": sum(stored.values()),
        "runs missing metrics": len(short),
    }
    print("\nMLflow load:", ", ".join(f"{k} {v}" for k, v in counts.items()))
    assert counts["recorded"] == counts["expected"] == WORKERS * RUNS
    assert counts["lost"] == 0 and counts["duplicated"] == 0 and counts["RUNNING"] == 0
    assert counts["FINISHED"] == WORKERS * RUNS - 1 and counts["FAILED"] == 1
    assert [r.data.params["job"] for r in runs if r.info.status == "FAILED"] == ["load {}-{}".format(*CRASH)]
    assert counts["metrics recorded"] == counts["metrics expected"] and not short, short
    # each finished job wrote its run id beside its output; the crashed one did not
    finished = {r.data.params["job"]: r.info.run_id for r in runs if r.info.status == "FINISHED"}
    written = {p.name.removesuffix(".run_id"): p.read_text().strip() for p in tmp_path.glob("*.run_id")}
    assert written == finished


def test_a_killed_job_leaves_its_run_running(store, tmp_path):
    """Known limitation: SIGKILL skips ``job_run``'s FAILED mark, and nothing sweeps such runs later."""
    p = multiprocessing.get_context("spawn").Process(target=_killed, args=(store, str(tmp_path)))
    p.start()
    p.join(timeout=300)
    assert p.exitcode == -signal.SIGKILL
    (run,) = _runs(store)
    print(f"\nkilled job: run {run.info.run_id} is {run.info.status}")
    assert run.info.status == "RUNNING" and run.data.metrics == {"before_kill": 1.0}
    assert not (tmp_path / "killed.run_id").exists()
