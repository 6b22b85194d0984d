"""MLflow: one run per Snakemake job, in an experiment named after the stage.

The database and every experiment are created once, in Snakemake's main process (``onstart``): a fresh
sqlite store migrated by parallel jobs crashes, and a parallel ``set_experiment`` can file runs under
Default. Jobs look their experiment up by name and pass its id; writes to a locked database are retried.
"""

from __future__ import annotations

import contextlib
import os
import random
import signal
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any, TypeVar

from einexus.io import write_text_atomic

STAGES = ("data", "benchmark", "extractors", "lfd", "baselines", "matcher", "evaluate", "tables")
DEFAULT_URI = "sqlite:///mlflow.db"
T = TypeVar("T")


def tracking_uri() -> str:
    return os.environ.get("MLFLOW_TRACKING_URI", DEFAULT_URI)


def retry(fn: Callable[..., T], *args: Any, attempts: int = 12, **kwargs: Any) -> T:
    """Call ``fn``, retrying with jittered back-off while the store reports a lock or a busy connection."""
    delay = 0.2
    for attempt in range(attempts):
        try:
            return fn(*args, **kwargs)
        except Exception as err:  # MLflow wraps sqlite's OperationalError in several exception types
            text = str(err).lower()
            if attempt == attempts - 1 or not ("locked" in text or "busy" in text):
                raise
            time.sleep(delay * (1 + random.random()))
            delay = min(delay * 2, 10.0)
    raise AssertionError("unreachable")


def recorded_run(run_id: str, path: str | Path, client: Any = None) -> Any:
    """The MLflow run ``run_id`` that ``path`` names; one-line DataError if the store lacks it."""
    import mlflow
    from mlflow.exceptions import MlflowException

    from einexus.errors import DataError

    client = client or mlflow.MlflowClient(tracking_uri=tracking_uri())
    try:
        return retry(client.get_run, run_id)
    except MlflowException as err:
        if err.error_code == "RESOURCE_DOES_NOT_EXIST":
            raise DataError(path, f"run_id {run_id} is not in the MLflow store {tracking_uri()}") from None
        first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise DataError(path, f"cannot look up MLflow run {run_id}: {first}") from None


def init_tracking(artifact_root: str | Path, stages: tuple[str, ...] = STAGES) -> dict[str, str]:
    """Create the store and one experiment per stage (main process only); returns name -> id."""
    import mlflow

    mlflow.set_tracking_uri(tracking_uri())
    client = mlflow.MlflowClient()
    root = Path(artifact_root).resolve()
    ids = {}
    for stage in stages:
        exp = client.get_experiment_by_name(stage)
        if exp is None:
            ids[stage] = client.create_experiment(stage, artifact_location=(root / stage).as_uri())
        else:
            ids[stage] = exp.experiment_id
    return ids


def _flatten(params: dict, prefix: str = "") -> dict[str, str]:
    out = {}
    for key, value in params.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(_flatten(value, f"{name}."))
        else:
            out[name] = str(value)[:6000]
    return out


def metric_key(name: str) -> str:
    """MLflow's name for a metric: the paper's ``x@k`` columns become ``x_at_k`` (MLflow refuses '@')."""
    return name.replace("@", "_at_")


class JobRun:
    """A handle on the active run that retries every write; metric names go through ``metric_key``."""

    def __init__(self, client: Any, run_id: str):
        self._client = client
        self.run_id = run_id

    def log_metrics(self, metrics: dict[str, float], step: int = 0) -> None:
        import mlflow.entities

        now = int(time.time() * 1000)
        batch = [mlflow.entities.Metric(metric_key(k), float(v), now, step) for k, v in metrics.items()]
        retry(self._client.log_batch, self.run_id, metrics=batch)

    def log_steps(self, rows: Iterable[tuple[int, dict[str, float]]]) -> None:
        """Many steps' metrics in a few writes, so that a training loop does not pay one write per step."""
        import mlflow.entities

        now = int(time.time() * 1000)
        batch = [
            mlflow.entities.Metric(metric_key(k), float(v), now, step)
            for step, row in rows
            for k, v in row.items()
        ]
        for start in range(0, len(batch), 1000):
            retry(self._client.log_batch, self.run_id, metrics=batch[start : start + 1000])

    def log_series(self, key: str, values: Iterable[float]) -> None:
        """A whole curve in batches, one step per value (a distribution, a loss curve)."""
        import mlflow.entities

        now = int(time.time() * 1000)
        batch = [mlflow.entities.Metric(metric_key(key), float(v), now, k) for k, v in enumerate(values)]
        for start in range(0, len(batch), 1000):
            retry(self._client.log_batch, self.run_id, metrics=batch[start : start + 1000])

    def log_artifact(self, path: str | Path, subdir: str | None = None) -> None:
        retry(self._client.log_artifact, self.run_id, str(path), subdir)


@contextlib.contextmanager
def job_run(
    stage: str, name: str, params: dict, tags: dict[str, str], run_id_path: str | Path
) -> Iterator[JobRun]:
    """One MLflow run for one job: FINISHED with its id written beside the output, or FAILED."""
    import mlflow

    client = mlflow.MlflowClient(tracking_uri=tracking_uri())
    exp = retry(client.get_experiment_by_name, stage)
    if exp is None:  # a job started outside Snakemake: this process is alone, so creating is safe
        experiment_id = retry(client.create_experiment, stage)
    else:
        experiment_id = exp.experiment_id
    run = retry(client.create_run, experiment_id, run_name=name, tags={"stage": stage, **tags})
    run_id = run.info.run_id
    handle = JobRun(client, run_id)
    with _terminate_as_exit():
        try:
            flat = _flatten(params)
            items = [mlflow.entities.Param(k, v) for k, v in flat.items()]
            for start in range(0, len(items), 100):
                retry(client.log_batch, run_id, params=items[start : start + 100])
            yield handle
        except BaseException:
            retry(client.set_terminated, run_id, "FAILED")
            raise
        retry(client.set_terminated, run_id, "FINISHED")
        write_text_atomic(run_id_path, run_id + "\n")


@contextlib.contextmanager
def _terminate_as_exit() -> Iterator[None]:
    """Turn SIGTERM into ``SystemExit`` while a run is open, so that it is marked FAILED, not left RUNNING.

    Snakemake stops its jobs with SIGTERM (Ctrl-C, a failed sibling job, a cluster's time limit); Python's
    default is to die without unwinding. Only the main thread may set a handler; SIGKILL cannot be caught.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def stop(signum: int, frame: object) -> None:
        raise SystemExit(128 + signum)

    previous = signal.signal(signal.SIGTERM, stop)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)
