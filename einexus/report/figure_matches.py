"""``figure_matches.png``: a method's matches on a few test pairs, green where the ground truth agrees.

Each panel is the event window (``figure_pairs.event_image``) beside the frame, with one line per match.
The labels come from ``gt_matches.ground_truth_matches`` on the matched keypoints: green for a true match,
red for a wrong one (the keypoint's true match is another, or it has none), grey where the ground truth
cannot tell (no depth, or between the 3 and 5 px radii).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from einexus.gt_matches import IGNORE  # noqa: E402
from einexus.io import atomic_path  # noqa: E402

COLOURS = {"correct": "limegreen", "wrong": "red", "unknown": "0.6"}


@dataclass(frozen=True)
class MatchPanel:
    """One pair: the two pictures, the matched pixels of both sides and each match's label."""

    title: str
    left: np.ndarray  # RGB event picture
    right: np.ndarray  # RGB frame
    pixels0: np.ndarray  # (K, 2)
    pixels1: np.ndarray  # (K, 2)
    labels: np.ndarray  # (K,) keys of COLOURS


def match_labels(matches: np.ndarray, gt_matches0: np.ndarray) -> np.ndarray:
    """``correct``, ``wrong`` or ``unknown`` per match ``(i, j)`` from the ground truth of side 0."""
    truth = gt_matches0[matches[:, 0]] if len(matches) else np.zeros(0, np.int64)
    labels = np.where(truth == matches[:, 1], "correct", "wrong") if len(matches) else np.zeros(0, str)
    return np.where(truth == IGNORE, "unknown", labels)


def plot_matches(panels: list[MatchPanel], method: str, out: str | Path) -> None:
    """All panels stacked, each titled with its precision over the matches the ground truth can judge."""
    fig, axes = plt.subplots(len(panels), 1, figsize=(9, 3.4 * max(len(panels), 1)), squeeze=False)
    for ax, panel in zip(axes[:, 0], panels, strict=True):
        width = panel.left.shape[1]
        ax.imshow(np.concatenate([panel.left, panel.right], axis=1))
        for label in ("unknown", "wrong", "correct"):  # correct on top
            sel = panel.labels == label
            for (x0, y0), (x1, y1) in zip(panel.pixels0[sel], panel.pixels1[sel], strict=True):
                ax.plot([x0, x1 + width], [y0, y1], "-", lw=0.6, color=COLOURS[label])
        judged = panel.labels != "unknown"
        correct = int((panel.labels == "correct").sum())
        precision = f"{correct}/{int(judged.sum())} correct" if judged.any() else "none judged"
        ax.set_title(f"{panel.title}  |  {len(panel.labels)} matches, {precision}", fontsize=9)
        ax.axis("off")
    fig.suptitle(f"{method}: green correct, red wrong, grey not judged (ground truth from depth and pose)")
    with atomic_path(out) as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    plt.close(fig)
