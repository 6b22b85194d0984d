"""What a step's signature says about its command-line options beyond their names and types (``einexus.cli``).

A parameter ``out_csv: Annotated[Path, "the table"]`` is ``--out-csv`` with that help; ``Opt`` says more: the
option's name where it is not the parameter's, its choices, or that it is given once per value. This module
imports nothing, so that a step can import it at no cost.
"""

from __future__ import annotations

from collections.abc import Collection, Mapping
from dataclasses import dataclass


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
