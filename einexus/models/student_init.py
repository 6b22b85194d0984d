"""How a distilled student starts: the authors' VGG from scratch, or its own teacher made to read events.

``lfd.student.init`` is ``random`` (the paper: ``EventExtractor``, a VGG trained from nothing), ``teacher``
(a copy of the frozen teacher, SuperPoint's VGG, SiLK's VGG or DISK's U-Net, whose input convolution is
widened from the image's channels to the event tensor's bins: ``ImageExtractor.widen_input`` says how its
weights are spread), or a mapping from extractor to one of the two, where a choice suits one teacher and not
another. A teacher-initialised student has its teacher's architecture, outputs and cost, and at step 0 it
computes the teacher on the mean of the bins; distillation then only has to teach it events, not features.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping

from einexus.errors import EinexusError
from einexus.models.checkpoints import ImageExtractor

STUDENT_INITS = ("random", "teacher")


def student_init(setting: str | Mapping[str, str], extractor: str) -> str:
    """The init of ``extractor``'s student under ``lfd.student.init`` (a mapping's missing key: random)."""
    init = setting.get(extractor, "random") if isinstance(setting, Mapping) else setting
    if init not in STUDENT_INITS:
        raise EinexusError(
            f"lfd.student.init: {init!r} for {extractor} is not one of {', '.join(STUDENT_INITS)}"
        )
    return init


def teacher_student(teacher: ImageExtractor, num_bins: int) -> ImageExtractor:
    """A trainable copy of ``teacher`` reading a ``num_bins``-bin event tensor; the teacher is untouched."""
    student = copy.deepcopy(teacher)
    student.widen_input(num_bins)
    student.requires_grad_(True)
    student.train()
    return student
