"""Training the reconstruction baselines that have no weights offline (E2VID+, HyperE2VID) on sequences with
ground-truth frames.

A sample is a window of ``window`` consecutive steps of one sequence (its voxel grids, as
``einexus.reconstruct.sequence_voxels`` builds them for the method, and its frames). The network runs over the
window from a fresh state and the loss of every step is backpropagated through the whole window: truncated
backpropagation through time, as E2VID's training on sequences of L = 40. Each window gets one random crop
and, with probability 1/2, a horizontal flip (Stoffregen et al.'s RandomCrop and RandomFlip). The windows of
step ``s`` are drawn from a generator seeded by ``(seed, s)``, so a resumed run draws exactly the batches the
interrupted one would have.

Loss, averaged over the window's steps: reconstruction (``"l1"``, or ``"ssim"``: kornia's ``ssim_loss``,
``(1 - SSIM) / 2`` with an 11x11 window) plus ``temporal_weight`` times the L1 distance between the change of
the prediction and the change of the ground truth from the previous step. The papers' temporal consistency
loss compares the prediction with the previous one warped by optical flow; the synthetic sequences carry no
flow, so the frame differences are compared instead (it penalises flicker, not motion). The papers' LPIPS
term is not used: its VGG/AlexNet weights are not available offline.

Adam at a constant learning rate (Stoffregen et al.'s optimiser). Checkpoints and logging as in
``train.lightglue``: ``train.checkpointing`` holds model, optimiser and RNGs; ``log([(step, metrics), ...])``
(e.g. ``tracking.JobRun.log_steps``) gets what was computed since the last checkpoint, right after saving it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from kornia.losses import ssim_loss
from torch import Tensor
from tqdm import tqdm

from einexus.errors import EinexusError
from einexus.models.reconstruction import Reconstructor
from einexus.train.checkpointing import deterministic_algorithms, resume_or_start, save_checkpoint

LOSSES = ("l1", "ssim")


@dataclass(frozen=True)
class ReconstructionParams:
    """One training: optimiser steps, windows per step, window length, crop (None: whole frames), loss."""

    steps: int
    batch: int
    window: int
    lr: float
    crop: int | None
    loss: str
    temporal_weight: float
    checkpoint_every: int


@dataclass(frozen=True)
class TrainingSequence:
    """``voxels`` float32 ``(N, bins, H, W)`` and the ground-truth ``frames`` ``(N, H, W)`` (uint8, or floats
    in ``[0, 1]``) at the same timestamps."""

    voxels: np.ndarray
    frames: np.ndarray


def _check(sequences: list[TrainingSequence], params: ReconstructionParams, num_bins: int) -> None:
    if params.loss not in LOSSES:
        raise EinexusError(f"reconstruction loss must be one of {', '.join(LOSSES)}, got {params.loss!r}")
    if not sequences:
        raise EinexusError("no training sequences for the reconstruction network")
    sizes = set()
    for i, s in enumerate(sequences):
        expected = (len(s.voxels), *s.voxels.shape[2:])
        if s.voxels.ndim != 4 or s.voxels.shape[1] != num_bins or s.frames.shape != expected:
            raise EinexusError(
                f"training sequence {i}: voxels {s.voxels.shape} and frames {s.frames.shape} do not match "
                f"(expected (N, {num_bins}, H, W) and (N, H, W))"
            )
        if len(s.frames) < params.window:
            raise EinexusError(
                f"training sequence {i} is {len(s.frames)} steps long, shorter than a window of "
                f"{params.window}"
            )
        if params.crop is not None and min(s.frames.shape[1:]) < params.crop:
            raise EinexusError(f"training sequence {i} is {s.frames.shape[1:]}, smaller than the crop")
        sizes.add(s.frames.shape[1:])
    if params.crop is None and len(sizes) > 1:
        raise EinexusError(f"training sequences differ in size {sorted(sizes)}; set a crop to batch them")


def draw_batch(
    sequences: list[TrainingSequence], params: ReconstructionParams, seed: int, step: int
) -> tuple[Tensor, Tensor]:
    """The windows of ``step``: voxels ``[B, L, bins, h, w]`` and frames ``[B, L, 1, h, w]`` in ``[0, 1]``."""
    rng = np.random.default_rng([seed, step])
    starts = [(i, k) for i, s in enumerate(sequences) for k in range(len(s.frames) - params.window + 1)]
    voxels, frames = [], []
    for index in rng.choice(len(starts), size=params.batch, replace=len(starts) < params.batch):
        i, k = starts[index]
        v = sequences[i].voxels[k : k + params.window]
        f = sequences[i].frames[k : k + params.window]
        if params.crop is not None:
            y0 = int(rng.integers(0, f.shape[1] - params.crop + 1))
            x0 = int(rng.integers(0, f.shape[2] - params.crop + 1))
            v = v[..., y0 : y0 + params.crop, x0 : x0 + params.crop]
            f = f[..., y0 : y0 + params.crop, x0 : x0 + params.crop]
        if rng.random() < 0.5:
            v, f = v[..., ::-1], f[..., ::-1]
        voxels.append(np.ascontiguousarray(v, dtype=np.float32))
        frames.append(f / np.float32(255.0) if f.dtype == np.uint8 else np.asarray(f, dtype=np.float32))
    return torch.from_numpy(np.stack(voxels)), torch.from_numpy(np.stack(frames)[:, :, None].copy())


def window_loss(
    model: Reconstructor, voxels: Tensor, frames: Tensor, loss: str, temporal_weight: float
) -> dict[str, Tensor]:
    """``{"total", "reconstruction", "temporal"}`` of one batch of windows, run from a fresh state."""
    state = None
    previous: Tensor | None = None
    reconstruction, temporal = [], []
    for k in range(voxels.shape[1]):
        image, state = model(voxels[:, k], state)
        target = frames[:, k]
        if loss == "ssim":
            reconstruction.append(ssim_loss(image, target, window_size=11))
        else:
            reconstruction.append(F.l1_loss(image, target))
        if previous is not None:
            temporal.append(F.l1_loss(image - previous, target - frames[:, k - 1]))
        previous = image
    rec = torch.stack(reconstruction).mean()
    tem = torch.stack(temporal).mean() if temporal else rec.new_zeros(())
    return {"total": rec + temporal_weight * tem, "reconstruction": rec, "temporal": tem}


@deterministic_algorithms()
def train_reconstructor(
    model: Reconstructor,
    sequences: list[TrainingSequence],
    params: ReconstructionParams,
    seed: int,
    checkpoint: Path,
    config: dict,
    log: Callable[[list[tuple[int, dict[str, float]]]], None],
) -> dict[str, float]:
    """Run (or resume from ``checkpoint``) the training; returns the last step's losses.

    ``config`` (plain values) is stored in the checkpoint with ``params`` and ``seed``: a checkpoint of
    another config is set aside and training starts afresh (``checkpointing.resume_or_start``). Seed torch
    before building ``model`` for a reproducible initialisation.
    """
    _check(sequences, params, model.num_bins)
    optimizer = torch.optim.Adam(model.parameters(), lr=params.lr)
    config = {**config, "train": asdict(params), "seed": seed}
    start = resume_or_start(checkpoint, model, optimizer, None, config, None)
    model.train()
    device = next(model.parameters()).device
    last: dict[str, float] = {}
    pending: list[tuple[int, dict[str, float]]] = []
    progress = tqdm(
        range(start, params.steps), desc=model.display_name, unit="step", initial=start, total=params.steps
    )
    for step in progress:
        voxels, frames = draw_batch(sequences, params, seed, step)
        losses = window_loss(model, voxels.to(device), frames.to(device), params.loss, params.temporal_weight)
        optimizer.zero_grad(set_to_none=True)
        losses["total"].backward()
        optimizer.step()
        last = {"loss" if k == "total" else f"loss_{k}": float(v.detach()) for k, v in losses.items()}
        pending.append((step + 1, last))
        if (step + 1) % params.checkpoint_every == 0 or step + 1 == params.steps:
            save_checkpoint(checkpoint, model, optimizer, None, config, 0, step + 1, None, None)
            log(pending)  # what is logged is what a resumed run will not repeat
            pending = []
    return last
