"""``results/figure_reconstructions.png``: the ground-truth frame beside each baseline's reconstruction."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from einexus.io import atomic_path  # noqa: E402


@dataclass(frozen=True)
class ReconstructionRow:
    """One frame of one sequence: the ground truth, then (method, its reconstruction) in column order."""

    title: str
    ground_truth: np.ndarray
    reconstructions: list[tuple[str, np.ndarray]]


def plot_reconstructions(rows: list[ReconstructionRow], out: Path) -> None:
    columns = 1 + max((len(r.reconstructions) for r in rows), default=0)
    fig, axes = plt.subplots(len(rows), columns, figsize=(2.6 * columns, 2.2 * len(rows)), squeeze=False)
    for ax_row, row in zip(axes, rows, strict=True):
        panels = [("ground truth", row.ground_truth), *row.reconstructions]
        for ax, (label, image) in zip(ax_row, panels, strict=False):
            ax.imshow(image, cmap="gray", vmin=0, vmax=255)
            ax.set_title(label, fontsize=8)
        ax_row[0].set_ylabel(row.title, fontsize=7)
        for ax in ax_row:
            ax.set_xticks([])
            ax.set_yticks([])
    fig.tight_layout()
    with atomic_path(Path(out)) as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    plt.close(fig)
