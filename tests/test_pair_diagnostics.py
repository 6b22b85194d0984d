"""Where RPE is lost (report.pair_diagnostics): the pairs' factors, their terciles and the correlations."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from einexus.errors import EinexusError
from einexus.geometry import make_pose
from einexus.metrics import error_auc
from einexus.report import pair_diagnostics as pd_


class SpinningSequence:
    """A camera turning about its optical axis at ``deg_per_s`` and moving along x at 1 m/s."""

    def __init__(self, deg_per_s: float):
        self.deg_per_s = deg_per_s

    def pose_at(self, times):
        poses = []
        for t in np.atleast_1d(times):
            a = np.radians(self.deg_per_s * t)
            R = np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])
            poses.append(make_pose(R, [t, 0.0, 0.0]))
        return np.stack(poses)


def pairs_table(offsets) -> pd.DataFrame:
    T = make_pose(np.eye(3), [0.1, 0.0, 0.0])
    rows = []
    for i, offset in enumerate(offsets):
        row = {"sequence": "s", "view0": i, "view1": i + 100, "event_t": 1.0 + i, "image_t": 1.0 + i + offset}
        rows.append(row | {f"T_0to1_{r}{c}": T[r, c] for r in range(4) for c in range(4)})
    return pd.DataFrame(rows)


def rpe_rows(pairs: pd.DataFrame, errors, num_events=None) -> pd.DataFrame:
    rows = []
    for i, (rec, err) in enumerate(zip(pairs.to_dict("records"), errors, strict=True)):
        ok = math.isfinite(err)
        rows.append(
            {
                "sequence": rec["sequence"],
                "view0": rec["view0"],
                "view1": rec["view1"],
                "status": "ok" if ok else "ransac_failed",
                "num_events": math.nan if num_events is None else num_events[i],
                "num_kpts0": 500,
                "num_matches": 100 + i,
                "num_correct": 50 + i,
                "num_correct_3px": 60 + i,
                "match_precision": (50 + i) / (100 + i),
                "num_inliers": 40 + i if ok else math.nan,
                "inlier_ratio": 0.4 if ok else math.nan,
                "pose_error": err,
            }
        )
    return pd.DataFrame(rows)


def test_pair_factors_measure_the_offset_and_the_motion_inside_the_window():
    pairs = pairs_table([0.05, 0.2])
    factors = pd_.pair_factors(pairs, {"s": SpinningSequence(deg_per_s=30.0)}, dt_s=0.4)
    np.testing.assert_allclose(factors["time_offset_s"], [0.05, 0.2])
    np.testing.assert_allclose(factors["window_rotation_deg"], [12.0, 12.0], atol=1e-9)
    np.testing.assert_allclose(factors["window_translation_m"], [0.4, 0.4], atol=1e-9)
    np.testing.assert_allclose(factors["pair_rotation_deg"], [0.0, 0.0], atol=1e-9)


def test_terciles_split_the_same_pairs_for_every_method_and_score_each_bin():
    pairs = pairs_table([0.1, 0.2, 0.3, 0.4, 0.5, 0.6])
    factors = pd_.pair_factors(pairs, {"s": SpinningSequence(0.0)}, dt_s=0.4)
    image = rpe_rows(pairs, [1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    events = rpe_rows(pairs, [2.0, 4.0, 15.0, 25.0, math.inf, math.inf], num_events=[10, 20, 30, 40, 50, 60])
    table = pd_.diagnose(
        pd_.join_factors({"Image-Image": image, "Ours": events}, factors), count_failures=True
    )
    assert list(table.columns) == pd_.DIAGNOSTIC_COLUMNS
    offset = table[(table["factor"] == "time_offset_s") & (table["method"] == "Ours")]
    assert list(offset["bin"]) == ["1/3", "2/3", "3/3"] and list(offset["num_pairs"]) == [2, 2, 2]
    assert list(offset["num_ok"]) == [2, 2, 0]
    expected = 100 * error_auc([15.0, 25.0], [20], count_failures=True)[0]
    assert offset["rpe_auc@20"].iloc[1] == pytest.approx(expected)
    assert offset["rpe_auc@20"].iloc[2] == 0.0
    assert list(offset["low"]) == pytest.approx([0.1, 0.3, 0.5]) and list(offset["high"]) == pytest.approx(
        [0.2, 0.4, 0.6]
    )
    whole = table[table["factor"] == "all"].set_index("method")
    assert whole.loc["Ours", "median_num_matches"] == 102.5 and whole.loc["Ours", "num_ok"] == 4
    # the event count bins by the event methods' windows, for Image-Image too
    counts = table[(table["factor"] == "num_events") & (table["method"] == "Image-Image")]
    assert list(counts["high"]) == [20, 40, 60]


def test_no_methods_give_an_empty_table_with_the_columns():
    table = pd_.diagnose({}, count_failures=True)
    assert table.empty and list(table.columns) == pd_.DIAGNOSTIC_COLUMNS


def test_rank_correlations_follow_the_pose_error_and_count_failures_as_the_largest():
    pairs = pairs_table([0.1, 0.2, 0.3, 0.4])
    factors = pd_.pair_factors(pairs, {"s": SpinningSequence(0.0)}, dt_s=0.4)
    rising = rpe_rows(pairs, [1.0, 2.0, 3.0, math.inf])
    falling = rpe_rows(pairs, [math.inf, 3.0, 2.0, 1.0])
    rho = pd_.rank_correlations(pd_.join_factors({"rising": rising, "falling": falling}, factors))
    assert rho.loc["rising", "time_offset_s"] == pytest.approx(1.0)
    assert rho.loc["falling", "time_offset_s"] == pytest.approx(-1.0)
    assert "num_events" not in rho.columns  # no method here read events
    md = pd_.markdown_diagnostics(
        pd_.diagnose(pd_.join_factors({"rising": rising}, factors), False), rho, "SuperPoint", 4
    )
    assert md.startswith("# Where RPE is lost: SuperPoint, 4 validation pairs")
    assert "| rising | 4 | 3 |" in md


def test_rows_of_other_pairs_are_refused():
    pairs = pairs_table([0.1, 0.2, 0.3])
    factors = pd_.pair_factors(pairs, {"s": SpinningSequence(0.0)}, dt_s=0.4)
    rows = rpe_rows(pairs, [1.0, 2.0, 3.0]).iloc[:2]
    with pytest.raises(EinexusError, match="Ours's per-pair rows are not the pairs"):
        pd_.join_factors({"Ours": rows}, factors)
