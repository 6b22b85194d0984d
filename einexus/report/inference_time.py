"""``results/table_inference_time.{csv,md}``: measured per-pair latency beside the paper's A800 figures.

Rows are keyed as the paper keys them, by method and model (``SP+MNN``, ``SiLK+LG``, ...); a reproduced
cell reads ``ours (paper)`` where the paper has that row. An event-to-video baseline that could not be
timed (no weights) is a row per model that says why, with the paper's figures beside it.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import pandas as pd

from einexus.io import write_csv, write_text_atomic
from einexus.names import EXTRACTOR_DISPLAY_NAMES, EXTRACTOR_SHORT_NAMES, OURS
from einexus.report.reference import load_reference
from einexus.report.tables import PAPER_SUFFIX, markdown_table

STAGES = ("data_processing_ms", "extractor_ms", "matcher_ms")


def model_name(extractor: str, matcher: str) -> str:
    """``SP+MNN``, ``SiLK+LG``: the paper does not tell LightGlue inits apart in this table."""
    return f"{EXTRACTOR_SHORT_NAMES[extractor]}+{'LG' if matcher.startswith('LG') else matcher}"


def _paper() -> dict[tuple[str, str], dict[str, float]]:
    ref = load_reference("inference_time")
    return {(r["method"], r["model"]): r for r in ref.to_dict("records")}


def _paper_values(paper: dict, method: str, model: str) -> dict[str, float]:
    row = paper.get((method, model), {})
    return {s + PAPER_SUFFIX: float(row.get(s, math.nan)) for s in STAGES}


def _weights(r: dict[str, Any]) -> str:
    event_side = "student" if r["method"] == OURS else "reconstruction"
    text = f"teacher {r['teacher_source']}; {event_side} {r['student_source']}"
    return text + (f"; matcher {r['matcher_source']}" if r["matcher_source"] else "")


def inference_table(
    rows: list[dict[str, Any]], run_id: str, not_timed: dict[str, str] | None = None
) -> pd.DataFrame:
    """The table: one row per timed pipeline, then one per baseline of ``not_timed`` (method -> reason)
    and model where the paper has that row (a method the paper has no row of, FireNet: every timed model)."""
    paper = _paper()
    paper_methods = {method for method, _ in paper}
    out = []
    for r in rows:
        model = model_name(r["extractor"], r["matcher"])
        total = sum(r[s] for s in STAGES)
        out.append(
            {
                "method": r["method"],
                "model": model,
                "extractor": EXTRACTOR_DISPLAY_NAMES[r["extractor"]],
                "matcher": r["matcher"],
                **{s: r[s] for s in STAGES},
                **_paper_values(paper, r["method"], model),
                "total_ms": total,
                "device": r["device"],
                "num_pairs": r["num_pairs"],
                "weights": _weights(r),
                "run_id": run_id,
            }
        )
    timed_models = list(dict.fromkeys(row["model"] for row in out))
    for method, reason in (not_timed or {}).items():
        for model in timed_models:
            values = _paper_values(paper, method, model)
            if method not in paper_methods or any(not math.isnan(v) for v in values.values()):
                out.append(
                    {"method": method, "model": model, **dict.fromkeys(STAGES, math.nan), **values,
                     "weights": f"not run: {reason}", "run_id": ""}
                )  # fmt: skip
    return pd.DataFrame(out)


def write_inference_table(
    rows: list[dict[str, Any]],
    out: Path,
    markdown: Path,
    run_id: str,
    not_timed: dict[str, str] | None = None,
) -> pd.DataFrame:
    """Write the CSV and its Markdown rendering atomically."""
    df = inference_table(rows, run_id, not_timed)
    write_csv(df, out)
    devices = ", ".join(sorted({str(d) for d in df["device"].dropna()}))
    text = (
        "# Inference time per pair (ms)\n\n"
        f"Measured here on {devices}: the median over all timed pairs and repeats (MLflow run `{run_id}`). "
        "Cells read `reproduced (paper)`; the paper's figures are from an NVIDIA A800 GPU, so compare them "
        "only on a GPU. Data processing = reading the window's events, the event representation and the "
        "event mask (a baseline: the 5-bin voxel grid of the events since the previous frame); extractor = "
        "E_E on the events (a baseline: one recurrent step of its network, then E_I on the reconstruction) "
        "plus E_I on the frame, with detection; matcher = MNN or LightGlue.\n\n" + markdown_table(df)
    )
    write_text_atomic(markdown, text)
    return df
