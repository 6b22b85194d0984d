"""Start the student's detector at the teacher's score statistics, so that few steps can learn structure.

Why: the detector head ends in a BatchNorm, so a fresh student's logits have mean 0 and variance 1 in
every channel. For a SuperPoint-like teacher the dustbin holds about a third of each cell's mass, i.e. its
logit sits ~3.5 nats above the 64 pixel channels. AdamW moves a parameter by at most about ``lr`` per
step, so with the ``quick`` preset's 300 steps at ``lr = 1e-3`` the student could not even reach the
teacher's mean: measured on the test frames, its softmax stayed at ~1/65 everywhere (mean 0.0155 against
the teacher's 0.0104) and its score error was 12x the teacher's own variance, i.e. worse than predicting
a constant. Setting the final BatchNorm's shift and scale to the per-channel mean and standard deviation
of the teacher's logits (over event pixels, the pixels ``L_score`` counts) removes that offset before the
first step; what the loss then teaches is the spatial structure. It changes only the initial values, not
the objective, and a resumed run overwrites them with the checkpoint.

The teacher cache stores post-activation scores, so the logits are recovered from them: ``log(s / (1 -
s))`` for a sigmoid (stride 1), and ``log p`` per cell position plus ``log(1 - sum p)`` for the dustbin
(stride > 1; softmax logits are defined up to a per-cell constant, and this choice has zero log-sum-exp).
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

EPS = 1e-6


def _cells(maps: np.ndarray, stride: int) -> torch.Tensor:
    """``[V, stride**2, h, w]`` of the whole cells of ``[V, 1, H, W]`` maps: ``pixel_unshuffle``, the inverse
    of the pixel shuffle in ``logits_to_scores``."""
    h, w = maps.shape[-2] // stride, maps.shape[-1] // stride
    whole = np.ascontiguousarray(maps[..., : h * stride, : w * stride])
    return F.pixel_unshuffle(torch.from_numpy(whole), stride)


def teacher_logits(scores: np.ndarray, stride: int) -> np.ndarray:
    """Logits ``[V, C, h, w]`` whose activation (sigmoid, softmax) gives the scores ``[V, 1, H, W]``."""
    s = np.clip(scores.astype(np.float64), EPS, 1.0 - EPS)
    if stride == 1:
        return np.log(s) - np.log1p(-s)
    cells = _cells(s, stride).numpy()
    dustbin = np.clip(1.0 - cells.sum(axis=1, keepdims=True), EPS, 1.0)
    return np.log(np.concatenate([cells, dustbin], axis=1))


def cell_mask(masks: np.ndarray, stride: int) -> np.ndarray:
    """``[V, 1, h, w]``: cells that hold at least one event pixel of the bool masks ``[V, 1, H, W]``."""
    if stride == 1:
        return masks
    return _cells(masks.astype(np.uint8), stride).amax(dim=1, keepdim=True).numpy() > 0


def logit_statistics(
    scores: np.ndarray, masks: np.ndarray, stride: int, chunk: int = 256
) -> tuple[np.ndarray, np.ndarray]:
    """Per-channel mean and standard deviation of the teacher's logits over event cells (``[C]`` each).

    Accumulated over ``chunk`` views at a time, so that memory stays bounded (the ``paper`` preset caches
    20000 views of 256 x 256). With no event cell at all the BatchNorm defaults (0, 1) are returned.
    """
    channels = 1 if stride == 1 else stride * stride + 1
    total, squares, count = np.zeros(channels), np.zeros(channels), 0
    for start in range(0, len(scores), chunk):
        logits = teacher_logits(scores[start : start + chunk], stride)
        keep = cell_mask(masks[start : start + chunk], stride)[:, 0]
        picked = logits.transpose(1, 0, 2, 3)[:, keep]  # [C, N]
        total += picked.sum(axis=1)
        squares += np.square(picked).sum(axis=1)
        count += picked.shape[1]
    if count == 0:
        return np.zeros(channels), np.ones(channels)
    mean = total / count
    return mean, np.sqrt(np.maximum(squares / count - np.square(mean), EPS * EPS))
