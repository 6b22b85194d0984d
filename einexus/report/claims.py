"""The paper's claims, each tested on this run's per-item results with a paired bootstrap.

Why a table of its own: the tables put each reproduced number beside the paper's, but on 60 pairs a
difference of a few AUC points between two methods may be noise. Here every claim that the tables can test
gets a verdict from the per-pair (or per-frame) rows, not from the two summary numbers alone.

* A claim compares method A with method B on one metric: AUC@20 of the pose error for the RPE tables
  (computed by ``metrics.error_auc`` from the per-pair errors, with the summaries' ``count_failures``), and
  the paper's Repeatability@1, VDD@1 and VDA@1 (means over the frames where they are defined, as in the
  summaries) for the representation and loss ablations and the temporal figure.
* ``difference`` is A's advantage over B in the metric's better direction: A - B where higher is better
  (AUC, repeatability), B - A where lower is better (VDD, VDA). So positive always favours A.
* Its 95% interval comes from a bootstrap over the items: each resample draws item indices with
  replacement, once, and both methods are scored on the *same* indices (items are matched by the identity
  columns that precede ``status`` in the per-item files: sequence, views and frame indices). The
  resampling is seeded from the config's seed and the claim's own identity, so the table is the same on
  every run and does not depend on which other claims are in it.
* Verdict: ``holds`` when the interval lies above zero, ``contradicted`` when it lies below, ``within
  noise`` otherwise; ``not run`` when either method's row could not be produced (its reason in ``note``),
  with no reproduced numbers at all; ``not measured`` when a method ran but its metric is over no items
  (every pair failed with ``count_failures`` false, or no frame where the metric is defined: the summary's
  NaN), so that there is nothing to compare. A resample in which a side has no such item is left out of
  the interval.
* The temporal claim (the best inference window is the training window) compares the trained window with
  the best of the other inference windows: ``difference`` is the trained window's margin over the best
  other one, and each bootstrap resample picks that best other window again on its own frames, so the
  choice of B is part of what the interval covers. B's reproduced value is the best other window on all
  frames; B's paper value is the paper's best among the same other windows.

The paper's values come from the packaged reference tables (``report.reference``); a table that is missing
leaves its paper columns empty, and the Markdown says so.
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from einexus.errors import DataError, EinexusError
from einexus.evaluate.summary import item_errors
from einexus.metrics import error_auc
from einexus.names import (
    EXTRACTOR_DISPLAY_NAMES,
    EXTRACTORS,
    IMAGE_IMAGE,
    LIGHTGLUE_INITS,
    OURS,
    REPRESENTATION_NAMES,
    TEACHER_ON_EVENTS,
)
from einexus.report.reference import PAPER_ABLATION_EXTRACTOR, load_reference
from einexus.report.summaries import Summary
from einexus.report.tables import (
    BASELINE_ORDER,
    LOSS_TERMS,
    MATCHER_ORDER,
    REFERENCE_ALIASES,
    NotRun,
    format_number,
    is_baseline,
    loss_flags,
    representation_name,
)

CONFIDENCE = 0.95
AUC_THRESHOLD_DEG = 20
AUC_METRIC = f"rpe_auc@{AUC_THRESHOLD_DEG}"
SIMILARITY_METRICS = ("repeatability@1", "vdd@1", "vda@1")  # the ablation tables' paper columns
TEMPORAL_METRICS = ("repeatability@1", "vda@1")  # Fig. 6's
LOWER_IS_BETTER = frozenset({"vdd@1", "vda@1"})
DATASET_NAMES = {"mvsec": "MVSEC", "ec": "EC"}
RPE_REFERENCE = {"mvsec": "rpe_mvsec", "ec": "rpe_ec"}
REFERENCE_NAMES = ("rpe_mvsec", "rpe_ec", "representation", "loss_ablation", "temporal")
MNN = "MNN"
VOXEL = "voxel"
FULL_LOSS = "+".join(LOSS_TERMS)
CLAIMS = (
    f"{OURS} beats the reconstruction baselines",
    "LightGlue beats MNN",
    "f.t. beats f.s.",
    f"{OURS} beats {TEACHER_ON_EVENTS}",
    "the voxel grid beats the other representations",
    "the full loss beats the partial losses",
    "the best inference Δt is the trained Δt",
)
HOLDS, CONTRADICTED, NOISE, NOT_RUN = "holds", "contradicted", "within noise", "not run"
NOT_MEASURED = "not measured"
VERDICTS = (HOLDS, CONTRADICTED, NOISE, NOT_RUN, NOT_MEASURED)
COLUMNS = [
    "claim",
    "dataset",
    "extractor",
    "matcher",
    "setting",
    "metric",
    "method_a",
    "method_b",
    "num_items",
    "a",
    "b",
    "difference",
    "ci_low",
    "ci_high",
    "paper_a",
    "paper_b",
    "verdict",
    "note",
]
KEY_COLUMNS = ["claim", "dataset", "extractor", "matcher", "setting", "metric", "method_a", "method_b"]

Indices = np.ndarray  # (resamples, items) item indices; row 0 of a point estimate is arange(items)
Statistic = Callable[[Indices], np.ndarray]  # one value per row of indices


# --- inputs ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Evaluation:
    """One evaluation job: its summary (checked against its MLflow run) and its per-item rows."""

    summary: Summary
    items: pd.DataFrame


@dataclass(frozen=True)
class Missing:
    """An RPE row the workflow could not produce: ``dataset|extractor|method|matcher|reason``."""

    dataset: str
    row: NotRun

    @classmethod
    def parse(cls, text: str) -> Missing:
        dataset, _, rest = text.partition("|")
        if dataset not in DATASET_NAMES:
            raise EinexusError(f"not-run row {text!r}: expected 'dataset|extractor|method|matcher|reason'")
        return cls(dataset, NotRun.parse(rest))


def item_keys(items: pd.DataFrame, path: object) -> pd.Index:
    """Each item's identity: the columns before ``status`` (sequence, views, frame index), as text."""
    columns = list(items.columns)
    if "status" not in columns or columns.index("status") == 0:
        raise DataError(str(path), "per-item file has no identity columns before 'status'")
    ident = items[columns[: columns.index("status")]].astype(str)
    keys = pd.Index(ident.agg("|".join, axis=1))
    if keys.has_duplicates:
        raise DataError(str(path), f"item {keys[keys.duplicated()][0]!r} appears twice")
    return keys


def count_failures_of(s: Summary) -> bool:
    """The AUC policy that the evaluation used (``evaluate.summary``), kept as text in the summary."""
    text = s.count_failures.strip().casefold()
    if text not in ("true", "false"):
        raise DataError(s.path, f"column 'count_failures' is {s.count_failures!r}, not True or False")
    return text == "true"


# --- statistics ------------------------------------------------------------------------------------------


def auc_statistic(errors: np.ndarray, count_failures: bool) -> Statistic:
    """AUC@20 (percent) of the resampled per-pair errors, by ``metrics.error_auc`` as in the summaries."""

    def stat(idx: Indices) -> np.ndarray:
        return np.array(
            [100.0 * error_auc(errors[row], [AUC_THRESHOLD_DEG], count_failures)[0] for row in idx]
        )

    return stat


def mean_statistic(values: np.ndarray) -> Statistic:
    """The mean over the resampled items where the value is finite (the summaries' means); NaN if none."""

    def stat(idx: Indices) -> np.ndarray:
        v = values[idx]
        finite = np.isfinite(v)
        count = finite.sum(axis=1)
        total = np.where(finite, v, 0.0).sum(axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(count > 0, total / np.maximum(count, 1), np.nan)

    return stat


def claim_seed(seed: int, identity: Sequence[str]) -> list[int]:
    """The claim's own seed: the config's seed and a stable hash of what the claim compares."""
    return [int(seed), zlib.crc32("|".join(identity).encode("utf-8"))]


def paired_bootstrap(
    difference: Statistic, num_items: int, resamples: int, seed: Sequence[int], confidence: float = CONFIDENCE
) -> tuple[float, float, float]:
    """``(point, low, high)``: the difference on all items and its percentile interval.

    ``difference`` scores both methods on the same index rows, which is what makes the bootstrap paired:
    item-level noise common to both methods cancels in each resample."""
    if num_items <= 0:
        raise EinexusError("a claim needs at least one item")
    if resamples < 1:
        raise EinexusError(f"bootstrap resamples must be positive, got {resamples}")
    point = float(difference(np.arange(num_items)[None, :])[0])
    rng = np.random.default_rng(list(seed))
    idx = rng.integers(0, num_items, size=(resamples, num_items))
    diffs = difference(idx)
    diffs = diffs[np.isfinite(diffs)]
    if diffs.size == 0:
        return point, math.nan, math.nan
    tail = 100.0 * (1.0 - confidence) / 2.0
    low, high = np.percentile(diffs, [tail, 100.0 - tail])
    return point, float(low), float(high)


def verdict(low: float, high: float) -> str:
    """Holds above zero, contradicted below, within noise when the interval holds zero (or is undefined)."""
    if low > 0:
        return HOLDS
    if high < 0:
        return CONTRADICTED
    return NOISE


def oriented(metric: str, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """A's advantage over B: positive when A is better in ``metric``'s direction."""
    return b - a if metric in LOWER_IS_BETTER else a - b


# --- one side of a claim ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class Side:
    """Method A or B of a claim: an evaluation on the claim's items, or the reason it could not be run."""

    label: str
    evaluation: Evaluation | None = None
    reason: str = ""
    paper: float = math.nan

    @property
    def run_id(self) -> str:
        return self.evaluation.summary.run_id if self.evaluation else ""


def _statistic(ev: Evaluation, metric: str) -> Statistic:
    if metric == AUC_METRIC:
        return auc_statistic(item_errors(ev.items, "pose_error"), count_failures_of(ev.summary))
    values = pd.to_numeric(ev.items[metric], errors="coerce").to_numpy(dtype=np.float64)
    return mean_statistic(values)


def _aligned(evs: Sequence[Evaluation]) -> list[Evaluation]:
    """The evaluations with their items in the first one's order; they must hold the same items."""
    first = item_keys(evs[0].items, evs[0].summary.path)
    out = [evs[0]]
    for ev in evs[1:]:
        keys = item_keys(ev.items, ev.summary.path)
        if len(keys) != len(first) or not keys.isin(first).all():
            raise DataError(
                ev.summary.path,
                f"its {len(keys)} items are not the {len(first)} items of {evs[0].summary.path}; "
                "a paired comparison needs the same pairs or frames",
            )
        out.append(Evaluation(ev.summary, ev.items.iloc[keys.get_indexer(first)].reset_index(drop=True)))
    return out


def check_point(ev: Evaluation, metric: str, value: float) -> None:
    """The value recomputed from the items must be the summary's (which its MLflow run logged)."""
    recorded = ev.summary.metrics.get(metric, math.nan)
    if math.isnan(value) and math.isnan(recorded):
        return
    if not math.isclose(value, recorded, rel_tol=1e-6, abs_tol=1e-9):
        raise DataError(ev.summary.path, f"'{metric}' is {recorded!r} but its per-item rows give {value!r}")


# --- rows ------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Claim:
    """One comparison: A against B (or, for the temporal claim, against the best of several B)."""

    claim: str
    dataset: str
    extractor: str
    matcher: str
    setting: str
    metric: str
    a: Side
    b: tuple[Side, ...]
    labels_b: str = ""  # the B column's text when B is chosen among several (temporal)
    paper_b: float = math.nan

    def identity(self) -> list[str]:
        b = self.labels_b or self.b[0].label
        head = [self.claim, self.dataset, self.extractor, self.matcher, self.setting, self.metric]
        return [*head, self.a.label, b]


def _display(dataset: str) -> str:
    return DATASET_NAMES.get(dataset, dataset)


def evaluate_claim(claim: Claim, seed: int, resamples: int) -> dict[str, Any]:
    """The claim's CSV row: both values, the difference with its interval, the paper's values, the verdict."""
    sides = (claim.a, *claim.b)
    row: dict[str, Any] = dict(zip(KEY_COLUMNS, claim.identity(), strict=True))
    row["paper_a"] = claim.a.paper
    row["paper_b"] = claim.paper_b if len(claim.b) > 1 else claim.b[0].paper
    missing = [s for s in sides if s.evaluation is None]
    empty = {c: math.nan for c in ("a", "b", "difference", "ci_low", "ci_high")}
    if missing:
        reasons = dict.fromkeys(f"{s.label}: {s.reason}" for s in missing if s.reason)
        return row | empty | {"num_items": pd.NA, "verdict": NOT_RUN, "note": "; ".join(reasons)}
    evs = _aligned([s.evaluation for s in sides if s.evaluation is not None])
    stats = [_statistic(ev, claim.metric) for ev in evs]
    n = len(evs[0].items)
    full = np.arange(n)[None, :]
    points = [float(st(full)[0]) for st in stats]
    for ev, value in zip(evs, points, strict=True):
        check_point(ev, claim.metric, value)
    pick = np.min if claim.metric in LOWER_IS_BETTER else np.max  # NaN if any B is NaN
    b = float(pick(points[1:]))
    unmeasured = list(dict.fromkeys(s.label for s, v in zip(sides, points, strict=True) if math.isnan(v)))
    if unmeasured:
        what = "no frame defines it"
        if claim.metric == AUC_METRIC:
            what = "every pair failed, so it is over no pairs"
        note = "; ".join(f"{label}: {what}" for label in unmeasured)
        return row | empty | {"num_items": n, "a": points[0], "b": b, "verdict": NOT_MEASURED, "note": note}

    def difference(idx: Indices) -> np.ndarray:
        return oriented(claim.metric, stats[0](idx), pick(np.stack([st(idx) for st in stats[1:]]), axis=0))

    point, low, high = paired_bootstrap(difference, n, resamples, claim_seed(seed, claim.identity()))
    return row | {
        "num_items": n,
        "a": points[0],
        "b": b,
        "difference": point,
        "ci_low": low,
        "ci_high": high,
        "verdict": verdict(low, high),
        "note": "",
    }


# --- which claims the inputs can test --------------------------------------------------------------------


def _norm(value: Any) -> str:
    return str(value).strip().casefold()


def _same_cell(cell: Any, value: Any) -> bool:
    """Equal as numbers where both are numbers (a CSV's 100.0 is the window 100), else as folded text."""
    try:
        return math.isclose(float(cell), float(value))
    except (TypeError, ValueError):
        return _norm(cell) == _norm(value)


def _lookup(reference: pd.DataFrame | None, metric: str, **match: Any) -> float:
    """The paper's ``metric`` in the one row matching every ``column=value``, else NaN (no such row)."""
    if reference is None or metric not in reference.columns or any(c not in reference for c in match):
        return math.nan
    keep = np.ones(len(reference), dtype=bool)
    for column, value in match.items():
        keep &= np.array([_same_cell(cell, value) for cell in reference[column]], dtype=bool)
    rows = reference[keep]
    return float(rows[metric].iloc[0]) if len(rows) == 1 else math.nan


def _reference_method(value: Any) -> str:
    return REFERENCE_ALIASES.get(_norm(value), _norm(value))


def _rpe_paper(
    refs: dict[str, pd.DataFrame | None], dataset: str, extractor: str, method: str, matcher: str
) -> float:
    """The paper's AUC@20 of one row of Table 2 (MVSEC) or Table 3 (EC); the EC table's E2VID is E2VID+."""
    ref = refs.get(RPE_REFERENCE.get(dataset, ""))
    if ref is not None and "method" in ref.columns:
        ref = ref.assign(method=ref["method"].map(_reference_method))
    name = EXTRACTOR_DISPLAY_NAMES.get(extractor, extractor)
    return _lookup(ref, AUC_METRIC, extractor=name, method=_reference_method(method), matcher=matcher)


def _label(method: str, matcher: str, other_matcher: str) -> str:
    return method if matcher == other_matcher else f"{method} / {matcher}"


def _rank(value: str, order: Sequence[str]) -> tuple[int, str]:
    known = [_norm(v) for v in order]
    return (known.index(_norm(value)), "") if _norm(value) in known else (len(order), _norm(value))


def rpe_claims(
    evaluations: Sequence[Evaluation], missing: Sequence[Missing], refs: dict[str, pd.DataFrame | None]
) -> list[Claim]:
    """The RPE claims (Tables 2 and 3) that the given rows, run or not run, let one test."""
    rows: dict[tuple[str, str, str, str], Evaluation | str] = {}
    for ev in evaluations:
        s = ev.summary
        key = (s.dataset, s.extractor, s.method, s.matcher)
        if key in rows:
            raise DataError(s.path, f"a second RPE evaluation of {', '.join(key)}")
        rows[key] = ev
    for m in missing:
        key = (m.dataset, m.row.extractor, m.row.method, m.row.matcher)
        if isinstance(rows.get(key), Evaluation):
            raise EinexusError(f"row {', '.join(key)} is both evaluated and declared not run")
        rows[key] = m.row.reason

    def side(key: tuple[str, str, str, str], label: str) -> Side:
        value = rows[key]
        paper = _rpe_paper(refs, *key)
        if isinstance(value, Evaluation):
            return Side(label, value, paper=paper)
        return Side(label, None, reason=value, paper=paper)

    out: list[Claim] = []

    def add(claim: str, a: tuple[str, str, str, str], b: tuple[str, str, str, str]) -> None:
        if a not in rows or b not in rows:
            return
        matcher = a[3] if a[3] == b[3] else f"{a[3]} vs {b[3]}"
        sides = (side(a, _label(a[2], a[3], b[3])), side(b, _label(b[2], b[3], a[3])))
        name = EXTRACTOR_DISPLAY_NAMES.get(a[1], a[1])
        out.append(Claim(claim, _display(a[0]), name, matcher, "", AUC_METRIC, sides[0], (sides[1],)))

    groups = sorted(
        {(k[0], k[1]) for k in rows},
        key=lambda g: (
            list(DATASET_NAMES).index(g[0]) if g[0] in DATASET_NAMES else 99,
            _rank(g[1], EXTRACTORS),
        ),
    )
    for dataset, extractor in groups:
        here = [k for k in rows if k[:2] == (dataset, extractor)]
        methods = sorted({k[2] for k in here}, key=_method_order)
        matchers = sorted({k[3] for k in here}, key=lambda m: _rank(m, MATCHER_ORDER))
        baselines = [m for m in methods if is_baseline(m)]
        g = (dataset, extractor)
        for b in baselines:
            for m in matchers:
                add(CLAIMS[0], (*g, OURS, m), (*g, b, m))
        lightglue = [m for m in matchers if _norm(m) != _norm(MNN)]
        for method in methods:
            for m in lightglue:
                add(CLAIMS[1], (*g, method, m), (*g, method, MNN))
        for method in methods:
            add(
                CLAIMS[2], (*g, method, LIGHTGLUE_INITS["finetune"]), (*g, method, LIGHTGLUE_INITS["scratch"])
            )
        for m in matchers:
            add(CLAIMS[3], (*g, OURS, m), (*g, TEACHER_ON_EVENTS, m))
    return out


def _method_order(method: str) -> tuple:
    """Image-Image, the baselines (E2VID+, HyperE2VID, others by name), Teacher on events, Ours."""
    if _norm(method) == _norm(IMAGE_IMAGE):
        return (0, 0, "")
    if is_baseline(method):
        return (1, *_rank(method, BASELINE_ORDER))
    return (2, *_rank(method, (TEACHER_ON_EVENTS, OURS)))


def _dt(value: float | None) -> int | None:
    return None if value is None or math.isnan(value) else int(round(value))


def _loss_key(s: Summary) -> str:
    flags = loss_flags(s)
    return "+".join(t for t in LOSS_TERMS if flags[f"l_{t}"])


def _ours_similarity(evaluations: Sequence[Evaluation]) -> list[Evaluation]:
    """Ours' similarity evaluations on MVSEC, one per (extractor, representation, Δt, losses, infer Δt)."""
    seen: dict[tuple, Evaluation] = {}
    for ev in evaluations:
        s = ev.summary
        if s.task != "similarity" or _norm(s.method) != _norm(OURS) or s.dataset != "mvsec":
            continue
        key = (s.extractor, s.representation, _dt(s.train_dt_ms), _loss_key(s), _dt(s.infer_dt_ms))
        if None in key[2:3] or key[4] is None:
            raise DataError(s.path, "an Ours similarity summary needs train_dt_ms and infer_dt_ms")
        if key in seen and seen[key].summary.path != s.path:
            raise DataError(s.path, f"the same student and window as {seen[key].summary.path}")
        seen[key] = ev
    return sorted(seen.values(), key=lambda ev: _rank(ev.summary.extractor, EXTRACTORS))


def _paper_table(refs: dict[str, pd.DataFrame | None], name: str, s: Summary) -> pd.DataFrame | None:
    """The paper's ablation table ``name``, for SuperPoint only: its ablations and Fig. 6 are SuperPoint's."""
    return refs.get(name) if s.extractor == PAPER_ABLATION_EXTRACTOR else None


def _trained_window(evaluations: Sequence[Evaluation]) -> dict[tuple, Evaluation]:
    """Ours at its trained window (inference Δt = trained Δt), by (extractor, representation, Δt, losses)."""
    out = {}
    for ev in _ours_similarity(evaluations):
        s = ev.summary
        if _dt(s.infer_dt_ms) == _dt(s.train_dt_ms):
            out[(s.extractor, s.representation, _dt(s.train_dt_ms), _loss_key(s))] = ev
    return out


def _ablation(
    claim: str, setting: str, a: Evaluation, b: Evaluation, label: Callable[[Summary], str], paper: Callable
) -> list[Claim]:
    """A against B on each of the ablation tables' metrics; ``paper(summary, metric)`` their paper values."""
    name = EXTRACTOR_DISPLAY_NAMES[a.summary.extractor]
    out = []
    for metric in SIMILARITY_METRICS:
        side_a = Side(label(a.summary), a, paper=paper(a.summary, metric))
        side_b = Side(label(b.summary), b, paper=paper(b.summary, metric))
        out.append(Claim(claim, "MVSEC", name, "", setting, metric, side_a, (side_b,)))
    return out


def ablation_claims(evaluations: Sequence[Evaluation], refs: dict[str, pd.DataFrame | None]) -> list[Claim]:
    """Tables 4 and 5: the voxel grid against each other representation (same Δt and losses), the full loss
    against each partial one (same representation and Δt), at the trained window, on the paper's metrics."""
    runs = _trained_window(evaluations)
    order = REPRESENTATION_NAMES

    def representation_paper(s: Summary, metric: str) -> float:
        ref = _paper_table(refs, "representation", s)
        return _lookup(ref, metric, representation=representation_name(s))

    def loss_paper(s: Summary, metric: str) -> float:
        return _lookup(_paper_table(refs, "loss_ablation", s), metric, **loss_flags(s))

    out: list[Claim] = []
    for (extractor, representation, dt, losses), ev in runs.items():
        if representation != VOXEL:
            continue
        others = [k for k in runs if (k[0], k[2], k[3]) == (extractor, dt, losses) and k[1] != VOXEL]
        for k in sorted(others, key=lambda k: _rank(k[1], order)):
            setting = f"Δt {dt} ms, {losses}"
            out += _ablation(CLAIMS[4], setting, ev, runs[k], representation_name, representation_paper)
    for (extractor, representation, dt, losses), ev in runs.items():
        if losses != FULL_LOSS:
            continue
        others = [k for k in runs if k[:3] == (extractor, representation, dt) and k[3] != FULL_LOSS]
        for k in sorted(others, key=lambda k: (k[3].count("+"), _rank(k[3], ("score", "desc")))):
            setting = f"{representation_name(ev.summary)}, Δt {dt} ms"
            out += _ablation(CLAIMS[5], setting, ev, runs[k], _loss_key, loss_paper)
    return out


def temporal_claims(evaluations: Sequence[Evaluation], refs: dict[str, pd.DataFrame | None]) -> list[Claim]:
    """Fig. 6: for each trained Δt evaluated at several inference windows, the trained window against the
    best other one (see the module docstring), on Repeatability@1 and VDA@1."""
    groups: dict[tuple, dict[int, Evaluation]] = {}
    for ev in _ours_similarity(evaluations):
        s = ev.summary
        key = (s.extractor, s.representation, _loss_key(s), _dt(s.train_dt_ms))
        groups.setdefault(key, {})[int(s.infer_dt_ms or 0)] = ev  # both windows: checked in _ours_similarity
    out: list[Claim] = []
    for key in sorted(groups, key=lambda k: (_rank(k[0], EXTRACTORS), *k[1:])):
        windows = groups[key]
        if len(windows) < 2:
            continue  # one window: nothing to compare (an ablation's student)
        extractor, _, losses, dt = key
        first = next(iter(windows.values())).summary
        name = EXTRACTOR_DISPLAY_NAMES[extractor]
        ref = _paper_table(refs, "temporal", first)
        setting = f"trained Δt {dt} ms, {representation_name(first)}, {losses}"
        others = sorted(w for w in windows if w != dt)
        for metric in TEMPORAL_METRICS:
            pick = min if metric in LOWER_IS_BETTER else max
            paper = {
                w: _lookup(ref, metric, method=f"{OURS} ({name})", train_dt_ms=dt, infer_dt_ms=w)
                for w in windows.keys() | {dt}
            }
            b_sides = tuple(Side(f"infer Δt {w} ms", windows[w], paper=paper[w]) for w in others)
            known = [paper[w] for w in others if not math.isnan(paper[w])]
            paper_b = pick(known) if known else math.nan
            label_a = f"infer Δt {dt} ms (trained)"
            if dt in windows:
                a = Side(label_a, windows[dt], paper=paper[dt])
                label_b = _best_label(windows, others, metric)
            else:
                shown = ", ".join(f"{w} ms" for w in others)
                a = Side(label_a, None, reason=f"not among the evaluated inference windows ({shown})")
                label_b = "best other Δt"
            out.append(Claim(CLAIMS[6], "MVSEC", name, "", setting, metric, a, b_sides, label_b, paper_b))
    return out


def _best_label(windows: dict[int, Evaluation], others: list[int], metric: str) -> str:
    """'best other Δt: 200 ms', the other window that is best on all frames (its summary's value)."""
    values = {w: windows[w].summary.metrics.get(metric, math.nan) for w in others}
    finite = {w: v for w, v in values.items() if not math.isnan(v)}
    if not finite:
        return "best other Δt"
    best = (min if metric in LOWER_IS_BETTER else max)(finite, key=lambda w: finite[w])
    return f"best other Δt: {best} ms"


# --- the table -------------------------------------------------------------------------------------------


def load_references(names: Iterable[str] = REFERENCE_NAMES) -> dict[str, pd.DataFrame | None]:
    """The paper's tables by name; a table that is not packaged is None (its paper columns stay empty)."""
    out: dict[str, pd.DataFrame | None] = {}
    for name in names:
        try:
            out[name] = load_reference(name)
        except (EinexusError, OSError, pd.errors.ParserError):
            out[name] = None
    return out


def enumerate_claims(
    evaluations: Sequence[Evaluation], missing: Sequence[Missing], refs: dict[str, pd.DataFrame | None]
) -> list[Claim]:
    """Every claim the inputs can test, grouped in the order of ``CLAIMS``."""
    rpe = [ev for ev in evaluations if ev.summary.task == "rpe"]
    claims = rpe_claims(rpe, missing, refs) + ablation_claims(evaluations, refs)
    claims += temporal_claims(evaluations, refs)
    return sorted(claims, key=lambda c: CLAIMS.index(c.claim))  # stable: each kind keeps its own order


def build_claims(claims: Sequence[Claim], seed: int, resamples: int) -> pd.DataFrame:
    """One row (``COLUMNS``) per claim: its values, difference, interval, paper values and verdict."""
    df = pd.DataFrame([evaluate_claim(c, seed, resamples) for c in claims], columns=COLUMNS)
    df["num_items"] = df["num_items"].astype("Int64")
    return df


def claim_runs(claims: Sequence[Claim]) -> pd.DataFrame:
    """Each claim's key columns and the MLflow runs of its A and B sides (several B: ';'-joined).

    Why a file of its own: run ids are random, so the claims table stays byte-identical across clones."""
    rows = [
        dict(zip(KEY_COLUMNS, c.identity(), strict=True))
        | {"run_id_a": c.a.run_id, "run_id_b": ";".join(s.run_id for s in c.b if s.run_id)}
        for c in claims
    ]
    return pd.DataFrame(rows, columns=[*KEY_COLUMNS, "run_id_a", "run_id_b"])


def _cell(value: Any, digits: int, missing: str = "") -> str:
    if value is None or value is pd.NA or (isinstance(value, float) and math.isnan(value)):
        return missing
    return f"{float(value):.{digits}f}"


def markdown_claims(
    df: pd.DataFrame,
    seed: int,
    resamples: int,
    items: dict[str, str],
    missing_references: Sequence[str] = (),
    preset: str = "none",
) -> str:
    """The claims table in Markdown, under a short header saying what a verdict means and how it is drawn.

    ``items``: how many pairs or frames each kind of evidence has, e.g. ``{"MVSEC-RPE pairs": 60}``."""
    counts = ", ".join(f"{v} {k}" for k, v in items.items()) or "no items"
    tally = ", ".join(f"{int((df['verdict'] == v).sum())} {v}" for v in VERDICTS)
    head = [
        "# The paper's claims, tested on this run",
        "",
        f"Built with the `{preset}` preset.",
        "",
        f"Each row compares method A with method B on one metric; Δ is A's advantage over B (A − B for "
        "AUC@20 and Repeatability, B − A for VDD and VDA, so positive favours A), with a "
        f"{round(100 * CONFIDENCE)}% percentile bootstrap interval over the test items ({resamples} "
        f"resamples, seeded from seed {seed} and the claim; both methods are scored on the same resampled "
        "pairs or frames). **holds**: the interval lies above zero; **contradicted**: below zero; **within "
        "noise**: it holds zero; **not run**: a method's row could not be produced (why, in the note), and "
        "no number is shown for it; **not measured**: a method ran but its metric is over no items (`n/a`: "
        "every pair failed with `count_failures` false, or no frame defines it), so there is nothing to "
        "compare.",
        "",
        f"Items: {counts}. AUC@20 is in percent, computed from the per-pair pose errors as in the tables "
        "(`count_failures` as each evaluation recorded it); Repeatability@1, VDD@1 and VDA@1 (degrees) are "
        "means over the frames where they are defined. The Δt claim compares the trained window with the "
        "best of the other inference windows, chosen again in every resample; its paper B is the paper's "
        "best among the same windows. Paper values are the paper's, where it has that row.",
        "",
        f"Verdicts: {tally}.",
    ]
    tested = set(df["claim"])
    untested = [c for c in CLAIMS if c not in tested]
    if untested:
        head += [
            "",
            "Not tested here, as none of their evaluations is among this file's inputs: "
            f"{'; '.join(untested)}.",
        ]
    if missing_references:
        head += [
            "",
            f"Paper tables not found: {', '.join(missing_references)}; their paper columns are empty.",
        ]
    lines = [
        "| claim | dataset | extractor | matcher | setting | A vs B | metric | n | A | B | Δ (95% CI) "
        "| paper A | paper B | verdict | note |",
        "|:---|:---|:---|:---|:---|:---|:---|---:|---:|---:|---:|---:|---:|:---|:---|",
    ]
    for _, r in df.iterrows():
        digits = 2 if r["metric"] == AUC_METRIC or r["metric"].startswith("vda") else 3
        unmeasured = "n/a" if r["verdict"] == NOT_MEASURED else ""
        if r["verdict"] in (NOT_RUN, NOT_MEASURED):
            delta = ""
        else:
            low, high = _cell(r["ci_low"], digits), _cell(r["ci_high"], digits)
            delta = f"{_cell(r['difference'], digits)} [{low}, {high}]"
        cells = [
            r["claim"],
            r["dataset"],
            r["extractor"],
            r["matcher"],
            r["setting"],
            f"{r['method_a']} vs {r['method_b']}",
            r["metric"],
            format_number(r["num_items"]),
            _cell(r["a"], digits, unmeasured),
            _cell(r["b"], digits, unmeasured),
            delta,
            format_number(r["paper_a"]),
            format_number(r["paper_b"]),
            f"**{r['verdict']}**",
            r["note"],
        ]
        lines.append("| " + " | ".join(str(c).replace("|", "\\|") for c in cells) + " |")
    return "\n".join(head) + "\n\n" + "\n".join(lines) + "\n"


def item_counts(evaluations: Sequence[Evaluation]) -> dict[str, str]:
    """How many items each kind of evidence has: ``{"MVSEC-RPE pairs": "60", "MVSEC frames": "40"}`` (a
    range where the evaluations of one kind differ)."""
    kinds: dict[str, set[int]] = {}
    for ev in evaluations:
        s = ev.summary
        kind = f"{_display(s.dataset)}-RPE pairs" if s.task == "rpe" else f"{_display(s.dataset)} frames"
        kinds.setdefault(kind, set()).add(len(ev.items))
    return {k: f"{min(v)}" if len(v) == 1 else f"{min(v)}-{max(v)}" for k, v in kinds.items()}
