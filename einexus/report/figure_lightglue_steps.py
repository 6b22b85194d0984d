"""RPE AUC@20 of a LightGlue against its training steps (``steps.lightglue_curve``), MNN beside it, and
its validation match precision and recall."""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import pandas as pd  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402

from einexus.io import atomic_path  # noqa: E402
from einexus.names import EXTRACTOR_DISPLAY_NAMES, OURS  # noqa: E402


def curve_title(df: pd.DataFrame) -> str:
    """'DISK Ours, 20 test pairs': the extractor's display name and the pairs every point is measured on."""
    extractor = str(df["extractor"].iloc[0])
    name = EXTRACTOR_DISPLAY_NAMES.get(extractor, extractor)
    return f"{name} {OURS}, {int(df['num_pairs'].iloc[0])} test pairs"


def plot_curve(df: pd.DataFrame, out_png: str | Path) -> None:
    """Left: LightGlue's test AUC@20 against steps, with MNN on the same pairs as a horizontal line.
    Right: its match precision and recall on the validation pairs at the same steps. Steps are whole."""
    fig, (ax, ax_val) = plt.subplots(1, 2, figsize=(10.0, 4.2), layout="constrained")
    lg = df[df["matcher"] != "MNN"].sort_values("step")
    matcher = str(lg["matcher"].iloc[0])
    ax.plot(lg["step"], lg["rpe_auc@20"], "o-", label=f"{matcher}, at each validation step")
    mnn = float(df.loc[df["matcher"] == "MNN", "rpe_auc@20"].iloc[0])
    ax.axhline(mnn, color="grey", ls="--", label="MNN (untrained), same pairs")
    unmeasured = [name for name, v in ((matcher, lg["rpe_auc@20"].max()), ("MNN", mnn)) if math.isnan(v)]
    if unmeasured:  # an AUC over no pairs has no point to draw: say so rather than leave the panel blank
        ax.text(0.5, 0.5, f"{', '.join(unmeasured)}: every test pair failed (AUC over no pairs)",
                transform=ax.transAxes, ha="center", fontsize=8, color="0.3")  # fmt: skip
    ax.set_ylabel("test RPE AUC@20 (%)")
    for column, marker in (("val_precision", "s-"), ("val_recall", "^-")):
        ax_val.plot(lg["step"], lg[column], marker, label=f"match {column.removeprefix('val_')}")
    ax_val.set_ylim(0.0, 1.0)
    ax_val.set_ylabel("validation matches")
    for a in (ax, ax_val):
        a.set_xlabel("LightGlue training steps")
        a.xaxis.set_major_locator(MaxNLocator(integer=True))
        a.grid(True, alpha=0.3)
        a.legend(fontsize=8)
    fig.suptitle(curve_title(df), fontsize=9)
    with atomic_path(out_png) as tmp:
        fig.savefig(tmp, format="png", dpi=120)
    plt.close(fig)
