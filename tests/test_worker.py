"""The jobs' fork server (einexus.worker): a command run through it is the command run on its own.

The smoke DAG (conftest) runs every job through it; these tests pin what a job must not notice: its
working directory, environment, streams and exit status, the signals Snakemake sends, and its death.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import psutil
import pytest

from einexus import worker

EINEXUS = [sys.executable, "-m", "einexus"]


@pytest.fixture
def einexus_worker(tmp_path_factory) -> tuple[str, Path]:
    """A worker with the real preload, serving this test process; its socket path and log."""
    log = tmp_path_factory.mktemp("worker") / "worker.log"
    path = worker.start_worker(log)
    os.environ.pop(worker.ENV_VAR)  # only the commands below may use it
    assert worker.wait_until_serving(path), log.read_text()
    yield path, log
    worker.stop_worker()
    assert not os.path.exists(path) and not os.path.exists(os.path.dirname(path))


def _einexus(args: list[str], cwd: Path, env: dict[str, str]) -> subprocess.CompletedProcess:
    return subprocess.run([*EINEXUS, *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=300)


def test_a_command_gets_its_own_directory_environment_streams_and_status(einexus_worker, tmp_path):
    path, log = einexus_worker
    runs = {}
    for name, extra in (("alone", {}), ("worker", {worker.ENV_VAR: path})):
        cwd = tmp_path / name
        cwd.mkdir()
        env = {**os.environ, "MLFLOW_TRACKING_URI": f"sqlite:///{cwd / 'mlflow.db'}", **extra}
        init = _einexus(["mlflow-init", "--artifact-root", "art"], cwd, env)
        bad = _einexus(["provenance", "missing.csv"], cwd, env)
        runs[name] = (init, bad)
        assert init.returncode == 0, init.stderr
        assert (cwd / "mlflow.db").exists()  # the job's directory and its MLFLOW_TRACKING_URI
    (init_alone, bad_alone), (init_worker, bad_worker) = runs["alone"], runs["worker"]
    assert [kv.split("=")[0] for kv in init_worker.stdout.split()] == [
        kv.split("=")[0] for kv in init_alone.stdout.split()
    ]
    assert bad_worker.returncode == bad_alone.returncode == 2
    assert bad_worker.stderr == bad_alone.stderr
    assert bad_worker.stderr.count("\n") == 1 and "missing.csv" in bad_worker.stderr
    served = log.read_text()  # the worker ran both, in the job's directory
    assert f"in {tmp_path / 'worker'}: einexus mlflow-init" in served
    assert f"in {tmp_path / 'worker'}: einexus provenance missing.csv" in served
    assert str(tmp_path / "alone") not in served


def test_a_worker_stopped_while_it_imports_leaves_nothing(tmp_path):
    # a Snakemake run with nothing to do stops its worker at once, before it has bound its socket
    path = worker.start_worker(tmp_path / "worker.log")
    worker.stop_worker()
    assert worker.ENV_VAR not in os.environ
    assert not os.path.exists(os.path.dirname(path))
    worker.stop_worker()  # twice, or with none started: nothing to do


def test_without_a_worker_at_the_socket_the_command_runs_here(tmp_path):
    assert worker.forward(str(tmp_path / "no-socket"), ["--help"]) is None
    env = {**os.environ, worker.ENV_VAR: str(tmp_path / "no-socket")}
    bad = _einexus(["provenance", "missing.csv"], tmp_path, env)
    assert bad.returncode == 2 and "missing.csv" in bad.stderr


# A server whose jobs sleep for argv[0] seconds, exit with argv[1], or raise if argv[1] is "raise".
SLEEPY_SERVER = textwrap.dedent(
    """
    import os, sys, time
    from einexus.worker import serve

    def run(argv):
        time.sleep(float(argv[0]))
        if argv[1] == "raise":
            raise RuntimeError("a job's bug")
        print("done", flush=True)
        return int(argv[1])

    serve(sys.argv[1], os.getppid(), run=run)
    """
)


@pytest.fixture
def sleepy_server(tmp_path):
    path = str(tmp_path / "socket")
    server = subprocess.Popen([sys.executable, "-c", SLEEPY_SERVER, path])
    assert worker.wait_until_serving(path)
    yield path, server
    server.terminate()
    server.wait(timeout=30)
    assert not os.path.exists(path)


def _client(path: str, *argv: str) -> subprocess.Popen:
    code = f"import sys; from einexus.worker import forward; sys.exit(forward({path!r}, {list(argv)!r}))"
    return subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE)


def _job_of(server: subprocess.Popen | psutil.Process) -> psutil.Process:
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        children = psutil.Process(server.pid).children()
        if children:
            return children[0]
        time.sleep(0.02)
    raise AssertionError("the server forked no job")


def _gone(process: psutil.Process, timeout: float = 10.0) -> bool:
    try:
        process.wait(timeout=timeout)
    except psutil.TimeoutExpired:
        return False
    return True


def test_exit_statuses_and_a_crash_come_back(sleepy_server):
    path, _ = sleepy_server
    ok, failing, crashing = _client(path, "0", "0"), _client(path, "0", "3"), _client(path, "0", "raise")
    out, _ = ok.communicate(timeout=60)
    assert ok.returncode == 0 and out == b"done\n"
    failing.communicate(timeout=60)
    assert failing.returncode == 3
    _, err = crashing.communicate(timeout=60)
    assert crashing.returncode == 1 and b"RuntimeError: a job's bug" in err


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_to_the_job_process_reaches_the_job(sleepy_server, signum):
    path, server = sleepy_server
    client = _client(path, "60", "0")
    job = _job_of(server)
    client.send_signal(signum)
    client.communicate(timeout=60)
    assert client.returncode == 128 + signum  # what a shell reports for a job the signal ended
    assert _gone(job)


def test_a_killed_job_process_takes_its_job_with_it(sleepy_server):
    path, server = sleepy_server
    client = _client(path, "60", "0")
    job = _job_of(server)
    client.kill()
    client.communicate(timeout=60)
    assert _gone(job)
    assert server.poll() is None  # the server goes on serving
    again = _client(path, "0", "0")
    again.communicate(timeout=60)
    assert again.returncode == 0


def test_the_server_stops_its_jobs_when_its_owner_is_gone(tmp_path):
    # the owner starts the server and dies while a job runs, like a Snakemake run killed mid-way
    path = str(tmp_path / "socket")
    owner_code = textwrap.dedent(
        f"""
        import os, subprocess, sys, time
        server = subprocess.Popen([sys.executable, "-c", {SLEEPY_SERVER!r}, {path!r}])
        while not os.path.exists({path!r}):
            time.sleep(0.05)
        print(server.pid, flush=True)
        sys.stdin.readline()
        """
    )
    owner = subprocess.Popen(
        [sys.executable, "-c", owner_code], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
    )
    server = psutil.Process(int(owner.stdout.readline()))
    client = _client(path, "60", "0")
    job = _job_of(server)
    owner.communicate("\n", timeout=60)
    _, err = client.communicate(timeout=60)
    assert client.returncode == 1 and b"stopped before job" in err
    assert _gone(job) and _gone(server)
    assert not os.path.exists(path)
