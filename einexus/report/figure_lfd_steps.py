"""The main students' validation and test accuracy against their distillation steps (``steps.lfd_curve``):
one column per extractor, a line per init, Image-Image and Teacher on events as reference lines."""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import pandas as pd  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402

from einexus.io import atomic_path  # noqa: E402
from einexus.names import EXTRACTOR_DISPLAY_NAMES, EXTRACTORS, IMAGE_IMAGE, OURS, TEACHER_ON_EVENTS  # noqa: E402

ROWS = {  # column -> axis label
    "val_repeatability@1": "val Repeatability@1",
    "val_vda@1": "val VDA@1 (deg)",
    "rpe_auc@20": "test RPE AUC@20 (%), MNN",
}
INIT_STYLES = {"random": ("o", "C0"), "teacher": ("s", "C1")}  # marker, colour
# the extractor's configured init (lfd.student.init: the tables' student) solid, the other dashed
CONFIGURED, OTHER = "-", "--"
# colour, line style, and whether the label sits above the line (below: the two do not collide when equal)
REFERENCE_STYLES = {IMAGE_IMAGE: ("k", "-.", True), TEACHER_ON_EVENTS: ("0.45", ":", False)}


def _configured(main: object) -> bool:
    return main is True or str(main) == "True"


def plot_lfd_steps(df: pd.DataFrame, out_png: str | Path) -> None:
    """Rows ``ROWS`` against steps; a line per init of Ours, the references on the AUC row (labelled)."""
    present = set(df["extractor"])
    extractors = [e for e in EXTRACTORS if e in present] + sorted(present - set(EXTRACTORS))
    fig, axes = plt.subplots(
        len(ROWS), len(extractors), figsize=(4.2 * len(extractors), 8.4), squeeze=False, layout="constrained"
    )
    handles: dict[str, Line2D] = {}
    for col, extractor in enumerate(extractors):
        rows = df[df["extractor"] == extractor]
        ours = rows[rows["method"] == OURS]
        for row, (metric, label) in enumerate(ROWS.items()):
            ax = axes[row, col]
            for init, curve in ours.groupby("init", sort=True):
                curve = curve.sort_values("step")
                marker, colour = INIT_STYLES.get(str(init), ("^", "C2"))
                ls = CONFIGURED if _configured(curve["main"].iloc[0]) else OTHER
                ax.plot(
                    curve["step"].astype(float), curve[metric].astype(float), marker=marker, ls=ls,
                    color=colour, ms=4,
                )  # fmt: skip
                handles.setdefault(
                    f"0{init}",
                    Line2D([], [], marker=marker, color=colour, ms=4, label=f"{OURS}, {init} init"),
                )
            if metric == "rpe_auc@20":
                # an AUC over no pairs (every pair failed) has nothing to draw: the panel says so instead
                unmeasured = [OURS] if len(ours) and ours[metric].isna().all() else []
                for method, (colour, ls, above) in REFERENCE_STYLES.items():
                    ref = rows.loc[rows["method"] == method, metric]
                    if not len(ref):
                        continue
                    value = float(ref.iloc[0])
                    if math.isnan(value):
                        unmeasured.append(method)
                        continue
                    line = ax.axhline(value, color=colour, ls=ls, lw=1.2, label=method)
                    ax.annotate(
                        f"{method} {value:.1f}", (1.0, value), xycoords=("axes fraction", "data"),
                        xytext=(-3, 2 if above else -2), textcoords="offset points", ha="right",
                        va="bottom" if above else "top", fontsize=7, color=colour,
                    )  # fmt: skip
                    handles.setdefault(f"~{method}", line)
                if unmeasured:
                    text = f"{', '.join(unmeasured)}: every test pair failed\n(AUC over no pairs)"
                    ax.text(0.5, 0.5, text, transform=ax.transAxes, ha="center", va="center", fontsize=7,
                            color="0.3")  # fmt: skip
            ax.xaxis.set_major_locator(MaxNLocator(integer=True))
            ax.margins(y=0.12)  # room for the reference lines' labels
            ax.grid(True, alpha=0.3)
            if row == 0:
                ax.set_title(EXTRACTOR_DISPLAY_NAMES.get(extractor, extractor))
            if row == len(ROWS) - 1:
                ax.set_xlabel("distillation steps")
            if col == 0:
                ax.set_ylabel(label)
    pairs = sorted({int(n) for n in df["num_pairs"].dropna()})
    on = f"{', '.join(map(str, pairs))} test pairs" if pairs else "test pairs"
    handles["1"] = Line2D(
        [], [], color="0.3", ls=CONFIGURED, label="the configured init (the tables' student)"
    )
    handles["2"] = Line2D([], [], color="0.3", ls=OTHER, label="the other init")
    ordered = [handles[k] for k in sorted(handles)]
    fig.legend(
        ordered, [h.get_label() for h in ordered], loc="outside lower center", ncol=min(4, len(ordered) or 1),
        fontsize=8,
    )  # fmt: skip
    fig.suptitle(
        f"LFD main students against distillation steps (validation: held-out training frames; test: {on},"
        f" MNN; lines: {IMAGE_IMAGE} and {TEACHER_ON_EVENTS} on the same pairs)",
        fontsize=9,
    )
    with atomic_path(out_png) as tmp:
        fig.savefig(tmp, format="png", dpi=120)
    plt.close(fig)
