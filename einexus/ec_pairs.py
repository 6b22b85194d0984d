"""EC-RPE: (events at frame i, image at frame i + offset) pairs with the ground-truth relative pose.

The frames of a sequence that can serve are those inside the trajectory's time range with a full event window
before them, less ``edge_frames`` at each end (the authors' ``generate_EC_val.py`` drops 100). Offsets lie in
``[offset_min, offset_max)`` frames. The pairs are drawn without replacement, seeded, uniformly from every
candidate pooled over the test sequences. The pose is interpolated at the two frame times.

EC has no depth, so there is no overlap score (the ``overlap`` column is left empty), no overlap filter and
no reliability check on ground-truth matches: unlike MVSEC-RPE, a pair may see little of the same scene.

A draw of no pair at all (no sequence has ``offset_min + 1`` usable frames) is an error naming the sequences
and their counts: an empty pairs file would only fail later, or worse, evaluate to an AUC of 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from einexus.data.sequence import Sequence
from einexus.errors import EinexusError
from einexus.geometry import relative_pose
from einexus.pairs_file import pair_row, pairs_table


@dataclass(frozen=True)
class ECPairParams:
    num_pairs: int = 198
    offset_min: int = 10
    offset_max: int = 60
    edge_frames: int = 100
    event_dt_s: float = 0.04

    @classmethod
    def from_config(cls, cfg: dict, event_dt_s: float) -> ECPairParams:
        """``benchmark.ec`` (its ``offset`` is ``[min, max)``) and EC's window ``ec.dt_ms`` in seconds."""
        cfg = dict(cfg)
        offset_min, offset_max = cfg.pop("offset")
        return cls(offset_min=offset_min, offset_max=offset_max, event_dt_s=event_dt_s, **cfg)


def usable_frames(seq: Sequence, event_dt_s: float, edge_frames: int) -> np.ndarray:
    """Indices of the frames that may be either side of a pair."""
    t = seq.image_t
    ok = (t >= seq.pose_t[0]) & (t <= seq.pose_t[-1]) & (t - event_dt_s >= seq.first_event_t)
    index = np.flatnonzero(ok)
    return index[edge_frames : len(index) - edge_frames]


def candidates(n: int, offset_min: int, offset_max: int) -> np.ndarray:
    """(a, b) positions in a list of ``n`` frames with ``b - a`` in ``[offset_min, offset_max)``, (N, 2)."""
    a, offset = np.meshgrid(np.arange(n), np.arange(offset_min, offset_max), indexing="ij")
    keep = a + offset < n
    return np.stack([a[keep], (a + offset)[keep]], axis=1)


def ec_pairs(test: list[Sequence], params: ECPairParams, seed: int) -> tuple[pd.DataFrame, dict]:
    """Seeded EC-RPE pairs pooled over the test sequences, and their statistics."""
    rng = np.random.default_rng(seed)
    frames = [usable_frames(seq, params.event_dt_s, params.edge_frames) for seq in test]
    pools = [candidates(len(f), params.offset_min, params.offset_max) for f in frames]
    if not any(len(p) for p in pools):
        counts = ", ".join(f"{seq.name} {len(f)}" for seq, f in zip(test, frames, strict=True)) or "none"
        raise EinexusError(
            f"benchmark.ec: 0 EC-RPE pairs drawn, too few usable frames (inside the poses, "
            f"{params.event_dt_s} s of events before them, {params.edge_frames} left off at each end; "
            f"a pair needs {params.offset_min + 1} in one sequence); usable frames: {counts}"
        )
    owner = np.concatenate([np.full(len(p), s) for s, p in enumerate(pools)])
    pool = np.concatenate(pools)
    pick = rng.choice(len(pool), size=min(params.num_pairs, len(pool)), replace=False)
    rows = []
    for k in pick:
        seq, index = test[owner[k]], frames[owner[k]]
        i, j = int(index[pool[k, 0]]), int(index[pool[k, 1]])
        T_w_c = seq.pose_at(seq.image_t[[i, j]])
        rows.append(pair_row(seq, i, j, i, j, np.nan, relative_pose(T_w_c[0], T_w_c[1])))
    df = pairs_table(rows)
    stats = {"num_candidates": len(pool), "num_pairs": len(df)}
    for seq, f in zip(test, frames, strict=True):
        stats[f"usable_frames_{seq.name}"] = len(f)
        stats[f"pairs_{seq.name}"] = int((df["sequence"] == seq.name).sum())
    R = df[["T_0to1_00", "T_0to1_11", "T_0to1_22"]].sum(axis=1).to_numpy()
    stats["gt_rotation_deg_median"] = float(np.median(np.degrees(np.arccos(np.clip((R - 1) / 2, -1, 1)))))
    baseline = np.linalg.norm(df[["T_0to1_03", "T_0to1_13", "T_0to1_23"]].to_numpy(), axis=1)
    stats["gt_baseline_m_median"] = float(np.median(baseline))
    return df, stats
