"""The event extractor E_E (student of Local Feature Distillation): a VGG-style net on event voxel grids.

Architecture, as the authors' ``VGGExtractor`` / ``VGGExtractorNP`` (EI-Nexus ``core/modules/net``):

- backbone: 4 stages of *two* VGG blocks, each block Conv3x3 (``padding=1``; ``dilation=padding=d`` where
  dilated, see below) -> ReLU -> BatchNorm, with 64, 64, 128, ``feat_channels`` (128) channels; for a
  stride-8 teacher (SuperPoint-like) a 2x2 max-pool follows each of the first three stages (generally
  ``log2(stride)`` pools after the first stages), for a stride-1 teacher (SiLK-like) there is no pooling
  and every map keeps the input resolution;
- detector head: block Conv3x3 (128 -> 256) -> ReLU -> BN, then Conv1x1 (256 -> ``score_channels``) -> BN;
  ``score_channels`` is ``stride**2 + 1`` (cell positions + dustbin, 65 for SuperPoint) when ``stride > 1``
  and 1 (one logit per pixel) when ``stride == 1``;
- descriptor head: block Conv3x3 (128 -> ``descriptor_dim``) -> ReLU -> BN, then Conv1x1 (``descriptor_dim``
  -> ``descriptor_dim``) -> BN; the output is L2-normalised along channels.

Parameter counts with a 16-bin voxel grid: 1,312,707 for the SuperPoint student (paper: 1.31 M) and
1,098,755 for the SiLK student (paper: 1.10 M); BatchNorm running statistics are buffers, not counted.

Dilation (an einexus addition; the authors' student has none): ``dilations`` gives each backbone conv a
dilation ``d`` (one pair per stage, one number per conv), with ``padding=d`` so every map keeps its size and
the weights, cost and parameter count stay those of the undilated net. It exists for full-resolution
students of teachers whose descriptors depend on wide context: without pooling, the nine 3x3 convs of the
stride-1 student (eight in the backbone, one in a head) see only 19x19 px (``1 + 2 * 9``), far less than
DISK's U-Net, and a DISK student distilled with that field collapses towards one shared descriptor. Per-conv
dilations ``[[1, 1], [1, 1], [2, 4], [8, 2]]`` widen it to 43x43 px (``1 + 2 * (1 + 1 + 1 + 1 + 2 + 4 + 8 +
2 + 1)``); the heads' convs are never dilated. ``None`` means all ones, the paper's architecture.

Outputs: the same dict keys as the teacher (``checkpoints.OUTPUT_KEYS``) with the same shapes, so that the
distillation losses can compare them one to one. ``scores`` come from ``score_logits`` by the teacher kind's
rule (``logits_to_scores``): softmax over the ``stride**2 + 1`` channels, dustbin dropped, cells rearranged
into pixels (pixel shuffle) for ``stride > 1``; sigmoid for ``stride == 1``.

Sizes not divisible by ``stride``: the event tensor is zero-padded at the bottom and right (zero = "no event
there", so padding adds no fake events), as SuperPoint pads its image; the cell maps keep
``ceil(H/stride) x ceil(W/stride)`` cells and ``scores`` are cropped back to ``H x W``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from einexus.errors import EinexusError
from einexus.models.blocks import ConvHead, conv_relu_bn, pad_to_multiple
from einexus.models.checkpoints import ImageExtractor
from einexus.models.scores import logits_to_scores

STAGE_CHANNELS = (64, 64, 128)  # the fourth stage has ``feat_channels`` channels
FEATURE_CHANNELS = 128
DETECTOR_CHANNELS = 256
SUPPORTED_STRIDES = (1, 2, 4, 8)  # one 2x2 max-pool per factor 2, after the first stages (at most 3)
NUM_STAGES = len(STAGE_CHANNELS) + 1
NO_DILATION = ((1, 1),) * NUM_STAGES  # the paper's student: no backbone conv is dilated


def score_channels_for(stride: int) -> int:
    """Detector output channels: one per cell pixel plus a dustbin for ``stride > 1``, else one logit."""
    return stride * stride + 1 if stride > 1 else 1


def check_dilations(dilations: Sequence[Sequence[int]] | None, name: str) -> tuple[tuple[int, int], ...]:
    """``dilations`` as a tuple of per-stage pairs (``None``: all ones); a one-line EinexusError if bad."""
    if dilations is None:
        return NO_DILATION

    def positive(value: object) -> bool:
        return isinstance(value, int) and not isinstance(value, bool) and value >= 1

    if not (
        isinstance(dilations, list | tuple)
        and len(dilations) == NUM_STAGES
        and all(isinstance(pair, list | tuple) and len(pair) == 2 for pair in dilations)
        and all(positive(d) for pair in dilations for d in pair)
    ):
        raise EinexusError(
            f"{name}: dilations need one pair of positive integers per stage ({NUM_STAGES} pairs), "
            f"got {' '.join(repr(dilations).split())}"
        )
    return tuple((int(a), int(b)) for a, b in dilations)


class EventExtractor(nn.Module):
    """Student E_E: event tensor ``[B, in_channels, H, W]`` -> the teacher's output dict (module docstring).

    Build it with ``EventExtractor.for_teacher(teacher, in_channels)`` so that stride, descriptor size and
    detector output match the frozen image extractor it is distilled from.
    """

    def __init__(
        self,
        in_channels: int,
        stride: int = 8,
        descriptor_dim: int = 256,
        feat_channels: int = FEATURE_CHANNELS,
        detector_channels: int = DETECTOR_CHANNELS,
        name: str = "event-extractor",
        stage_channels: tuple[int, ...] = STAGE_CHANNELS,
        dilations: tuple[tuple[int, int], ...] | None = None,
    ) -> None:
        super().__init__()
        for label, value in (
            ("in_channels", in_channels),
            ("descriptor_dim", descriptor_dim),
            ("feat_channels", feat_channels),
            ("detector_channels", detector_channels),
            *(("stage_channels", c) for c in stage_channels),
        ):
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise EinexusError(f"{name}: {label} must be a positive integer, got {value!r}")
        if stride not in SUPPORTED_STRIDES:
            raise EinexusError(
                f"{name}: teacher stride {stride!r} is not supported (one of "
                f"{', '.join(map(str, SUPPORTED_STRIDES))})"
            )
        self.name = name
        self.in_channels = in_channels
        self.stride = stride
        self.descriptor_dim = descriptor_dim
        self.feat_channels = feat_channels
        self.score_channels = score_channels_for(stride)
        self.num_pools = int(math.log2(stride))

        if len(stage_channels) != len(STAGE_CHANNELS):
            raise EinexusError(
                f"{name}: stage_channels needs {len(STAGE_CHANNELS)} widths, got {list(stage_channels)}"
            )
        self.stage_channels = tuple(stage_channels)
        self.dilations = check_dilations(dilations, name)
        self.detector_channels = detector_channels
        channels = (*stage_channels, feat_channels)
        stages = []
        for c_in, c_out, (d1, d2) in zip(
            (in_channels, *channels[:-1]), channels, self.dilations, strict=True
        ):
            stages.append(
                nn.Sequential(conv_relu_bn(c_in, c_out, d1, d1), conv_relu_bn(c_out, c_out, d2, d2))
            )
        self.stages = nn.ModuleList(stages)
        self.detector_head = ConvHead(feat_channels, detector_channels, self.score_channels, padding=1)
        self.descriptor_head = ConvHead(feat_channels, descriptor_dim, descriptor_dim, padding=1)

    @classmethod
    def for_teacher(
        cls,
        teacher: ImageExtractor,
        in_channels: int,
        feat_channels: int | None = None,
        stage_channels: tuple[int, ...] = STAGE_CHANNELS,
        detector_channels: int = DETECTOR_CHANNELS,
        dilations: tuple[tuple[int, int], ...] | None = None,
    ) -> EventExtractor:
        """A student whose outputs have the teacher's keys and shapes (stride, descriptor and score sizes).

        ``feat_channels`` (the backbone width compared by feature distillation) defaults to the teacher's
        ``feature_channels`` (128 for SuperPoint conv4b and SiLK, 80 for DISK).
        ``stage_channels`` and ``detector_channels`` are the widths that do not meet the teacher; the paper's
        are the defaults, and a CPU preset may narrow them (the full-resolution students cost most).
        ``dilations`` (one pair per stage, ``None`` = all ones) widen the receptive field (module docstring).
        """
        if feat_channels is None:
            feat_channels = teacher.feature_channels
        return cls(
            in_channels=in_channels,
            stride=teacher.stride,
            descriptor_dim=teacher.descriptor_dim,
            feat_channels=feat_channels,
            detector_channels=detector_channels,
            name=f"event-{teacher.name}",
            stage_channels=tuple(stage_channels),
            dilations=dilations,
        )

    def set_score_statistics(self, mean: Sequence[float], std: Sequence[float]) -> None:
        """Make the detector's logits start with this per-channel mean and standard deviation.

        They are the shift and scale of the head's final BatchNorm (``train.score_prior`` says why).
        """
        norm = self.detector_head.block2[-1]
        if len(mean) != self.score_channels or len(std) != self.score_channels:
            raise EinexusError(
                f"{self.name}: score statistics need {self.score_channels} channels, "
                f"got {len(mean)} and {len(std)}"
            )
        with torch.no_grad():
            norm.bias.copy_(torch.as_tensor(mean, dtype=norm.bias.dtype))
            norm.weight.copy_(torch.as_tensor(std, dtype=norm.weight.dtype))

    def check_events(self, events: Tensor) -> None:
        """One-line EinexusError unless ``events`` is a float ``[B, in_channels, H, W]`` tensor."""
        if not isinstance(events, Tensor) or events.dim() != 4 or events.shape[1] != self.in_channels:
            shape = list(events.shape) if isinstance(events, Tensor) else type(events).__name__
            raise EinexusError(
                f"{self.name}: expected an event tensor [B, {self.in_channels}, H, W], got {shape}"
            )
        if not events.is_floating_point():
            raise EinexusError(f"{self.name}: expected a float event tensor, got dtype {events.dtype}")
        if min(events.shape[-2:]) < 1:
            raise EinexusError(f"{self.name}: empty event tensor {list(events.shape)}")

    def encode(self, events: Tensor) -> Tensor:
        """Backbone on a tensor whose H, W are multiples of ``stride``: ``[B, feat, H/stride, W/stride]``."""
        x = events
        for index, stage in enumerate(self.stages):
            x = stage(x)
            if index < self.num_pools:
                x = F.max_pool2d(x, kernel_size=2, stride=2)
        return x

    def forward(self, events: Tensor) -> dict[str, Tensor]:
        self.check_events(events)
        height, width = events.shape[-2:]
        events = pad_to_multiple(events, self.stride)  # zeros: no events in the padding
        features = self.encode(events)
        logits = self.detector_head(features)
        descriptors = F.normalize(self.descriptor_head(features), p=2, dim=1)
        return {
            "features": features,
            "scores": logits_to_scores(logits, self.stride, height, width),
            "descriptors": descriptors,
            "score_logits": logits,
        }
