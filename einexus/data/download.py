"""Fetching dataset files and released weights: checksums, resume, retries, an offline mirror, atomic writes.

``fetch(remote, dest)`` hands out ``dest`` only once its sha256 is right:

* ``dest`` already there and verified: nothing is downloaded;
* a mirror folder (argument, else ``$EINEXUS_MIRROR``) holding ``remote.name`` stands in for the network;
* otherwise HTTP(S) into ``<dest>.part``. After a dropped connection the next try asks for the rest
  (``Range: bytes=<have>-``); a server that answers 200 instead of 206 restarts the file. Tries back off
  exponentially. The verified file is renamed into place, so ``dest`` is never half-written.

A file with no published checksum (``sha256=None``) is pinned on first download: its digest goes into a
lock file (JSON, name -> sha256) that later fetches verify against. A mismatch deletes the bad bytes and
is one line naming the file, both digests and the URL; so is a failure to reach the host, which also says
where to put the file by hand.
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import os
import shutil
import time
import urllib.error
import urllib.request
from dataclasses import dataclass
from http.client import HTTPException
from pathlib import Path

from tqdm import tqdm

from einexus.errors import DataError
from einexus.io import atomic_path, write_text_atomic

MIRROR_ENV = "EINEXUS_MIRROR"
CHUNK = 1 << 20


@dataclass(frozen=True)
class RemoteFile:
    """A file somewhere on the web: its URL, the name it is stored under, and its sha256 if published."""

    url: str
    name: str
    sha256: str | None = None


class DownloadError(DataError):
    """A file could not be fetched or did not verify."""


def sha256_of(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for chunk in iter(lambda: handle.read(CHUNK), b""):
            digest.update(chunk)
    return digest.hexdigest()


def _read_lock(lock: Path | None) -> dict[str, str]:
    if lock is None or not lock.exists():
        return {}
    try:
        data = json.loads(lock.read_text())
    except (OSError, ValueError) as error:
        raise DataError(lock, f"not a readable checksum lock file ({type(error).__name__})") from None
    if not isinstance(data, dict):
        raise DataError(lock, "a checksum lock file maps file names to sha256 digests")
    return data


def _expected(remote: RemoteFile, lock: Path | None) -> str | None:
    return remote.sha256 or _read_lock(lock).get(remote.name)


def _verify_or_remove(path: Path, remote: RemoteFile, expected: str | None, dest: Path) -> str:
    actual = sha256_of(path)
    if expected is not None and actual != expected:
        path.unlink(missing_ok=True)
        raise DownloadError(dest, f"sha256 {actual} does not match {expected} (from {remote.url}); removed")
    return actual


def _pin(lock: Path | None, name: str, digest: str) -> None:
    """Record ``name``'s digest; parallel jobs take turns (``flock`` on a sidecar) so no pin is lost."""
    if lock is None:
        return
    lock.parent.mkdir(parents=True, exist_ok=True)
    with open(lock.with_name(lock.name + ".flock"), "w") as guard:
        fcntl.flock(guard, fcntl.LOCK_EX)
        pins = _read_lock(lock)
        if pins.get(name) != digest:
            pins[name] = digest
            write_text_atomic(lock, json.dumps(pins, indent=2, sort_keys=True) + "\n")


def _download_once(url: str, part: Path, timeout: float) -> None:
    """One try: append to ``part`` from where it ends (or restart if the server ignores the range)."""
    have = part.stat().st_size if part.exists() else 0
    request = urllib.request.Request(url, headers={"Range": f"bytes={have}-"} if have else {})
    with urllib.request.urlopen(request, timeout=timeout) as response:
        resumed = have > 0 and response.status == 206
        total = response.headers.get("Content-Length")
        total = int(total) + (have if resumed else 0) if total is not None else None
        with (
            open(part, "ab" if resumed else "wb") as out,
            tqdm(
                total=total,
                initial=have if resumed else 0,
                unit="B",
                unit_scale=True,
                desc=part.name,
                mininterval=10,
            ) as bar,
        ):
            while chunk := response.read(CHUNK):
                out.write(chunk)
                bar.update(len(chunk))
    if total is not None and part.stat().st_size < total:
        raise HTTPException(f"connection closed after {part.stat().st_size} of {total} bytes")


def fetch(
    remote: RemoteFile,
    dest: str | Path,
    mirror: str | Path | None = None,
    lock: str | Path | None = None,
    retries: int = 4,
    backoff_s: float = 1.0,
    timeout_s: float = 60.0,
) -> Path:
    """``dest`` holding ``remote``'s verified bytes (module docstring)."""
    dest = Path(dest)
    lock = Path(lock) if lock is not None else None
    expected = _expected(remote, lock)
    if dest.exists():
        _pin(lock, remote.name, _verify_or_remove(dest, remote, expected, dest))
        return dest
    dest.parent.mkdir(parents=True, exist_ok=True)
    mirror = mirror if mirror is not None else os.environ.get(MIRROR_ENV)
    if mirror:
        source = Path(mirror) / remote.name
        if not source.is_file():
            raise DownloadError(
                dest, f"the mirror {mirror} has no {remote.name}; place it there or unset the mirror"
            )
        with atomic_path(dest) as tmp:
            shutil.copyfile(source, tmp)
            _pin(lock, remote.name, _verify_or_remove(Path(tmp), remote, expected, dest))
        return dest
    part = dest.with_name(dest.name + ".part")
    for attempt in range(retries + 1):
        try:
            _download_once(remote.url, part, timeout_s)
            break
        except urllib.error.HTTPError as error:
            if error.code == 416 and part.exists():  # the range starts at the end: the file is complete
                break
            part.unlink(missing_ok=True)
            raise DownloadError(dest, f"{remote.url} answered HTTP {error.code} ({error.reason})") from None
        except (urllib.error.URLError, HTTPException, OSError) as error:
            if attempt == retries:
                reason = getattr(error, "reason", None) or error
                raise DownloadError(
                    dest,
                    f"cannot download {remote.url} ({reason}); offline, place {remote.name} at {dest} "
                    f"by hand or in a folder named by ${MIRROR_ENV}",
                ) from None
            time.sleep(backoff_s * 2**attempt)
    _pin(lock, remote.name, _verify_or_remove(part, remote, expected, dest))
    os.replace(part, dest)
    return dest
