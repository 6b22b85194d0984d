"""RPE AUC@20 of a LightGlue against its training steps (``steps.lightglue_curve``), MNN beside it."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import pandas as pd  # noqa: E402

from einexus.io import atomic_path  # noqa: E402


def plot_curve(df: pd.DataFrame, title: str, out_png: str | Path) -> None:
    """LightGlue's AUC@20 against steps, with MNN on the same pairs as a horizontal line."""
    fig, ax = plt.subplots(figsize=(6.4, 4.4), layout="constrained")
    lg = df[df["matcher"] != "MNN"].sort_values("step")
    ax.plot(lg["step"], lg["rpe_auc@20"], "o-", label=str(lg["matcher"].iloc[0]))
    ax.axhline(
        float(df.loc[df["matcher"] == "MNN", "rpe_auc@20"].iloc[0]), color="grey", ls="--", label="MNN"
    )
    ax.set_xlabel("LightGlue training steps")
    ax.set_ylabel("RPE AUC@20 (%)")
    ax.set_title(title, fontsize=9)
    ax.grid(True, alpha=0.3)
    ax.legend()
    with atomic_path(out_png) as tmp:
        fig.savefig(tmp, format="png", dpi=120)
    plt.close(fig)
