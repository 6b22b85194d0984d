"""After Ctrl-C, or a kill of the whole run, the same command continues it."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import time
from pathlib import Path

import pytest
from conftest import job_process, run_snakemake, smoke_workdir, snakemake_call

from einexus.run_lock import clear_stale_lock, record_owner, release_owner

TARGET = "data/rectified/mvsec/indoor_flying1.h5"
JOB = b"synth-sequence"  # the first of the target's jobs that takes seconds


def _dead_pid() -> int:
    child = subprocess.Popen(["true"])
    child.wait()
    return child.pid


def _stale(state: Path, pid: int, host: str | None = None) -> None:
    (state / "locks").mkdir(parents=True)
    (state / "locks" / "0.output.lock").write_text("data/x.h5\n")
    owner = {"pid": pid, "host": host or socket.gethostname()}
    (state / "einexus_lock_owner.json").write_text(json.dumps(owner))


def test_a_dead_owners_lock_is_cleared_and_said(tmp_path):
    pid = _dead_pid()
    _stale(tmp_path, pid)
    line = clear_stale_lock(tmp_path)
    assert line is not None and f"pid {pid}" in line
    assert not (tmp_path / "locks").exists() and not (tmp_path / "einexus_lock_owner.json").exists()


@pytest.mark.parametrize("case", ["alive", "other host", "no owner"])
def test_a_lock_that_may_be_held_is_left_alone(tmp_path, case):
    if case == "alive":
        _stale(tmp_path, os.getpid())
    elif case == "other host":
        _stale(tmp_path, _dead_pid(), host="login-node-that-is-not-this-one")
    else:
        _stale(tmp_path, _dead_pid())
        (tmp_path / "einexus_lock_owner.json").unlink()
    assert clear_stale_lock(tmp_path) is None
    assert (tmp_path / "locks" / "0.output.lock").exists()


def test_the_owner_is_recorded_and_released(tmp_path):
    record_owner(tmp_path)
    assert json.loads((tmp_path / "einexus_lock_owner.json").read_text())["pid"] == os.getpid()
    assert clear_stale_lock(tmp_path) is None  # this process is alive
    release_owner(tmp_path)
    assert not (tmp_path / "einexus_lock_owner.json").exists()


@pytest.mark.skipif(not Path("/proc/self/cwd").exists(), reason="finds the job's process through /proc")
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGKILL], ids=["ctrl-c", "kill"])
def test_the_same_command_continues_an_interrupted_run(tmp_path, sig):
    """SIGINT to the run's process group is a Ctrl-C in its terminal; SIGKILL to it, a closed terminal or
    the OOM killer. Either way the next plain call (no --rerun-incomplete, no --unlock) finishes."""
    work = smoke_workdir(tmp_path / "work")
    cmd, env = snakemake_call(work, TARGET, cores=1)
    run = subprocess.Popen(
        cmd,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        start_new_session=True,
        # a shell's background job inherits SIGINT ignored: the run must see Ctrl-C however pytest started
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    try:
        deadline = time.monotonic() + 300
        while job_process(work, JOB) is None and run.poll() is None and time.monotonic() < deadline:
            time.sleep(0.01)
        assert run.poll() is None, "the run ended before a job was seen"
        os.killpg(run.pid, sig)
        run.communicate(timeout=120)
    finally:
        if run.poll() is None:
            os.killpg(run.pid, signal.SIGKILL)
            run.wait()
    assert not (work / TARGET).exists()
    if sig == signal.SIGKILL:
        assert any((work / ".snakemake/locks").iterdir())  # the lock a killed run leaves
    proc = run_snakemake(work, TARGET, cores=1)
    assert proc.returncode == 0, proc.stderr[-4000:]
    assert (work / TARGET).exists()
    if sig == signal.SIGKILL:
        assert "removed the lock of an interrupted run" in proc.stderr
