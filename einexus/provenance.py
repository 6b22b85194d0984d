"""What produced a result: package version, git commit (and whether the tree was dirty), config hash, seed and
the scale preset (a smoke table must not pass for a real one)."""

from __future__ import annotations

import subprocess
from pathlib import Path

from einexus import __version__
from einexus.config import config_hash
from einexus.errors import DataError
from einexus.tracking import current_preset, recorded_run

FIELDS = ("einexus_version", "git_commit", "git_dirty", "config_hash", "seed", "preset")


def _git(*args: str, cwd: Path) -> str | None:
    try:
        out = subprocess.run(["git", *args], cwd=cwd, capture_output=True, text=True, timeout=10, check=True)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip()


def git_state(cwd: str | Path = ".") -> tuple[str, bool]:
    """(commit, dirty) of the working tree, or ('unknown', False) outside a git checkout."""
    cwd = Path(cwd)
    commit = _git("rev-parse", "HEAD", cwd=cwd)
    if not commit:
        return "unknown", False
    status = _git("status", "--porcelain", "--untracked-files=no", cwd=cwd)
    return commit, bool(status)


def provenance(config_slice: dict, seed: int | None = None) -> dict[str, str]:
    """Provenance attributes for a result file or an MLflow run."""
    commit, dirty = git_state()
    out = {
        "einexus_version": __version__,
        "git_commit": commit,
        "git_dirty": str(dirty).lower(),
        "config_hash": config_hash(config_slice),
        "preset": current_preset(),
    }
    if seed is not None:
        out["seed"] = str(seed)
    return out


def recorded_provenance(result: str | Path) -> dict[str, str]:
    """The provenance of a result file, read from the MLflow run named in its ``<file>.run_id`` sidecar:
    the run's id, stage, name and status, then ``FIELDS`` as the job recorded them."""
    sidecar = Path(f"{result}.run_id")
    if not sidecar.is_file():
        raise DataError(result, f"no {sidecar.name} beside it: not a result of the workflow")
    run_id = sidecar.read_text().strip()
    run = recorded_run(run_id, sidecar)
    tags = run.data.tags
    out = {
        "run_id": run_id,
        "stage": tags.get("stage", ""),
        "run_name": run.info.run_name,
        "status": run.info.status,
    }
    return out | {field: tags.get(field, "not recorded") for field in FIELDS}
