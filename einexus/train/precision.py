"""Training precision: float32, or bfloat16 autocast, which halves the convolutions' cost on CPUs with
bfloat16 instructions (``benchmarks/bench_lfd_precision.py``). On a CPU without them (AVX2 only) oneDNN
emulates bfloat16 and a step is many times slower (on an AVX2-only AMD EPYC, a SiLK student's step: 54 s
against 2.1 s in float32), so ``bfloat16_warning`` says so before such a training starts.

The weights, the optimizer's state and the gradients stay float32 (autocast only lowers the operations
inside it), so a checkpoint is the same file either way; validation and evaluation run in float32.
"""

from __future__ import annotations

import contextlib
import sys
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


def native_bfloat16() -> bool:
    """Whether this CPU computes bfloat16 natively (AVX512-BF16 or AMX), as torch's dispatcher sees it;
    True where torch cannot tell, so that only a CPU known to emulate it is warned about."""
    probes = [
        getattr(torch.cpu, name, None) for name in ("_is_avx512_bf16_supported", "_is_amx_tile_supported")
    ]
    known = [probe() for probe in probes if probe is not None]
    return any(known) or not known


def bfloat16_warning(precision: str, extractor: str) -> str | None:
    """The line a bfloat16 training prints on a CPU that emulates bfloat16, else None."""
    if precision != "bfloat16" or native_bfloat16():
        return None
    capability = torch.backends.cpu.get_cpu_capability()
    return (
        f"einexus: warning: lfd.precision bfloat16 for {extractor} on a CPU without bfloat16 instructions "
        f"(torch sees {capability}): each step will be many times slower than float32"
    )


def warn_if_emulated(precision: str, extractor: str) -> None:
    """Print ``bfloat16_warning`` to the job's stderr (its log under Snakemake), if there is one."""
    if line := bfloat16_warning(precision, extractor):
        print(line, file=sys.stderr)
