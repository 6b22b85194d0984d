"""Training LightGlue on ground-truth matches: from scratch (f.s.) or from another matcher (f.t.).

Batches are drawn from a ``PairSet`` in an order seeded by ``(seed, epoch)``, so a resumed run draws the
interrupted run's batches; checkpoints (``train.checkpointing``) hold model, optimiser and RNGs. Adam at
a constant learning rate, as LightGlue's training starts (the paper's 1e-4). Validation, every
``val_every`` steps and at the end, runs the last layer on the held-out pairs and reports match
precision (correct over predicted matches of labelled keypoints) and recall (correct over positives).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from kornia.feature import LightGlue
from torch import Tensor
from tqdm import tqdm

from einexus.errors import EinexusError
from einexus.gt_matches import IGNORE
from einexus.models.lightglue import layer_outputs, matches_from_assignment
from einexus.train.checkpointing import deterministic_algorithms, resume_or_start, save_checkpoint
from einexus.train.lightglue_data import PairSet
from einexus.train.lightglue_loss import lightglue_loss

# (step, model, that validation's precision and recall) -> more metrics to log, see train_lightglue
Validation = Callable[[int, LightGlue, dict[str, float]], dict[str, float]]


@dataclass(frozen=True)
class LightGlueParams:
    """One training: optimiser steps, batch, learning rate, and how often to checkpoint and validate."""

    steps: int
    batch: int
    lr: float
    checkpoint_every: int
    val_every: int


def _tensors(pairs: PairSet, index: np.ndarray) -> dict[str, Tensor]:
    sub = pairs.subset(index)

    def sizes(size: tuple[int, int]) -> Tensor:
        return torch.tensor([list(size)] * len(index), dtype=torch.float32)

    return {
        "kpts0": torch.from_numpy(sub.kpts0),
        "kpts1": torch.from_numpy(sub.kpts1),
        "desc0": torch.from_numpy(sub.desc0),
        "desc1": torch.from_numpy(sub.desc1),
        "valid0": torch.from_numpy(sub.valid0),
        "valid1": torch.from_numpy(sub.valid1),
        "gt0": torch.from_numpy(sub.gt0),
        "gt1": torch.from_numpy(sub.gt1),
        "size0": sizes(pairs.size0),
        "size1": sizes(pairs.size1),
    }


def _forward(model: LightGlue, batch: dict[str, Tensor]):
    return layer_outputs(
        model, batch["kpts0"], batch["kpts1"], batch["desc0"], batch["desc1"], batch["size0"], batch["size1"]
    )


def match_precision_recall(model: LightGlue, pairs: PairSet, batch: int = 8) -> dict[str, float]:
    """Precision and recall of the last layer's matches over ``pairs`` (module docstring)."""
    model.eval()
    correct = predicted = positives = 0
    with torch.inference_mode():
        for start in range(0, len(pairs), batch):
            index = np.arange(start, min(start + batch, len(pairs)))
            b = _tensors(pairs, index)
            last = _forward(model, b).log_assignments[-1]
            for p in range(len(index)):
                found = matches_from_assignment(last[p]).numpy()
                gt0 = pairs.gt0[index[p]]
                valid = pairs.valid0[index[p]]
                keep = valid[found[:, 0]] & (gt0[found[:, 0]] != IGNORE) if len(found) else np.zeros(0, bool)
                found = found[keep]
                predicted += len(found)
                correct += int((gt0[found[:, 0]] == found[:, 1]).sum()) if len(found) else 0
                positives += int(((gt0 >= 0) & valid).sum())
    model.train()
    return {
        "val_precision": correct / predicted if predicted else 0.0,
        "val_recall": correct / positives if positives else 0.0,
    }


def _validation(
    model: LightGlue, val: PairSet, step: int, on_validate: Validation | None
) -> dict[str, float]:
    """Match precision and recall on ``val``, then ``on_validate``'s metrics, if given, with the model back
    in training mode afterwards."""
    metrics = match_precision_recall(model, val)
    if on_validate is not None:
        with torch.inference_mode():
            metrics |= on_validate(step, model, dict(metrics))
        model.train()
    return metrics


@deterministic_algorithms()
def train_lightglue(
    model: LightGlue,
    train: PairSet,
    val: PairSet,
    params: LightGlueParams,
    seed: int,
    checkpoint: Path,
    config: dict,
    log: Callable[[list[tuple[int, dict[str, float]]]], None],
    on_validate: Validation | None = None,
) -> dict[str, float]:
    """Run (or resume) a training; ``log([(step, metrics), ...])`` gets losses and validations.

    ``on_validate(step, model, precision_recall)``, if given, runs with every validation and gets its
    precision and recall; a fresh start with it also validates at step 0. Its metrics are logged with the
    validation's (e.g. an evaluation curve against steps).
    """
    if len(train) < params.batch:
        raise EinexusError(
            f"{len(train)} LightGlue training pairs are fewer than one batch of {params.batch}"
        )
    steps_per_epoch = len(train) // params.batch
    optimizer = torch.optim.Adam(model.parameters(), lr=params.lr)
    start = resume_or_start(checkpoint, model, optimizer, None, config, None)
    model.train()
    last: dict[str, float] = {}
    pending: list[tuple[int, dict[str, float]]] = []
    if on_validate is not None and start == 0:
        pending.append((0, _validation(model, val, 0, on_validate)))
    progress = tqdm(
        range(start, params.steps),
        desc="LightGlue",
        unit="step",
        initial=start,
        total=params.steps,
        mininterval=10,
    )
    for step in progress:
        epoch, position = divmod(step, steps_per_epoch)
        order = np.random.default_rng([seed, epoch]).permutation(len(train))
        index = np.sort(order[position * params.batch : (position + 1) * params.batch])
        b = _tensors(train, index)
        loss = lightglue_loss(_forward(model, b), b["gt0"], b["gt1"], b["valid0"], b["valid1"])
        optimizer.zero_grad(set_to_none=True)
        loss["total"].backward()
        optimizer.step()
        last = {f"loss_{k}" if k != "total" else "loss": float(v.detach()) for k, v in loss.items()}
        pending.append((step + 1, last))
        done = step + 1 == params.steps
        if (step + 1) % params.val_every == 0 or done:
            pending.append((step + 1, _validation(model, val, step + 1, on_validate)))
        if (step + 1) % params.checkpoint_every == 0 or done:
            save_checkpoint(checkpoint, model, optimizer, None, config, epoch, step + 1, None, None)
            log(pending)  # what is logged is what a resumed run will not repeat
            pending = []
    return {**last, **match_precision_recall(model, val)}
