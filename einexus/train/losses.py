"""Local Feature Distillation (LFD) losses: the student E_E imitates the frozen teacher E_I's outputs.

Both arguments are output dicts of ``checkpoints.ImageExtractor`` / ``EventExtractor`` (keys ``features``,
``scores``, ``descriptors``, ``score_logits``, same shapes on both sides). The event mask ``[B, 1, H, W]``
marks the full-resolution pixels that saw an event (any dtype, nonzero = event); the score and descriptor
terms only count those pixels, because where no event fired the student has nothing to see (the caller
chooses the mask, e.g. dilated by ``keypoints.dilate_mask``).

- ``L_score`` (``score_loss``): MSE between the post-activation full-resolution score maps ``scores``
  (softmax + pixel shuffle for SuperPoint-like, sigmoid for SiLK-like):
  ``sum_masked (s_E - s_I)^2 / N``, ``N`` = number of masked pixels over the whole batch.
- ``L_desc`` (``descriptor_loss``): both dense descriptor maps are upsampled bilinearly
  (``align_corners=False``, so coarse cell ``c`` sits at pixel ``stride*c + stride/2``, the convention of
  ``keypoints.sample_descriptors``) to full resolution, L2-normalised per pixel, and compared by L1:
  ``sum_masked sum_channels |d_E - d_I| / N``. This is the per-pixel L1 *summed over the D channels*,
  averaged over masked pixels; it is ``D`` times the authors' ``mae`` mode, which divides by the mask
  repeated over channels. Its range is ``[0, 2 sqrt(D)]``.
- ``L_feats`` (``feature_loss``): MSE between the backbone ``features``, mean over all elements, unmasked.

Empty mask: ``N = 0`` makes the masked terms exactly 0 (with zero gradient), not NaN, so a batch of frames
without events does not poison training.

The teacher side is detached here as well (the caller normally passes outputs computed under
``torch.no_grad``), so gradients can only reach the student.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from types import MappingProxyType

import torch
import torch.nn.functional as F
from torch import Tensor

TERMS = ("feats", "score", "desc")
DEFAULT_WEIGHTS: Mapping[str, float] = MappingProxyType({"feats": 1.0, "score": 1.0, "desc": 1.0})
# the paper's loss ablation (which terms are switched on)
ABLATIONS: Mapping[str, tuple[str, ...]] = MappingProxyType(
    {
        "score": ("score",),
        "desc": ("desc",),
        "score+desc": ("score", "desc"),
        "feats+score+desc": ("feats", "score", "desc"),
    }
)


def _check_same_shape(student: Tensor, teacher: Tensor, what: str) -> None:
    if student.shape != teacher.shape:
        raise ValueError(
            f"{what}: student shape {tuple(student.shape)} differs from teacher {tuple(teacher.shape)}"
        )


def _as_mask(mask: Tensor, reference: Tensor) -> Tensor:
    """``mask`` as bool ``[B, 1, H, W]`` matching ``reference`` (a full-resolution ``[B, C, H, W]`` map)."""
    b, _, h, w = reference.shape
    if mask.dim() != 4 or tuple(mask.shape) != (b, 1, h, w):
        raise ValueError(f"event mask must have shape {(b, 1, h, w)}, got {tuple(mask.shape)}")
    return mask if mask.dtype == torch.bool else mask != 0


def _masked_pixel_mean(per_pixel: Tensor, mask: Tensor) -> Tensor:
    """Mean of ``per_pixel`` ``[B, 1, H, W]`` over masked pixels; 0 (not NaN) when no pixel is masked."""
    total = torch.where(mask, per_pixel, torch.zeros((), dtype=per_pixel.dtype, device=per_pixel.device))
    return total.sum() / mask.sum().clamp(min=1).to(per_pixel.dtype)


def score_loss(student_scores: Tensor, teacher_scores: Tensor, event_mask: Tensor) -> Tensor:
    """L_score: squared score difference averaged over the masked pixels of the batch (module docstring)."""
    _check_same_shape(student_scores, teacher_scores, "scores")
    mask = _as_mask(event_mask, student_scores)
    diff = (student_scores - teacher_scores.detach()) ** 2
    return _masked_pixel_mean(diff.sum(dim=1, keepdim=True), mask)


def _infer_stride(coarse: tuple[int, int], full: tuple[int, int]) -> int:
    """Smallest ``s`` with ``ceil(H/s), ceil(W/s)`` equal to the coarse size (SuperPoint-style padding)."""
    (h, w), (height, width) = coarse, full
    stride = max(-(-height // h), -(-width // w))
    if -(-height // stride) != h or -(-width // stride) != w:
        raise ValueError(
            f"descriptor map {h}x{w} is no stride-s grid of a {height}x{width} image; pass stride"
        )
    return stride


def descriptors_at_pixels(descriptors: Tensor, rows: Tensor, cols: Tensor, stride: int) -> Tensor:
    """Unit descriptors ``[N, D]`` of one map ``[D, h, w]`` at full-resolution pixels ``(rows, cols)``.

    Equal to upsampling the map bilinearly (``align_corners=False``) to the padded size ``(h*stride,
    w*stride)``, reading those pixels and L2-normalising them, but it only computes the pixels asked for:
    ``grid_sample`` at the pixel centres with border clamping is that interpolation, point by point.
    """
    d, h, w = descriptors.shape
    if stride == 1:
        picked = descriptors[:, rows, cols]
    else:
        x = 2.0 * (cols.to(descriptors.dtype) + 0.5) / (w * stride) - 1.0
        y = 2.0 * (rows.to(descriptors.dtype) + 0.5) / (h * stride) - 1.0
        grid = torch.stack([x, y], dim=-1)[None, None]
        picked = F.grid_sample(
            descriptors[None], grid, mode="bilinear", padding_mode="border", align_corners=False
        )[0, :, 0]
    return F.normalize(picked.transpose(0, 1), p=2, dim=1)


def descriptor_loss(
    student_descriptors: Tensor, teacher_descriptors: Tensor, event_mask: Tensor, stride: int | None = None
) -> Tensor:
    """L_desc: per-pixel L1 (summed over channels) of upsampled unit descriptors, mean over masked pixels.

    Only the masked pixels are interpolated (``descriptors_at_pixels``): the full upsampled maps of a
    256-d SuperPoint student cost more than the student itself, and unmasked pixels do not count.
    """
    _check_same_shape(student_descriptors, teacher_descriptors, "descriptors")
    if event_mask.dim() != 4 or event_mask.shape[:2] != (student_descriptors.shape[0], 1):
        raise ValueError(f"event mask must have shape [B, 1, H, W], got {tuple(event_mask.shape)}")
    height, width = event_mask.shape[-2:]
    h, w = student_descriptors.shape[-2:]
    if stride is None:
        stride = _infer_stride((h, w), (height, width))
    if h * stride < height or w * stride < width:
        raise ValueError(f"descriptor map {h}x{w} at stride {stride} does not cover a {height}x{width} image")
    mask = event_mask[:, 0] != 0
    total = student_descriptors.new_zeros(())
    for b in range(mask.shape[0]):
        rows, cols = torch.nonzero(mask[b], as_tuple=True)
        if len(rows):
            ours = descriptors_at_pixels(student_descriptors[b], rows, cols, stride)
            target = descriptors_at_pixels(teacher_descriptors[b].detach(), rows, cols, stride)
            total = total + (ours - target).abs().sum()
    return total / mask.sum().clamp(min=1).to(total.dtype)


def feature_loss(student_features: Tensor, teacher_features: Tensor) -> Tensor:
    """L_feats: MSE over all elements of the backbone features (no mask: the whole map is distilled)."""
    _check_same_shape(student_features, teacher_features, "features")
    return F.mse_loss(student_features, teacher_features.detach())


def lfd_loss(
    student_out: Mapping[str, Tensor],
    teacher_out: Mapping[str, Tensor],
    event_mask: Tensor,
    weights: Mapping[str, float] = DEFAULT_WEIGHTS,
    enabled: Iterable[str] = TERMS,
    stride: int | None = None,
) -> tuple[Tensor, dict[str, Tensor]]:
    """Weighted sum of the enabled LFD terms; returns ``(total, parts)``.

    ``parts`` holds the *unweighted* value of each enabled term (keys ``"feats"``, ``"score"``,
    ``"desc"``); disabled terms are neither computed nor present, and ``total = sum(weights[k] *
    parts[k])``. ``weights`` may list only some terms (the others weigh 1). ``stride`` is the descriptor
    map's stride, inferred from the shapes when None. Use ``ABLATIONS`` for the paper's term sets.
    """
    enabled = tuple(dict.fromkeys(enabled))
    unknown = [term for term in (*enabled, *weights) if term not in TERMS]
    if unknown:
        raise ValueError(f"unknown LFD term '{unknown[0]}' (terms: {', '.join(TERMS)})")
    if not enabled:
        raise ValueError("no LFD term enabled")
    parts: dict[str, Tensor] = {}
    if "feats" in enabled:
        parts["feats"] = feature_loss(student_out["features"], teacher_out["features"])
    if "score" in enabled:
        parts["score"] = score_loss(student_out["scores"], teacher_out["scores"], event_mask)
    if "desc" in enabled:
        parts["desc"] = descriptor_loss(
            student_out["descriptors"], teacher_out["descriptors"], event_mask, stride
        )
    total = sum(float(weights.get(term, 1.0)) * value for term, value in parts.items())
    return total, parts
