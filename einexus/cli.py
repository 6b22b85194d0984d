"""Command line: one subcommand per Snakemake rule, each calling its step function in einexus.steps.

A subcommand's options are its step's parameters, read from the step's signature (``step_options``): the
arguments are written once, and a job imports only its own step's module. A user error (bad file, key or
config value) or an output the machine refuses (full disk, read-only or forbidden folder) prints one line and
exits with status 2.
"""

from __future__ import annotations

import argparse
import importlib
import inspect
import json
import os
import sys
import types
import typing
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Annotated, Any

from einexus.errors import UNWRITABLE, EinexusError, os_error_line
from einexus.names import WORKER_ENV_VAR
from einexus.options import Opt

# name -> (module:function under einexus.steps, help); the names are the ones workflow/rules/*.smk call
COMMANDS: dict[str, tuple[str, str]] = {
    "provenance": ("records:provenance_step", "version, commit, config hash and seed of a result file's run"),
    "mlflow-init": ("records:mlflow_init_step", "create the MLflow store and one experiment per stage"),
    "download-mvsec-recording": (
        "download:download_mvsec_recording_step",
        "fetch one MVSEC HDF5 file, verified",
    ),
    "download-mvsec-calibration": (
        "download:download_mvsec_calibration_step",
        "fetch and unpack a scene's calibration",
    ),
    "synth-calibration": (
        "data:synthesize_calibration_step",
        "write a synthetic MVSEC scene's calibration files",
    ),
    "synth-sequence": ("data:synthesize_sequence_step", "render a synthetic sequence in MVSEC's file layout"),
    "rectify": ("data:rectify_step", "rectify an MVSEC recording into the normalized sequence file"),
    "benchmark": ("benchmark:mvsec_benchmark_step", "generate the MVSEC-RPE pairs and the training pairs"),
    "validation-pairs": (
        "benchmark:validation_pairs_step",
        "validation pairs of the training sequences, evenly spaced",
    ),
    "synth-ec-sequence": ("ec_data:synthesize_ec_step", "render a synthetic sequence in EC's text layout"),
    "download-ec-sequence": (
        "download:download_ec_sequence_step",
        "fetch and unpack one EC sequence, verified",
    ),
    "rectify-ec": ("ec_data:rectify_ec_step", "undistort an EC folder into the normalized sequence file"),
    "ec-benchmark": ("benchmark:ec_benchmark_step", "generate the EC-RPE pairs"),
    "figure-pairs": (
        "figure_pairs:figure_pairs_step",
        "draw benchmark pairs with ground-truth correspondences",
    ),
    "image-extractor": (
        "extractors:image_extractor_step",
        "import or train an image extractor; its homography MMA",
    ),
    "teacher-cache": ("lfd:teacher_cache_step", "cache the frozen teacher's outputs on the training views"),
    "lfd": ("lfd:lfd_step", "distil one event extractor from its cached teacher"),
    "lfd-curve": ("lfd_curve:lfd_curve_step", "distil the main student, measuring it against its steps"),
    "figure-lfd-steps": ("lfd_curve:figure_lfd_steps_step", "the lfd-curve CSVs as one table and figure"),
    "image-features": (
        "evaluate:image_features_step",
        "the image extractor's features on every evaluated frame",
    ),
    "rpe": ("evaluate:rpe_step", "relative pose estimation over the pairs file, one method"),
    "similarity": (
        "evaluate:similarity_step",
        "keypoint similarity of events vs. the image at the same time",
    ),
    "lightglue-images": ("lightglue:lightglue_images_step", "image features of the LightGlue training pairs"),
    "lightglue-events": (
        "lightglue:lightglue_events_step",
        "a student's event features of the training pairs",
    ),
    "lightglue": ("lightglue:lightglue_step", "train one LightGlue on ground-truth matches"),
    "lightglue-released": ("lightglue:released_matcher_step", "a released LightGlue as a matcher file"),
    "lightglue-curve": (
        "lightglue_curve:lightglue_curve_step",
        "train a LightGlue, measuring its test RPE AUC@20",
    ),
    "figure-matches": (
        "figure_matches:figure_matches_step",
        "one method's matches on a few RPE pairs, by ground truth",
    ),
    "figure-nms-topk": ("nms_topk:figure_nms_topk_step", "a student at each NMS radius x top-k, MNN and LG"),
    "inference-time": (
        "inference_time:inference_time_step",
        "per-pair latency of Ours: data, extractor, matcher",
    ),
    "download-firenet": (
        "reconstruction:download_firenet_step",
        "EVREAL's FireNet weights, checked by sha256",
    ),
    "train-reconstruction": (
        "reconstruction:train_reconstruction_step",
        "train E2VID+ or HyperE2VID on frames",
    ),
    "reconstruct": (
        "reconstruction:reconstruct_step",
        "a baseline's video of one sequence, one frame per image",
    ),
    "reconstructed-features": (
        "reconstruction:reconstructed_features_step",
        "E_I on a baseline's reconstructions",
    ),
    "figure-reconstructions": (
        "figure_reconstructions:figure_reconstructions_step",
        "ground truth beside each reconstruction",
    ),
    "table": ("tables:table_step", "one of the paper's tables from evaluation summaries"),
    "claims": ("claims:claims_step", "the paper's claims, each with a paired-bootstrap verdict"),
    "pair-diagnostics": (
        "pair_diagnostics:pair_diagnostics_step",
        "where Ours loses RPE against Image-Image, on validation pairs",
    ),
    "synth-rig-sequence": ("rig:synthesize_rig_step", "render a synthetic event + RGB rig recording"),
    "rig-reproject": ("rig:reproject_rig_step", "RGB frames reprojected into the rig's event camera"),
    "rig-rpe": ("rig:rig_rpe_step", "the rig's extrinsic relative pose, event camera vs RGB camera"),
    "rig-lightglue": (
        "rig_lightglue:rig_lightglue_step",
        "train the rig's LightGlue: event camera vs RGB camera",
    ),
    "figure-temporal": ("tables:figure_temporal_step", "trained vs. inference event window (Fig. 6)"),
}

# what a parameter's (element) type parses as: None leaves the text (a dict is --params, read by _params)
_TYPES: dict[type, type | None] = {Path: Path, int: int, float: float, str: None, dict: None}


def _params(text: str) -> dict:
    """``--params``: the rule's config section, as a JSON object."""
    try:
        value = json.loads(text)
    except json.JSONDecodeError as err:
        raise EinexusError(f"--params is not valid JSON: {err}") from None
    if not isinstance(value, dict):
        raise EinexusError("--params must be a JSON object")
    return value


def step_of(command: str) -> Callable[..., None]:
    """The step function a command runs (importing its module, and only that one)."""
    module, name = COMMANDS[command][0].split(":")
    return getattr(importlib.import_module(f"einexus.steps.{module}"), name)


def _option(param: inspect.Parameter, hint: Any) -> tuple[str, dict[str, Any], Callable[[Any], Any]]:
    """``param``'s option (a positional argument, for a positional-only parameter): its name, argparse's
    keywords for it, and what turns the parsed value into the step's argument.

    ``X | None``: optional, default None; a default: optional, with it. ``list[X]`` (any sequence): one or
    more values, none or more with a default. ``dict``: ``--params``' JSON object."""
    opt = Opt()
    if typing.get_origin(hint) is Annotated:
        hint, extra = typing.get_args(hint)[:2]
        opt = Opt(help=extra) if isinstance(extra, str) else extra
    args = typing.get_args(hint)
    if typing.get_origin(hint) in (typing.Union, types.UnionType) and type(None) in args:
        (hint,) = (a for a in args if a is not type(None))
        kwargs: dict[str, Any] = {"default": None if param.default is param.empty else param.default}
    elif param.default is not param.empty:
        kwargs = {"default": param.default}
    else:
        kwargs = {} if param.kind is param.POSITIONAL_ONLY else {"required": True}
    item = hint
    if typing.get_origin(hint) in (list, tuple, Sequence):
        item = typing.get_args(hint)[0]
        if opt.repeat:
            kwargs |= {"action": "append", "default": list(param.default)}
        elif kwargs.get("default") is None:
            kwargs["nargs"] = "+"
        else:
            kwargs |= {"nargs": "*", "default": list(param.default)}
    convert: Callable[[Any], Any] = _params if hint is dict else (lambda value: value)
    if isinstance(opt.choices, Mapping):
        if item is not hint:
            raise TypeError(f"{param.name}: a mapping of choices is for one value, not a list")
        convert = opt.choices.__getitem__
    if opt.choices is not None:
        kwargs["choices"] = list(opt.choices)
    if item not in _TYPES:
        raise TypeError(f"{param.name}: no command-line option for the type {item!r}")
    kwargs |= {"type": _TYPES[item], "help": opt.help}
    if param.kind is param.POSITIONAL_ONLY:
        return param.name, kwargs, convert
    return opt.flag or "--" + param.name.replace("_", "-"), kwargs, convert


def step_options(parser: argparse.ArgumentParser, step: Callable[..., None]) -> None:
    """Give ``parser`` one option per parameter of ``step`` (keyword-only ones are a Python caller's, not
    the command's), and the call of ``step`` with the parsed values (``call_step``)."""
    hints = typing.get_type_hints(step, include_extras=True)
    fields = []
    for param in inspect.signature(step).parameters.values():
        if param.kind is param.KEYWORD_ONLY:
            continue
        name, kwargs, convert = _option(param, hints[param.name])
        action = parser.add_argument(name, **kwargs)
        fields.append((param, action.dest, convert))
    parser.set_defaults(step=(step, fields))


def call_step(args: argparse.Namespace) -> None:
    """Run the parsed command's step with its options' values."""
    step, fields = args.step
    positional, keywords = [], {}
    for param, dest, convert in fields:
        value = convert(getattr(args, dest))
        if param.kind is param.POSITIONAL_ONLY:
            positional.append(value)
        else:
            keywords[param.name] = value
    step(*positional, **keywords)


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """Every command with its help, and the options of ``command`` only: the other steps stay unimported."""
    parser = argparse.ArgumentParser(prog="einexus", description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=None, help="CPU threads for numba, torch and OpenMP")
    sub = parser.add_subparsers(dest="command", required=True)
    for name, (_, help_) in COMMANDS.items():
        p = sub.add_parser(name, help=help_)
        if name == command:
            step_options(p, step_of(name))
    return parser


def _set_threads(n: int) -> None:
    """Hold a job to the cores Snakemake gave it, so parallel jobs do not oversubscribe the machine."""
    os.environ["OMP_NUM_THREADS"] = str(n)
    import numba
    import torch

    numba.set_num_threads(min(n, numba.config.NUMBA_NUM_THREADS))
    torch.set_num_threads(n)


def main(argv: list[str] | None = None) -> int:
    """The ``einexus`` command: in the workflow's worker if one is running (``einexus.worker``), else here."""
    argv = sys.argv[1:] if argv is None else argv
    path = os.environ.get(WORKER_ENV_VAR)
    if path:  # the worker's module only then: a job without one does not pay for its imports
        from einexus.worker import forward

        status = forward(path, argv)
        if status is not None:
            return status
    return run(argv)


def run(argv: list[str]) -> int:
    """Run one command in this process."""
    command = next((arg for arg in argv if arg in COMMANDS), None)  # only --threads' number comes before it
    args = build_parser(command).parse_args(argv)
    if args.threads:
        _set_threads(args.threads)
    try:
        call_step(args)
    except EinexusError as err:
        print(f"einexus {args.command}: error: {err}", file=sys.stderr)
        return 2
    except OSError as err:  # written outside einexus.io: still the machine's refusal, not a bug
        if err.errno not in UNWRITABLE:
            raise
        print(f"einexus {args.command}: error: {os_error_line(err)}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
