"""``figure_benchmark_pairs.png``: benchmark pairs as an event image beside its frame, with ground-truth
correspondences from depth and pose drawn across, and a legend that says what each mark is."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402

from einexus.data.sequence import Sequence  # noqa: E402
from einexus.events import voxel_grid  # noqa: E402
from einexus.geometry import grid_pixels, warp_with_depth  # noqa: E402
from einexus.io import atomic_path  # noqa: E402
from einexus.pairs_file import pair_pose  # noqa: E402

LINE, END = "limegreen", "darkgreen"  # a correspondence and its two ends
GRID_PX = 8  # the event view's pixels that may get a correspondence: every 8th in x and y


def event_image(seq: Sequence, t_end: float, dt: float) -> np.ndarray:
    """RGB picture of a window: positive events red, negative blue, on white. Events are splatted
    bilinearly, as the voxel grid does, so rectification leaves no rings of empty pixels."""
    ev = seq.events_between(t_end - dt, t_end)
    img = np.ones((seq.height, seq.width, 3), dtype=np.float32)
    for polarity, channels in ((1, (1, 2)), (-1, (0, 1))):
        m = ev.p == polarity
        counts = voxel_grid(
            ev.x[m],
            ev.y[m],
            ev.t[m],
            np.ones(int(m.sum()), np.int8),
            1,
            seq.height,
            seq.width,
            normalize=False,
        )[0]
        strength = np.clip(counts / 3.0, 0, 1)
        for c in channels:
            img[..., c] -= strength * 0.9
    return np.clip(img, 0, 1)


def legend_handles(lines: int, dt: float) -> list:
    """What each mark is: the two event colours, a correspondence line and its ends."""
    truth = (
        f"ground truth: a pixel of the event view (every {GRID_PX} px, up to {lines} at random) carried into "
        "the frame by its depth and the pair's pose"
    )
    return [
        Patch(color=(1.0, 0.1, 0.1), label=f"positive events (last {1000 * dt:g} ms before the event time)"),
        Patch(color=(0.1, 0.1, 1.0), label="negative events"),
        Line2D([], [], color=LINE, lw=0.8, label=truth),
        Line2D([], [], ls="", marker=".", ms=6, color=END, label="the two ends of a correspondence"),
    ]


def figure_benchmark_pairs(
    pairs: pd.DataFrame,
    sequences: dict[str, Path],
    out: Path,
    count: int,
    dt: float,
    seed: int,
    lines: int = 25,
) -> None:
    """Draw ``count`` pairs, chosen with ``seed``, each with up to ``lines`` ground-truth correspondences."""
    rng = np.random.default_rng(seed)
    chosen = pairs.iloc[np.sort(rng.choice(len(pairs), size=min(count, len(pairs)), replace=False))]
    fig, axes = plt.subplots(
        len(chosen), 1, figsize=(9, 3.4 * max(len(chosen), 1) + 0.8), squeeze=False, layout="constrained"
    )
    for ax, (_, row) in zip(axes[:, 0], chosen.iterrows(), strict=True):
        with Sequence.open(sequences[row["sequence"]]) as seq:
            left = event_image(seq, row["event_t"], dt)
            frame = seq.image(int(row["image1_index"]))
            right = np.repeat(frame[..., None] / 255.0, 3, axis=2)
            T = pair_pose(row)
            warp = warp_with_depth(
                seq.depth(int(row["view0"])),
                seq.depth(int(row["view1"])),
                seq.K,
                T,
                grid_pixels(seq.height, seq.width, GRID_PX),
            )
        ax.imshow(np.concatenate([left, right], axis=1))
        visible = np.flatnonzero(warp.visible)
        pick = rng.choice(visible, size=min(lines, len(visible)), replace=False) if len(visible) else []
        for k in pick:
            x0, y0 = warp.pixels0[k]
            x1, y1 = warp.pixels1[k]
            ax.plot([x0, x1 + seq.width], [y0, y1], "-", lw=0.8, color=LINE)
            ax.plot([x0, x1 + seq.width], [y0, y1], ".", ms=3, color=END)
        ax.set_title(
            f"{row['sequence']}  events at view {row['view0']}  |  image at view {row['view1']}  "
            f"(overlap {row['overlap']:.2f})",
            fontsize=9,
        )
        ax.axis("off")
    fig.legend(handles=legend_handles(lines, dt), loc="outside lower center", ncol=2, fontsize=7)
    with atomic_path(out) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
