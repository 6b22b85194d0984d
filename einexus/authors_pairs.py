"""The authors' MVSEC-RPE pairs (``benchmark.mvsec.pairs: authors``), from their published indices.

The index files are the package's own copy (``einexus/reference/authors_pairs/``, from
ZhonghuaYi/EI-Nexus_official at commit 6451781): one ``view0 view1`` pair of integers per line. They count the
depth frames of the raw ``{sequence}_gt.hdf5`` whose timestamps lie strictly inside the pose time range,
after dropping the first 20 and the last 40 of them. Those timestamps are read from the raw file, so that an
index means what it meant to the authors whatever rectification kept; each frame is then found, by its
exact timestamp, among the rectified sequence's depth frames. As for generated pairs, the image is the frame
nearest in time to each depth frame and the pose is interpolated at the depth timestamps. The overlap score
is recorded but filters nothing, and no reliability check is applied: the pairs are the authors'.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import numpy as np
import pandas as pd

from einexus.benchmark import PairParams
from einexus.data import mvsec
from einexus.data.h5 import check_sorted, open_h5, read, require
from einexus.data.sequence import Sequence
from einexus.errors import DataError, EinexusError
from einexus.geometry import overlap_score, relative_pose
from einexus.pairs_file import pair_row, pairs_table

SOURCE = "ZhonghuaYi/EI-Nexus_official@6451781"
CROP = (20, 40)  # depth frames dropped at the start and the end of the in-pose-range list
SUFFIX = "_final_indices.txt"


def _folder():
    return resources.files("einexus").joinpath("reference", "authors_pairs")


def authors_sequences() -> tuple[str, ...]:
    """The sequences the authors published pair indices for."""
    return tuple(sorted(e.name.removesuffix(SUFFIX) for e in _folder().iterdir() if e.name.endswith(SUFFIX)))


def authors_indices(sequence: str) -> np.ndarray:
    """The authors' ``(view0, view1)`` indices of ``sequence``, (N, 2) int."""
    entry = _folder().joinpath(f"{sequence}{SUFFIX}")
    if not entry.is_file():
        raise EinexusError(
            f"the authors published no MVSEC-RPE pairs for {sequence!r} (only for "
            f"{', '.join(authors_sequences())}): use benchmark.mvsec.pairs: generated"
        )
    pairs = []
    for number, line in enumerate(entry.read_text().splitlines(), start=1):
        try:
            view0, view1 = (int(v) for v in line.split())
        except ValueError:
            raise DataError(str(entry), f"line {number}: expected two integers 'view0 view1'") from None
        if not 0 <= view0 < view1:
            raise DataError(str(entry), f"line {number}: expected 0 <= view0 < view1")
        pairs.append((view0, view1))
    if not pairs:
        raise DataError(str(entry), "holds no pairs")
    return np.array(pairs, dtype=np.int64)


def authors_depth_times(gt_path: str | Path) -> np.ndarray:
    """Timestamps of the depth frames the authors' indices count, read from a raw ``_gt.hdf5``."""
    with open_h5(gt_path) as gt:
        depth_t = read(require(gt, mvsec.DEPTH_TS, ndim=1, kind="f"))
        pose_t = read(require(gt, mvsec.POSE_TS, ndim=1, kind="f"))
    check_sorted(depth_t, str(gt_path), mvsec.DEPTH_TS)
    check_sorted(pose_t, str(gt_path), mvsec.POSE_TS, strict=True)
    if len(pose_t) < 2:
        raise DataError(gt_path, f"'{mvsec.POSE_TS}' holds fewer than 2 poses")
    inside = depth_t[(depth_t > pose_t[0]) & (depth_t < pose_t[-1])]
    return inside[CROP[0] : len(inside) - CROP[1]]


def _depth_index(seq: Sequence, times: np.ndarray, gt_path: Path) -> np.ndarray:
    """The rectified depth frame of each raw timestamp (exact match: rectification copies them)."""
    index = np.searchsorted(seq.depth_t, times)
    found = index < len(seq.depth_t)
    found[found] = seq.depth_t[index[found]] == times[found]
    if not found.all():
        t = times[~found][0]
        problem = f"has no depth frame at t={t:.6f} s of {gt_path.name}, which an authors' pair uses"
        raise DataError(seq.path, f"{problem} (cut by mvsec.crop?)")
    return index


def authors_pairs(test: list[tuple[Sequence, Path]], params: PairParams) -> tuple[pd.DataFrame, dict]:
    """The authors' pairs of each ``(rectified sequence, its raw _gt.hdf5)``, and their statistics."""
    rows = []
    short = 0  # pairs whose event window starts before the first event
    for seq, gt_path in test:
        indices = authors_indices(seq.name)
        times = authors_depth_times(gt_path)
        if indices.max() >= len(times):
            crop = f"[{CROP[0]}:-{CROP[1]}]"
            held = f"has {len(times)} depth frames in the pose range after the authors' {crop} crop"
            raise DataError(
                gt_path,
                f"{held}, but their {seq.name} pairs index up to {indices.max()}: too short for "
                "benchmark.mvsec.pairs: authors",
            )
        depth_index = _depth_index(seq, times[indices], Path(gt_path))
        T_w_c = seq.pose_at(seq.depth_t[depth_index].ravel()).reshape(-1, 2, 4, 4)
        for (d0, d1), (T_w_c0, T_w_c1) in zip(depth_index, T_w_c, strict=True):
            T = relative_pose(T_w_c0, T_w_c1)
            i0, i1 = seq.nearest_image(seq.depth_t[d0]), seq.nearest_image(seq.depth_t[d1])
            overlap = overlap_score(seq.depth(int(d0)), seq.depth(int(d1)), seq.K, T, params.overlap_stride)
            rows.append(pair_row(seq, d0, d1, i0, i1, overlap, T))
            short += int(seq.image_t[i0] - params.event_dt_s < seq.first_event_t)
    df = pairs_table(rows)
    overlap = df["overlap"].to_numpy()
    in_range = (overlap > params.overlap_min) & (overlap < params.overlap_max)
    stats = {
        "num_pairs": len(df),
        "num_in_overlap_range": int(in_range.sum()),
        "num_short_event_window": short,
        "overlap_mean": float(overlap.mean()) if len(df) else 0.0,
    }
    return df, stats
