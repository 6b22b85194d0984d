"""The file a LightGlue matcher is kept in: ``models/lightglue/{dataset}/{extractor}/{method}_{init}.pt``.

``{"format": "einexus-lightglue", "model": state_dict, "info": MatcherInfo as a dict}``. The info says
which features it matches (extractor, method, the teacher's and, for Ours, the student's weights), how it
was initialised, and how it was trained, so that an evaluation can refuse features it was not trained on
and every table row can name the matcher's weights. A ``released`` file holds an official checkpoint as it
was published (no training here), named for the features it is evaluated on like a trained one.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from pathlib import Path

import torch
from kornia.feature import LightGlue

from einexus.errors import DataError
from einexus.io import atomic_path
from einexus.models.checkpoints import read_model_file
from einexus.models.lightglue import new_lightglue
from einexus.names import LIGHTGLUE_INITS

FILE_FORMAT = "einexus-lightglue"
# file-name slug -> the matcher's label in the tables (the paper's two, and LG (released))
INITS = LIGHTGLUE_INITS


@dataclass(frozen=True)
class MatcherInfo:
    """What an evaluation needs to know about a trained LightGlue besides its weights."""

    extractor: str
    method: str  # "Image-Image" or "Ours"
    init: str  # a key of INITS
    init_source: str  # "random" or the weights it started from (released: the official checkpoint)
    teacher_source: str
    student_source: str  # "" for Image-Image
    input_dim: int
    matcher_source: str  # e.g. "trained:einexus LightGlue, 200 steps, 256 kpts, seed 0"

    @property
    def label(self) -> str:
        return INITS[self.init]

    @property
    def description(self) -> str:
        """What trained it and what it started from, as the summaries' ``matcher_source`` column holds it."""
        return f"{self.matcher_source}; init {self.init_source}"


def save_matcher(model: LightGlue, info: MatcherInfo, path: str | Path) -> None:
    """Write the matcher file atomically (module docstring)."""
    payload = {"format": FILE_FORMAT, "model": model.state_dict(), "info": asdict(info)}
    with atomic_path(path) as tmp:
        torch.save(payload, tmp)


def load_matcher(path: str | Path) -> tuple[LightGlue, MatcherInfo]:
    """The LightGlue (eval mode) and its info; one-line DataError for a file that is not one."""
    state, raw = read_model_file(path, FILE_FORMAT, "LightGlue", {f.name for f in fields(MatcherInfo)})
    info = MatcherInfo(**raw)
    if info.init not in INITS:
        raise DataError(path, f"unknown init {info.init!r}; expected one of {', '.join(INITS)}")
    model = new_lightglue(info.input_dim)
    try:
        model.load_state_dict(state, strict=True)
    except (RuntimeError, KeyError, TypeError) as error:
        detail = str(error).splitlines()[0]
        raise DataError(path, f"weights do not fit LightGlue ({detail})") from None
    return model.eval(), info
