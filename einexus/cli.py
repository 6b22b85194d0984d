"""Command line: one subcommand per Snakemake rule. Argument parsing only; the work lives in einexus.steps.

A user error (bad file, key or config value) prints one line and exits with status 2.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from einexus.errors import EinexusError


def _params(text: str) -> dict:
    try:
        value = json.loads(text)
    except json.JSONDecodeError as err:
        raise EinexusError(f"--params is not valid JSON: {err}") from None
    if not isinstance(value, dict):
        raise EinexusError("--params must be a JSON object")
    return value


def _cmd_mlflow_init(args: argparse.Namespace) -> None:
    from einexus.tracking import init_tracking

    ids = init_tracking(args.artifact_root)
    print(" ".join(f"{k}={v}" for k, v in ids.items()))


def _cmd_synth_calibration(args: argparse.Namespace) -> None:
    from einexus.steps.data import synthesize_calibration_step

    synthesize_calibration_step(_params(args.params), args.scene, args.out_dir, args.run_id)


def _cmd_synth_sequence(args: argparse.Namespace) -> None:
    from einexus.steps.data import synthesize_sequence_step

    synthesize_sequence_step(
        _params(args.params), args.sequence, args.calib_dir, args.data, args.gt, args.run_id
    )


def _cmd_rectify(args: argparse.Namespace) -> None:
    from einexus.steps.data import rectify_step

    rectify_step(
        _params(args.params), args.sequence, args.data, args.gt, args.calib_dir, args.out, args.run_id
    )


def _cmd_benchmark(args: argparse.Namespace) -> None:
    from einexus.steps.benchmark import mvsec_benchmark_step

    mvsec_benchmark_step(_params(args.params), args.test, args.train, args.out, args.train_out, args.run_id)


def _cmd_figure_pairs(args: argparse.Namespace) -> None:
    from einexus.benchmark import read_pairs
    from einexus.report.figure_pairs import figure_benchmark_pairs

    params = _params(args.params)
    sequences = {p.stem: p for p in args.sequences}
    figure_benchmark_pairs(
        read_pairs(args.pairs),
        sequences,
        args.out,
        params["benchmark"]["figure_pairs"],
        params["benchmark"]["mvsec"]["event_dt_s"],
        params["seed"],
    )


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="einexus", description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=None, help="CPU threads for numba, torch and OpenMP")
    sub = parser.add_subparsers(dest="command", required=True)

    def add(name: str, func, help_: str) -> argparse.ArgumentParser:
        p = sub.add_parser(name, help=help_)
        p.set_defaults(func=func)
        return p

    p = add("mlflow-init", _cmd_mlflow_init, "create the MLflow store and one experiment per stage")
    p.add_argument("--artifact-root", type=Path, default=Path("mlartifacts"))

    p = add("synth-calibration", _cmd_synth_calibration, "write a synthetic MVSEC scene's calibration files")
    p.add_argument("--params", required=True)
    p.add_argument("--scene", required=True)
    p.add_argument("--out-dir", type=Path, required=True)
    p.add_argument("--run-id", type=Path, required=True)

    p = add("synth-sequence", _cmd_synth_sequence, "render a synthetic sequence in MVSEC's file layout")
    p.add_argument("--params", required=True)
    p.add_argument("--sequence", required=True)
    p.add_argument("--calib-dir", type=Path, required=True)
    p.add_argument("--data", type=Path, required=True)
    p.add_argument("--gt", type=Path, required=True)
    p.add_argument("--run-id", type=Path, required=True)

    p = add("rectify", _cmd_rectify, "rectify an MVSEC recording into the normalized sequence file")
    p.add_argument("--params", required=True)
    p.add_argument("--sequence", required=True)
    p.add_argument("--data", type=Path, required=True)
    p.add_argument("--gt", type=Path, required=True)
    p.add_argument("--calib-dir", type=Path, required=True)
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--run-id", type=Path, required=True)

    p = add("benchmark", _cmd_benchmark, "generate the MVSEC-RPE pairs and the training pairs")
    p.add_argument("--params", required=True)
    p.add_argument("--test", type=Path, nargs="+", required=True)
    p.add_argument("--train", type=Path, nargs="+", required=True)
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--train-out", type=Path, required=True)
    p.add_argument("--run-id", type=Path, required=True)

    p = add("figure-pairs", _cmd_figure_pairs, "draw benchmark pairs with ground-truth correspondences")
    p.add_argument("--params", required=True)
    p.add_argument("--pairs", type=Path, required=True)
    p.add_argument("--sequences", type=Path, nargs="+", required=True)
    p.add_argument("--out", type=Path, required=True)
    return parser


def _set_threads(n: int) -> None:
    """Hold a job to the cores Snakemake gave it, so parallel jobs do not oversubscribe the machine."""
    import os

    os.environ["OMP_NUM_THREADS"] = str(n)
    import numba
    import torch

    numba.set_num_threads(min(n, numba.config.NUMBA_NUM_THREADS))
    torch.set_num_threads(n)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.threads:
        _set_threads(args.threads)
    try:
        args.func(args)
    except EinexusError as err:
        print(f"einexus {args.command}: error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
