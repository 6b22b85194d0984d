"""Benchmark stage: the MVSEC-RPE pairs file (generated, or the authors'), the training pair list, the
validation pairs drawn from it, and the EC-RPE pairs file."""

from __future__ import annotations

import collections.abc
import contextlib
from pathlib import Path
from typing import Annotated

import numpy as np

from einexus.authors_pairs import SOURCE, authors_pairs
from einexus.benchmark import PairParams, SequenceViews, benchmark_pairs, training_pairs
from einexus.data.sequence import Sequence
from einexus.ec_pairs import ECPairParams, ec_pairs
from einexus.errors import EinexusError
from einexus.pairs_file import evenly, read_pairs, write_pairs
from einexus.provenance import provenance
from einexus.tracking import job_run


def _raw_gt_of(seqs: list[Sequence], raw_gt: collections.abc.Sequence[Path]) -> list[tuple[Sequence, Path]]:
    """Each test sequence with its raw ``{sequence}_gt.hdf5``, which the authors' indices count in."""
    by_name = {Path(p).name.removesuffix("_gt.hdf5"): Path(p) for p in raw_gt}
    missing = [s.name for s in seqs if s.name not in by_name]
    if missing:
        raise EinexusError(f"benchmark.mvsec.pairs: authors needs the raw {missing[0]}_gt.hdf5 (--raw-gt)")
    return [(s, by_name[s.name]) for s in seqs]


def mvsec_benchmark_step(
    params: dict,
    test: list[Path],
    train: list[Path],
    out: Path,
    train_out: Path,
    run_id: Path,
    raw_gt: Annotated[
        collections.abc.Sequence[Path], "each test sequence's raw _gt.hdf5 (authors' pairs)"
    ] = (),
) -> None:
    """The MVSEC-RPE pairs (seeded and generated, or the authors' from ``raw_gt``) and the training pairs,
    with their statistics logged."""
    pair_params = PairParams.from_config(params["benchmark"]["mvsec"], params["lfd"]["dt_ms"] / 1000.0)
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

        header = {"rule": "mvsec_benchmark", **prov}  # no run id here: the file must be reproducible
        if pair_params.pairs == "authors":
            seqs = [stack.enter_context(Sequence.open(p)) for p in test]
            pairs, stats = authors_pairs(_raw_gt_of(seqs, raw_gt), pair_params)
            header["pairs"] = f"the authors' indices ({SOURCE})"
        else:
            pairs, stats = benchmark_pairs(views(test), pair_params, seed)
        train_df = training_pairs(views(train), pair_params, seed)
        counts = (
            f"{stats.get('num_candidates', '?')} candidates, {stats.get('num_in_overlap_range', '?')} in the "
            f"overlap range, {stats.get('num_reliability_rejected', '?')} rejected by the pose check"
        )
        for kind, table, paths, why in (
            ("test", pairs, test, counts),
            ("training", train_df, train, "none reaches benchmark.mvsec.train_overlap_min"),
        ):
            if table.empty:  # every reader refuses an empty pairs file: say why here, where it is known
                names = ", ".join(path.stem for path in paths)
                raise EinexusError(f"benchmark.mvsec: 0 {kind} pairs drawn from {names} ({why})")
        write_pairs(pairs, out, header)
        write_pairs(train_df, train_out, header)
        stats["num_train_pairs"] = len(train_df)
        run.log_metrics(stats)
        run.log_series("pair_overlap_sorted", np.sort(pairs["overlap"].to_numpy()))
        run.log_artifact(out)


def validation_pairs_step(params: dict, train_pairs: Path, out: Path) -> None:
    """``diagnostics.num_pairs`` pairs of the training sequences, evenly spaced over the training pairs: what
    a diagnosis or a choice is measured on, never the test pairs (no MLflow run: nothing is computed)."""
    table = evenly(read_pairs(train_pairs), params["diagnostics"]["num_pairs"])
    header = {"rule": "validation_pairs", **provenance(params, params["seed"]), "from": str(train_pairs)}
    write_pairs(table.reset_index(drop=True), out, header)


def ec_benchmark_step(params: dict, test: list[Path], out: Path, run_id: Path) -> None:
    """The seeded EC-RPE pairs, and their statistics logged."""
    pair_params = ECPairParams.from_config(params["benchmark"]["ec"], params["ec"]["dt_ms"] / 1000.0)
    seed = params["seed"]
    prov = provenance(params, seed)
    with (
        job_run("benchmark", "ec_rpe", params, {"rule": "ec_benchmark", **prov}, run_id) as run,
        contextlib.ExitStack() as stack,
    ):
        seqs = [stack.enter_context(Sequence.open(p)) for p in test]
        pairs, stats = ec_pairs(seqs, pair_params, seed)
        write_pairs(pairs, out, {"rule": "ec_benchmark", **prov})
        run.log_metrics(stats)
        run.log_artifact(out)
