"""Training checkpoints that let an interrupted run resume exactly, bit for bit.

A checkpoint is one ``torch.save`` dict (see ``CHECKPOINT_KEYS``): ``model`` (state dict, BatchNorm
running statistics included), ``optimizer``, ``scheduler`` (or ``None``), ``config``, ``epoch``, ``step``,
``rng_state``, ``mlflow_run_id``, ``extra`` and ``format_version``. Everything in it is a tensor or a plain
container, so it loads with ``torch.load(weights_only=True)``: numpy's RNG states (which hold ``ndarray``
keys) are stored as lists of Python ints and converted back on restore.

``rng_state`` covers every random stream a training loop here can draw from: Python's ``random``, numpy's
legacy global state (``np.random.*``), the ``np.random.Generator`` the loop draws its batches from (no
``DataLoader``: restoring the generator restores the batch order), torch's CPU generator (dropout, ``randn``)
and, when CUDA is available, every CUDA device's generator.

Writes go through ``einexus.io.atomic_path`` (temporary file, fsync, rename), so a run killed mid-save keeps
its previous checkpoint; a killed save may leave a hidden ``.<name>.*.tmp`` file beside it, never a
truncated checkpoint. Loading checks the file before touching the model: an unreadable file, a missing key
or a checkpoint written for a different config is one ``DataError`` line naming the file and the key.

``resume_or_start`` treats a checkpoint of another config (a changed seed, resolution or learning rate) as
left over, not as damage: it renames it to ``<name>.stale`` (``.stale.2``, ... if that is taken; never
replaced, never deleted), logs one warning naming the differing key and the new name, and starts from step
0. Only a checkpoint of the very same config is resumed, so a resume stays exact.

The loop pattern (``step`` counts completed optimiser steps; the checkpoint's ``step`` is where to resume)::

    start = resume_or_start(ckpt, model, optimizer, scheduler, config, rng)
    for step in range(start + 1, total + 1):
        batch = draw_batch(rng)  # from the seeded np.random.Generator
        ...  # forward, backward, optimizer.step(), scheduler.step()
        if step % every == 0 or step == total:
            save_checkpoint(ckpt, model, optimizer, scheduler, config, epoch, step, rng, run_id)

The checkpoint written at ``step == total`` is the final model file's precursor. Seed everything *before*
``resume_or_start`` (a resume overwrites the seeded states). Bit-identical resumption also needs
deterministic kernels: every training function here runs under ``deterministic_algorithms`` (and CUDA also
needs ``CUBLAS_WORKSPACE_CONFIG=:4096:8``), with the same torch build, device and thread count. CPU results
depend on ``torch.get_num_threads()`` (a tiny conv net trained with 1 and 2 threads ends differently), so put
the thread count in ``config`` if a resume may run with other ``--cores``: a mismatch then starts afresh.
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import random
import warnings
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

from einexus.errors import DataError
from einexus.io import atomic_path
from einexus.models.checkpoints import load_strict, read_checkpoint

FORMAT_VERSION = 1

CHECKPOINT_KEYS = (
    "format_version",
    "model",
    "optimizer",
    "scheduler",
    "config",
    "epoch",
    "step",
    "rng_state",
    "mlflow_run_id",
    "extra",
)

RNG_KEYS = ("python", "numpy_legacy", "generator", "torch_cpu", "cuda")

_NDARRAY = "__ndarray_dtype__"  # marks a numpy array stored as {"__ndarray_dtype__": dtype, "values": list}

log = logging.getLogger(__name__)


class ConfigMismatch(DataError):
    """A checkpoint of another config: ``key`` is the first differing dotted key, ``how`` says how."""

    def __init__(self, path: str | Path, key: str, how: str):
        self.key, self.how = key, how
        super().__init__(path, f"checkpoint was written for a different config: key '{key}' {how}")


# --- RNG state ----------------------------------------------------------------------------------------------


@contextlib.contextmanager
def deterministic_algorithms() -> Iterator[None]:
    """Deterministic kernels while it is open (warn, not fail, where an op has none); also a decorator.

    Every training function runs under it, so that a seed gives the same weights in any run and a resumed
    run ends where an uninterrupted one does (on a GPU too, where atomics make some kernels vary)."""
    enabled = torch.are_deterministic_algorithms_enabled()
    warn_only = torch.is_deterministic_algorithms_warn_only_enabled()
    torch.use_deterministic_algorithms(True, warn_only=True)
    try:
        yield
    finally:
        torch.use_deterministic_algorithms(enabled, warn_only=warn_only)


def _encode(value: Any) -> Any:
    """A numpy RNG state with every ndarray / numpy scalar turned into plain Python values."""
    if isinstance(value, np.ndarray):
        return {_NDARRAY: value.dtype.str, "values": value.tolist()}
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Mapping):
        return {key: _encode(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [_encode(item) for item in value]
    return value


def _decode(value: Any) -> Any:
    """Inverse of ``_encode``."""
    if isinstance(value, Mapping):
        if _NDARRAY in value:
            return np.asarray(value["values"], dtype=np.dtype(value[_NDARRAY]))
        return {key: _decode(item) for key, item in value.items()}
    if isinstance(value, list):
        return [_decode(item) for item in value]
    return value


@dataclass
class RngState:
    """The state of every random stream a training loop draws from; ``capture`` and ``restore`` it.

    ``generator`` is the ``bit_generator.state`` of the loop's ``np.random.Generator`` (``None`` when none
    was passed); ``cuda`` holds one state per CUDA device (``None`` without CUDA).
    """

    python: list
    numpy_legacy: dict
    torch_cpu: Tensor
    generator: dict | None = None
    cuda: list[Tensor] | None = None

    @classmethod
    def capture(cls, rng: np.random.Generator | None = None) -> RngState:
        if rng is not None and not isinstance(rng, np.random.Generator):
            raise TypeError(f"rng must be a numpy.random.Generator or None, got {type(rng).__name__}")
        version, internal, gauss_next = random.getstate()
        return cls(
            python=[version, list(internal), gauss_next],
            numpy_legacy=_encode(np.random.get_state(legacy=False)),  # noqa: NPY002
            torch_cpu=torch.get_rng_state().clone(),
            generator=None if rng is None else _encode(rng.bit_generator.state),
            cuda=[s.clone() for s in torch.cuda.get_rng_state_all()] if torch.cuda.is_available() else None,
        )

    def restore(self, rng: np.random.Generator | None = None) -> None:
        """Set the global streams (and ``rng``, if given) back to this state.

        ``rng`` must be given when the state holds a generator state that the caller wants back; a state
        captured without a generator cannot restore one (ValueError). CUDA states are restored for the
        devices present; a different device count warns, as resumption is then not bit-identical.
        """
        if rng is not None:
            if not isinstance(rng, np.random.Generator):
                raise TypeError(f"rng must be a numpy.random.Generator or None, got {type(rng).__name__}")
            if self.generator is None:
                raise ValueError("no np.random.Generator state was captured (saved with rng=None)")
            rng.bit_generator.state = _decode(self.generator)  # first: a wrong bit generator type fails here
        version, internal, gauss_next = self.python
        random.setstate((int(version), tuple(int(x) for x in internal), gauss_next))
        np.random.set_state(_decode(self.numpy_legacy))  # noqa: NPY002
        torch.set_rng_state(self.torch_cpu)
        if self.cuda is not None and torch.cuda.is_available():
            count = torch.cuda.device_count()
            if count != len(self.cuda):
                warnings.warn(
                    f"RNG state holds {len(self.cuda)} CUDA device(s), this process sees {count}; "
                    "restoring the first ones only, resumption will not be bit-identical",
                    stacklevel=2,
                )
            for index, state in enumerate(self.cuda[:count]):
                torch.cuda.set_rng_state(state, index)
        elif self.cuda is not None:
            warnings.warn("RNG state holds CUDA states but CUDA is not available; ignored", stacklevel=2)

    def to_dict(self) -> dict:
        """Plain containers and tensors only (loads with ``weights_only=True``)."""
        return {
            "python": self.python,
            "numpy_legacy": self.numpy_legacy,
            "generator": self.generator,
            "torch_cpu": self.torch_cpu,
            "cuda": self.cuda,
        }

    @classmethod
    def from_dict(cls, state: Mapping, label: str | Path = "rng_state") -> RngState:
        """Inverse of ``to_dict``; a missing or malformed entry is a DataError naming ``rng_state.<key>``."""
        if not isinstance(state, Mapping):
            raise DataError(label, f"key 'rng_state' is a {type(state).__name__}, not a dict")
        for key in RNG_KEYS:
            if key not in state:
                raise DataError(label, f"checkpoint lacks key 'rng_state.{key}'")
        python = state["python"]
        if not (isinstance(python, (list, tuple)) and len(python) == 3):
            raise DataError(label, "key 'rng_state.python' is not a [version, state, gauss_next] triple")
        if not (isinstance(state["torch_cpu"], Tensor) and state["torch_cpu"].dtype == torch.uint8):
            raise DataError(label, "key 'rng_state.torch_cpu' is not a uint8 tensor")
        cuda = state["cuda"]
        if cuda is not None and not (
            isinstance(cuda, (list, tuple)) and all(isinstance(s, Tensor) for s in cuda)
        ):
            raise DataError(label, "key 'rng_state.cuda' is not a list of tensors")
        for key in ("numpy_legacy", "generator"):
            if state[key] is not None and not isinstance(state[key], Mapping):
                raise DataError(label, f"key 'rng_state.{key}' is a {type(state[key]).__name__}, not a dict")
        if state["numpy_legacy"] is None:
            raise DataError(label, "key 'rng_state.numpy_legacy' is empty")
        return cls(
            python=list(python),
            numpy_legacy=dict(state["numpy_legacy"]),
            torch_cpu=state["torch_cpu"],
            generator=None if state["generator"] is None else dict(state["generator"]),
            cuda=None if cuda is None else list(cuda),
        )


# --- saving -------------------------------------------------------------------------------------------------


def _check_plain(value: Any, where: str, tensors: bool) -> None:
    """TypeError unless ``value`` is made of plain containers (and tensors, if allowed) only.

    Checked at save time so that a checkpoint that ``weights_only=True`` cannot load is never written.
    """
    if value is None or isinstance(value, (bool, int, float, str, bytes)):
        return
    if tensors and isinstance(value, Tensor):
        return
    if isinstance(value, Mapping):
        for key, item in value.items():
            if not isinstance(key, (str, int)):
                raise TypeError(f"{where}: key {key!r} is a {type(key).__name__}; use str or int keys")
            _check_plain(item, f"{where}.{key}", tensors)
        return
    if isinstance(value, (list, tuple)):
        for index, item in enumerate(value):
            _check_plain(item, f"{where}[{index}]", tensors)
        return
    raise TypeError(
        f"{where} is a {type(value).__name__}; checkpoints hold plain values"
        f"{' and tensors' if tensors else ''} only (convert it, e.g. str() a Path, .item() a numpy scalar)"
    )


def _check_count(value: Any, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
        raise ValueError(f"{name} must be a non-negative int, got {value!r}")
    return int(value)


def save_checkpoint(
    path: str | Path,
    model: nn.Module,
    optimizer: torch.optim.Optimizer,
    scheduler: torch.optim.lr_scheduler.LRScheduler | None,
    config: dict,
    epoch: int,
    step: int,
    rng: np.random.Generator | None,
    mlflow_run_id: str | None,
    extra: dict | None = None,
) -> None:
    """Write the checkpoint atomically: ``path`` holds either the previous checkpoint or this one, whole.

    ``step`` is the number of completed optimiser steps (where a resumed loop starts). Call it after the
    step's ``optimizer.step()`` / ``scheduler.step()`` and before drawing the next batch, so that the saved
    RNG states are the ones the next step starts from. ``config`` and ``extra`` must be plain values
    (``extra`` may hold tensors); anything else is a TypeError before anything is written.
    """
    if not isinstance(config, Mapping):
        raise TypeError(f"config must be a dict, got {type(config).__name__}")
    _check_plain(config, "config", tensors=False)
    if extra is not None:
        if not isinstance(extra, Mapping):
            raise TypeError(f"extra must be a dict or None, got {type(extra).__name__}")
        _check_plain(extra, "extra", tensors=True)
    if mlflow_run_id is not None and not isinstance(mlflow_run_id, str):
        raise TypeError(f"mlflow_run_id must be a str or None, got {type(mlflow_run_id).__name__}")
    payload = {
        "format_version": FORMAT_VERSION,
        "model": model.state_dict(),
        "optimizer": optimizer.state_dict(),
        "scheduler": None if scheduler is None else scheduler.state_dict(),
        "config": dict(config),
        "epoch": _check_count(epoch, "epoch"),
        "step": _check_count(step, "step"),
        "rng_state": RngState.capture(rng).to_dict(),
        "mlflow_run_id": mlflow_run_id,
        "extra": None if extra is None else dict(extra),
    }
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as handle:
            torch.save(payload, handle)
            handle.flush()
            os.fsync(handle.fileno())


# --- loading ------------------------------------------------------------------------------------------------


def _same(a: Any, b: Any) -> bool:
    """Config equality as YAML sees it: tuples equal lists, 1 equals 1.0, NaN equals NaN."""
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, Mapping) and isinstance(b, Mapping):
        return first_config_difference(a, b) is None
    if isinstance(a, bool) != isinstance(b, bool):  # True == 1 in Python, not in a config
        return False
    return (
        type(a) is type(b)
        and a == b
        or isinstance(a, (int, float))
        and isinstance(b, (int, float))
        and a == b
    )


def _short(value: Any) -> str:
    text = repr(value).replace("\n", " ")
    return text if len(text) <= 60 else text[:57] + "..."


def first_config_difference(saved: Mapping, current: Mapping, prefix: str = "") -> tuple[str, str] | None:
    """``(dotted key, description)`` of the first difference (current run's key order first), or ``None``."""
    for key in list(current) + [k for k in saved if k not in current]:
        name = f"{prefix}{key}"
        if key not in saved:
            return name, f"is absent from the checkpoint, {_short(current[key])} in this run"
        if key not in current:
            return name, f"is {_short(saved[key])} in the checkpoint, absent from this run"
        old, new = saved[key], current[key]
        if isinstance(old, Mapping) and isinstance(new, Mapping):
            found = first_config_difference(old, new, f"{name}.")
            if found is not None:
                return found
        elif not _same(old, new):
            return name, f"is {_short(old)} in the checkpoint, {_short(new)} in this run"
    return None


def _one_line(error: BaseException) -> str:
    lines = str(error).strip().splitlines()
    return f"{type(error).__name__}: {lines[0].strip() if lines else ''}".rstrip(": ")


def load_checkpoint(
    path: str | Path,
    model: nn.Module,
    optimizer: torch.optim.Optimizer | None = None,
    scheduler: torch.optim.lr_scheduler.LRScheduler | None = None,
    rng: np.random.Generator | None = None,
    *,
    config: Mapping | None = None,
    restore_rng: bool = True,
) -> dict:
    """Load ``path`` into ``model`` (strictly) and, if given, ``optimizer``, ``scheduler`` and ``rng``.

    Returns the metadata ``{"epoch", "step", "config", "mlflow_run_id", "extra"}`` (the run id lets the caller
    reopen its MLflow run). With ``config``, a checkpoint written for a different config is a
    ``ConfigMismatch`` (a DataError) naming the first differing key, checked before anything is loaded.
    ``restore_rng=True`` also sets the global RNG streams (Python, numpy, torch, CUDA) to the saved state, as
    a resume needs; pass ``False`` to load weights for evaluation without touching them. Every failure is one
    ``DataError`` line naming the file.
    """
    path = Path(path)
    ckpt, _ = read_checkpoint(path)  # weights_only=True; missing / truncated / corrupt file -> DataError
    if not isinstance(ckpt, Mapping):
        raise DataError(path, f"not a training checkpoint (holds a {type(ckpt).__name__}, not a dict)")
    for key in CHECKPOINT_KEYS:
        if key not in ckpt:
            raise DataError(path, f"checkpoint lacks key '{key}'")
    if ckpt["format_version"] != FORMAT_VERSION:
        raise DataError(
            path, f"key 'format_version' is {ckpt['format_version']!r}, this code reads {FORMAT_VERSION}"
        )
    for key in ("epoch", "step"):
        if isinstance(ckpt[key], bool) or not isinstance(ckpt[key], int):
            raise DataError(path, f"key '{key}' is a {type(ckpt[key]).__name__}, not an int")
    for key in ("model", "optimizer", "config"):
        if not isinstance(ckpt[key], Mapping):
            raise DataError(path, f"key '{key}' is a {type(ckpt[key]).__name__}, not a dict")
    if config is not None:
        found = first_config_difference(ckpt["config"], config)
        if found is not None:
            raise ConfigMismatch(path, *found)
    rng_state = RngState.from_dict(ckpt["rng_state"], path) if restore_rng or rng is not None else None
    if rng is not None and rng_state.generator is None:
        raise DataError(path, "key 'rng_state.generator' is empty (saved with rng=None), cannot restore rng")
    if scheduler is not None and ckpt["scheduler"] is None:
        raise DataError(path, "key 'scheduler' is empty (saved without a scheduler), cannot restore one")

    load_strict(model, ckpt["model"], str(path), "the model's")
    for key, target in (("optimizer", optimizer), ("scheduler", scheduler)):
        if target is None:
            continue
        try:
            target.load_state_dict(ckpt[key])
        except Exception as error:  # wrong parameter groups or sizes, another optimiser class, ...
            raise DataError(path, f"key '{key}' does not fit this {key} ({_one_line(error)})") from error
    if rng_state is not None:
        try:
            if restore_rng:
                rng_state.restore(rng)
            else:
                rng.bit_generator.state = _decode(rng_state.generator)
        except (TypeError, ValueError, KeyError, RuntimeError) as error:
            raise DataError(path, f"key 'rng_state' cannot be restored ({_one_line(error)})") from error
    return {
        "epoch": ckpt["epoch"],
        "step": ckpt["step"],
        "config": ckpt["config"],
        "mlflow_run_id": ckpt["mlflow_run_id"],
        "extra": ckpt["extra"],
    }


def resume_or_start(
    path: str | Path,
    model: nn.Module,
    optimizer: torch.optim.Optimizer,
    scheduler: torch.optim.lr_scheduler.LRScheduler | None,
    config: Mapping,
    rng: np.random.Generator | None,
) -> int:
    """The step to start from: 0 without a checkpoint at ``path``, else restore it all and return its step.

    A checkpoint written for another config is set aside (``set_aside``, one warning) and the run starts from
    0, with the model, optimiser and RNGs untouched; one that exists but cannot be read is a DataError, never
    a silent fresh start. Callers that need the metadata (e.g. ``mlflow_run_id``) call ``load_checkpoint``.
    """
    path = Path(path)
    if not path.exists():
        return 0
    try:
        return load_checkpoint(path, model, optimizer, scheduler, rng, config=config)["step"]
    except ConfigMismatch as stale:
        moved = set_aside(path)
        log.warning(
            "%s: checkpoint was written for a different config (key '%s' %s); moved to %s, "
            "training starts from step 0",
            path, stale.key, stale.how, moved,
        )  # fmt: skip
        return 0


def set_aside(path: Path) -> Path:
    """Rename ``path`` to the first free ``<name>.stale``, ``<name>.stale.2``, ...; returns the new path.

    A rename is atomic, and an earlier stale checkpoint is never replaced: it may be the only copy of a long
    training under a config the user will come back to. One job owns a checkpoint, so the free name it picks
    cannot be taken before the rename."""
    target, number = path.with_name(f"{path.name}.stale"), 1
    while target.exists():
        number += 1
        target = path.with_name(f"{path.name}.stale.{number}")
    os.replace(path, target)
    return target
