"""LightGlue's training loss: assignment NLL averaged over layers, plus the token-confidence loss.

Labels are ``gt_matches`` indices per keypoint (``j >= 0`` a positive, ``UNMATCHED``, or ``IGNORE``,
which padding keypoints also get). Per pair, as in the LightGlue paper and glue-factory:

* ``nll = (pos + neg) / 2``, with ``pos`` the mean ``-log P[i, j]`` over positive pairs and ``neg`` the
  mean of ``-log P[i, dustbin]`` and ``-log P[dustbin, j]`` over unmatched points of both sides; a pair
  without positives (or without unmatched points) contributes only the other half;
* every layer's assignment is supervised and their NLLs are averaged (deep supervision);
* the confidence of layer ``l < L`` is trained by binary cross-entropy to predict whether that layer's
  best assignment of a point (a match or the dustbin) already equals the last layer's. Its target is
  detached: it teaches the exit classifier and must not pull on the matcher.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor

from einexus.gt_matches import UNMATCHED
from einexus.models.lightglue import LayerOutputs


def assignment_nll(log_assignment: Tensor, gt0: Tensor, gt1: Tensor) -> Tensor:
    """Mean over the batch of the per-pair NLL of one ``[B, M+1, N+1]`` log-assignment."""
    b, m1, n1 = log_assignment.shape
    m, n = m1 - 1, n1 - 1
    positive = gt0 >= 0
    rows = torch.arange(b, device=gt0.device)[:, None].expand(b, m)
    cols = torch.arange(m, device=gt0.device)[None].expand(b, m)
    target = gt0.clamp_min(0)
    pos_terms = -log_assignment[rows, cols, target] * positive
    num_pos = positive.sum(1)
    neg0, neg1 = gt0 == UNMATCHED, gt1 == UNMATCHED
    neg_terms = -(log_assignment[:, :m, n] * neg0).sum(1) - (log_assignment[:, m, :n] * neg1).sum(1)
    num_neg = neg0.sum(1) + neg1.sum(1)
    pos = pos_terms.sum(1) / num_pos.clamp_min(1)
    neg = neg_terms / num_neg.clamp_min(1)
    halves = (num_pos > 0).float() + (num_neg > 0).float()
    return ((pos + neg) / halves.clamp_min(1)).mean()


def confidence_loss(outputs: LayerOutputs, valid0: Tensor, valid1: Tensor) -> Tensor:
    """BCE of each layer's token confidence against "this layer already agrees with the last"."""
    last = outputs.log_assignments[-1].detach()
    final0, final1 = last[:, :-1, :].argmax(2), last[:, :, :-1].argmax(1)
    losses = []
    for la, c0, c1 in zip(
        outputs.log_assignments[:-1], outputs.confidences0, outputs.confidences1, strict=True
    ):
        la = la.detach()
        agree0 = (la[:, :-1, :].argmax(2) == final0).float()
        agree1 = (la[:, :, :-1].argmax(1) == final1).float()
        l0 = F.binary_cross_entropy(c0.clamp(1e-6, 1 - 1e-6), agree0, reduction="none")[valid0]
        l1 = F.binary_cross_entropy(c1.clamp(1e-6, 1 - 1e-6), agree1, reduction="none")[valid1]
        losses.append(torch.cat([l0, l1]).mean())
    return torch.stack(losses).mean() if losses else last.new_zeros(())


def lightglue_loss(
    outputs: LayerOutputs, gt0: Tensor, gt1: Tensor, valid0: Tensor, valid1: Tensor
) -> dict[str, Tensor]:
    """``total = nll + confidence``; ``valid*`` mark real (not padding) keypoints for the confidence."""
    nll = torch.stack([assignment_nll(la, gt0, gt1) for la in outputs.log_assignments]).mean()
    confidence = confidence_loss(outputs, valid0, valid1)
    return {"total": nll + confidence, "nll": nll, "confidence": confidence}
