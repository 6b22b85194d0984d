"""Tables stage: the paper's tables and Fig. 6, rebuilt from evaluation summaries recorded in MLflow."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Annotated

from einexus.io import write_csv
from einexus.options import Opt
from einexus.provenance import provenance
from einexus.report.figure_temporal import plot_temporal, temporal_table
from einexus.report.summaries import load_summaries
from einexus.report.tables import NotRun, table_spec, write_table
from einexus.tracking import job_run


def table_step(
    params: dict,
    table: str,
    summaries: list[Path],
    out_csv: Annotated[Path, Opt(flag="--out")],
    out_md: Annotated[Path, Opt(flag="--markdown")],
    out_runs: Annotated[Path, Opt("each row's MLflow run id (CSV)", flag="--runs")],
    run_id: Path,
    not_run: Annotated[Sequence[str], Opt("extractor|method|matcher|reason, repeated", repeat=True)] = (),
) -> None:
    """Table ``table`` (one of ``report.tables.TABLES``) as CSV and Markdown; row run ids in ``out_runs``.

    ``not_run``: ``extractor|method|matcher|reason`` rows the workflow could not produce.
    """
    spec = table_spec(table)  # an unknown name fails before any run is opened
    missing = tuple(NotRun.parse(text) for text in not_run)
    prov = provenance(params, params.get("seed"))
    with job_run("tables", table, params, {"rule": f"table_{table}", **prov}, run_id) as run:
        rows = load_summaries(summaries, task=spec.task)
        df = write_table(table, rows, Path(out_csv), Path(out_md), Path(out_runs), missing, prov["preset"])
        run.log_metrics(
            {"num_rows": len(df), "num_paper_rows": int(df[spec.paper_metrics[0] + "_paper"].notna().sum())}
        )
        run.log_artifact(out_csv)
        run.log_artifact(out_md)
        run.log_artifact(out_runs)


def figure_temporal_step(
    params: dict,
    summaries: list[Path],
    out_csv: Annotated[Path, Opt(flag="--out")],
    out_png: Annotated[Path, Opt(flag="--figure")],
    run_id: Path,
) -> None:
    """Fig. 6: its rows as CSV and the two-panel PNG."""
    prov = provenance(params, params.get("seed"))
    with job_run("tables", "figure_temporal", params, {"rule": "figure_temporal", **prov}, run_id) as run:
        rows = load_summaries(summaries, task="similarity")
        df = temporal_table(rows)
        write_csv(df, out_csv)
        plot_temporal(df, out_png)
        run.log_metrics({"num_rows": len(df)})
        run.log_artifact(out_csv)
        run.log_artifact(out_png)
