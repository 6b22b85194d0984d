"""HDF5 access that turns every low-level failure into one line naming the file and the problem."""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np

from einexus.errors import DataError


def open_h5(path: str | Path) -> h5py.File:
    """Open an HDF5 file for reading; a missing, truncated or corrupt file is a DataError."""
    path = Path(path)
    if not path.is_file():
        raise DataError(path, "file not found")
    try:
        return h5py.File(path, "r")
    except OSError as err:
        reason = str(err).splitlines()[0] if str(err) else type(err).__name__
        raise DataError(path, f"not a readable HDF5 file (truncated or corrupt): {reason}") from None


def require(
    f: h5py.File,
    key: str,
    ndim: int | None = None,
    kind: str | None = None,
    trailing: tuple[int, ...] | None = None,
) -> h5py.Dataset:
    """The dataset ``key``, checked for rank, dtype kind ('f', 'u', 'i', 'b') and trailing shape."""
    if key not in f:
        raise DataError(f.filename, f"missing dataset '{key}'")
    ds = f[key]
    if not isinstance(ds, h5py.Dataset):
        raise DataError(f.filename, f"'{key}' is a group, expected a dataset")
    if ndim is not None and ds.ndim != ndim:
        raise DataError(f.filename, f"dataset '{key}' has shape {ds.shape}, expected {ndim} dimensions")
    if kind is not None and ds.dtype.kind not in kind:
        raise DataError(f.filename, f"dataset '{key}' has dtype {ds.dtype}, expected kind '{kind}'")
    if trailing is not None and tuple(ds.shape[-len(trailing) :]) != tuple(trailing):
        raise DataError(f.filename, f"dataset '{key}' has shape {ds.shape}, expected (..., {trailing})")
    return ds


def read(ds: h5py.Dataset, selection: slice | tuple = slice(None)) -> np.ndarray:
    """Read a slice of ``ds``; a read error inside a damaged file is a DataError, not an OSError."""
    try:
        return ds[selection]
    except (OSError, RuntimeError) as err:
        raise DataError(
            ds.file.filename, f"cannot read dataset '{ds.name}': {str(err).splitlines()[0]}"
        ) from None


def check_sorted(values: np.ndarray, path: str, key: str, strict: bool = False) -> None:
    """Timestamps must be finite and non-decreasing; ``strict``: increasing, as interpolation needs."""
    if values.size and not np.all(np.isfinite(values)):
        raise DataError(path, f"dataset '{key}' has non-finite timestamps")
    steps = np.diff(values)
    if values.size > 1 and np.any(steps <= 0 if strict else steps < 0):
        order = "strictly increasing" if strict else "sorted"
        raise DataError(path, f"dataset '{key}' timestamps are not {order}")
