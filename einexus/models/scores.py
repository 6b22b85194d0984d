"""Detector logits to full-resolution score maps: one rule per extractor kind, shared by teachers and
students, so that the distillation compares maps made the same way."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor

from einexus.errors import EinexusError


def logits_to_scores(logits: Tensor, stride: int, height: int, width: int) -> Tensor:
    """Full-resolution ``[B, 1, height, width]`` scores in ``[0, 1]`` from detector logits.

    ``stride > 1`` (SuperPoint rule): softmax over the ``stride**2 + 1`` channels, dustbin (last channel)
    dropped, channel ``c`` of a cell placed at row ``c // stride``, column ``c % stride`` of its pixels
    (``pixel_shuffle``), cropped to ``height x width``; the ``stride**2`` probabilities of a cell sum to
    ``1 - p(dustbin) <= 1``. ``stride == 1`` (SiLK rule): ``sigmoid`` of the single logit channel.
    """
    if stride == 1:
        if logits.shape[1] != 1:
            raise EinexusError(f"stride 1 expects 1 logit channel, got {logits.shape[1]}")
        return torch.sigmoid(logits)[..., :height, :width]
    cells = stride * stride
    if logits.shape[1] != cells + 1:
        raise EinexusError(f"stride {stride} expects {cells + 1} logit channels, got {logits.shape[1]}")
    probabilities = F.softmax(logits, dim=1)[:, :cells]
    return F.pixel_shuffle(probabilities, stride)[..., :height, :width]


def detection_scores(logits: Tensor, stride: int, height: int, width: int) -> Tensor:
    """``-log(1 - p)`` for the scores ``p`` of ``logits_to_scores``: the same order, but never saturated.

    Why: float32 rounds a sigmoid or softmax probability to exactly 1 once the logit margin passes
    ~17 nats, and a confident detector (DISK) has thousands of such pixels per frame. Ties at 1 are
    then broken by raster order, so every keypoint lands in the image's top rows. ``-log(1 - p)``
    is ``softplus(logit)`` for the sigmoid, and for the softmax the log-sum-exp of all channels minus
    that of all but the pixel's own, both exact in float32 at any margin. It is ``>= 0`` and ``0``
    only where ``p`` is, so masking by zero and top-k of positive values work as on ``p``.
    """
    if stride == 1:
        if logits.shape[1] != 1:
            raise EinexusError(f"stride 1 expects 1 logit channel, got {logits.shape[1]}")
        return F.softplus(logits)[..., :height, :width]
    cells = stride * stride
    if logits.shape[1] != cells + 1:
        raise EinexusError(f"stride {stride} expects {cells + 1} logit channels, got {logits.shape[1]}")
    everything = torch.logsumexp(logits, dim=1, keepdim=True)
    own = logits[:, :cells]
    others = logits[:, None].expand(-1, cells, -1, -1, -1)  # [B, cells, cells + 1, h, w]
    leave_out = torch.eye(cells, cells + 1, dtype=torch.bool, device=logits.device)[None, :, :, None, None]
    others = torch.logsumexp(others.masked_fill(leave_out, float("-inf")), dim=2)
    ranking = (everything - others).clamp_min(0.0)
    ranking = torch.where(torch.isfinite(own), ranking, torch.zeros_like(ranking))
    return F.pixel_shuffle(ranking, stride)[..., :height, :width]
