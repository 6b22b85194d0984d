"""Keypoint post-processing on dense score maps: border removal, max-pool NMS, top-k, descriptor sampling.

Coordinate convention (used throughout this module and by ``einexus.models.matchers`` callers):

* Keypoints are ``(x, y)`` with ``x`` to the right (column) and ``y`` down (row), in full-resolution
  pixel units with the *pixel-edge* convention: pixel ``(row, col)`` covers the square
  ``[col, col + 1) x [row, row + 1)``, so its centre is ``(col + 0.5, row + 0.5)``. ``top_k`` returns
  exactly these centres; ``floor(position)`` recovers the integer pixel.
* A descriptor map at stride ``s`` (``[B, D, h, w]``, coarse cell ``c`` covering full-res pixels
  ``[s*c, s*c + s)``) is sampled at continuous coarse coordinate ``p / s``; the centre of coarse
  cell ``c`` is therefore at full-res position ``s*c + s/2`` (``8c + 4`` for SuperPoint). This is the
  ``align_corners=False`` convention of ``grid_sample``, and it does not depend on the full-res image
  size (unlike the ``align_corners=True`` rescaling in SuperPoint/EI-Nexus' ``sample_descriptors``,
  which assumes integer keypoints without the +0.5 offset).

All functions work on batches without Python loops over pixels and never modify their inputs.
"""

from __future__ import annotations

from typing import NamedTuple

import torch
import torch.nn.functional as F
from torch import Tensor


class Detections(NamedTuple):
    """Padded per-image detections, so that a batch stays one tensor even when images differ in count."""

    keypoints: Tensor  # [B, k, 2] float (x, y), pixel centres (+0.5); zeros where invalid
    scores: Tensor  # [B, k] float, descending per image; zeros where invalid
    mask: Tensor  # [B, k] bool, True for real detections (a prefix of each row)


def _as_b1hw(scores: Tensor) -> tuple[Tensor, bool]:
    """View ``[B,H,W]`` or ``[B,1,H,W]`` as ``[B,1,H,W]`` (what the pooling ops need); flag if squeezed."""
    if scores.dim() == 3:
        return scores.unsqueeze(1), True
    if scores.dim() == 4 and scores.shape[1] == 1:
        return scores, False
    raise ValueError(f"expected scores of shape [B,H,W] or [B,1,H,W], got {tuple(scores.shape)}")


def _restore(x: Tensor, squeezed: bool) -> Tensor:
    return x.squeeze(1) if squeezed else x


def remove_borders(scores: Tensor, border: int = 4) -> Tensor:
    """Zero a ``border``-pixel frame: descriptors and NMS windows there are built from padding.

    Accepts ``[B,H,W]`` or ``[B,1,H,W]`` and returns a new tensor of the same shape. A border at least
    half the image size zeroes everything; ``border=0`` returns an unchanged copy.
    """
    if border < 0:
        raise ValueError(f"border must be >= 0, got {border}")
    s, squeezed = _as_b1hw(scores)
    out = s.clone()
    if border > 0:
        h, w = s.shape[-2:]
        rows = torch.arange(h, device=s.device)
        cols = torch.arange(w, device=s.device)
        inside_r = (rows >= border) & (rows < h - border)
        inside_c = (cols >= border) & (cols < w - border)
        inside = inside_r[:, None] & inside_c[None, :]
        out = torch.where(inside, out, torch.zeros((), dtype=out.dtype, device=out.device))
    return _restore(out, squeezed)


def _max_pool(x: Tensor, radius: int) -> Tensor:
    """Max over the (2r+1)^2 window centred on each pixel; the implicit padding is -inf, not zero.

    Done as a row pass then a column pass: identical result to one square pool (max is separable),
    about twice as fast on CPU for r=4.
    """
    k = 2 * radius + 1
    x = F.max_pool2d(x, kernel_size=(1, k), stride=1, padding=(0, radius))
    return F.max_pool2d(x, kernel_size=(k, 1), stride=1, padding=(radius, 0))


def nms(scores: Tensor, radius: int = 4, max_iter: int | None = None) -> Tensor:
    """Max-pool non-maximum suppression (SuperPoint/LightGlue ``simple_nms``), iterated until stable.

    A pixel is kept if it is the maximum of its ``(2r+1) x (2r+1)`` window (9x9 for ``r=4``, Chebyshev
    distance ``<= r``). Kept maxima then suppress their windows, and maxima of what remains *outside*
    the suppressed region are added; that refinement step is repeated. Why repeat: a point suppressed
    by a stronger neighbour no longer suppresses its own weaker neighbours, which must be re-found.

    * ``max_iter=None`` (default): repeat until the kept set stops changing. The kept set only grows, so
      this terminates after at most ``H*W`` steps (the safety cap). For distinct scores the fixed point
      equals greedy NMS (visit points by descending score, keep one unless a kept point lies within
      ``r``). This matches the iterate-to-convergence behaviour of the authors' EI-Nexus code, whose
      event extractor calls SiLK's ``fast_nms`` (repeat until the number of local maxima is stable).
    * ``max_iter=2`` reproduces LightGlue's / SuperGlue's ``simple_nms`` (two refinement passes), which
      can drop the tail of a chain of decreasing peaks spaced between ``r/2`` and ``r`` apart.

    Suppressed values are set to ``-inf`` during the search (LightGlue uses 0), so signed scores work
    too; the output keeps the score at kept maxima and 0 elsewhere (plateaus of equal maxima are all
    kept, as in the reference). ``radius=0`` means no NMS: an unchanged copy is returned.
    """
    if radius < 0:
        raise ValueError(f"radius must be >= 0, got {radius}")
    if max_iter is not None and max_iter < 0:
        raise ValueError(f"max_iter must be >= 0 or None, got {max_iter}")
    s, squeezed = _as_b1hw(scores)
    if radius == 0:
        return _restore(s.clone(), squeezed)
    if not s.is_floating_point():
        s = s.float()

    neg_inf = torch.tensor(float("-inf"), dtype=s.dtype, device=s.device)
    max_mask = s == _max_pool(s, radius)
    limit = s.shape[-2] * s.shape[-1] if max_iter is None else max_iter
    for _ in range(limit):
        supp_mask = _max_pool(max_mask.to(s.dtype), radius) > 0
        supp_scores = torch.where(supp_mask, neg_inf, s)
        new_max = (supp_scores == _max_pool(supp_scores, radius)) & ~supp_mask
        updated = max_mask | new_max
        if torch.equal(updated, max_mask):
            break
        max_mask = updated
    out = torch.where(max_mask, s, torch.zeros((), dtype=s.dtype, device=s.device))
    return _restore(out, squeezed)


def top_k(scores: Tensor, k: int, threshold: float = 0.0) -> Detections:
    """Per image, the ``k`` highest-scoring pixels with score ``> threshold``, padded to ``k``.

    Padding (``mask`` False, keypoint and score 0) keeps a batch rectangular when an image has fewer
    than ``k`` candidates. Order is by score descending, ties by linear index ``row*W + col``
    ascending (a stable sort), so results do not depend on the backend's ``topk`` tie handling.
    Keypoints are pixel centres ``(col + 0.5, row + 0.5)``.
    """
    if k < 0:
        raise ValueError(f"k must be >= 0, got {k}")
    s, _ = _as_b1hw(scores)
    b, _, h, w = s.shape
    flat = s.reshape(b, h * w)
    fdtype = flat.dtype if flat.is_floating_point() else torch.float32
    vals, idx = torch.sort(flat, dim=1, descending=True, stable=True)
    kk = min(k, h * w)
    vals = vals[:, :kk].to(fdtype)
    idx = idx[:, :kk]
    valid = vals > threshold
    if kk < k:
        pad = k - kk
        vals = torch.cat([vals, vals.new_zeros(b, pad)], dim=1)
        idx = torch.cat([idx, idx.new_zeros(b, pad)], dim=1)
        valid = torch.cat([valid, valid.new_zeros(b, pad)], dim=1)
    xy = torch.stack([idx % w, idx // w], dim=-1).to(fdtype) + 0.5
    keypoints = torch.where(valid[..., None], xy, torch.zeros((), dtype=fdtype, device=xy.device))
    vals = torch.where(valid, vals, torch.zeros((), dtype=fdtype, device=vals.device))
    return Detections(keypoints, vals, valid)


def dilate_mask(mask: Tensor, size: int = 3) -> Tensor:
    """Binary dilation by a ``size x size`` square: the paper keeps event scores within 1 px of an event.

    Equivalent to the authors' ``conv2d(mask, ones(3,3)/9, padding=1) > 0``. Accepts ``[B,H,W]`` or
    ``[B,1,H,W]`` (bool or numeric, nonzero = set) and returns a bool tensor of the same shape.
    """
    if size < 1 or size % 2 == 0:
        raise ValueError(f"size must be a positive odd integer, got {size}")
    m, squeezed = _as_b1hw(mask)
    out = _max_pool((m != 0).float(), size // 2) > 0
    return _restore(out, squeezed)


def detect(
    scores: Tensor,
    k: int,
    border: int = 4,
    nms_radius: int = 4,
    mask: Tensor | None = None,
    threshold: float = 0.0,
    nms_max_iter: int | None = None,
) -> Detections:
    """Score map to keypoints: remove_borders -> (x dilated event mask) -> nms -> top_k.

    The event mask is applied before NMS (as in the authors' code), so scores where no event fired
    can neither be detected nor suppress detections inside the mask. Border removal and masking are
    both pointwise zeroing, so their order does not matter.
    """
    s = remove_borders(scores, border)
    if mask is not None:
        m = dilate_mask(mask.reshape(s.shape), 3)
        s = s * m.to(s.dtype)
    s = nms(s, nms_radius, max_iter=nms_max_iter)
    return top_k(s, k, threshold)


def sample_descriptors(descriptors: Tensor, keypoints: Tensor, stride: int) -> Tensor:
    """Descriptors at keypoints, L2-normalised: ``[B,D,h,w]`` x ``[B,N,2]`` -> ``[B,N,D]``.

    ``keypoints`` are full-res ``(x, y)`` with the +0.5 pixel-centre convention (see module docstring).

    * ``stride > 1`` (SuperPoint-like, ``stride=8``): bilinear ``grid_sample(align_corners=False)`` at
      coarse coordinate ``p / stride``, i.e. normalised ``g = 2 p / (stride * w) - 1``. A keypoint at
      ``stride*c + stride/2`` returns cell ``c`` exactly; in between, neighbouring cells are blended.
      Within half a cell of the map edge the edge cell is replicated (``padding_mode="border"``); after
      normalisation this equals zero padding but avoids near-zero vectors.
    * ``stride == 1`` (SiLK-like, full-res descriptors): the descriptor of pixel ``floor(p)``, clamped
      to the map, with no interpolation (the keypoint *is* a pixel).
    """
    if descriptors.dim() != 4 or keypoints.dim() != 3 or keypoints.shape[-1] != 2:
        raise ValueError(
            f"expected descriptors [B,D,h,w] and keypoints [B,N,2], got "
            f"{tuple(descriptors.shape)} and {tuple(keypoints.shape)}"
        )
    if descriptors.shape[0] != keypoints.shape[0]:
        raise ValueError("descriptors and keypoints have different batch sizes")
    if stride < 1:
        raise ValueError(f"stride must be >= 1, got {stride}")
    b, d, h, w = descriptors.shape
    n = keypoints.shape[1]
    if stride == 1:
        col = keypoints[..., 0].floor().long().clamp(0, w - 1)
        row = keypoints[..., 1].floor().long().clamp(0, h - 1)
        lin = (row * w + col)[:, None, :].expand(b, d, n)
        out = descriptors.reshape(b, d, h * w).gather(2, lin)  # [B,D,N]
    else:
        size = torch.tensor([w * stride, h * stride], dtype=descriptors.dtype, device=descriptors.device)
        grid = 2.0 * keypoints.to(descriptors.dtype) / size - 1.0
        out = F.grid_sample(
            descriptors, grid[:, None], mode="bilinear", padding_mode="border", align_corners=False
        )  # [B,D,1,N]
        out = out.reshape(b, d, n)
    return F.normalize(out.transpose(1, 2), p=2, dim=-1)
