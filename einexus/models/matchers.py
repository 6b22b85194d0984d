"""Descriptor matchers: mutual nearest neighbours on cosine similarity, and its dual-softmax variant.

Dicts out, LightGlue style. The batched functions take padded ``[B,N,D]`` / ``[B,M,D]`` descriptors with
optional validity masks ``[B,N]`` / ``[B,M]`` (e.g. ``Detections.mask`` from ``keypoints.top_k``) and return

* ``matches0`` ``[B,N]`` long: index into image 1 or -1; ``matches1`` ``[B,M]``: index into image 0 or -1;
* ``matching_scores0`` ``[B,N]`` / ``matching_scores1`` ``[B,M]``: the match score, 0 where unmatched;
* ``matches`` / ``scores``: per image, a list of ``[K,2]`` long pairs ``(i, j)`` and their ``[K]`` scores.

The single-pair functions take ``[N,D]`` / ``[M,D]`` and return ``{"matches": [K,2], "scores": [K]}``.
Pairs are listed by ascending ``i``. Ties in an argmax go to the lowest index (``torch.max`` semantics).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor


def cosine_similarity(desc0: Tensor, desc1: Tensor) -> Tensor:
    """``[...,N,D]`` x ``[...,M,D]`` -> ``[...,N,M]``; normalises first so raw descriptors are fine too."""
    if desc0.shape[-1] != desc1.shape[-1]:
        raise ValueError(f"descriptor dims differ: {desc0.shape[-1]} vs {desc1.shape[-1]}")
    return F.normalize(desc0, dim=-1) @ F.normalize(desc1, dim=-1).transpose(-1, -2)


def _masks(
    b: int, n: int, m: int, mask0: Tensor | None, mask1: Tensor | None, device: torch.device
) -> tuple[Tensor, Tensor]:
    m0 = torch.ones(b, n, dtype=torch.bool, device=device) if mask0 is None else mask0.bool().reshape(b, n)
    m1 = torch.ones(b, m, dtype=torch.bool, device=device) if mask1 is None else mask1.bool().reshape(b, m)
    return m0, m1


def _mutual_argmax(score: Tensor, m0: Tensor, m1: Tensor, threshold: float | None) -> dict:
    """Mutual argmax of a ``[B,N,M]`` score matrix over valid rows/columns, keeping scores > threshold."""
    b, n, m = score.shape
    matches0 = torch.full((b, n), -1, dtype=torch.long, device=score.device)
    matches1 = torch.full((b, m), -1, dtype=torch.long, device=score.device)
    scores0 = score.new_zeros(b, n)
    scores1 = score.new_zeros(b, m)
    if n > 0 and m > 0:
        pair_valid = m0[:, :, None] & m1[:, None, :]
        s = score.masked_fill(~pair_valid, float("-inf"))
        best0, j_of_i = s.max(dim=2)  # [B,N]
        _, i_of_j = s.max(dim=1)  # [B,M]
        rows = torch.arange(n, device=score.device)[None]
        mutual = i_of_j.gather(1, j_of_i) == rows
        keep = mutual & m0 & torch.isfinite(best0)
        if threshold is not None:
            keep &= best0 > threshold
        matches0 = torch.where(keep, j_of_i, matches0)
        scores0 = torch.where(keep, best0, scores0)
        cols = torch.arange(m, device=score.device)[None]
        keep1 = (matches0.gather(1, i_of_j) == cols) & m1
        matches1 = torch.where(keep1, i_of_j, matches1)
        scores1 = torch.where(keep1, scores0.gather(1, i_of_j), scores1)
    pairs, pair_scores = [], []
    for bi in range(b):
        (i,) = torch.nonzero(matches0[bi] >= 0, as_tuple=True)
        pairs.append(torch.stack([i, matches0[bi, i]], dim=-1))
        pair_scores.append(scores0[bi, i])
    return {
        "matches0": matches0,
        "matches1": matches1,
        "matching_scores0": scores0,
        "matching_scores1": scores1,
        "matches": pairs,
        "scores": pair_scores,
    }


def _check_batched(desc0: Tensor, desc1: Tensor) -> None:
    if desc0.dim() != 3 or desc1.dim() != 3 or desc0.shape[0] != desc1.shape[0]:
        raise ValueError(f"expected [B,N,D] and [B,M,D], got {tuple(desc0.shape)} and {tuple(desc1.shape)}")


def _check_single(desc0: Tensor, desc1: Tensor) -> None:
    if desc0.dim() != 2 or desc1.dim() != 2:
        raise ValueError(f"expected [N,D] and [M,D], got {tuple(desc0.shape)} and {tuple(desc1.shape)}")


def _single(out: dict) -> dict:
    return {"matches": out["matches"][0], "scores": out["scores"][0]}


def _opt_unsqueeze(x: Tensor | None) -> Tensor | None:
    return None if x is None else x[None]


def mutual_nearest_neighbours_batched(
    desc0: Tensor,
    desc1: Tensor,
    threshold: float | None = None,
    *,
    mask0: Tensor | None = None,
    mask1: Tensor | None = None,
) -> dict:
    """Mutual nearest neighbours on cosine similarity; score = similarity, kept if ``> threshold``.

    Invalid (padded) keypoints are excluded before the argmax, so they can neither match nor break a
    mutual pair between real points.
    """
    _check_batched(desc0, desc1)
    b, n, m = desc0.shape[0], desc0.shape[1], desc1.shape[1]
    m0, m1 = _masks(b, n, m, mask0, mask1, desc0.device)
    return _mutual_argmax(cosine_similarity(desc0, desc1), m0, m1, threshold)


def mutual_nearest_neighbours(
    desc0: Tensor,
    desc1: Tensor,
    threshold: float | None = None,
    *,
    mask0: Tensor | None = None,
    mask1: Tensor | None = None,
) -> dict:
    """Single-pair ``[N,D]``/``[M,D]`` form of :func:`mutual_nearest_neighbours_batched`."""
    _check_single(desc0, desc1)
    return _single(
        mutual_nearest_neighbours_batched(
            desc0[None], desc1[None], threshold, mask0=_opt_unsqueeze(mask0), mask1=_opt_unsqueeze(mask1)
        )
    )


def dual_softmax(
    sim: Tensor, temperature: float = 0.1, mask0: Tensor | None = None, mask1: Tensor | None = None
) -> Tensor:
    """``P = softmax(S/t, rows) * softmax(S/t, cols)`` on ``[B,N,M]``, over valid points only.

    Masked rows/columns get probability 0 and take no mass from the valid ones.
    """
    if temperature <= 0:
        raise ValueError(f"temperature must be > 0, got {temperature}")
    b, n, m = sim.shape
    m0, m1 = _masks(b, n, m, mask0, mask1, sim.device)
    pair_valid = m0[:, :, None] & m1[:, None, :]
    logits = (sim / temperature).masked_fill(~pair_valid, float("-inf"))
    p = logits.softmax(dim=1) * logits.softmax(dim=2)  # fully masked rows/cols give NaN here...
    return torch.where(pair_valid, p, torch.zeros((), dtype=p.dtype, device=p.device))  # ...removed here


def dual_softmax_mnn_batched(
    desc0: Tensor,
    desc1: Tensor,
    temperature: float = 0.1,
    threshold: float = 0.0,
    *,
    mask0: Tensor | None = None,
    mask1: Tensor | None = None,
) -> dict:
    """MNN with the dual-softmax mutual check (EI-Nexus supplement): match ``(i, j)`` if ``j`` is the
    argmax of ``P[i]``, ``i`` the argmax of ``P[:, j]`` and ``P[i, j] > threshold``; score = ``P[i, j]``.

    ``P`` is computed on cosine similarity, so ``temperature`` acts on values in ``[-1, 1]``.
    """
    _check_batched(desc0, desc1)
    b, n, m = desc0.shape[0], desc0.shape[1], desc1.shape[1]
    m0, m1 = _masks(b, n, m, mask0, mask1, desc0.device)
    sim = cosine_similarity(desc0, desc1)
    p = dual_softmax(sim, temperature, m0, m1) if n > 0 and m > 0 else sim
    return _mutual_argmax(p, m0, m1, threshold)


def dual_softmax_mnn(
    desc0: Tensor,
    desc1: Tensor,
    temperature: float = 0.1,
    threshold: float = 0.0,
    *,
    mask0: Tensor | None = None,
    mask1: Tensor | None = None,
) -> dict:
    """Single-pair ``[N,D]``/``[M,D]`` form of :func:`dual_softmax_mnn_batched`."""
    _check_single(desc0, desc1)
    return _single(
        dual_softmax_mnn_batched(
            desc0[None],
            desc1[None],
            temperature,
            threshold,
            mask0=_opt_unsqueeze(mask0),
            mask1=_opt_unsqueeze(mask1),
        )
    )
