"""The smoke workflow through Snakemake's SLURM executor, on a single-node cluster started here, gives the
local run's outputs byte for byte, and its jobs log to an MLflow tracking server as on a real cluster.

Needs root, Debian's slurmctld, slurmd, slurm-client and munge, and the ``cluster`` extra; skips otherwise.
CI runs the short version (one job). The full version (the six jobs of the data stage) runs alone with
    EINEXUS_SLURM_FULL=1 .venv/bin/python -m pytest -m cluster tests/cluster -v --durations=0
"""

from __future__ import annotations

import collections
import os
import shutil
import subprocess
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
from conftest import ROOT, run_snakemake
from slurm_cluster import (
    ClusterError,
    SlurmCluster,
    TrackingServer,
    start_cluster,
    start_tracking_server,
    unavailable_reason,
)

pytestmark = pytest.mark.cluster

CALIBRATION = "data/raw/mvsec/indoor_flying/indoor_flying_calib"


@dataclass(frozen=True)
class Case:
    """A target of the smoke preset, the files compared byte for byte, and its jobs by rule."""

    target: str
    outputs: tuple[str, ...]
    jobs: dict[str, int]


CASES = {
    # CI's short version: one job, the synthetic calibration of the smoke preset's one scene
    "short": Case(
        f"{CALIBRATION}/indoor_flying_left_x_map.txt",
        tuple(
            f"{CALIBRATION}/{name}"
            for name in (
                "camchain-imucam-indoor_flying.yaml",
                "indoor_flying_left_x_map.txt",
                "indoor_flying_left_y_map.txt",
            )
        ),
        {"synthesize_mvsec_calibration": 1},
    ),
    # the whole data stage behind the benchmark pairs (one training and one test sequence of one scene)
    "full": Case(
        "data/benchmarks/mvsec_rpe.csv",
        ("data/benchmarks/mvsec_rpe.csv", "data/benchmarks/mvsec_train_pairs.csv"),
        {
            "synthesize_mvsec_calibration": 1,
            "synthesize_mvsec_sequence": 2,
            "rectify_mvsec": 2,
            "mvsec_benchmark": 1,
        },
    ),
}
FULL = os.environ.get("EINEXUS_SLURM_FULL") == "1"


@pytest.fixture(scope="module")
def cluster(tmp_path_factory) -> Iterator[SlurmCluster]:
    reason = unavailable_reason()
    if reason:
        pytest.skip(reason)
    try:
        running = start_cluster(tmp_path_factory.mktemp("slurm"))
    except ClusterError as err:
        pytest.skip(f"the single-node SLURM cluster did not start: {err}")
    yield running
    running.stop()


@pytest.fixture(scope="module")
def tracking_server(cluster, tmp_path_factory) -> Iterator[TrackingServer]:
    server = start_tracking_server(
        tmp_path_factory.mktemp("mlflow"), cluster.host, Path(sys.executable).parent / "mlflow"
    )
    yield server
    server.stop()


def snapshot(dest: Path) -> Path:
    """The checkout as a commit would take it (tracked and untracked files, not ignored ones), in ``dest``.

    Both runs read the Snakefile and import einexus from this copy (and SLURM jobs re-read the Snakefile
    minutes after the start), so that edits to the checkout during the test cannot reach them."""
    listed = subprocess.run(
        ["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
        cwd=ROOT, capture_output=True, check=True,
    ).stdout  # fmt: skip
    for name in filter(None, listed.split(b"\0")):
        src = ROOT / os.fsdecode(name)
        if src.is_file():  # a tracked file deleted in the checkout is listed too
            (dest / src.relative_to(ROOT)).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / src.relative_to(ROOT))
    return dest


def workdir(repo: Path, path: Path) -> Path:
    """A working directory of its own per run (outputs, .snakemake, sqlite store), with the copy's config."""
    path.mkdir(parents=True)
    shutil.copy(repo / "config.yaml", path / "config.yaml")
    return path


def rule_of(comment: str) -> str:
    """The rule name in the plugin's job comment, ``rule_<name>`` or ``rule_<name>_wildcards_<values>``."""
    return comment.removeprefix("rule_").split("_wildcards_")[0]


@pytest.mark.parametrize("case", ["short", "full"])
def test_smoke_target_through_slurm_equals_the_local_run(case, cluster, tracking_server, tmp_path):
    if case == "full" and not FULL:
        pytest.skip("the full version runs with EINEXUS_SLURM_FULL=1 (module docstring)")
    target, outputs, expected_jobs = CASES[case].target, CASES[case].outputs, CASES[case].jobs
    repo = snapshot(tmp_path / "repo")
    code = {"PYTHONPATH": str(repo)}  # the copy's einexus, ahead of the editable install
    local = workdir(repo, tmp_path / "local")
    proc = run_snakemake(local, target, snakefile=repo / "Snakefile", extra_env=code)
    assert proc.returncode == 0, proc.stderr[-4000:]

    tracking_server.wait_ready()
    remote = workdir(repo, tmp_path / "slurm")
    proc = run_snakemake(
        remote,
        target,
        snakefile=repo / "Snakefile",
        # the profile as a user runs it; the first status poll after 5 s instead of 40 s keeps the test short
        flags=(
            "--profile",
            str(repo / "workflow/profiles/slurm"),
            "--slurm-init-seconds-before-status-checks",
            "5",
        ),
        extra_env={**code, "SLURM_CONF": str(cluster.conf), "MLFLOW_TRACKING_URI": tracking_server.uri},
    )
    assert proc.returncode == 0, proc.stderr[-4000:]

    jobs = cluster.jobs()
    assert len({name for name, _, _ in jobs}) == 1  # one Snakemake run submitted them all
    assert {state for _, _, state in jobs} == {"COMPLETED"}
    assert collections.Counter(rule_of(comment) for _, comment, _ in jobs) == expected_jobs
    for rel in outputs:
        assert (remote / rel).read_bytes() == (local / rel).read_bytes(), rel

    import mlflow

    client = mlflow.MlflowClient(tracking_uri=tracking_server.uri)
    run_ids = [path.read_text().strip() for path in remote.rglob("*.run_id")]
    assert len(run_ids) == sum(expected_jobs.values())
    assert {client.get_run(run_id).info.status for run_id in run_ids} == {"FINISHED"}
