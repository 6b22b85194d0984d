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
