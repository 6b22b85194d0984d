"""Where an event-based method loses against Image-Image on RPE, from per-pair rows on the same pairs.

Why: a student can match its teacher on the similarity metrics (Repeatability, VDA on the same instant) and
still trail it on relative pose. The RPE rows say where a pair is lost (keypoints, matches, matches that are
correct under the ground-truth epipolar geometry, RANSAC's pose inliers) and the pair itself says what makes
it hard for events:

* ``time_offset_s``: |image_t - event_t|, how far apart the two views are in time, and
  ``pair_rotation_deg``, the ground-truth rotation between them (the pair's own difficulty);
* ``window_rotation_deg`` and ``window_translation_m``: the camera's motion inside the event window
  [event_t - dt, event_t], which smears the events that the student sees, and which an image has not;
* ``num_events``: how many events the window holds.

Each factor splits the pairs into terciles (``FACTOR_BINS`` equal-count bins, the same pairs for every
method), and each bin gets, per method, the AUC@20 of its pose errors (``metrics.error_auc`` with the run's
``count_failures``) and the medians of the per-pair counts. ``rank_correlations`` gives, per method and
factor, Spearman's rho between the factor and the pose error (a failed pair ranks as the largest error).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import pandas as pd

from einexus.data.sequence import Sequence
from einexus.errors import EinexusError
from einexus.evaluate import pose
from einexus.evaluate.summary import item_errors
from einexus.geometry import relative_pose
from einexus.metrics import error_auc, rotation_error_deg
from einexus.pairs_file import pair_pose

PAIR_KEYS = ["sequence", "view0", "view1"]
FACTORS = ("time_offset_s", "pair_rotation_deg", "window_rotation_deg", "window_translation_m", "num_events")
FACTOR_BINS = 3
AUC_THRESHOLD_DEG = 20
# the RPE rows' per-pair counts and shares (num_kpts1 is the image side's, alike for every method;
# num_events is a factor)
COUNT_COLUMNS = tuple(
    c
    for c in pose.METRIC_COLUMNS
    if c not in ("status", "num_events", "num_kpts1", "err_R", "err_t", "pose_error")
)
DIAGNOSTIC_COLUMNS = [
    "method",
    "factor",
    "bin",
    "low",
    "high",
    "num_pairs",
    "num_ok",
    f"rpe_auc@{AUC_THRESHOLD_DEG}",
    "median_pose_error",
    *(f"median_{c}" for c in COUNT_COLUMNS),
]


def pair_factors(pairs: pd.DataFrame, seqs: Mapping[str, Sequence], dt_s: float) -> pd.DataFrame:
    """``PAIR_KEYS`` and the factors of each pair of a pairs file (``num_events`` comes with the RPE rows)."""
    rows = []
    for rec in pairs.to_dict("records"):
        seq = seqs[str(rec["sequence"])]
        t = float(rec["event_t"])
        start, end = seq.pose_at([t - dt_s, t])
        window = relative_pose(start, end)
        rows.append(
            {
                **{k: rec[k] for k in PAIR_KEYS},
                "time_offset_s": abs(float(rec["image_t"]) - t),
                "window_rotation_deg": rotation_error_deg(window[:3, :3], np.eye(3)),
                "window_translation_m": float(np.linalg.norm(window[:3, 3])),
                "pair_rotation_deg": rotation_error_deg(pair_pose(rec)[:3, :3], np.eye(3)),
            }
        )
    return pd.DataFrame(rows)


def _joined(items: pd.DataFrame, factors: pd.DataFrame, method: str) -> pd.DataFrame:
    keys = items[PAIR_KEYS].astype(str).agg("|".join, axis=1)
    expected = factors[PAIR_KEYS].astype(str).agg("|".join, axis=1)
    if sorted(keys) != sorted(expected):
        raise EinexusError(f"{method}'s per-pair rows are not the pairs of the pairs file")
    return factors.merge(items, on=PAIR_KEYS, how="left", suffixes=("", "_item"))


def _bin_row(
    method: str, factor: str, name: str, rows: pd.DataFrame, values: pd.Series, count_failures: bool
) -> dict:
    errors = item_errors(rows, "pose_error")
    ok = rows[rows["status"].astype(str) == "ok"]
    auc = error_auc(errors, [AUC_THRESHOLD_DEG], count_failures)[0] if len(rows) else np.nan
    finite = errors[np.isfinite(errors)]
    return {
        "method": method,
        "factor": factor,
        "bin": name,
        "low": float(values.min()) if len(values) else np.nan,
        "high": float(values.max()) if len(values) else np.nan,
        "num_pairs": len(rows),
        "num_ok": len(ok),
        f"rpe_auc@{AUC_THRESHOLD_DEG}": 100.0 * auc if np.isfinite(auc) else np.nan,
        "median_pose_error": float(np.median(finite)) if len(finite) else np.nan,
        **{f"median_{c}": float(rows[c].median()) for c in COUNT_COLUMNS},
    }


def factor_bins(factors: pd.DataFrame, factor: str, num_events: pd.Series) -> pd.Series:
    """Each pair's tercile of ``factor`` (0 = lowest), by rank so that ties split evenly and every method
    sees the same pairs in a bin (``num_events`` is the event-based methods' own column)."""
    values = num_events if factor == "num_events" else factors[factor]
    ranks = values.rank(method="first").to_numpy() - 1
    return pd.Series(np.floor(ranks * FACTOR_BINS / len(values)).astype(int), index=factors.index)


def join_factors(items: Mapping[str, pd.DataFrame], factors: pd.DataFrame) -> dict[str, pd.DataFrame]:
    """Method name -> its per-pair RPE rows joined to the factors of the same pairs (checked), in the order
    of ``factors``: what ``diagnose`` and ``rank_correlations`` read."""
    return {m: _joined(df, factors, m) for m, df in items.items()}


def diagnose(joined: Mapping[str, pd.DataFrame], count_failures: bool) -> pd.DataFrame:
    """``DIAGNOSTIC_COLUMNS`` per method: all pairs, then each factor's terciles (module docstring).

    ``joined``: ``join_factors``' tables. The event count that bins ``num_events`` is the first event-based
    method's (every event method reads the same windows). No methods give a table with no rows."""
    if not joined:
        return pd.DataFrame(columns=DIAGNOSTIC_COLUMNS)
    factors = next(iter(joined.values()))  # every joined table holds the factors, in one order
    event_counts = next((j["num_events"] for j in joined.values() if j["num_events"].notna().any()), None)
    splits = {  # factor -> (each pair's tercile, the factor's values): the same for every method
        f: (factor_bins(factors, f, event_counts), event_counts if f == "num_events" else factors[f])
        for f in FACTORS
        if f != "num_events" or event_counts is not None
    }
    rows = []
    for method, table in joined.items():
        rows.append(_bin_row(method, "all", "all", table, pd.Series(dtype=float), count_failures))
        for factor, (bins, values) in splits.items():
            for b in range(FACTOR_BINS):
                inside = (bins == b).to_numpy()
                name = f"{b + 1}/{FACTOR_BINS}"
                rows.append(_bin_row(method, factor, name, table[inside], values[inside], count_failures))
    return pd.DataFrame(rows, columns=DIAGNOSTIC_COLUMNS)


def rank_correlations(joined: Mapping[str, pd.DataFrame]) -> pd.DataFrame:
    """Per method (rows) and factor (columns) of ``join_factors``' tables, Spearman's rho between the factor
    and the pose error; a failed pair counts as the largest error. Pearson's correlation of the ranks, which
    needs no scipy."""
    out = {}
    for method, table in joined.items():
        errors = pd.Series(item_errors(table, "pose_error"), index=table.index).rank()
        values = {f: table[f] for f in FACTORS if table[f].notna().all()}
        out[method] = {f: float(v.rank().corr(errors)) for f, v in values.items()}
    return pd.DataFrame.from_dict(out, orient="index")


def _cell(value: float, digits: int) -> str:
    return "" if not np.isfinite(value) else f"{value:.{digits}f}"


def markdown_diagnostics(
    table: pd.DataFrame, correlations: pd.DataFrame, extractor: str, num_pairs: int
) -> str:
    """The diagnostics as Markdown: all pairs, each factor's terciles, and the rank correlations."""
    auc = f"rpe_auc@{AUC_THRESHOLD_DEG}"
    lines = [
        f"# Where RPE is lost: {extractor}, {num_pairs} validation pairs of the training sequences",
        "",
        "Medians over the pairs; `correct`: matches within RANSAC's 1 px of their ground-truth epipolar",
        "line (`at 3 px`: within 3 px, the right point poorly localised too); `precision`: the 1 px share",
        "of the matches; `inliers`: RANSAC's, after the cheirality check.",
        "",
        "| method | pairs | ok | AUC@20 | median error (deg) | keypoints | matches | correct | at 3 px"
        " | precision | inliers |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in table[table["factor"] == "all"].to_dict("records"):
        lines.append(
            f"| {r['method']} | {r['num_pairs']} | {r['num_ok']} | {_cell(r[auc], 2)}"
            f" | {_cell(r['median_pose_error'], 2)} | {_cell(r['median_num_kpts0'], 0)}"
            f" | {_cell(r['median_num_matches'], 0)} | {_cell(r['median_num_correct'], 0)}"
            f" | {_cell(r['median_num_correct_3px'], 0)}"
            f" | {_cell(r['median_match_precision'], 3)} | {_cell(r['median_num_inliers'], 0)} |"
        )
    methods = list(dict.fromkeys(table["method"]))
    for factor in FACTORS:
        part = table[table["factor"] == factor]
        if part.empty:
            continue
        lines += ["", f"## AUC@20 and correct matches by `{factor}`", ""]
        lines.append("| tercile | range | " + " | ".join(f"{m}: AUC@20 / correct" for m in methods) + " |")
        lines.append("|---|---|" + "---:|" * len(methods))
        for name in dict.fromkeys(part["bin"]):
            cells = part[part["bin"] == name].set_index("method")
            first = cells.iloc[0]
            values = " | ".join(
                f"{_cell(cells.loc[m, auc], 2)} / {_cell(cells.loc[m, 'median_num_correct'], 0)}"
                for m in methods
            )
            lines.append(f"| {name} | {first['low']:.3g} to {first['high']:.3g} | {values} |")
    lines += ["", "## Spearman's rho of the pose error with each factor", ""]
    columns = list(correlations.columns)
    lines.append("| method | " + " | ".join(f"`{c}`" for c in columns) + " |")
    lines.append("|---|" + "---:|" * len(columns))
    for method, r in correlations.iterrows():
        lines.append(f"| {method} | " + " | ".join(_cell(r[c], 2) for c in columns) + " |")
    return "\n".join(lines) + "\n"
