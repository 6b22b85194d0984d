"""MLflow: one run per Snakemake job, in an experiment named after the stage.

The database and every experiment are created once, in Snakemake's main process (``onstart``): a fresh
sqlite store migrated by parallel jobs crashes, and a parallel ``set_experiment`` can file runs under
Default. Jobs look their experiment up by name and pass its id; writes to a locked database are retried.

What ``mlflow ui`` needs to compare runs: each experiment has a description and is marked as classic model
development (MLflow 3 otherwise opens an experiment on its GenAI onboarding page). Each run is named after
its output, so that a name is unique and says the dataset, and carries ``dataset`` and ``preset`` params.
The runs of one stage share the names that its ablations are compared by (``SHARED_PARAMS``; ``none`` where
one does not apply). A rerun of the same output tags the runs it replaces (``einexus.superseded_by``, and
``einexus.current`` false), so that a comparison can leave them out: ``tags.einexus.current = 'true'``.
"""

from __future__ import annotations

import contextlib
import os
import random
import re
import signal
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any, TypeVar

from einexus.io import write_text_atomic
from einexus.names import PRESET_ENV_VAR

STAGES = ("data", "benchmark", "extractors", "lfd", "baselines", "matcher", "evaluate", "tables")
DESCRIPTIONS = {
    "data": "Synthetic or downloaded recordings, and their rectification into normalised sequences.",
    "benchmark": "The MVSEC-RPE and EC-RPE pairs, and LightGlue's training pairs.",
    "extractors": "The frozen image extractors E_I (trained here or official weights), and their outputs "
    "cached as distillation targets.",
    "lfd": "Local Feature Distillation: one run per event extractor E_E (student); compare the ablations by "
    "extractor, representation, dt_ms and losses.",
    "baselines": "The video-reconstruction baselines (E2VID+, HyperE2VID, FireNet): their training and "
    "reconstructions.",
    "matcher": "LightGlue trainings (f.s., f.t.) and the released matchers as evaluated.",
    "evaluate": "One run per evaluation (RPE, similarity, MMA/HE): compare by extractor, method, task, "
    "representation, dt_ms and infer_dt_ms.",
    "tables": "The tables and figures of the paper, each built from the runs its rows name.",
}
# the names a stage's runs are compared by in `mlflow ui`: every run of the stage has them
SHARED_PARAMS = {
    "lfd": ("extractor", "representation", "dt_ms", "losses", "weights_source"),
    "evaluate": ("extractor", "method", "task", "representation", "dt_ms", "infer_dt_ms"),
}
EXPERIMENT_KIND = {"mlflow.experimentKind": "custom_model_development"}
SUPERSEDED_TAG, CURRENT_TAG = "einexus.superseded_by", "einexus.current"
DATASETS = ("mvsec", "ec", "evimo2")  # evimo2: the synthetic depth-aware rig, named as its files are
DEFAULT_URI = "sqlite:///mlflow.db"
T = TypeVar("T")


def current_preset() -> str:
    """The preset of the Snakemake run that started this job (``EINEXUS_PRESET``), or ``none`` outside one."""
    return os.environ.get(PRESET_ENV_VAR, "none")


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
        tags = {**EXPERIMENT_KIND, "mlflow.note.content": DESCRIPTIONS.get(stage, stage)}
        for key, value in tags.items():
            client.set_experiment_tag(ids[stage], key, value)
    return ids


def dataset_of(output: str | Path) -> str:
    """The dataset an output belongs to, from its path (``data/rectified/ec/...``, ``table_ec_rpe``): mvsec,
    ec or evimo2 (the rig); outputs that name none (image extractors, reconstruction training, MVSEC's
    tables and figures) are MVSEC's."""
    path = Path(output)
    with contextlib.suppress(ValueError):  # the workflow's own outputs are relative to its directory
        path = path.resolve().relative_to(Path.cwd().resolve())
    tokens = re.split(r"[/_.\-]", str(path))
    found = [t for t in tokens if t in DATASETS]
    return found[0] if found else "mvsec"


def run_name_of(run_id_path: str | Path) -> str:
    """A run's name: its output, the path its ``<output>.run_id`` sidecar belongs to."""
    return str(run_id_path).removesuffix(".run_id")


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


def _supersede(client: Any, experiment_id: str, name: str, run_id: str) -> None:
    """Tag the earlier runs of the same output as replaced by ``run_id``; this one is the current one.

    An output whose path holds a quote cannot be named in MLflow's filter: its earlier runs stay untagged."""
    quoted = "'" not in name
    query = f"attributes.run_name = '{name}'"
    earlier = retry(client.search_runs, [experiment_id], filter_string=query) if quoted else []
    for run in earlier:
        if run.info.run_id != run_id and SUPERSEDED_TAG not in run.data.tags:
            retry(client.set_tag, run.info.run_id, SUPERSEDED_TAG, run_id)
            retry(client.set_tag, run.info.run_id, CURRENT_TAG, "false")
    retry(client.set_tag, run_id, CURRENT_TAG, "true")


@contextlib.contextmanager
def job_run(
    stage: str, name: str, params: dict, tags: dict[str, str], run_id_path: str | Path
) -> Iterator[JobRun]:
    """One MLflow run for one job: FINISHED with its id written beside the output, or FAILED.

    ``name`` (the job's short name) becomes the ``job`` param; the run is named after its output."""
    import mlflow

    client = mlflow.MlflowClient(tracking_uri=tracking_uri())
    exp = retry(client.get_experiment_by_name, stage)
    if exp is None:  # a job started outside Snakemake: this process is alone, so creating is safe
        experiment_id = retry(client.create_experiment, stage)
    else:
        experiment_id = exp.experiment_id
    run_name = run_name_of(run_id_path)
    run = retry(client.create_run, experiment_id, run_name=run_name, tags={"stage": stage, **tags})
    run_id = run.info.run_id
    handle = JobRun(client, run_id)
    shared = {key: "none" for key in SHARED_PARAMS.get(stage, ())}
    identity = {"job": name, "preset": current_preset()}  # a step's own `dataset` param wins over its path's
    with _terminate_as_exit():
        try:
            flat = {**shared, "dataset": dataset_of(run_name), **_flatten(params), **identity}
            flat.update({k: "none" for k, v in flat.items() if v == "None"})
            items = [mlflow.entities.Param(k, v) for k, v in flat.items()]
            for start in range(0, len(items), 100):
                retry(client.log_batch, run_id, params=items[start : start + 100])
            yield handle
        except BaseException:
            retry(client.set_terminated, run_id, "FAILED")
            raise
        retry(client.set_terminated, run_id, "FINISHED")
        _supersede(client, experiment_id, run_name, run_id)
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
