"""Claims stage: the paper's claims tested on the per-pair and per-frame evaluation files (report.claims)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Annotated

import pandas as pd

from einexus.errors import DataError, EinexusError
from einexus.io import write_csv, write_text_atomic
from einexus.options import Opt
from einexus.provenance import provenance
from einexus.report.claims import (
    VERDICTS,
    Evaluation,
    Missing,
    build_claims,
    claim_runs,
    enumerate_claims,
    item_counts,
    load_references,
    markdown_claims,
)
from einexus.report.summaries import check_recorded, read_summary
from einexus.tracking import job_run, metric_key, tracking_uri

SUMMARY_SUFFIX = ".summary.csv"


def summary_of(items: Path) -> Path:
    """The summary an evaluation job writes beside its per-item file: ``X.csv`` -> ``X.summary.csv``."""
    return items.with_name(items.name.removesuffix(".csv") + SUMMARY_SUFFIX)


def read_items(path: Path) -> pd.DataFrame:
    """A per-item evaluation file (one row per pair or frame), or a one-line DataError."""
    try:
        items = pd.read_csv(path, comment="#")
    except FileNotFoundError:
        raise DataError(path, "no such per-item file") from None
    except (OSError, UnicodeDecodeError, pd.errors.ParserError, pd.errors.EmptyDataError) as err:
        raise DataError(path, f"not a readable per-item file ({type(err).__name__})") from None
    if "status" not in items.columns:
        raise DataError(path, "missing column 'status'")
    return items


def load_evaluations(items: Sequence[Path]) -> list[Evaluation]:
    """Each per-item file with its summary, the summary checked against its MLflow run (``check_recorded``)
    so that every number in the claims table comes from a recorded evaluation."""
    import mlflow

    client = mlflow.MlflowClient(tracking_uri=tracking_uri())
    out = []
    for path in dict.fromkeys(Path(p) for p in items):  # a file named twice is read once
        summary = read_summary(summary_of(path))
        check_recorded(summary, client)
        out.append(Evaluation(summary, read_items(path)))
    return out


def claims_step(
    params: dict,
    items: Annotated[list[Path], "per-pair/per-frame evaluation CSVs"],
    out_csv: Annotated[Path, Opt(flag="--out")],
    out_md: Annotated[Path, Opt(flag="--markdown")],
    out_runs: Annotated[Path, Opt("each claim's two MLflow run ids (CSV)", flag="--runs")],
    run_id: Path,
    not_run: Annotated[
        Sequence[str], Opt("dataset|extractor|method|matcher|reason, repeated", repeat=True)
    ] = (),
) -> None:
    """``results/claims.{csv,md}``: each claim's verdict from a paired bootstrap over the evaluated items.

    ``params``: ``seed`` and ``claims.bootstrap`` (resamples). ``not_run``: the rows the workflow could not
    produce, as ``dataset|extractor|method|matcher|reason``."""
    if not items:
        raise EinexusError("claims: no per-item evaluation files given")
    missing = tuple(Missing.parse(text) for text in not_run)
    seed = int(params.get("seed", 0))
    resamples = int(params.get("claims", {}).get("bootstrap", 2000))
    prov = provenance(params, seed)
    with job_run("tables", "claims", params, {"rule": "claims", **prov}, run_id) as run:
        evaluations = load_evaluations(items)
        refs = load_references()
        claims = enumerate_claims(evaluations, missing, refs)
        df = build_claims(claims, seed, resamples)
        absent = [name for name, table in refs.items() if table is None]
        text = markdown_claims(df, seed, resamples, item_counts(evaluations), absent, prov["preset"])
        write_csv(claim_runs(claims), out_runs)
        write_csv(df, out_csv)
        write_text_atomic(out_md, text)
        counts = {f"num_{metric_key(v).replace(' ', '_')}": int((df["verdict"] == v).sum()) for v in VERDICTS}
        run.log_metrics({"num_claims": len(df), "resamples": resamples, **counts})
        for path in (out_csv, out_md, out_runs):
            run.log_artifact(path)
