"""What a step's signature says about its command-line options beyond their names and types (``einexus.cli``).

A parameter ``out_csv: Annotated[Path, "the table"]`` is ``--out-csv`` with that help; ``Opt`` says more: the
option's name where it is not the parameter's, its choices, or that it is given once per value; the options
that several steps declare alike are defined once at the end. This module imports nothing of einexus, nor
anything heavy, so that a step can import it at no cost.
"""

from __future__ import annotations

from collections.abc import Collection, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated


@dataclass(frozen=True)
class Opt:
    """One parameter's option.

    ``choices``: the values the command line accepts; a mapping's keys are what it accepts and the step gets
    the key's value (a file-name slug on the command line, the method's display name in the step).
    ``repeat``: given once per value (``--not-run a --not-run b``), rather than as one list.
    """

    help: str | None = None
    flag: str | None = None
    choices: Collection[str] | Mapping[str, str] | None = None
    repeat: bool = False


# The options that several steps declare alike
StudentFile = Annotated[Path, Opt("the distilled student", flag="--student")]
OptionalStudentFile = Annotated[Path | None, Opt("the distilled student (method ours)", flag="--student")]
LightGlueImages = Annotated[Path, Opt("lightglue-images output", flag="--images")]
TestImageFeatures = Annotated[Path, Opt("the test image-feature store", flag="--image-features")]
TestPairs = Annotated[Path, "the MVSEC-RPE pairs file"]
