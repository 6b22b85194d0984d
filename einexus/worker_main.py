"""The worker's program (``python -m einexus.worker_main <socket> <owner pid>``, started by
``worker.start_worker``): it imports what jobs import, once, then serves them with the CLI's ``run``.

Why a module of its own: the CLI forwards to the worker (``worker.forward``) and the worker runs the CLI, so
the two meet here, above both, and neither imports the other.
"""

from __future__ import annotations

import importlib
import pkgutil
import sys

from einexus import cli, steps
from einexus.worker import serve

# what the step modules import, and what a job's first MLflow call imports (its sqlite store and migrations)
PRELOAD = (
    *("numpy", "torch", "mlflow", "cv2", "kornia", "h5py", "pandas", "numba", "matplotlib.pyplot"),
    *("mlflow.store.tracking.sqlalchemy_store", "alembic.script", "alembic.migration"),
)


def preload() -> None:
    """Import what jobs import, so that each forked child starts with it (imports only: no threads yet)."""
    for name in PRELOAD:
        importlib.import_module(name)
    for module in pkgutil.iter_modules(steps.__path__):
        importlib.import_module(f"einexus.steps.{module.name}")
    cli.build_parser()


if __name__ == "__main__":
    preload()
    serve(sys.argv[1], int(sys.argv[2]), cli.run)
