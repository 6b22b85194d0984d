"""Evaluation summaries: one-row CSVs, each naming the MLflow run that recorded its numbers.

A table may only show numbers that an evaluation run recorded, so every summary is checked against the
tracking store before it is used: its ``run_id`` must exist, be FINISHED, and have logged every finite
number of the summary (``num_items``, ``num_ok`` and the task's metrics) as a metric of the same name
(``metric_key``) and value (1e-6 relative). Anything else is a one-line ``DataError(path, problem)``.

The summaries are those of ``einexus.evaluate.summary``: ``failures`` is text (``"too_few_matches:3;..."``,
the non-ok statuses by count), so the number of failed items is ``num_items - num_ok``; ``count_failures``
is the AUC policy (True/False), kept as text.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from einexus.errors import DataError
from einexus.evaluate.summary import COMMON_COLUMNS, METRIC_COLUMNS
from einexus.names import EXTRACTORS
from einexus.tracking import metric_key, recorded_run, tracking_uri

# the summary contract is the evaluation's own (``evaluate.summary``); read here, never restated
BASE_COLUMNS = tuple(COMMON_COLUMNS)
TASK_METRICS: dict[str, tuple[str, ...]] = {task: tuple(cols) for task, cols in METRIC_COLUMNS.items()}
COUNT_COLUMNS = ("num_items", "num_ok")  # integers, logged as metrics too
DT_COLUMNS = ("train_dt_ms", "infer_dt_ms")  # numbers, not cross-checked (they are run parameters)
REL_TOL = 1e-6


@dataclass(frozen=True)
class Summary:
    """One evaluation summary: its identifying text, its counts and its metrics (NaN where empty)."""

    path: Path
    dataset: str
    task: str
    extractor: str
    method: str
    matcher: str
    representation: str
    losses: str
    teacher_source: str
    student_source: str
    matcher_source: str  # a trained matcher's weights; empty for MNN
    run_id: str
    failures: str  # the failure kinds with their counts, e.g. "too_few_matches:3;no_keypoints:1"
    count_failures: str
    train_dt_ms: float | None
    infer_dt_ms: float | None
    num_items: int
    num_ok: int
    metrics: dict[str, float] = field(default_factory=dict)

    @property
    def num_failed(self) -> int:
        return self.num_items - self.num_ok

    def recorded(self) -> dict[str, float]:
        """Every number that the evaluation run must have logged: the counts and the finite metrics."""
        out = {c: float(getattr(self, c)) for c in COUNT_COLUMNS}
        out.update({k: v for k, v in self.metrics.items() if math.isfinite(v)})
        return out


def _rows(path: Path) -> tuple[list[str], list[list[str]]]:
    """Header and data rows; leading '#' provenance lines are skipped (as ``write_pairs`` writes them)."""
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise DataError(path, "no such summary file") from None
    except (OSError, UnicodeDecodeError) as err:
        raise DataError(path, f"cannot read summary: {err}") from None
    lines = text.splitlines()
    while lines and lines[0].startswith("#"):
        lines.pop(0)
    try:
        rows = [r for r in csv.reader(io.StringIO("\n".join(lines))) if r]
    except csv.Error as err:
        raise DataError(path, f"not a CSV file: {err}") from None
    if not rows:
        raise DataError(path, "empty summary (no header)")
    return [c.strip() for c in rows[0]], rows[1:]


def _number(path: Path, column: str, text: str, *, integer: bool = False) -> float | None:
    text = text.strip()
    if text == "":
        return None
    try:
        value = float(text)
    except ValueError:
        raise DataError(path, f"column '{column}' is not a number: {text!r}") from None
    if integer and not (value.is_integer() and value >= 0):
        raise DataError(path, f"column '{column}' is not a count: {text!r}")
    return value


def read_summary(path: str | Path) -> Summary:
    """Read and validate one summary file (columns, one row, known task and extractor, numbers)."""
    path = Path(path)
    header, data = _rows(path)
    missing = [c for c in BASE_COLUMNS if c not in header]
    if missing:
        names = ", ".join(f"'{c}'" for c in missing)
        raise DataError(path, f"missing column{'s' if len(missing) > 1 else ''} {names}")
    if len(set(header)) != len(header):
        raise DataError(path, "duplicate column names")
    if len(data) != 1:
        raise DataError(path, f"expected one data row, found {len(data)}")
    if len(data[0]) != len(header):
        raise DataError(path, f"the row has {len(data[0])} fields for {len(header)} columns")
    row = {c: v.strip() for c, v in zip(header, data[0], strict=True)}
    task = row["task"]
    if task not in TASK_METRICS:
        raise DataError(path, f"unknown task {task!r}; expected one of {', '.join(TASK_METRICS)}")
    missing = [c for c in TASK_METRICS[task] if c not in row]
    if missing:
        raise DataError(path, f"task '{task}' summary lacks column '{missing[0]}'")
    if row["extractor"] not in EXTRACTORS:
        known = ", ".join(EXTRACTORS)
        raise DataError(path, f"unknown extractor {row['extractor']!r}; expected one of {known}")
    for column in ("dataset", "method", "run_id"):
        if not row[column]:
            raise DataError(path, f"column '{column}' is empty")
    counts = {}
    for column in COUNT_COLUMNS:
        value = _number(path, column, row[column], integer=True)
        if value is None:
            raise DataError(path, f"column '{column}' is empty")
        counts[column] = int(value)
    if counts["num_ok"] > counts["num_items"]:
        raise DataError(path, f"num_ok {counts['num_ok']} exceeds num_items {counts['num_items']}")
    metrics = {}
    for column in TASK_METRICS[task]:
        value = _number(path, column, row[column])
        metrics[column] = math.nan if value is None else value
    dts = {c: _number(path, c, row[c]) for c in DT_COLUMNS}
    text = {
        c: row[c]
        for c in BASE_COLUMNS
        if c not in COUNT_COLUMNS and c not in DT_COLUMNS and c not in ("dataset", "task")
    }
    return Summary(path=path, dataset=row["dataset"], task=task, metrics=metrics, **text, **dts, **counts)


def _client() -> Any:
    import mlflow

    return mlflow.MlflowClient(tracking_uri=tracking_uri())


def _same(a: float, b: float) -> bool:
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)
    return math.isclose(a, b, rel_tol=REL_TOL, abs_tol=1e-12)


def check_recorded(summary: Summary, client: Any = None) -> None:
    """One-line DataError unless ``summary.run_id`` is a FINISHED run that logged the summary's numbers."""
    path, run_id = summary.path, summary.run_id
    run = recorded_run(run_id, path, client)
    if run.info.status != "FINISHED":
        raise DataError(path, f"MLflow run {run_id} is {run.info.status}, not FINISHED")
    logged = run.data.metrics
    for column, value in summary.recorded().items():
        key = metric_key(column)
        if key not in logged:
            raise DataError(path, f"MLflow run {run_id} logged no metric '{key}' (column '{column}')")
        if not _same(value, float(logged[key])):
            raise DataError(
                path, f"'{column}' = {value!r} but MLflow run {run_id} logged '{key}' = {logged[key]!r}"
            )


def load_summaries(paths: Sequence[str | Path], task: str | None = None) -> list[Summary]:
    """Read, validate and cross-check every summary; all must share one dataset (and ``task``, if given)."""
    if not paths:
        raise DataError("<summaries>", "no evaluation summaries given")
    client = _client()
    out: list[Summary] = []
    for p in paths:
        s = read_summary(p)
        if task is not None and s.task != task:
            raise DataError(s.path, f"task is '{s.task}', this table needs '{task}' summaries")
        if out and s.dataset != out[0].dataset:
            raise DataError(s.path, f"dataset '{s.dataset}' differs from '{out[0].dataset}' of {out[0].path}")
        check_recorded(s, client)
        out.append(s)
    return out
