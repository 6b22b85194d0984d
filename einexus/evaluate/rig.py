"""Relative pose between the rig's two cameras (the supplement's EVIMO2 experiment), one pair per test frame.

Pair ``(sequence, i)``: side 0 is the event camera at frame time ``t_i`` (the event window ending there, or
a reconstruction of it), side 1 the RGB frame ``i`` of the RGB camera. Both are taken at the same instant
by rigidly mounted cameras, so the ground-truth relative pose is the extrinsic ``T_rgb_event`` (event-camera
coordinates into RGB-camera coordinates, ``T_0to1``), with each side's own intrinsics. Each pair is
``evaluate.pose.evaluate_pair``: failures are counted rows with their status, never exceptions.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable

import pandas as pd

from einexus.data.rig import RigGeometry
from einexus.evaluate import pose
from einexus.features import Features, MatcherConfig

PAIR_COLUMNS = ["sequence", "image_index", "image_t"]


def evaluate_rig_pairs(
    pairs: Iterable[tuple[str, int, float]],
    geometry: dict[str, RigGeometry],
    event_side: Callable[[str, int], tuple[Features, int | None]],
    rgb_side: Callable[[str, int], Features],
    matcher: MatcherConfig,
    min_matches: int = 5,
) -> pd.DataFrame:
    """One row per ``(sequence, image_index, image_t)``: those columns and ``pose.METRIC_COLUMNS``.

    ``event_side`` gives side 0's features and its number of events (``None``: not event-based, e.g. a
    reconstruction); ``rgb_side`` side 1's.
    """
    rows = []
    for sequence, index, t in pairs:
        g = geometry[sequence]
        f0, num_events = event_side(sequence, index)
        f1 = rgb_side(sequence, index)
        metrics = pose.evaluate_pair(
            f0, f1, g.K_event, g.K_rgb, g.T_rgb_event, matcher, min_matches, num_events
        )
        rows.append({"sequence": sequence, "image_index": int(index), "image_t": float(t)} | metrics)
    return pd.DataFrame(rows, columns=PAIR_COLUMNS + pose.METRIC_COLUMNS)
