"""Fig. 6: Repeatability@1 and VDA@1 of the student against the inference window Δt, one line per
training window, with the paper's curves dashed in the same colours."""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import pandas as pd  # noqa: E402
from matplotlib.ticker import FixedLocator, NullLocator  # noqa: E402

from einexus.errors import DataError  # noqa: E402
from einexus.io import atomic_path  # noqa: E402
from einexus.report.reference import PAPER_ABLATION_EXTRACTOR, load_reference  # noqa: E402
from einexus.report.summaries import Summary  # noqa: E402
from einexus.report.tables import (  # noqa: E402
    PAPER_SUFFIX,
    check_unique,
    extractor_name,
    is_baseline,
    method_rank,
    modality,
)

METRICS = ("repeatability@1", "vda@1")
AXIS_LABELS = {"repeatability@1": "Repeatability@1", "vda@1": "VDA@1 (degrees)"}
X_TICKS_MS = (50, 100, 200, 400, 800)


def temporal_label(s: Summary) -> str:
    """The figure's name of a curve: 'Ours (SuperPoint)'; a SuperPoint baseline by its own name."""
    if modality(s.method) == "intra" and s.extractor == PAPER_ABLATION_EXTRACTOR:
        return s.method
    return f"{s.method} ({extractor_name(s)})"


def _dt(value: float | None) -> float | None:
    return (
        None if value is None or (isinstance(value, float) and math.isnan(value)) else round(float(value), 6)
    )


def _key(label: str, train: float | None, infer: float | None) -> tuple:
    return (label.strip().casefold(), _dt(train), _dt(infer))


def _is_baseline(s: Summary) -> bool:
    """A reconstruction baseline's summary: it reads no event window, so it is a flat line."""
    return is_baseline(s.method) and s.infer_dt_ms is None


def temporal_table(summaries: list[Summary]) -> pd.DataFrame:
    """Rows (method, train_dt_ms, infer_dt_ms, repeatability@1, its paper value, vda@1, its paper value,
    run_id), ordered by method, training Δt, inference Δt. A baseline's one summary (it reads no event
    window) becomes a flat line: the same values at every inference Δt of the other curves."""
    for s in summaries:
        if s.task != "similarity":
            raise DataError(s.path, f"task is '{s.task}', the temporal figure needs 'similarity' summaries")
        if s.infer_dt_ms is None and not _is_baseline(s):
            raise DataError(s.path, "column 'infer_dt_ms' is empty; the temporal figure needs it")
        if s.student_source and s.train_dt_ms is None and not _is_baseline(s):
            raise DataError(
                s.path, "column 'train_dt_ms' is empty; the temporal figure needs it for a student"
            )
    windows = sorted({s.infer_dt_ms for s in summaries if s.infer_dt_ms is not None})
    points = [(s, dt) for s in summaries for dt in (windows if _is_baseline(s) else [s.infer_dt_ms])]
    check_unique(summaries, lambda s: _key(temporal_label(s), s.train_dt_ms, s.infer_dt_ms), "curve point")
    ref = load_reference("temporal")
    paper = {
        _key(r["method"], r["train_dt_ms"], r["infer_dt_ms"]): {m: float(r[m]) for m in METRICS}
        for _, r in ref.iterrows()
    }

    def order(point: tuple[Summary, float]) -> tuple:
        s, infer = point
        train = -1.0 if s.train_dt_ms is None else s.train_dt_ms
        return (method_rank(s.method), temporal_label(s), train, infer)

    rows = []
    for s, infer in sorted(points, key=order):
        values = paper.get(_key(temporal_label(s), s.train_dt_ms, infer), {})
        row = {"method": temporal_label(s), "train_dt_ms": s.train_dt_ms, "infer_dt_ms": infer}
        for m in METRICS:
            row[m] = s.metrics[m]
            row[m + PAPER_SUFFIX] = values.get(m, math.nan)
        row["run_id"] = s.run_id
        rows.append(row)
    return pd.DataFrame(rows)


def _curve_name(method: str, train: float | None) -> str:
    return method if train is None else f"{method}, trained Δt = {train:g} ms"


def _in_group(df: pd.DataFrame, method: str, train: float | None) -> list[bool]:
    """Rows of one curve (None == None for the baselines, which have no training Δt)."""
    return [
        m.strip().casefold() == method.strip().casefold() and _dt(t) == train
        for m, t in zip(df["method"], df["train_dt_ms"], strict=True)
    ]


def plot_temporal(df: pd.DataFrame, out_png: str | Path) -> list[str]:
    """Two panels against inference Δt (log axis, 50–800 ms): reproduced solid, paper dashed in the same
    colour where the paper has that curve. Returns the legend's labels."""
    ref = load_reference("temporal")
    fig, axes = plt.subplots(1, 2, figsize=(11, 5.0), layout="constrained")
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    groups = list(dict.fromkeys((m, _dt(t)) for m, t in zip(df["method"], df["train_dt_ms"], strict=True)))
    for k, (method, train) in enumerate(groups):
        colour = colours[k % len(colours)]
        ours = df[_in_group(df, method, train)].sort_values("infer_dt_ms")
        theirs = ref[_in_group(ref, method, train)].sort_values("infer_dt_ms")
        name = _curve_name(method, train)
        for ax, metric in zip(axes, METRICS, strict=True):
            ax.plot(ours["infer_dt_ms"], ours[metric], "o-", color=colour, label=name, clip_on=False)
            if len(theirs):
                ax.plot(
                    theirs["infer_dt_ms"],
                    theirs[metric],
                    "s--",
                    color=colour,
                    alpha=0.7,
                    ms=4,
                    label=f"{name} (paper)",
                    clip_on=False,
                )
    for ax, metric in zip(axes, METRICS, strict=True):
        ax.set_xscale("log")
        ax.set_xlim(X_TICKS_MS[0], X_TICKS_MS[-1])
        ax.xaxis.set_major_locator(FixedLocator(X_TICKS_MS))
        ax.xaxis.set_minor_locator(NullLocator())
        ax.set_xticklabels([str(t) for t in X_TICKS_MS])
        ax.set_xlabel("inference Δt (ms)")
        ax.set_ylabel(AXIS_LABELS[metric])
        ax.set_title(AXIS_LABELS[metric])
        ax.grid(True, alpha=0.3)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=min(3, max(len(labels), 1)), fontsize=8)
    fig.suptitle("Fig. 6: temporal robustness (solid: reproduced, dashed: paper)")
    with atomic_path(out_png) as tmp:
        fig.savefig(tmp, format="png", dpi=120)
    plt.close(fig)
    return labels
