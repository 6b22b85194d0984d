"""The paper's numbers, one CSV per table or figure, shipped as package data in ``einexus/reference/``.

The files are copies of the tables typed from the EI-Nexus paper (see ``einexus/reference/README.md``);
the workflow reads only this copy, never a folder beside the checkout. A table is named as in the paper:
``rpe_mvsec`` is ``table_rpe_mvsec.csv``, ``temporal`` (or ``figure_temporal``) is ``figure_temporal.csv``.
"""

from __future__ import annotations

from importlib import resources
from typing import TYPE_CHECKING

import pandas as pd

from einexus.errors import EinexusError

if TYPE_CHECKING:  # importlib.resources.abc is new in Python 3.11
    from importlib.resources.abc import Traversable

PACKAGE = "einexus"
FOLDER = "reference"
# The extractor of the paper's ablations (Tables 4 and 5) and Fig. 6: only its rows have the paper's numbers
PAPER_ABLATION_EXTRACTOR = "superpoint"


def _folder() -> Traversable:
    return resources.files(PACKAGE).joinpath(FOLDER)


def reference_names() -> tuple[str, ...]:
    """Names of the shipped tables and figures (file names without ``table_``/``figure_`` and ``.csv``)."""
    names = []
    for entry in _folder().iterdir():
        stem = entry.name.removesuffix(".csv")
        if entry.name.endswith(".csv") and entry.is_file():
            names.append(stem.removeprefix("table_").removeprefix("figure_"))
    return tuple(sorted(names))


def reference_file(name: str) -> Traversable:
    """The packaged CSV of table or figure ``name``; a one-line EinexusError for an unknown name."""
    folder = _folder()
    stem = name.removesuffix(".csv")
    for candidate in (f"{stem}.csv", f"table_{stem}.csv", f"figure_{stem}.csv"):
        entry = folder.joinpath(candidate)
        if entry.is_file():
            return entry
    raise EinexusError(f"no paper table named {name!r}; known: {', '.join(reference_names())}")


def load_reference(name: str) -> pd.DataFrame:
    """The paper's table ``name`` as printed (AUCs in percent, empty cells as NaN)."""
    with reference_file(name).open("r", encoding="utf-8") as f:
        return pd.read_csv(f)
