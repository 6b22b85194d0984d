"""Training precision: float32, or bfloat16 autocast, which halves the convolutions' cost on CPUs with
bfloat16 instructions (``benchmarks/bench_lfd_precision.py``).

The weights, the optimizer's state and the gradients stay float32 (autocast only lowers the operations
inside it), so a checkpoint is the same file either way; validation and evaluation run in float32.
"""

from __future__ import annotations

import contextlib
from collections.abc import Mapping

import torch

from einexus.errors import EinexusError
from einexus.names import PRECISIONS


def precision_for(setting: str | Mapping[str, str], extractor: str) -> str:
    """``extractor``'s training precision under ``lfd.precision``: one value for all, or one per extractor
    (a mapping's missing key: float32), since a precision that leaves one student as good can hurt another."""
    precision = setting.get(extractor, "float32") if isinstance(setting, Mapping) else setting
    if precision not in PRECISIONS:
        raise EinexusError(
            f"lfd.precision: {precision!r} for {extractor} is not one of {', '.join(PRECISIONS)}"
        )
    return precision


def autocast(precision: str) -> contextlib.AbstractContextManager:
    """The forward pass's context: bfloat16 autocast on the CPU, or nothing for float32."""
    if precision not in PRECISIONS:
        raise ValueError(f"precision must be one of {', '.join(PRECISIONS)}, not {precision!r}")
    if precision == "float32":
        return contextlib.nullcontext()
    return torch.autocast("cpu", dtype=torch.bfloat16)
