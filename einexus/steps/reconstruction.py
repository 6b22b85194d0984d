"""Event-to-video baselines as workflow steps: weights, training, reconstruction, E_I on the reconstructions.

A baseline (E2VID+, HyperE2VID, FireNet) turns each test sequence's events into a video with one frame per
image timestamp (``data.reconstructed``); the evaluation then treats a reconstructed frame as it treats a
real one (``steps.evaluate``, method = the baseline's display name). Weights: FireNet's official file
(downloaded), a user's official file, or trained here (E2VID+, HyperE2VID) on the training sequences'
frames, which the synthetic source renders, as E2VID was trained on simulated data.
"""

from __future__ import annotations

import contextlib
from pathlib import Path
from typing import Annotated

import numpy as np
import torch

from einexus.data.download import RemoteFile, fetch
from einexus.data.reconstructed import Reconstruction, write_reconstruction
from einexus.data.sequence import Sequence, open_sequences
from einexus.errors import DataError, EinexusError
from einexus.evaluate.image_store import write_image_features
from einexus.evaluate.jobs import read_rpe_pairs, similarity_frames
from einexus.evaluate.reconstruction import reconstruction_metrics
from einexus.features import DetectionConfig
from einexus.models.reconstruction import (
    build_reconstructor,
    load_reconstructor,
    save_reconstructor,
)
from einexus.models.registry import load_image_extractor
from einexus.names import BASELINE_DISPLAY_NAMES, BASELINES, TRAINABLE_BASELINES
from einexus.options import Opt
from einexus.provenance import provenance
from einexus.reconstruct import reconstruct_sequence, sequence_events, sequence_voxels
from einexus.tracking import job_run
from einexus.train.reconstruction import ReconstructionParams, TrainingSequence, train_reconstructor

FIRENET_FILE = "firenet/model.pth"  # its name under a mirror folder (download.mirror, $EINEXUS_MIRROR)


def download_firenet_step(params: dict, out: Path) -> None:
    """EVREAL's released FireNet from its upstream address (or the mirror), verified by sha256."""
    cfg, download = params["baselines"]["firenet"], params["download"]
    remote = RemoteFile(cfg["url"], FIRENET_FILE, cfg["sha256"])
    fetch(remote, out, mirror=download["mirror"], retries=download["retries"])


def reconstructed_features_step(
    params: dict,
    extractor_file: Path,
    reconstructions: Annotated[list[Path], "one per test sequence"],
    pairs: Path,
    sequences: list[Path],
    out: Path,
    run_id: Path,
) -> None:
    """E_I on the reconstructed frames that stand for the event side: RPE's view 0 and the similarity frames.

    Every reconstruction must be of the same baseline and match its sequence's frame times.
    """
    name, teacher = load_image_extractor(extractor_file)
    detection = DetectionConfig.from_params(params["evaluation"])
    with contextlib.ExitStack() as stack:
        seqs = open_sequences(stack, sequences)
        recons = {}
        for path in reconstructions:
            stem = Path(path).stem
            if stem not in seqs:
                raise DataError(path, f"reconstructs {stem!r}, which is not among the test sequences")
            recons[stem] = stack.enter_context(Reconstruction.open(path, seqs[stem].image_t))
        methods = {r.method for r in recons.values()}
        if len(methods) != 1 or set(recons) != set(seqs):
            got = f"{sorted(methods)} of {sorted(recons)}"
            expected = f"one baseline's reconstruction of each of {sorted(seqs)}"
            raise DataError(reconstructions[0], f"expected {expected}, got {got}")
        (method,) = methods
        display = BASELINE_DISPLAY_NAMES[method]
        sources = sorted({r.weights_source for r in recons.values()})
        if len(sources) != 1:
            raise DataError(reconstructions[0], f"the reconstructions come from different weights: {sources}")
        table = read_rpe_pairs(Path(pairs), seqs)
        frames = similarity_frames(params, seqs)
        frames += [(str(s), int(i)) for s, i in zip(table["sequence"], table["image0_index"], strict=True)]
        run_params = {
            "extractor": name,
            "method": display,
            "weights_source": teacher.weights_source,
            "reconstruction_source": sources[0],
            **params,
        }
        tags = {"rule": "reconstructed_features", **provenance(params, params.get("seed"))}
        with job_run("evaluate", f"reconstructed_features/{name}/{method}", run_params, tags, run_id) as run:
            count = write_image_features(
                Path(out), teacher, recons, frames, detection, teacher.weights_source, (display, sources[0])
            )
            run.log_metrics({"num_frames": count})


def _training_sequences(paths: list[Path], num_bins: int, normalize: bool) -> list[TrainingSequence]:
    """Every training sequence's voxel grids between consecutive frames, with its frames as ground truth."""
    out = []
    with contextlib.ExitStack() as stack:
        for seq in open_sequences(stack, paths).values():
            voxels = sequence_voxels(
                sequence_events(seq), seq.image_t, num_bins, seq.height, seq.width, normalize
            )
            out.append(TrainingSequence(voxels, seq.images()))
    return out


def train_reconstruction_step(
    params: dict,
    method: Annotated[str, Opt(choices=TRAINABLE_BASELINES)],
    sequences: Annotated[list[Path], "rectified training sequences"],
    out: Path,
    run_id: Path,
) -> None:
    """Train E2VID+ or HyperE2VID (``train.reconstruction``); resumes from ``<out>.ckpt``."""
    cfg = params["baselines"]
    if method not in TRAINABLE_BASELINES:
        raise EinexusError(f"{method!r} has no training rule; trainable: {', '.join(TRAINABLE_BASELINES)}")
    train = cfg["training"]
    seed = params["seed"]
    torch.manual_seed(seed)
    model = build_reconstructor(method)
    if cfg["num_bins"] != model.num_bins:
        raise EinexusError(f"baselines.num_bins is {cfg['num_bins']}, but {method} takes {model.num_bins}")
    train_params = ReconstructionParams(
        steps=train["steps"],
        batch=train["batch"],
        window=train["sequence_length"],
        lr=train["lr"],
        crop=train["crop"],
        loss="l1",
        temporal_weight=train["temporal_weight"],
        checkpoint_every=train["checkpoint_every"],
    )
    source = f"trained:einexus {model.display_name}, {train['steps']} steps, seed {seed}"
    run_params = {"method": method, "weights_source": source, "threads": torch.get_num_threads(), **params}
    tags = {"rule": "train_reconstruction", **provenance(params, seed)}
    checkpoint = out.with_name(out.name + ".ckpt")
    data = _training_sequences(sequences, model.num_bins, model.normalize_voxels)
    with job_run("baselines", f"train/{method}", run_params, tags, run_id) as run:
        final = train_reconstructor(
            model, data, train_params, seed, checkpoint, {"method": method}, run.log_steps
        )
        run.log_metrics({f"final_{k}": v for k, v in final.items()}, train_params.steps)
        save_reconstructor(out, model, source)
        checkpoint.unlink(missing_ok=True)


def reconstruct_step(
    params: dict,
    method: Annotated[str, Opt(choices=BASELINES)],
    weights: Path,
    sequence: Path,
    out: Path,
    run_id: Path,
) -> None:
    """Reconstruct one sequence (``einexus.reconstruct``); its MSE and SSIM against the frames to MLflow."""
    model, source = load_reconstructor(method, weights)
    run_params = {"method": method, "weights_source": source, "sequence": Path(sequence).stem, **params}
    tags = {"rule": "reconstruct", **provenance(params, params.get("seed"))}
    with Sequence.open(sequence) as seq:
        with job_run("baselines", f"reconstruct/{method}/{seq.name}", run_params, tags, run_id) as run:
            frames, t = reconstruct_sequence(model, seq, as_uint8=True)
            quality = reconstruction_metrics(frames, seq.images())
            run.log_steps([(i, {k: float(v[i]) for k, v in quality.items()}) for i in range(len(t))])
            summary = {k: float(np.mean(v)) for k, v in quality.items()}
            run.log_metrics({f"mean_{k}": v for k, v in summary.items()})
            write_reconstruction(out, frames, t, method, source, seq.name, summary, run.run_id)
