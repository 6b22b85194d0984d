"""The reconstructions' figure and quality table: ground truth beside each baseline's frames, with the MSE and
SSIM that each reconstruct run recorded.

A module of its own, beside ``steps.reconstruction``, so that the training and reconstruction jobs do not
import matplotlib for a figure that one job draws.
"""

from __future__ import annotations

import contextlib
from pathlib import Path
from typing import Annotated

import pandas as pd

from einexus.data.reconstructed import Reconstruction
from einexus.data.sequence import open_sequences
from einexus.errors import DataError
from einexus.io import write_csv_and_runs
from einexus.names import BASELINE_DISPLAY_NAMES
from einexus.pairs_file import evenly_spaced
from einexus.report.figure_reconstructions import ReconstructionRow, plot_reconstructions

QUALITY_COLUMNS = ["method", "sequence", "weights", "mse", "ssim", "num_frames"]


def figure_reconstructions_step(
    params: dict,
    reconstructions: list[Path],
    sequences: list[Path],
    out: Path,
    table: Annotated[Path, "the reconstructions' MSE and SSIM (CSV)"],
    runs: Annotated[Path, "each row's reconstruct run id (CSV)"],
) -> None:
    """Ground truth beside every baseline's reconstruction on ``figure_frames`` frames of each test sequence,
    and the table of their recorded quality (``table``: one row per baseline and sequence; ``runs``: each
    row's reconstruct run, kept out of the table so that it is byte-reproducible)."""
    count = int(params["baselines"]["figure_frames"])
    rows, quality = [], []
    with contextlib.ExitStack() as stack:
        seqs = open_sequences(stack, sequences)
        by_sequence: dict[str, list[Reconstruction]] = {name: [] for name in seqs}
        for path in reconstructions:
            name = Path(path).stem
            if name not in seqs:
                raise DataError(path, f"reconstructs {name!r}, which is not among the test sequences")
            rec = stack.enter_context(Reconstruction.open(path, seqs[name].image_t))
            by_sequence[name].append(rec)
            recorded = rec.quality
            if not rec.run_id or set(recorded) != {"mse", "ssim"}:
                raise DataError(path, "holds no recorded quality (rerun its reconstruct rule)")
            quality.append(
                {
                    "method": BASELINE_DISPLAY_NAMES[rec.method],
                    "sequence": name,
                    "weights": rec.weights_source,
                    **recorded,
                    "num_frames": len(rec.image_t),
                    "run_id": rec.run_id,
                }
            )
        for name, seq in seqs.items():
            half = len(seq.image_t) // 2  # the second half: the networks have seen events for a while
            for index in half + evenly_spaced(len(seq.image_t) - half, count):
                panels = [(BASELINE_DISPLAY_NAMES[r.method], r.image(int(index))) for r in by_sequence[name]]
                rows.append(ReconstructionRow(f"{name} frame {index}", seq.image(int(index)), panels))
    plot_reconstructions(rows, Path(out))
    df = pd.DataFrame(quality, columns=[*QUALITY_COLUMNS, "run_id"])
    write_csv_and_runs(df, ["method", "sequence"], Path(table), Path(runs))
