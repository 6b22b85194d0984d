"""The paper's tables rebuilt from evaluation summaries, each reproduced number beside the paper's.

A table is a ``TableSpec``: which summaries it takes (task), which leading columns name a row, which
metrics it shows, and how a row finds its row in the paper's table (``einexus.report.reference``).
Rows are never listed here: any (extractor, method, matcher, ...) that a summary brings becomes a row,
with empty paper columns where the paper has no such row, in the table's own order (extractor, method,
matcher or representation), rows that could not run among them. Every metric with a paper value gets a
``<metric>_paper`` column right after it; the Markdown rendering merges the two as ``reproduced (paper)``,
reads an empty metric (over no items, or not run) as ``n/a``, and moves each row's weights into one
numbered list under the table.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import pandas as pd

from einexus.errors import DataError, EinexusError
from einexus.io import write_csv_and_runs, write_text_atomic
from einexus.names import (
    BASELINE_DISPLAY_NAMES,
    EXTRACTOR_DISPLAY_NAMES,
    EXTRACTORS,
    IMAGE_IMAGE,
    LIGHTGLUE_INITS,
    OURS,
    TEACHER_ON_EVENTS,
    TRAINED_LIGHTGLUE_INITS,
)
from einexus.report.reference import PAPER_ABLATION_EXTRACTOR, load_reference
from einexus.report.summaries import TASK_METRICS, Summary

PAPER_SUFFIX = "_paper"
INTER_METHODS = (TEACHER_ON_EVENTS, OURS)  # an event extractor against the frame extractor
BASELINE_ORDER = tuple(BASELINE_DISPLAY_NAMES.values())  # names.BASELINES' order, then any other by name
# the paper's matchers; the released LightGlue (no training here: the anchor) before the f.t. started from it
MATCHER_ORDER = ("MNN", *(LIGHTGLUE_INITS[init] for init in ("scratch", "released", "finetune")))
REPRESENTATIONS = {
    "stack": "Event Stack",
    "time_surface": "Time Surface",
    "voxel": "Voxel Grid",
    "count_image": "Count Image",  # what the teacher sees in "Teacher on events"
}
LOSS_TERMS = ("feats", "score", "desc")
NOT_RUN_PREFIX = "not run: "  # a not-run row's weights cell: this, then why
FAILURE_KINDS = "failure_kinds"  # similarity tables: the summary's failed frames by status
SIMILARITY_FAILURES = (
    "A failed frame (`failures`; by status in `failure_kinds`) is one without a homography estimate: "
    "`no_events` (empty window), `no_keypoints` (either side has none), `too_few_matches` (fewer matches "
    "than the homography needs) or `homography_failed`. Repeatability, VDD, VDA, MMA and MR are means over "
    "every frame where they are defined (keypoints on both sides; VDD and VDA also need a keypoint pair "
    "within ε), so a frame that failed only at matching or homography still counts in them; the HE inlier "
    "ratio is over ok frames, the HE ratios score a failed frame as a miss, the HE AUCs follow "
    "`count_failures`."
)


def _norm(value: Any) -> str:
    return str(value).strip().casefold()


def _rank(value: str, order: tuple[str, ...]) -> tuple[int, str]:
    """Position in ``order`` (case-insensitive), unknown values after it in alphabetical order."""
    known = [_norm(v) for v in order]
    return (known.index(_norm(value)), "") if _norm(value) in known else (len(order), _norm(value))


def extractor_name(s: Summary) -> str:
    return EXTRACTOR_DISPLAY_NAMES[s.extractor]


def modality(method: str) -> str:
    """'inter' for an event extractor matched against frames, 'intra' for frame-frame comparisons."""
    return "inter" if _norm(method) in [_norm(m) for m in INTER_METHODS] else "intra"


def method_rank(method: str) -> tuple:
    """Image-Image, then the baselines (E2VID+, HyperE2VID, others by name), Teacher on events, Ours."""
    if _norm(method) == _norm(IMAGE_IMAGE):
        return (0, 0, "")
    if modality(method) == "inter":
        return (2, *_rank(method, INTER_METHODS))
    return (1, *_rank(method, BASELINE_ORDER))


def is_baseline(method: str) -> bool:
    """A reconstruction baseline: frame-frame matching on frames a network made from the events."""
    return modality(method) == "intra" and _norm(method) != _norm(IMAGE_IMAGE)


def weights_label(s: Summary) -> str:
    """The teacher's weights, and for a student, a reconstruction network or a trained matcher also theirs
    (a baseline's summary keeps its network's weights in ``student_source``, the event side's column)."""
    if not (s.student_source or s.matcher_source):
        return s.teacher_source
    parts = [f"teacher: {s.teacher_source}"]
    event_side = "reconstruction" if is_baseline(s.method) else "student"
    parts += [f"{event_side}: {s.student_source}"] if s.student_source else []
    parts += [f"matcher: {s.matcher_source}"] if s.matcher_source else []
    return ", ".join(parts)


def representation_name(s: Summary) -> str:
    return REPRESENTATIONS.get(s.representation, s.representation)


def representation_label(s: Summary) -> str:
    """Table 4's row name: the input representation for Ours, the method's name for a baseline."""
    return representation_name(s) if _norm(s.method) == _norm(OURS) else s.method


def loss_flags(s: Summary) -> dict[str, int]:
    """``{"l_feats": 0/1, "l_score": 0/1, "l_desc": 0/1}`` from ``losses`` such as 'score+desc'."""
    terms = [t.strip() for t in s.losses.split("+") if t.strip()]
    if not terms:
        raise DataError(s.path, "column 'losses' is empty; the loss ablation needs it")
    unknown = [t for t in terms if t not in LOSS_TERMS]
    if unknown:
        known = "+".join(LOSS_TERMS)
        raise DataError(s.path, f"unknown loss term {unknown[0]!r} in {s.losses!r}; known: {known}")
    return {f"l_{t}": int(t in terms) for t in LOSS_TERMS}


class RowName(Protocol):
    """What orders an RPE row: a summary, or a row that could not run (``NotRun``); both frozen."""

    @property
    def extractor(self) -> str: ...
    @property
    def method(self) -> str: ...
    @property
    def matcher(self) -> str: ...


def _rpe_order(r: RowName) -> tuple:
    """The RPE tables' order: extractor (``EXTRACTORS``), method (``method_rank``), then matcher
    (``MATCHER_ORDER``)."""
    return (EXTRACTORS.index(r.extractor), method_rank(r.method), _rank(r.matcher, MATCHER_ORDER))


def _is_paper_ablation_ours(s: Summary) -> bool:
    return s.extractor == PAPER_ABLATION_EXTRACTOR and _norm(s.method) == _norm(OURS)


@dataclass(frozen=True)
class TableSpec:
    """How one of the paper's tables is rebuilt (see the module docstring)."""

    name: str
    title: str
    dataset: str  # the summaries' dataset (mvsec, ec): a table never mixes benchmarks
    task: str
    count_column: str  # what num_items counts: pairs or frames
    paper_metrics: tuple[str, ...]  # shown with the paper's value
    extra_metrics: tuple[str, ...]  # shown without (the paper has none for them)
    identity: Callable[[Summary], dict[str, Any]]  # the leading columns
    key_columns: tuple[str, ...]  # of the leading columns, those that name a row (no two alike)
    order: Callable[[Summary], tuple]
    paper_key: Callable[[Summary], tuple | None]  # None: the paper has no such row
    reference_key: Callable[[pd.Series], tuple]
    note: str = ""  # what its Markdown says beyond the common note (scope, columns left unmatched)

    @property
    def metrics(self) -> tuple[str, ...]:
        return self.paper_metrics + self.extra_metrics

    @property
    def identity_columns(self) -> tuple[str, ...]:
        return IDENTITY_COLUMNS[self.name]


def _rpe_identity(s: Summary) -> dict[str, Any]:
    return {
        "extractor": extractor_name(s),
        "modality": modality(s.method),
        "method": s.method,
        "matcher": s.matcher,
        "weights": weights_label(s),
    }


def _similarity_identity(s: Summary) -> dict[str, Any]:
    return {
        "extractor": extractor_name(s),
        "method": s.method,
        "modality": modality(s.method),
        "weights": weights_label(s),
    }


def _representation_identity(s: Summary) -> dict[str, Any]:
    return {
        "extractor": extractor_name(s),
        "representation": representation_label(s),
        "method": s.method,
        "weights": weights_label(s),
    }


def _loss_identity(s: Summary) -> dict[str, Any]:
    return {
        **loss_flags(s),
        "extractor": extractor_name(s),
        "method": s.method,
        "representation": representation_name(s),
        "weights": weights_label(s),
    }


RPE_IDENTITY = ("extractor", "modality", "method", "matcher", "weights")
IDENTITY_COLUMNS = {"rpe_mvsec": RPE_IDENTITY, "rpe_ec": RPE_IDENTITY}  # the tables that take not-run rows


def _extractor_rank(s: Summary) -> int:
    return EXTRACTORS.index(s.extractor)


SIMILARITY_PAPER = ("repeatability@1", "repeatability@3", "vdd@1", "vdd@3", "vda@1", "vda@3")
ABLATION_METRICS = ("repeatability@1", "vdd@1", "vda@1")
MMA_HE_PAPER = tuple(
    m for m in TASK_METRICS["similarity"] if m.startswith(("mma@", "mr", "he_"))
)  # mma@{1,3}, mr, he_inlier, he_ratio@{3,5,10}, he_auc@{3,5,10}
# The supplement's EC table names its reconstruction row "E2VID"; everywhere else the paper's baseline is
# E2VID+ (Stoffregen et al.'s retraining), the network einexus runs, so that row is read as E2VID+.
REFERENCE_ALIASES = {"e2vid": "e2vid+"}


def _reference_method(value: Any) -> str:
    return REFERENCE_ALIASES.get(_norm(value), _norm(value))


def _frame_spec(
    name: str,
    title: str,
    dataset: str,
    paper_metrics: tuple[str, ...],
    extra_metrics: tuple[str, ...],
    reference_key: Callable[[pd.Series], tuple],
) -> TableSpec:
    """Table 1 and the EC MMA/HE table: one row per (extractor, method) of per-frame similarity summaries."""
    return TableSpec(
        name=name,
        title=title,
        dataset=dataset,
        task="similarity",
        count_column="num_frames",
        paper_metrics=paper_metrics,
        extra_metrics=extra_metrics,
        identity=_similarity_identity,
        key_columns=("extractor", "method"),
        order=lambda s: (_extractor_rank(s), method_rank(s.method)),
        paper_key=lambda s: (_norm(extractor_name(s)), _norm(s.method)),
        reference_key=reference_key,
    )


def _rpe_spec(name: str, title: str, dataset: str) -> TableSpec:
    """Tables 2 and 3: one row per (extractor, method, matcher)."""
    return TableSpec(
        name=name,
        title=title,
        dataset=dataset,
        task="rpe",
        count_column="num_pairs",
        paper_metrics=TASK_METRICS["rpe"],
        extra_metrics=(),
        identity=_rpe_identity,
        key_columns=("extractor", "method", "matcher"),
        order=_rpe_order,
        paper_key=lambda s: (_norm(extractor_name(s)), _norm(s.method), _norm(s.matcher)),
        reference_key=lambda r: (_norm(r["extractor"]), _norm(r["method"]), _norm(r["matcher"])),
    )


TABLES: dict[str, TableSpec] = {
    spec.name: spec
    for spec in (
        _rpe_spec("rpe_mvsec", "Table 2: relative pose estimation on MVSEC-RPE", "mvsec"),
        _rpe_spec("rpe_ec", "Table 3: relative pose estimation on EC-RPE", "ec"),
        _frame_spec(
            "similarity",
            "Table 1: keypoint and descriptor similarity on MVSEC",
            "mvsec",
            SIMILARITY_PAPER,
            tuple(m for m in TASK_METRICS["similarity"] if m not in SIMILARITY_PAPER),
            lambda r: (_norm(r["extractor"]), _norm(r["method"])),
        ),
        TableSpec(
            name="representation",
            title="Table 4: event representations (SuperPoint)",
            dataset="mvsec",
            task="similarity",
            count_column="num_frames",
            paper_metrics=ABLATION_METRICS,
            extra_metrics=(),
            identity=_representation_identity,
            key_columns=("extractor", "representation", "method"),
            order=lambda s: (
                _extractor_rank(s),
                method_rank(s.method),
                _rank(s.representation, tuple(REPRESENTATIONS)),
            ),
            paper_key=lambda s: (
                (_norm(representation_label(s)),) if s.extractor == PAPER_ABLATION_EXTRACTOR else None
            ),
            reference_key=lambda r: (_norm(r["representation"]),),
        ),
        TableSpec(
            name="loss_ablation",
            title="Table 5: loss ablation (SuperPoint)",
            dataset="mvsec",
            task="similarity",
            count_column="num_frames",
            paper_metrics=ABLATION_METRICS,
            extra_metrics=(),
            identity=_loss_identity,
            key_columns=("l_feats", "l_score", "l_desc", "extractor", "method", "representation"),
            order=lambda s: _loss_order(loss_flags(s), s),
            paper_key=lambda s: tuple(loss_flags(s).values()) if _is_paper_ablation_ours(s) else None,
            reference_key=lambda r: (int(r["l_feats"]), int(r["l_score"]), int(r["l_desc"])),
        ),
        TableSpec(
            name="evimo2",
            title="Supplement: relative pose of a depth-aware event + RGB rig (EVIMO2 experiment, synthetic)",
            dataset="evimo2",
            task="rpe",
            count_column="num_pairs",
            paper_metrics=tuple(m for m in TASK_METRICS["rpe"] if m != "rpe_inlier"),
            extra_metrics=("rpe_inlier",),
            identity=_rpe_identity,
            key_columns=("extractor", "method", "matcher"),
            order=_rpe_order,
            paper_key=lambda s: (_norm(s.method),),  # the paper's rows name only the method
            reference_key=lambda r: (_norm(r["method"]),),
            note=(
                "Synthetic rig, not EVIMO2's recordings: the ground truth is the extrinsic pose between the "
                "event camera and the RGB camera. Matchers: MNN, and for Ours also a LightGlue trained on "
                "the rig (event windows against the RGB camera's original frames); the paper's rows name "
                "only the method, so both Ours rows show its Ours row. The "
                "paper's `avg_pose_error` is not reproduced: the RPE summary has no such column."
            ),
        ),
        _frame_spec(
            "mma_he_ec",
            "Supplement: MMA, MR and homography estimation on EC (events and frame at one time)",
            "ec",
            MMA_HE_PAPER,
            (),
            lambda r: (_norm(r["extractor"]), _reference_method(r["method"])),
        ),
    )
}


def _loss_order(flags: dict[str, int], s: Summary) -> tuple:
    """Fewer loss terms first; among equals the score loss before the descriptor loss (the paper's order)."""
    f, sc, d = flags["l_feats"], flags["l_score"], flags["l_desc"]
    return (_extractor_rank(s), method_rank(s.method), f + sc + d, f, 1 - sc, d)


def table_spec(name: str) -> TableSpec:
    if name not in TABLES:
        raise EinexusError(f"unknown table {name!r}; expected one of {', '.join(TABLES)}")
    return TABLES[name]


def paper_lookup(
    reference: pd.DataFrame, key: Callable[[pd.Series], tuple], metrics: tuple[str, ...], name: str
) -> dict[tuple, dict[str, float]]:
    """The paper's metric values by row key; a reference table lacking a metric is a packaging error."""
    missing = [m for m in metrics if m not in reference.columns]
    if missing:
        raise EinexusError(f"the paper's table '{name}' has no column '{missing[0]}'")
    out: dict[tuple, dict[str, float]] = {}
    for _, row in reference.iterrows():
        out[key(row)] = {m: float(row[m]) for m in metrics}
    return out


def check_unique(summaries: list[Summary], key: Callable[[Summary], tuple], what: str) -> None:
    """One-line DataError naming both files when two summaries would fill the same row."""
    seen: dict[tuple, Summary] = {}
    for s in summaries:
        k = key(s)
        if k in seen:
            shown = ", ".join(str(v) for v in k)
            raise DataError(s.path, f"same {what} ({shown}) as {seen[k].path}")
        seen[k] = s


@dataclass(frozen=True)
class NotRun:
    """A row the workflow could not produce (e.g. no official weights offline) and why; shown empty."""

    extractor: str  # registry name
    method: str
    matcher: str
    reason: str

    @classmethod
    def parse(cls, text: str) -> NotRun:
        """From ``extractor|method|matcher|reason``."""
        parts = text.split("|", 3)
        if len(parts) != 4 or parts[0] not in EXTRACTORS:
            raise EinexusError(f"not-run row {text!r}: expected 'extractor|method|matcher|reason'")
        return cls(*parts)


def _not_run_row(spec: TableSpec, row: NotRun, paper: dict[tuple, dict[str, float]]) -> dict[str, Any]:
    name = EXTRACTOR_DISPLAY_NAMES[row.extractor]
    out: dict[str, Any] = {
        "extractor": name,
        "modality": modality(row.method),
        "method": row.method,
        "matcher": row.matcher,
        "weights": NOT_RUN_PREFIX + row.reason,
    }
    out = {c: out.get(c, "") for c in spec.identity_columns}
    out |= {spec.count_column: pd.NA, "failures": pd.NA}
    values = paper.get((_norm(name), _norm(row.method), _norm(row.matcher)))
    for m in spec.paper_metrics:
        out[m] = math.nan
        out[m + PAPER_SUFFIX] = values[m] if values else math.nan
    for m in spec.extra_metrics:
        out[m] = math.nan
    out["run_id"] = ""
    return out


def build_table(name: str, summaries: list[Summary], not_run: tuple[NotRun, ...] = ()) -> pd.DataFrame:
    """Table ``name`` from validated summaries, the paper's values beside the reproduced ones; ``not_run``
    rows (RPE tables only) take their place in the table's order, with their reason in the weights column
    and no numbers. Similarity tables also name their failed frames' statuses (``failure_kinds``)."""
    spec = table_spec(name)
    if not_run and spec.name not in IDENTITY_COLUMNS:
        raise EinexusError(f"table '{name}' takes no not-run rows")
    for s in summaries:
        if s.task != spec.task:
            raise DataError(s.path, f"task is '{s.task}', table '{name}' needs '{spec.task}' summaries")
        if s.dataset != spec.dataset:
            raise DataError(s.path, f"dataset is '{s.dataset}', table '{name}' is on '{spec.dataset}'")
    check_unique(summaries, lambda s: tuple(spec.identity(s)[c] for c in spec.key_columns), "row")
    paper = paper_lookup(load_reference(name), spec.reference_key, spec.paper_metrics, name)
    rows: list[tuple[tuple, dict[str, Any]]] = []
    for s in summaries:
        key = spec.paper_key(s)
        values = paper.get(key) if key is not None else None
        row: dict[str, Any] = {**spec.identity(s), spec.count_column: s.num_items, "failures": s.num_failed}
        if spec.task == "similarity":
            row[FAILURE_KINDS] = s.failures
        for m in spec.paper_metrics:
            row[m] = s.metrics[m]
            row[m + PAPER_SUFFIX] = values[m] if values else math.nan
        for m in spec.extra_metrics:
            row[m] = s.metrics[m]
        row["run_id"] = s.run_id
        rows.append((spec.order(s), row))
    rows += [(_rpe_order(r), _not_run_row(spec, r, paper)) for r in not_run]  # only RPE tables take them
    df = pd.DataFrame([row for _, row in sorted(rows, key=lambda kr: kr[0])])
    for column in (spec.count_column, "failures", "l_feats", "l_score", "l_desc"):
        if column in df:
            df[column] = df[column].astype("Int64")
    return df


# --- writing ---------------------------------------------------------------------------------------------


def format_number(value: Any) -> str:
    """A cell: empty for a missing value, integers as such, other numbers with up to three decimals."""
    if value is None or (isinstance(value, float) and math.isnan(value)) or value is pd.NA:
        return ""
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        if float(value).is_integer():
            return str(int(value))
        text = f"{float(value):.3f}".rstrip("0").rstrip(".")
        return text if text not in ("", "-0") else "0"
    return str(value)


def _numeric(series: pd.Series) -> bool:
    return pd.api.types.is_numeric_dtype(series.dtype) and not pd.api.types.is_bool_dtype(series.dtype)


def markdown_table(df: pd.DataFrame, metrics: tuple[str, ...] = ()) -> str:
    """A GitHub Markdown table; ``<m>`` and ``<m>_paper`` merge into one ``reproduced (paper)`` cell, and an
    empty cell of ``metrics`` or beside a paper value reads ``n/a`` (no measurement, not a zero)."""
    columns = [c for c in df.columns if not (c.endswith(PAPER_SUFFIX) and c.removesuffix(PAPER_SUFFIX) in df)]
    cells = []
    for _, row in df.iterrows():
        line = []
        for c in columns:
            text = format_number(row[c])
            paper = format_number(row.get(c + PAPER_SUFFIX)) if c + PAPER_SUFFIX in df else ""
            if not text and (c in metrics or paper):
                text = "n/a"
            if paper:
                text = f"{text} ({paper})"
            line.append(text.replace("|", "\\|"))
        cells.append(line)
    right = [_numeric(df[c]) for c in columns]
    out = ["| " + " | ".join(c.replace("|", "\\|") for c in columns) + " |"]
    out.append("|" + "|".join("---:" if r else ":---" for r in right) + "|")
    out += ["| " + " | ".join(line) + " |" for line in cells]
    return "\n".join(out) + "\n"


def weights_footnotes(df: pd.DataFrame) -> tuple[pd.DataFrame, str]:
    """``df`` with each weights cell replaced by its footnote's ``[k]``, and the numbered list under the
    table: each distinct weights string once, in row order. Why: the strings are long, and many rows share
    one. A row that could not run reads ``not run [k]``, its footnote says why."""
    notes = list(dict.fromkeys(df["weights"]))
    number = {w: k for k, w in enumerate(notes, 1)}

    def cell(w: str) -> str:
        return f"not run [{number[w]}]" if w.startswith(NOT_RUN_PREFIX) else f"[{number[w]}]"

    listing = "\n".join(f"{k}. {w or 'not named'}" for k, w in enumerate(notes, 1))
    return df.assign(weights=df["weights"].map(cell)), listing + "\n"


def markdown_document(
    title: str,
    df: pd.DataFrame,
    dataset: str,
    count_failures: tuple[str, ...] = (),
    runs_file: str = "",
    extra_note: str = "",
    percent_aucs: bool = True,
    metrics: tuple[str, ...] = (),
    preset: str = "none",
) -> str:
    """Title, a short note (units, where the numbers come from, ``extra_note``), the table, then the
    numbered list of the rows' weights (``weights_footnotes``).

    ``runs_file``: where each row's MLflow run id is (else the table's ``run_id`` column); ``metrics``: the
    columns whose empty cells read ``n/a``; ``preset``: the scale preset the table was built at."""
    where = f"`{runs_file}`" if runs_file else "`run_id`"
    note = [
        f"Reproduced on `{dataset}` with the `{preset}` preset; each row is an evaluation run, named "
        f"(MLflow) in {where}. "
        "Cells read `reproduced (paper)` where the paper reports that row, else just `reproduced`.",
        "A row's `weights` `[k]` is the k-th entry of the list under the table." if "weights" in df else "",
    ]
    shown = [m for m in metrics if m in df]
    if shown and df[shown].isna().any().any():
        note.append(
            "`n/a`: no measurement, not a zero (a row not run, or a metric over no items: an AUC where "
            "every pair failed and failures are left out, a mean with nothing to average); `failures` says "
            "how many items failed."
        )
    if percent_aucs and any("auc" in c for c in df.columns):
        note.append("AUCs are percentages, as in the paper.")
        if count_failures:
            note.append(
                f"`count_failures` = {', '.join(count_failures)} (True: failed items enter the AUCs as "
                "infinite errors; False: they are left out, as in the authors' code)."
            )
    if any(c.startswith("vda") for c in df.columns):
        note.append("VDA is in degrees.")
    note.append(extra_note)
    head = f"# {title}\n\n" + " ".join(n for n in note if n) + "\n\n"
    if "weights" not in df:
        return head + markdown_table(df, metrics)
    table, listing = weights_footnotes(df)
    return head + markdown_table(table, metrics) + "\nWeights:\n\n" + listing


def trained_below_mnn(df: pd.DataFrame, metric: str = "rpe_auc@20") -> str:
    """The RPE Markdown's note on the LightGlues trained here that end below MNN, for the same extractor
    and method on the same pairs: rows this preset's training steps did not make worth their cost, said
    beside the table rather than left for the reader to find (results/claims.md tests each difference)."""
    if metric not in df or "matcher" not in df:
        return ""
    mnn = df[df["matcher"] == "MNN"].set_index(["extractor", "method"])[metric]
    trained = {LIGHTGLUE_INITS[i] for i in TRAINED_LIGHTGLUE_INITS}
    below = []
    for r in df[df["matcher"].isin(trained)].to_dict("records"):
        base = mnn.get((r["extractor"], r["method"]), math.nan)
        if r[metric] < base:  # False for a NaN on either side
            below.append(f"{r['extractor']} {r['method']} {r['matcher']} {r[metric]:.2f} (MNN {base:.2f})")
    if not below:
        return ""
    return (
        f"Trained here and still below MNN's {metric} on the same pairs, so not trained meaningfully at "
        f"this preset's steps: {'; '.join(below)}. `results/claims.md` gives each such difference its "
        "95% interval."
    )


def write_table(
    name: str,
    summaries: list[Summary],
    out_csv: Path,
    out_md: Path,
    out_runs: Path,
    not_run: tuple[NotRun, ...] = (),
    preset: str = "none",
) -> pd.DataFrame:
    """Build table ``name`` and write its CSV, Markdown and runs CSV atomically; returns it with ``run_id``.

    Each row's MLflow run id goes to ``out_runs`` (the row's key columns and ``run_id``), not into the
    table: run ids are random, and the same config must give byte-identical tables in any clone.
    """
    df = build_table(name, summaries, not_run)
    spec = table_spec(name)
    table = write_csv_and_runs(df, list(spec.key_columns), out_csv, out_runs)
    policy = tuple(sorted({s.count_failures for s in summaries if s.count_failures}))
    notes = (spec.note, SIMILARITY_FAILURES if spec.task == "similarity" else "", trained_below_mnn(table))
    note = " ".join(n for n in notes if n)
    dataset = summaries[0].dataset
    text = markdown_document(
        spec.title, table, dataset, policy, out_runs.name, note, metrics=spec.metrics, preset=preset
    )
    write_text_atomic(out_md, text)
    return df
