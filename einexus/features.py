"""Sparse local features of one image or one event window, as every evaluation compares them.

``Features`` holds keypoints in the pixel-edge convention of ``einexus.models.keypoints`` (pixel
``(row, col)`` has its centre at ``(col + 0.5, row + 0.5)``), their scores, and L2-normalised descriptors
sampled from the model's dense map. Zero keypoints is a valid value (``N = 0``), never an error: an empty
event window or a blank count image simply yields no features.

Three ways to get them, matching the three sides of the paper's comparisons:

* ``image_features``: an image extractor E_I on a uint8 frame (``frame / 255`` as ``[1, 1, H, W]``);
* ``student_event_features``: the distilled event extractor E_E on its ``EventInput`` of a window (the
  representation's bins span exactly that window), detection restricted to the 3x3-dilated event mask, as
  in distillation (``einexus.event_input``);
* ``teacher_event_features``: the image extractor on the event-count image of the window, same mask.

Geometry (``einexus.geometry``, ``K``) puts pixel centres at integer coordinates; ``Features.pixels``
converts (``keypoints - 0.5``) for anything that uses a camera matrix.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import torch
from torch import Tensor, nn

from einexus.data.sequence import EventWindow
from einexus.event_input import EventInput
from einexus.events import event_count_image, event_mask
from einexus.models.keypoints import detect, sample_descriptors
from einexus.models.matchers import dual_softmax_mnn, mutual_nearest_neighbours
from einexus.models.scores import detection_scores

if TYPE_CHECKING:  # the file's reader imports torch models; only its fields are read here
    from einexus.data.sequence import Sequence
    from einexus.models.student_io import StudentInfo

__all__ = [
    "DetectionConfig",
    "Features",
    "MatcherConfig",
    "extract_features",
    "image_features",
    "image_tensor",
    "student_event_features",
    "student_input",
    "teacher_event_features",
]


@dataclass(frozen=True, eq=False)
class Features:
    """Keypoints ``[N, 2]`` float32 (x, y; pixel centre = +0.5), scores ``[N]``, descriptors ``[N, D]``."""

    keypoints: np.ndarray
    scores: np.ndarray
    descriptors: np.ndarray

    def __post_init__(self) -> None:
        n = len(self.keypoints)
        if self.keypoints.shape != (n, 2) or self.scores.shape != (n,) or self.descriptors.ndim != 2:
            raise ValueError(
                f"Features: expected keypoints [N,2], scores [N], descriptors [N,D], got "
                f"{self.keypoints.shape}, {self.scores.shape}, {self.descriptors.shape}"
            )
        if len(self.descriptors) != n:
            raise ValueError(f"Features: {n} keypoints but {len(self.descriptors)} descriptors")

    @classmethod
    def empty(cls, descriptor_dim: int) -> Features:
        """No keypoints, descriptors of the given size."""
        return cls(
            np.zeros((0, 2), np.float32), np.zeros(0, np.float32), np.zeros((0, descriptor_dim), np.float32)
        )

    def __len__(self) -> int:
        return len(self.keypoints)

    @property
    def descriptor_dim(self) -> int:
        return int(self.descriptors.shape[1])

    @property
    def pixels(self) -> np.ndarray:
        """Keypoints as float64 coordinates with pixel centres at integers (the convention of ``K``)."""
        return self.keypoints.astype(np.float64) - 0.5


@dataclass(frozen=True)
class DetectionConfig:
    """Keypoint detection of the evaluation: top-``k`` after border removal and NMS."""

    k: int = 1024
    border: int = 4
    nms_radius: int = 4
    event_mask_quirk: bool = False  # the authors' uint8-scaled event mask (events.event_mask)

    @classmethod
    def from_params(cls, evaluation: dict) -> DetectionConfig:
        """From the ``evaluation`` config section."""
        return cls(
            k=int(evaluation["k"]),
            border=int(evaluation["border"]),
            nms_radius=int(evaluation["nms_radius"]),
            event_mask_quirk=bool(evaluation.get("event_mask_quirk", False)),
        )


@dataclass(frozen=True)
class MatcherConfig:
    """Mutual nearest neighbours on cosine similarity, with the dual-softmax check when ``dual_softmax``.

    ``threshold`` applies to the dual-softmax probability, or to the cosine similarity for plain MNN.
    """

    dual_softmax: bool = True
    temperature: float = 0.1
    threshold: float = 0.0

    @classmethod
    def from_params(cls, evaluation: dict) -> MatcherConfig:
        m = evaluation["matcher"]
        return cls(
            dual_softmax=bool(m.get("dual_softmax", True)),
            temperature=float(m.get("temperature", 0.1)),
            threshold=float(m.get("threshold", 0.0)),
        )

    @property
    def name(self) -> str:
        """The matcher's name in result tables (the dual-softmax check is a variant of MNN)."""
        return "MNN"

    def match(self, f0: Features, f1: Features) -> np.ndarray:
        """``[K, 2]`` int64 index pairs ``(i into f0, j into f1)``; empty when either side is empty."""
        if len(f0) == 0 or len(f1) == 0:
            return np.zeros((0, 2), dtype=np.int64)
        d0 = torch.from_numpy(f0.descriptors)
        d1 = torch.from_numpy(f1.descriptors)
        if self.dual_softmax:
            out = dual_softmax_mnn(d0, d1, self.temperature, self.threshold)
        else:
            out = mutual_nearest_neighbours(d0, d1, self.threshold)
        return out["matches"].cpu().numpy().astype(np.int64).reshape(-1, 2)


def extract_features(
    outputs: dict[str, Tensor],
    stride: int,
    k: int,
    border: int,
    nms_radius: int,
    mask: Tensor | np.ndarray | None = None,
) -> Features:
    """Features of a single image (batch of 1) from a model's output dict.

    Keypoints come from ``keypoints.detect`` (border, optional event ``mask`` ``[H, W]`` dilated 3x3
    there, NMS, top-k of scores > 0) on ``detection_scores`` of ``outputs["score_logits"]``, the
    unsaturated twin of ``outputs["scores"]``; their reported scores are the probabilities. Descriptors
    are sampled from ``outputs["descriptors"]`` ``[1, D, h, w]`` at the keypoints with ``stride``.
    """
    probabilities = outputs["scores"]
    scores = detection_scores(outputs["score_logits"], stride, *probabilities.shape[-2:])
    desc = outputs["descriptors"]
    if scores.shape[0] != 1 or desc.shape[0] != 1:
        raise ValueError(f"extract_features takes a batch of one image, got {scores.shape[0]}")
    if mask is not None:
        m = torch.as_tensor(np.asarray(mask) if not isinstance(mask, Tensor) else mask)
        if tuple(m.shape[-2:]) != tuple(scores.shape[-2:]):
            raise ValueError(f"mask {tuple(m.shape)} does not fit scores {tuple(scores.shape)}")
        mask = m.to(scores.device)
    det = detect(scores, k, border=border, nms_radius=nms_radius, mask=mask)
    valid = det.mask[0]
    kpts = det.keypoints[0][valid]
    d = int(desc.shape[1])
    if kpts.shape[0] == 0:
        return Features.empty(d)
    sampled = sample_descriptors(desc, kpts[None].to(desc.dtype), stride)[0]
    pixels = kpts.floor().long()
    return Features(
        keypoints=kpts.float().cpu().numpy(),
        scores=probabilities.reshape(probabilities.shape[-2:])[pixels[:, 1], pixels[:, 0]]
        .float()
        .cpu()
        .numpy(),
        descriptors=sampled.float().cpu().numpy(),
    )


def image_tensor(frame: np.ndarray) -> Tensor:
    """A uint8 ``[H, W]`` frame as the float ``[1, 1, H, W]`` image in ``[0, 1]`` the extractors take."""
    frame = np.asarray(frame)
    if frame.ndim != 2:
        raise ValueError(f"expected a grey frame [H, W], got shape {frame.shape}")
    return torch.from_numpy(frame.astype(np.float32) / 255.0)[None, None]


def model_outputs(model: nn.Module, x: Tensor) -> dict[str, Tensor]:
    """A model's outputs on ``x``, moved to the model's device, without autograd."""
    device = next(iter(model.parameters()), torch.empty(0)).device
    with torch.inference_mode():
        return model(x.to(device))


def image_outputs(model: nn.Module, frame: np.ndarray) -> dict[str, Tensor]:
    """An image extractor's outputs on a uint8 frame."""
    return model_outputs(model, image_tensor(frame))


def image_features(model: nn.Module, frame: np.ndarray, cfg: DetectionConfig) -> Features:
    """An image extractor on a uint8 frame (no mask)."""
    out = image_outputs(model, frame)
    return extract_features(out, int(model.stride), cfg.k, cfg.border, cfg.nms_radius)


def masked_features(
    model: nn.Module, out: dict[str, Tensor], mask: np.ndarray, cfg: DetectionConfig
) -> Features:
    """Features of an event-based model's outputs ``out``, detection restricted to the event ``mask``."""
    return extract_features(out, int(model.stride), cfg.k, cfg.border, cfg.nms_radius, mask=mask)


def student_input(info: StudentInfo, dt_ms: int, cfg: DetectionConfig) -> EventInput:
    """How the student of ``info`` reads a window of ``dt_ms``: its representation and bins, and the
    evaluation's event mask (``cfg.event_mask_quirk``, the key distillation reads too)."""
    return EventInput(info.representation, info.num_bins, dt_ms, cfg.event_mask_quirk)


def event_tensor(
    event_input: EventInput, events: EventWindow, window: tuple[float, float], height: int, width: int
) -> Tensor:
    """The ``[1, C, H, W]`` float32 student input: ``event_input``'s tensor of ``events`` over ``window``."""
    tensor = event_input.tensor(events, window, height, width)
    return torch.from_numpy(np.ascontiguousarray(tensor, dtype=np.float32))[None]


def student_event_outputs(
    model: nn.Module,
    event_input: EventInput,
    events: EventWindow,
    window: tuple[float, float],
    height: int,
    width: int,
) -> dict[str, Tensor]:
    """The event extractor's outputs on ``event_input``'s tensor of a non-empty window."""
    return model_outputs(model, event_tensor(event_input, events, window, height, width))


def student_event_features(
    model: nn.Module,
    event_input: EventInput,
    events: EventWindow,
    window: tuple[float, float],
    height: int,
    width: int,
    cfg: DetectionConfig,
) -> Features:
    """The event extractor on ``event_input``'s tensor of ``events`` over ``window``, scores x event mask.

    An empty window gives no keypoints without running the model.
    """
    if len(events) == 0:
        return Features.empty(int(model.descriptor_dim))
    out = student_event_outputs(model, event_input, events, window, height, width)
    return masked_features(model, out, event_input.mask(events, height, width), cfg)


def student_window_features(
    model: nn.Module, event_input: EventInput, seq: Sequence, t_end: float, cfg: DetectionConfig
) -> tuple[Features, int]:
    """The student's features on ``seq``'s window before ``t_end``, read as in distillation
    (``EventInput``), and the window's number of events."""
    window = event_input.window(t_end)
    events = seq.events_between(*window)
    f = student_event_features(model, event_input, events, window, seq.height, seq.width, cfg)
    return f, len(events)


def teacher_event_features(
    model: nn.Module, events: EventWindow, height: int, width: int, cfg: DetectionConfig
) -> Features:
    """The image extractor on the window's event-count image (in ``[0, 1]``), scores x event mask."""
    if len(events) == 0:
        return Features.empty(int(model.descriptor_dim))
    count = event_count_image(events.x, events.y, events.p, height, width)
    mask = event_mask(events.x, events.y, height, width, authors_quirk=cfg.event_mask_quirk)
    return masked_features(model, model_outputs(model, torch.from_numpy(count)[None, None]), mask, cfg)
