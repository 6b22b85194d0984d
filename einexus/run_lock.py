"""The lock that a killed Snakemake leaves behind, recognised and cleared, so that the same command resumes.

Snakemake locks the working directory while it runs (``.snakemake/locks/``) and removes the lock when it
ends, on success, failure or Ctrl-C. A SIGKILL (a closed terminal, the kernel's OOM killer, a cluster's
time limit) leaves the lock, and the next run stops with "Directory cannot be locked" until the user finds
``--unlock``. The lock does not say who holds it, so ``onstart`` records the process that took it
(``record_owner``), and the next run's Snakefile clears a lock whose owner is no longer alive on this host
(``clear_stale_lock``). Incomplete outputs are then rerun by ``rerun-incomplete`` of the default profile,
and an interrupted training resumes from its checkpoint.
"""

from __future__ import annotations

import json
import os
import shutil
import socket
from pathlib import Path

from einexus.io import atomic_path

OWNER_FILE = "einexus_lock_owner.json"


def _owner_path(state_dir: Path) -> Path:
    return state_dir / OWNER_FILE


def record_owner(state_dir: Path = Path(".snakemake")) -> None:
    """Note this process (Snakemake's main process, in ``onstart``) as the holder of the run's lock."""
    state_dir.mkdir(parents=True, exist_ok=True)
    with atomic_path(_owner_path(state_dir)) as tmp:
        tmp.write_text(json.dumps({"pid": os.getpid(), "host": socket.gethostname()}))


def release_owner(state_dir: Path = Path(".snakemake")) -> None:
    """Forget the holder (``onsuccess``, ``onerror``): Snakemake has removed its lock itself."""
    _owner_path(state_dir).unlink(missing_ok=True)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process holds that pid now
        return True
    return True


def clear_stale_lock(state_dir: Path = Path(".snakemake")) -> str | None:
    """Remove the lock of a run whose main process died on this host; the line to tell the user, or None.

    A lock with no recorded owner, or one held on another host (a cluster's login node) or by a live
    process, is left alone: only Snakemake's own check may refuse it."""
    owner_path, locks = _owner_path(state_dir), state_dir / "locks"
    try:
        owner = json.loads(owner_path.read_text())
        pid, host = int(owner["pid"]), str(owner["host"])
    except (OSError, ValueError, KeyError, TypeError):
        return None
    if host != socket.gethostname() or _alive(pid):
        return None
    owner_path.unlink(missing_ok=True)
    if not locks.is_dir() or not any(locks.iterdir()):
        return None
    shutil.rmtree(locks, ignore_errors=True)
    return f"einexus: removed the lock of an interrupted run (Snakemake pid {pid} is gone); continuing it"
