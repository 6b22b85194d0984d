"""Benchmark stage: the MVSEC-RPE pairs file and the training pair list."""

from __future__ import annotations

import contextlib
from pathlib import Path

import numpy as np

from einexus.benchmark import PairParams, SequenceViews, benchmark_pairs, training_pairs, write_pairs
from einexus.data.sequence import Sequence
from einexus.provenance import provenance
from einexus.tracking import job_run


def mvsec_benchmark_step(
    params: dict, test: list[Path], train: list[Path], out: Path, train_out: Path, run_id: Path
) -> None:
    """Generate the seeded MVSEC-RPE pairs and the training pairs, and log their statistics."""
    pair_params = PairParams.from_config(params["benchmark"]["mvsec"])
    seed = params["seed"]
    prov = provenance(params, seed)
    with (
        job_run("benchmark", "mvsec_rpe", params, {"rule": "mvsec_benchmark", **prov}, run_id) as run,
        contextlib.ExitStack() as stack,
    ):

        def views(paths: list[Path]) -> list[SequenceViews]:
            return [
                SequenceViews(stack.enter_context(Sequence.open(p)), pair_params.event_dt_s) for p in paths
            ]

        pairs, stats = benchmark_pairs(views(test), pair_params, seed)
        train_df = training_pairs(views(train), pair_params, seed)
        header = {"rule": "mvsec_benchmark", **prov}  # no run id here: the file must be reproducible
        write_pairs(pairs, out, header)
        write_pairs(train_df, train_out, header)
        stats["num_train_pairs"] = len(train_df)
        run.log_metrics(stats)
        run.log_series("pair_overlap_sorted", np.sort(pairs["overlap"].to_numpy()))
        run.log_artifact(out)
