"""The MLflow store's own commands: create it, and print what it recorded of a result. They log no run."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

from einexus import provenance, tracking


def mlflow_init_step(artifact_root: Path = Path("mlartifacts")) -> None:
    """Create the store and one experiment per stage; print ``stage=id`` for each."""
    ids = tracking.init_tracking(artifact_root)
    print(" ".join(f"{k}={v}" for k, v in ids.items()))


def provenance_step(
    result: Annotated[Path, "a file the workflow wrote, with its .run_id beside it"], /
) -> None:
    """Print the version, commit, config hash and seed of the run that wrote ``result``."""
    for key, value in provenance.recorded_provenance(result).items():
        print(f"{key}: {value}")
