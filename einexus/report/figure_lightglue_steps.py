"""RPE AUC@20 of a LightGlue against its training steps (``steps.lightglue_curve``), MNN beside it, and
its validation match precision and recall."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import pandas as pd  # noqa: E402

from einexus.io import atomic_path  # noqa: E402


def plot_curve(df: pd.DataFrame, title: str, out_png: str | Path) -> None:
    """Left: LightGlue's test AUC@20 against steps, with MNN on the same pairs as a horizontal line.
    Right: its match precision and recall on the validation pairs at the same steps."""
    fig, (ax, ax_val) = plt.subplots(1, 2, figsize=(10.0, 4.2), layout="constrained")
    lg = df[df["matcher"] != "MNN"].sort_values("step")
    ax.plot(lg["step"], lg["rpe_auc@20"], "o-", label=str(lg["matcher"].iloc[0]))
    ax.axhline(
        float(df.loc[df["matcher"] == "MNN", "rpe_auc@20"].iloc[0]), color="grey", ls="--", label="MNN"
    )
    ax.set_ylabel("test RPE AUC@20 (%)")
    for column, marker in (("val_precision", "s-"), ("val_recall", "^-")):
        ax_val.plot(lg["step"], lg[column], marker, label=column.removeprefix("val_"))
    ax_val.set_ylim(0.0, 1.0)
    ax_val.set_ylabel("validation matches")
    for a in (ax, ax_val):
        a.set_xlabel("LightGlue training steps")
        a.grid(True, alpha=0.3)
        a.legend()
    fig.suptitle(title, fontsize=9)
    with atomic_path(out_png) as tmp:
        fig.savefig(tmp, format="png", dpi=120)
    plt.close(fig)
