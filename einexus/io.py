"""Atomic output: a file appears whole or not at all, so an interrupted job leaves no half-written file."""

from __future__ import annotations

import contextlib
import glob
import io
import json
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING

from einexus.errors import UNWRITABLE, OutputError

if TYPE_CHECKING:  # pandas and h5py are imported by the callers; this module stays light
    import h5py
    import pandas as pd

_UMASK = os.umask(0)
os.umask(_UMASK)


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it onto ``path`` only if the block succeeds."""
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        for stale in path.parent.glob(f".{glob.escape(path.name)}.*.tmp"):  # left by a writer that was killed
            stale.unlink(missing_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    except OSError as err:
        if err.errno not in UNWRITABLE:
            raise
        raise _unwritable(path, err) from None
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        os.chmod(tmp_path, 0o666 & ~_UMASK)  # mkstemp makes 0600; a result should be as readable as any file
        os.replace(tmp_path, path)
    except OSError as err:
        # a full disk or a read-only folder, met while writing this output (not an input the block read)
        if err.errno not in UNWRITABLE or err.filename not in (None, tmp, str(path)):
            raise
        raise _unwritable(path, err) from None
    finally:
        tmp_path.unlink(missing_ok=True)


def _unwritable(path: Path, err: OSError) -> OutputError:
    return OutputError(path, f"cannot be written: {os.strerror(err.errno)}")


class _WriteGuard(io.RawIOBase):
    """A file that never lets a failed write reach libhdf5: the first ``OSError`` of a write, truncate or
    flush is kept in ``error`` and the call reports success (writes past it are skipped).

    Why: libhdf5 (h5py 3.16, HDF5 2.0) crashes with SIGSEGV while closing a file whose writes failed, e.g. on
    a full disk, so the job would die before it could say why. Behind this guard the file closes normally,
    and ``atomic_h5`` raises the kept error once it has."""

    def __init__(self, raw: io.RawIOBase):
        super().__init__()
        self._raw = raw
        self.error: OSError | None = None

    def readable(self) -> bool:
        return True

    def writable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return True

    def seek(self, offset: int, whence: int = io.SEEK_SET) -> int:
        return self._raw.seek(offset, whence)

    def tell(self) -> int:
        return self._raw.tell()

    def readinto(self, buffer) -> int:
        return self._raw.readinto(buffer)

    def write(self, data) -> int:
        size = memoryview(data).nbytes
        if self.error is None:
            try:
                self._raw.write(data)  # unbuffered: all of it, or an OSError
                return size
            except OSError as err:
                self.error = err
        self._raw.seek(size, io.SEEK_CUR)
        return size

    def truncate(self, size: int | None = None) -> int:
        try:
            return self._raw.truncate(size)
        except OSError as err:
            self.error = self.error or err
            return self.tell() if size is None else size

    def flush(self) -> None:
        try:
            self._raw.flush()
        except OSError as err:
            self.error = self.error or err


@contextlib.contextmanager
def atomic_h5(path: str | Path) -> Iterator[h5py.File]:
    """A new HDF5 file at ``path``, written atomically (``atomic_path``) through ``_WriteGuard``: on a full
    disk or a lost write permission the block ends in ``OutputError`` ("cannot be written: ...")."""
    import h5py

    with atomic_path(path) as tmp:
        with open(tmp, "r+b", buffering=0) as raw:
            guard = _WriteGuard(raw)
            try:
                with h5py.File(guard, "w") as h5:
                    yield h5
            finally:
                if guard.error is not None:  # the cause, also of any error met reading back its writes
                    err = guard.error
                    raise OSError(err.errno, err.strerror, str(tmp)) from None


def write_text_atomic(path: str | Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def write_csv(df: pd.DataFrame, path: str | Path) -> None:
    """Write a table to ``path`` atomically, without its index."""
    with atomic_path(path) as tmp:
        df.to_csv(tmp, index=False)


def write_csv_and_runs(df: pd.DataFrame, keys: list[str], path: str | Path, runs: str | Path) -> pd.DataFrame:
    """``df`` without its ``run_id`` column to ``path``, and its ``keys`` with ``run_id`` to ``runs``.

    Why: MLflow run ids are random, so a result table that held them could never be byte-identical across
    clones; the runs file keeps each row traceable. Returns the table as written."""
    write_csv(df[[*keys, "run_id"]], runs)
    table = df.drop(columns="run_id")
    write_csv(table, path)
    return table


def read_curve_points(path: str | Path) -> dict[int, dict[str, float]]:
    """A steps curve's points so far (``{step: metrics}``), kept beside its checkpoint; none yet: {}."""
    path = Path(path)
    return {int(k): v for k, v in json.loads(path.read_text()).items()} if path.is_file() else {}


def write_curve_points(points: dict[int, dict[str, float]], path: str | Path) -> None:
    """Keep a steps curve's points atomically, so that a resumed job measures only the steps it lacks."""
    write_text_atomic(path, json.dumps({str(k): v for k, v in sorted(points.items())}))
