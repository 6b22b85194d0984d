"""Diagnostics stage: where Ours loses against Image-Image on RPE, on validation pairs of the training
sequences (``report.pair_diagnostics``), so that what it finds may steer a choice without the test pairs."""

from __future__ import annotations

import contextlib
from pathlib import Path
from typing import Annotated

from einexus.data.sequence import open_sequences
from einexus.errors import EinexusError
from einexus.evaluate.jobs import read_rpe_pairs
from einexus.io import write_csv, write_text_atomic
from einexus.names import EXTRACTOR_DISPLAY_NAMES
from einexus.options import Opt
from einexus.provenance import provenance
from einexus.report.pair_diagnostics import (
    diagnose,
    join_factors,
    markdown_diagnostics,
    pair_factors,
    rank_correlations,
)
from einexus.steps.claims import load_evaluations
from einexus.tracking import job_run


def pair_diagnostics_step(
    params: dict,
    items: Annotated[list[Path], Opt("the per-pair RPE files of the methods, on the same pairs")],
    pairs: Path,
    sequences: list[Path],
    out: Path,
    markdown: Path,
    run_id: Path,
) -> None:
    """Per method, the RPE of all pairs and of each factor's terciles (``out``, ``markdown``), from per-pair
    files whose summaries MLflow recorded; the event window is ``lfd.dt_ms``."""
    evaluations = load_evaluations(items)
    extractors = {e.summary.extractor for e in evaluations}
    if len(extractors) != 1:
        raise EinexusError(f"the per-pair files are of several extractors ({sorted(extractors)}), not one")
    extractor = extractors.pop()
    by_method = {e.summary.method: e.items for e in evaluations}
    count_failures = bool(params["evaluation"]["count_failures"])
    tags = {"rule": "pair_diagnostics", **provenance(params, params["seed"])}
    with contextlib.ExitStack() as stack:
        seqs = open_sequences(stack, sequences)
        pair_table = read_rpe_pairs(Path(pairs), seqs)
        factors = pair_factors(pair_table, seqs, params["lfd"]["dt_ms"] / 1000.0)
    with job_run("evaluate", f"pair_diagnostics/{extractor}", params, tags, run_id) as run:
        joined = join_factors(by_method, factors)
        table = diagnose(joined, count_failures)
        correlations = rank_correlations(joined)
        name = EXTRACTOR_DISPLAY_NAMES.get(extractor, extractor)
        write_csv(table, out)
        write_text_atomic(markdown, markdown_diagnostics(table, correlations, name, len(factors)))
        run.log_artifact(out)
        run.log_artifact(markdown)
