"""The pairs file: one row per (event view, image view) pair with its ground-truth pose, and provenance in
leading comment lines. MVSEC-RPE, EC-RPE, the authors' pairs and LightGlue's training pairs all write and read
it through these helpers, so a reader never depends on how the pairs were drawn.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np
import pandas as pd

from einexus.data.sequence import Sequence
from einexus.errors import DataError
from einexus.io import atomic_path

POSE_COLUMNS = [f"T_0to1_{r}{c}" for r in range(4) for c in range(4)]
PAIR_FILE_COLUMNS = [
    "sequence",
    "view0",
    "view1",
    "event_t",
    "image_t",
    "image0_index",
    "image1_index",
    "overlap",
    *POSE_COLUMNS,
]


def pair_pose(row: Mapping) -> np.ndarray:
    """The 4x4 ground-truth ``T_0to1`` of one pairs-file row (its ``POSE_COLUMNS``)."""
    return np.array([row[c] for c in POSE_COLUMNS], dtype=np.float64).reshape(4, 4)


def pair_row(
    seq: Sequence, view0: int, view1: int, image0: int, image1: int, overlap: float, T_0to1: np.ndarray
) -> dict:
    """One pairs-file row: the event side at frame ``image0``'s time, the image side at frame ``image1``."""
    row = {
        "sequence": seq.name,
        "view0": int(view0),
        "view1": int(view1),
        "event_t": float(seq.image_t[image0]),
        "image_t": float(seq.image_t[image1]),
        "image0_index": int(image0),
        "image1_index": int(image1),
        "overlap": float(overlap),
    }
    row.update(zip(POSE_COLUMNS, np.asarray(T_0to1).ravel().tolist(), strict=True))
    return row


def pairs_table(rows: list[dict]) -> pd.DataFrame:
    """Rows in the pairs file's column order, sorted by sequence and views."""
    df = pd.DataFrame(rows, columns=PAIR_FILE_COLUMNS)
    return df.sort_values(["sequence", "view0", "view1"], kind="stable").reset_index(drop=True)


def write_pairs(df: pd.DataFrame, path: str | Path, header: dict[str, str]) -> None:
    """CSV with provenance in leading '#' comment lines (read back with ``comment='#'``)."""
    with atomic_path(path) as tmp:
        with open(tmp, "w") as f:
            for key, value in header.items():
                f.write(f"# {key}: {value}\n")
            df.to_csv(f, index=False)


def read_pairs(path: str | Path) -> pd.DataFrame:
    """A pairs file (``write_pairs``); one that holds no pair is a one-line DataError naming it, so that no
    job evaluates, trains on or draws nothing and reports it as a result (an RPE AUC of 0 over 0 pairs)."""
    path = Path(path)
    try:
        if path.stat().st_size == 0:
            raise DataError(path, "is empty (0 bytes): not a pairs file")
        df = pd.read_csv(path, comment="#")
    except pd.errors.EmptyDataError:
        raise DataError(path, "holds no pairs and no header line, only comments") from None
    except (OSError, ValueError) as error:
        raise DataError(path, f"not a readable pairs file ({type(error).__name__})") from None
    if df.empty:
        raise DataError(path, "holds a header line but no pairs")
    return df


def evenly_spaced(total: int, count: int) -> np.ndarray:
    """``count`` indices spread evenly over ``range(total)`` (all of them if there are fewer)."""
    if total <= count:
        return np.arange(total)
    return np.round(np.linspace(0, total - 1, count)).astype(int)


def evenly(table: pd.DataFrame, count: int) -> pd.DataFrame:
    """``count`` rows of ``table`` spread evenly over it (all of them if it has fewer)."""
    return table.iloc[evenly_spaced(len(table), count)]
