"""The benchmark figure: pairs of the MVSEC-RPE file drawn with their ground-truth correspondences.

A module of its own, beside ``steps.benchmark``, so that the benchmark job does not import matplotlib.
"""

from __future__ import annotations

from pathlib import Path

from einexus.pairs_file import read_pairs
from einexus.provenance import provenance
from einexus.report.figure_pairs import figure_benchmark_pairs
from einexus.tracking import job_run


def figure_pairs_step(params: dict, pairs: Path, sequences: list[Path], out: Path, run_id: Path) -> None:
    """``benchmark.figure_pairs`` pairs of ``pairs``, chosen with ``seed``, each with its ground truth and the
    events of its window (``lfd.dt_ms``)."""
    seed = params["seed"]
    benchmark = params["benchmark"]
    tags = {"rule": "figure_benchmark_pairs", **provenance(params, seed)}
    with job_run("benchmark", "figure_benchmark_pairs", params, tags, run_id) as run:
        figure_benchmark_pairs(
            read_pairs(pairs),
            {p.stem: p for p in sequences},
            out,
            benchmark["figure_pairs"],
            params["lfd"]["dt_ms"] / 1000.0,
            seed,
        )
        run.log_artifact(out)
