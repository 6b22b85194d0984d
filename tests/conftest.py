"""Shared fixtures: the repository root, and one real Snakemake run of the smoke preset for the session."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared"


def snakemake_call(
    workdir: Path,
    *targets: str,
    cores: int = 2,
    flags: tuple[str, ...] = (),
    config: tuple[str, ...] = (),
    snakefile: Path = ROOT / "Snakefile",
    extra_env: dict[str, str] | None = None,
) -> tuple[list[str], dict[str, str]]:
    """The command line and environment that run the project's Snakefile in ``workdir`` (holding its own
    config.yaml) on the smoke preset, as a user would.

    ``extra_env`` is laid over the environment after the default sqlite store, so it may name another."""
    env = {**os.environ, "MLFLOW_TRACKING_URI": f"sqlite:///{workdir / 'mlflow.db'}", **(extra_env or {})}
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    cmd = [
        sys.executable,
        "-m",
        "snakemake",
        *targets,
        "--snakefile",
        str(snakefile),
        "--directory",
        str(workdir),
        "--cores",
        str(cores),
        *flags,
        "--config",
        "preset=smoke",
        *config,
    ]
    return cmd, env


def run_snakemake(workdir: Path, *targets: str, **options) -> subprocess.CompletedProcess:
    """``snakemake_call(workdir, *targets, **options)``, run to the end."""
    cmd, env = snakemake_call(workdir, *targets, **options)
    # the smoke DAG (MVSEC and EC, about 150 jobs) takes 10-15 min on two busy cores; a hang still ends
    return subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=2400)


def job_process(work: Path, command: bytes) -> int | None:
    """The pid of an ``einexus <command>`` job running in ``work`` (found through /proc), if there is one."""
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            argv = (entry / "cmdline").read_bytes().split(b"\0")
            cwd = os.readlink(entry / "cwd")
        except OSError:  # gone, or not ours to read
            continue
        if command in argv and cwd == str(work):
            return int(entry.name)
    return None


def smoke_workdir(tmp: Path) -> Path:
    tmp.mkdir(parents=True, exist_ok=True)
    shutil.copy(ROOT / "config.yaml", tmp / "config.yaml")
    return tmp


FIRENET_WEIGHTS = SHARED / "weights" / "firenet" / "model.pth"


def enable_firenet_download(work: Path) -> dict[str, str]:
    """Let the FireNet baseline download its official weights from the offline copy in ../shared, a mirror
    of the upstream file: set ``baselines.weights.firenet: download`` in ``work``'s config and return the
    environment naming the mirror. Without the copy, nothing changes and the FireNet rows are "not run"."""
    if not FIRENET_WEIGHTS.exists():
        return {}
    config = yaml.safe_load((work / "config.yaml").read_text())
    config["baselines"]["weights"]["firenet"] = "download"
    (work / "config.yaml").write_text(yaml.safe_dump(config, sort_keys=False))
    return {"EINEXUS_MIRROR": str(SHARED / "weights")}


def pytest_collection_modifyitems(config, items) -> None:
    """Tests that read the smoke DAG run last, so that the others run while it builds (``_smoke_dag``)."""
    items.sort(key=lambda item: "smoke_run" in getattr(item, "fixturenames", ()))


@pytest.fixture(scope="session", autouse=True)
def _smoke_dag(request, tmp_path_factory):
    """The smoke DAG, started in the background before the first test when any collected test reads it.

    Why: the DAG is most of the suite's time, and about a third of the rest (the SLURM, resume and fault
    tests) waits on processes; running both at once shortens the suite. Yields ``(workdir, process)`` or
    None; the process writes its output to ``snakemake.out`` / ``snakemake.err`` in the working directory.
    """
    if not any("smoke_run" in getattr(item, "fixturenames", ()) for item in request.session.items):
        yield None
        return
    work = smoke_workdir(tmp_path_factory.mktemp("smoke"))
    cmd, env = snakemake_call(work, extra_env=enable_firenet_download(work))
    with open(work / "snakemake.out", "w") as out, open(work / "snakemake.err", "w") as err:
        # a process group of its own, so that an early end of the session stops its jobs too
        proc = subprocess.Popen(cmd, stdout=out, stderr=err, text=True, env=env, start_new_session=True)
    yield work, proc
    if proc.poll() is None:  # the session ended (a failure under -x, Ctrl-C) before a test waited for it
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


@pytest.fixture(scope="session")
def smoke_run(_smoke_dag) -> Path:
    """Everything the default target builds, on the smoke preset, by the real DAG; the working directory."""
    work, proc = _smoke_dag
    returncode = proc.wait(timeout=2400)  # 10-15 min on two busy cores; a hang still ends
    assert returncode == 0, (work / "snakemake.err").read_text()[-4000:]
    return work


def shared_file(relative: str) -> Path:
    """A file of ../shared, or a skip saying it is missing."""
    path = SHARED / relative
    if not path.exists():
        pytest.skip(f"{path} is not present (../shared is beside the checkout in CI)")
    return path
