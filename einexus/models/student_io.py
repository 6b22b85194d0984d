"""The file a distilled event extractor is kept in, so that evaluation rebuilds exactly what LFD trained.

``models/lfd/{dataset}/{extractor}/{representation}_dt{dt_ms}_{losses}.pt`` holds
``{"format": "einexus-event-extractor", "model": state_dict, "info": StudentInfo as a dict}``. The info
carries the architecture (so the student is rebuilt without its teacher), the event input it was trained
on (representation, bins, Δt) and both weight labels: the teacher's and the student's own.

The architecture includes the backbone convs' ``dilations``, which the state dict cannot show (a dilated
conv has the weights of an undilated one). Files written before dilation existed have no ``dilations``
key; they are read as all ones, the only architecture there was then.

``init`` says which architecture it is (``models.student_init``): ``random``, the VGG student built from
the width fields, or ``teacher``, the teacher's own architecture reading ``num_bins`` bins (the width and
dilation fields then hold the VGG defaults and are not read). Files written before ``init`` existed are
``random``, the only student there was then.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from pathlib import Path

import torch

from einexus.errors import DataError, EinexusError
from einexus.io import atomic_path
from einexus.models.checkpoints import ImageExtractor, read_model_file
from einexus.models.event_extractor import NO_DILATION, EventExtractor
from einexus.models.registry import new_image_extractor
from einexus.models.student_init import STUDENT_INITS

Student = EventExtractor | ImageExtractor  # by ``StudentInfo.init``: random | teacher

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
    dilations: tuple[tuple[int, int], ...]  # per backbone stage, one per conv (1 = undilated)
    init: str = "random"  # models.student_init.STUDENT_INITS

    def build(self) -> Student:
        """A fresh student with this architecture."""
        if self.init not in STUDENT_INITS:
            raise EinexusError(f"unknown student init {self.init!r}")
        if self.init == "teacher":
            student = new_image_extractor(self.extractor)
            student.widen_input(self.num_bins)
            return student
        return EventExtractor(
            in_channels=self.num_bins,
            stride=self.stride,
            descriptor_dim=self.descriptor_dim,
            feat_channels=self.feat_channels,
            detector_channels=self.detector_channels,
            name=f"event-{self.extractor}",
            stage_channels=self.stage_channels,
            dilations=self.dilations,
        )


def save_student(model: Student, info: StudentInfo, path: str | Path) -> None:
    """Write the student file atomically (module docstring)."""
    payload = {"format": FILE_FORMAT, "model": model.state_dict(), "info": asdict(info)}
    with atomic_path(path) as tmp:
        torch.save(payload, tmp)


def load_student(path: str | Path) -> tuple[Student, StudentInfo]:
    """The frozen student (eval mode, no gradients) and its info; one-line DataError for a bad file."""
    state, raw = read_model_file(
        path,
        FILE_FORMAT,
        "event-extractor",
        {f.name for f in fields(StudentInfo)},
        optional_fields=frozenset({"dilations", "init"}),
    )
    # A file from before dilation existed has no "dilations": its student had none (all ones). The weights
    # would load into a dilated net just as well, so the default must be this explicit one, not a guess.
    dilations = raw.get("dilations", NO_DILATION)
    if isinstance(dilations, list | tuple):  # torch.save keeps tuples, but a hand-made file may hold lists
        dilations = tuple(tuple(pair) if isinstance(pair, list | tuple) else pair for pair in dilations)
    info = StudentInfo(
        **{
            **raw,
            "losses": tuple(raw["losses"]),
            "stage_channels": tuple(raw["stage_channels"]),
            "dilations": dilations,
        }
    )
    try:
        model = info.build()
    except EinexusError as error:
        raise DataError(path, f"bad recorded architecture ({error})") from None
    try:
        model.load_state_dict(state, strict=True)
    except (RuntimeError, KeyError, TypeError) as error:
        detail = str(error).splitlines()[0]
        raise DataError(path, f"weights do not fit the recorded architecture ({detail})") from None
    model.eval()
    model.requires_grad_(False)
    return model, info
