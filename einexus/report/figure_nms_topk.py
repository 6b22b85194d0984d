"""The supplement's NMS/top-k figure: one panel per metric against top-k, one curve per NMS radius,
reproduced solid and the paper's (SuperPoint) dashed in the same colour.

The sweep's CSV keeps the paper's figure's units (AUC as a fraction); the panels show AUC in percent, as
the tables do, so that a value read off the figure is the one a table prints.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from matplotlib.ticker import FixedLocator, NullLocator  # noqa: E402

from einexus.io import atomic_path  # noqa: E402
from einexus.names import EXTRACTOR_DISPLAY_NAMES, OURS  # noqa: E402

PANELS = {  # metric -> (title, factor from the CSV's value to the axis, axis label)
    "repeatability@1": ("Repeatability@1", 1.0, "Repeatability@1"),
    "rpe_auc@20_mnn": ("RPE AUC@20, MNN", 100.0, "RPE AUC@20 (%)"),
    "rpe_auc@20_lg": ("RPE AUC@20, LightGlue", 100.0, "RPE AUC@20 (%)"),
}


def sweep_title(df: pd.DataFrame) -> str:
    """'SuperPoint Ours, 20 pairs, 4 frames': the extractor's display name and what each panel is over."""
    name = EXTRACTOR_DISPLAY_NAMES.get(str(df["extractor"].iloc[0]), str(df["extractor"].iloc[0]))
    pairs = int(df.loc[df["metric"].str.startswith("rpe_"), "num_items"].max())
    frames = int(df.loc[df["metric"] == "repeatability@1", "num_items"].max())
    return f"{name} {OURS}, {pairs} pairs, {frames} frames"


def plot_nms_topk(df: pd.DataFrame, out_png: str | Path) -> None:
    """Three panels (``PANELS``) of ``value`` against ``top_k`` (log axis) per ``nms_radius``; a
    ``paper`` column, where finite, is drawn dashed beside each curve."""
    fig, axes = plt.subplots(1, len(PANELS), figsize=(14, 4.6), layout="constrained")
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    ticks = sorted(int(k) for k in df["top_k"].unique())
    for ax, (metric, (title, factor, unit)) in zip(axes, PANELS.items(), strict=True):
        rows = df[df["metric"] == metric]
        for n, radius in enumerate(sorted(rows["nms_radius"].unique())):
            curve = rows[rows["nms_radius"] == radius].sort_values("top_k")
            colour = colours[n % len(colours)]
            ax.plot(curve["top_k"], factor * curve["value"], "o-", color=colour, label=f"NMS {radius}")
            paper = curve[np.isfinite(curve["paper"].astype(float))]
            if len(paper):
                ax.plot(paper["top_k"], factor * paper["paper"], "s--", color=colour, alpha=0.6, ms=4,
                        label=f"NMS {radius} (paper)")  # fmt: skip
        ax.set_xscale("log", base=2)
        ax.xaxis.set_major_locator(FixedLocator(ticks))
        ax.xaxis.set_minor_locator(NullLocator())
        ax.set_xticklabels([str(t) for t in ticks])
        ax.set_xlabel("top-k keypoints")
        ax.set_ylabel(unit)
        ax.set_title(title)
        ax.grid(True, alpha=0.3)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=min(6, max(len(labels), 1)), fontsize=8)
    fig.suptitle(
        f"NMS radius and top-k ({sweep_title(df)}; solid: reproduced, dashed: paper, SuperPoint; a point "
        "missing from an AUC curve: every pair failed there)"
    )
    with atomic_path(out_png) as tmp:
        fig.savefig(tmp, format="png", dpi=120)
    plt.close(fig)
