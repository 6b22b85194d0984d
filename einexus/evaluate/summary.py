"""One evaluation job's per-item table (pairs or frames) reduced to the one-row summary the tables read.

Columns (exact order, ``SUMMARY_COLUMNS[task]``): the descriptive ``COMMON_COLUMNS`` (empty where not
applicable), then the task's metrics:

* ``rpe``: ``rpe_inlier`` (mean inlier ratio after the cheirality check, over ok pairs; ``evaluate.pose``),
  ``rpe_ratio@{5,10,20}`` (fraction of *all* pairs with pose error within the threshold: a failed pair is a
  miss), ``rpe_auc@{5,10,20}`` (percent);
* ``similarity``: repeatability, VDD, VDA, MMA and MR are means over every frame where they are defined
  (both sides have keypoints; VDD/VDA also need a pair within ε), whatever the matching did afterwards: a
  frame whose homography failed still has comparable keypoints. The homography inlier ratio is a mean over
  ok frames, ``he_ratio@{3,5,10}`` over all frames (failures are misses), ``he_auc@{3,5,10}`` in percent.

AUCs follow ``count_failures`` (``metrics.error_auc``): ``False`` (the authors) drops failed items before
the curve, ``True`` keeps them as infinite errors. Whatever the per-item error column holds, a row whose
status is not ``ok`` counts as failed. A metric over no items (with ``False``, an AUC where every item
failed; any mean with nothing to average) is NaN, an empty cell, never 0: ``failures`` still says why.
"""

from __future__ import annotations

import math
from collections import Counter

import numpy as np
import pandas as pd

from einexus.errors import EinexusError
from einexus.metrics import error_auc, error_ratio

COMMON_COLUMNS = [
    "dataset",
    "task",
    "extractor",
    "method",
    "matcher",
    "representation",
    "train_dt_ms",
    "infer_dt_ms",
    "losses",
    "teacher_source",
    "student_source",
    "matcher_source",
    "run_id",
    "num_items",
    "num_ok",
    "failures",
    "count_failures",
]
RPE_THRESHOLDS_DEG = (5, 10, 20)
HE_THRESHOLDS_PX = (3, 5, 10)
SIMILARITY_MEANS = [
    "repeatability@1",
    "repeatability@3",
    "vdd@1",
    "vdd@3",
    "vda@1",
    "vda@3",
    "mma@1",
    "mma@3",
    "mr",
]
METRIC_COLUMNS = {
    "rpe": [
        "rpe_inlier",
        *(f"rpe_ratio@{t}" for t in RPE_THRESHOLDS_DEG),
        *(f"rpe_auc@{t}" for t in RPE_THRESHOLDS_DEG),
    ],
    "similarity": [
        *SIMILARITY_MEANS,
        "he_inlier",
        *(f"he_ratio@{t}" for t in HE_THRESHOLDS_PX),
        *(f"he_auc@{t}" for t in HE_THRESHOLDS_PX),
    ],
}
SUMMARY_COLUMNS = {task: COMMON_COLUMNS + cols for task, cols in METRIC_COLUMNS.items()}
DESCRIPTIVE = COMMON_COLUMNS[: COMMON_COLUMNS.index("run_id") + 1]


def failure_counts(status: pd.Series) -> str:
    """``"too_few_matches:3;no_keypoints:1"``: non-ok statuses, most frequent first (ties by name)."""
    counts = Counter(str(s) for s in status if s != "ok")
    return ";".join(f"{k}:{v}" for k, v in sorted(counts.items(), key=lambda kv: (-kv[1], kv[0])))


def _mean(values: pd.Series) -> float:
    v = pd.to_numeric(values, errors="coerce").to_numpy(dtype=np.float64)
    v = v[np.isfinite(v)]
    return float(v.mean()) if v.size else math.nan


def _errors(items: pd.DataFrame, column: str, ok: np.ndarray) -> np.ndarray:
    e = pd.to_numeric(items[column], errors="coerce").to_numpy(dtype=np.float64)
    return np.where(ok & np.isfinite(e), e, np.inf)


def item_errors(items: pd.DataFrame, column: str) -> np.ndarray:
    """The per-item errors that the AUCs are built from: a row whose status is not ``ok``, or whose error is
    not finite, is a failure (``inf``), which ``error_auc``'s ``count_failures`` then keeps or drops."""
    if not len(items):
        return np.zeros(0)
    return _errors(items, column, (items["status"].astype(str) == "ok").to_numpy())


def _text(value: object) -> str:
    return "" if value is None else str(value)


def summarize(items: pd.DataFrame, task: str, meta: dict, count_failures: bool) -> pd.DataFrame:
    """The one-row summary (module docstring) of per-item rows with a ``status`` column.

    ``meta`` holds the descriptive columns (``dataset``, ``extractor``, ``method``, ... ``run_id``); a
    missing or ``None`` entry is left empty.
    """
    if task not in METRIC_COLUMNS:
        raise EinexusError(f"unknown evaluation task {task!r}; expected one of {', '.join(METRIC_COLUMNS)}")
    status = items["status"].astype(str) if len(items) else pd.Series([], dtype=str)
    ok = (status == "ok").to_numpy()
    row: dict = {c: _text(meta.get(c)) for c in DESCRIPTIVE}
    row["task"] = task
    row.update(
        num_items=len(items),
        num_ok=int(ok.sum()),
        failures=failure_counts(status),
        count_failures=bool(count_failures),
    )
    okrows = items[ok] if len(items) else items
    if task == "rpe":
        errors = item_errors(items, "pose_error")
        row["rpe_inlier"] = _mean(okrows["inlier_ratio"]) if len(okrows) else math.nan
        for t in RPE_THRESHOLDS_DEG:
            row[f"rpe_ratio@{t}"] = error_ratio(errors, t, count_failures=True)
        aucs = error_auc(errors, RPE_THRESHOLDS_DEG, count_failures=count_failures)
        for t, auc in zip(RPE_THRESHOLDS_DEG, aucs, strict=True):
            row[f"rpe_auc@{t}"] = 100.0 * auc
    else:
        errors = item_errors(items, "he_error")
        for c in SIMILARITY_MEANS:
            row[c] = _mean(items[c]) if len(items) else math.nan
        row["he_inlier"] = _mean(okrows["he_inlier"]) if len(okrows) else math.nan
        for t in HE_THRESHOLDS_PX:
            row[f"he_ratio@{t}"] = error_ratio(errors, t, count_failures=True)
        aucs = error_auc(errors, HE_THRESHOLDS_PX, count_failures=count_failures)
        for t, auc in zip(HE_THRESHOLDS_PX, aucs, strict=True):
            row[f"he_auc@{t}"] = 100.0 * auc
    return pd.DataFrame([row], columns=SUMMARY_COLUMNS[task])


def summary_metrics(summary: pd.DataFrame) -> dict[str, float]:
    """The summary's finite numbers (counts and metrics), for ``JobRun.log_metrics`` (which renames ``@``)."""
    row = summary.iloc[0]
    task = str(row["task"])
    out = {"num_items": float(row["num_items"]), "num_ok": float(row["num_ok"])}
    for c in METRIC_COLUMNS[task]:
        v = float(row[c])
        if math.isfinite(v):
            out[c] = v
    return out
