"""The file a distilled event extractor is kept in, so that evaluation rebuilds exactly what LFD trained.

``models/lfd/{dataset}/{extractor}/{representation}_dt{dt_ms}_{losses}.pt`` holds
``{"format": "einexus-event-extractor", "model": state_dict, "info": StudentInfo as a dict}``. The info
carries the architecture (so the student is rebuilt without its teacher), the event input it was trained
on (representation, bins, Δt) and both weight labels: the teacher's and the student's own.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from pathlib import Path

import torch

from einexus.errors import DataError
from einexus.io import atomic_path
from einexus.models.checkpoints import read_model_file
from einexus.models.event_extractor import EventExtractor

FILE_FORMAT = "einexus-event-extractor"


@dataclass(frozen=True)
class StudentInfo:
    """What an evaluation needs to know about a distilled student besides its weights."""

    extractor: str  # the teacher's registry name
    teacher_source: str  # the teacher's weights_source
    student_source: str  # e.g. "trained:einexus LFD, 300 steps, seed 0"
    representation: str  # events.REPRESENTATIONS key
    num_bins: int
    dt_ms: int
    losses: tuple[str, ...]
    stride: int
    descriptor_dim: int
    feat_channels: int
    detector_channels: int
    stage_channels: tuple[int, ...]

    def build(self) -> EventExtractor:
        """A fresh student with this architecture."""
        return EventExtractor(
            in_channels=self.num_bins,
            stride=self.stride,
            descriptor_dim=self.descriptor_dim,
            feat_channels=self.feat_channels,
            detector_channels=self.detector_channels,
            name=f"event-{self.extractor}",
            stage_channels=self.stage_channels,
        )


def save_student(model: EventExtractor, info: StudentInfo, path: str | Path) -> None:
    """Write the student file atomically (module docstring)."""
    payload = {"format": FILE_FORMAT, "model": model.state_dict(), "info": asdict(info)}
    with atomic_path(path) as tmp:
        torch.save(payload, tmp)


def load_student(path: str | Path) -> tuple[EventExtractor, StudentInfo]:
    """The frozen student (eval mode, no gradients) and its info; one-line DataError for a bad file."""
    state, raw = read_model_file(path, FILE_FORMAT, "event-extractor", {f.name for f in fields(StudentInfo)})
    info = StudentInfo(
        **{**raw, "losses": tuple(raw["losses"]), "stage_channels": tuple(raw["stage_channels"])}
    )
    model = info.build()
    try:
        model.load_state_dict(state, strict=True)
    except (RuntimeError, KeyError, TypeError) as error:
        detail = str(error).splitlines()[0]
        raise DataError(path, f"weights do not fit the recorded architecture ({detail})") from None
    model.eval()
    model.requires_grad_(False)
    return model, info
