"""A fork server for workflow jobs, so that each job does not import torch, MLflow and OpenCV again.

Every Snakemake job is a fresh ``einexus`` process, and its imports take 7-10 s on two cores
(``benchmarks/bench_job_overhead.py``): most of a small job's time, and most of the ``smoke`` preset's.
With ``execution.worker: true`` the Snakefile starts one server per run (``start_worker``, in ``onstart``)
that imports everything once. Each job's ``einexus`` then hands the server its command line, working
directory, environment and standard streams over a Unix socket (``forward``). The server forks a child,
which runs the command as a fresh process would (its own process group, threads, MLflow run and signal
handlers) and exits. The job's process waits for the child's exit status and returns it, and passes on the
signals Snakemake sends it. If the job's process is killed, the server kills the child.

The server loads its libraries for one thread, as every rule asks (``threads: 1``); a job given more by
``--set-threads`` gets them in torch and numba but not in numpy's BLAS.

Where the socket is missing or refuses (a job on a cluster node, a server that stopped), ``einexus`` runs
the command itself. Snakemake's ``benchmark:`` files then still time each job, but the memory and CPU time
they record are the waiting process's, not the child's: profile memory with the worker off.
"""

from __future__ import annotations

import atexit
import contextlib
import json
import os
import select
import shutil
import signal
import socket
import struct
import subprocess
import sys
import tempfile
import time
import traceback
from collections.abc import Callable
from pathlib import Path

from einexus.names import WORKER_ENV_VAR as ENV_VAR

FORWARDED_SIGNALS = (signal.SIGTERM, signal.SIGINT, signal.SIGHUP)
_HEADER = struct.Struct("!I")
_FOLDER_PREFIX = "einexus-worker-"  # start_worker's socket folder, which the server removes

Runner = Callable[[list[str]], int]
_server: tuple[subprocess.Popen, str] | None = None  # the server start_worker started, and its socket


def _send(conn: socket.socket, message: dict, fds: list[int] | None = None) -> None:
    data = json.dumps(message).encode()
    payload = _HEADER.pack(len(data)) + data
    if fds:
        sent = socket.send_fds(conn, [payload], fds)
        conn.sendall(payload[sent:])
    else:
        conn.sendall(payload)


def _receive(conn: socket.socket, max_fds: int = 0) -> tuple[dict | None, list[int]]:
    """One message and the descriptors sent with it; ``(None, [])`` if the peer closed first."""
    buffer, fds = b"", []
    while len(buffer) < _HEADER.size or len(buffer) < _HEADER.size + _HEADER.unpack(buffer[:4])[0]:
        if max_fds and not fds:
            chunk, fds, _, _ = socket.recv_fds(conn, 65536, max_fds)
        else:
            chunk = conn.recv(65536)
        if not chunk:
            for fd in fds:
                os.close(fd)
            return None, []
        buffer += chunk
    return json.loads(buffer[_HEADER.size :]), fds


def forward(path: str, argv: list[str]) -> int | None:
    """Run ``argv`` in the worker at ``path``: its exit status, or None if no worker answers there."""
    conn = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    try:
        for fd in (0, 1, 2):  # a job started with a closed standard stream runs here
            os.fstat(fd)
        conn.connect(path)
    except OSError:
        conn.close()
        return None
    job: list[int] = []  # the child's pid, once the server has sent it
    pending: list[int] = []  # signals that came before it

    def pass_on(signum: int, frame: object) -> None:
        if not job:
            pending.append(signum)
            return
        with contextlib.suppress(ProcessLookupError):
            os.killpg(job[0], signum)

    previous = {signum: signal.signal(signum, pass_on) for signum in FORWARDED_SIGNALS}
    with conn:
        request = {"argv": argv, "cwd": os.getcwd(), "env": dict(os.environ)}
        try:
            _send(conn, request, [0, 1, 2])
            started, _ = _receive(conn)
        except OSError:
            started = None
        if started is None:  # the worker is stopping: nothing ran, and this process takes its signals
            for signum, handler in previous.items():
                signal.signal(signum, handler)
            for signum in pending:
                signal.raise_signal(signum)
            return None
        job.append(started["pid"])
        for signum in pending:
            pass_on(signum, None)
        try:
            finished, _ = _receive(conn)
        except OSError:
            finished = None
    if finished is None:
        print(f"einexus: the worker at {path} stopped before job {job[0]} ended", file=sys.stderr)
        return 1
    return finished["status"]


def _exit_status(wait_status: int) -> int:
    """The status a shell reports for a child: its exit code, or 128 + the signal that killed it."""
    if os.WIFSIGNALED(wait_status):
        return 128 + os.WTERMSIG(wait_status)
    return os.waitstatus_to_exitcode(wait_status)


def _run_child(request: dict, fds: list[int], run: Runner) -> None:
    """In the forked child: become the job (group, streams, directory, environment, signals) and run it."""
    status = 1
    try:
        os.setpgid(0, 0)  # the server does the same from its side, whichever runs first
        # the job's streams take descriptors 0-2, under the same sys.std* objects: handlers that imports
        # bound to sys.stderr (MLflow's logging) then write to the job's log as well
        for target, fd in enumerate(fds):
            os.dup2(fd, target)
            os.close(fd)
        for signum in FORWARDED_SIGNALS:
            signal.signal(signum, signal.default_int_handler if signum == signal.SIGINT else signal.SIG_DFL)
        signal.pthread_sigmask(signal.SIG_UNBLOCK, FORWARDED_SIGNALS)  # what came since the fork arrives now
        os.chdir(request["cwd"])
        os.environ.clear()
        os.environ.update(request["env"])
        sys.argv = ["einexus", *request["argv"]]
        status = run(request["argv"])
    except SystemExit as stop:  # as the interpreter ends on it: an int is the status, else printed, 1
        if stop.code is None or isinstance(stop.code, int):
            status = stop.code or 0
        else:
            print(stop.code, file=sys.stderr)
            status = 1
    except KeyboardInterrupt:  # SIGINT: a fresh interpreter ends as killed by it
        traceback.print_exc()
        status = 128 + signal.SIGINT
    except BaseException:
        traceback.print_exc()
    finally:
        # what interpreter exit does; os._exit keeps the child out of the server's own clean-up
        with contextlib.suppress(BaseException):
            atexit._run_exitfuncs()
            sys.stdout.flush()
            sys.stderr.flush()
        os._exit(status)


def serve(path: str, owner: int, run: Runner) -> None:
    """Serve jobs on the socket ``path`` until process ``owner`` (the Snakemake run) is gone, or SIGTERM;
    each job is ``run(argv)`` in a forked child (the CLI's, given by ``einexus.worker_main``)."""
    stopping = False

    def stop(signum: int, frame: object) -> None:
        nonlocal stopping
        stopping = True

    signal.signal(signal.SIGTERM, stop)
    listener = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    listener.bind(path)
    listener.listen(64)
    jobs: dict[int, socket.socket] = {}
    orphans: set[int] = set()  # jobs whose process was killed: their child is killed and not yet reaped
    try:
        while not stopping and os.getppid() == owner:
            waiting = [conn for pid, conn in jobs.items() if pid not in orphans]
            readable, _, _ = select.select([listener, *waiting], [], [], 0.2)
            for conn in readable:
                if conn is listener:
                    _start_job(listener, jobs, run)
                else:  # a job's process closed its end before the job ended: it was killed, so is the job
                    pid = next(p for p, c in jobs.items() if c is conn)
                    orphans.add(pid)
                    with contextlib.suppress(ProcessLookupError):
                        os.killpg(pid, signal.SIGKILL)
            _reap(jobs)
            orphans &= jobs.keys()
    finally:
        listener.close()
        with contextlib.suppress(FileNotFoundError):
            os.unlink(path)
        if os.path.basename(os.path.dirname(path)).startswith(_FOLDER_PREFIX):
            with contextlib.suppress(OSError):
                os.rmdir(os.path.dirname(path))
        for pid in jobs:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(pid, signal.SIGTERM)


def _start_job(listener: socket.socket, jobs: dict[int, socket.socket], run: Runner) -> None:
    conn, _ = listener.accept()
    conn.settimeout(10.0)
    try:
        request, fds = _receive(conn, max_fds=3)
    except (OSError, ValueError):
        conn.close()
        return
    if request is None or len(fds) != 3:
        for fd in fds:
            os.close(fd)
        conn.close()
        return
    sys.stdout.flush()
    sys.stderr.flush()
    # a signal the job's process passes on may come as soon as it has the pid: the child holds signals
    # until its own handlers are set, and its process group exists before the pid is sent
    signal.pthread_sigmask(signal.SIG_BLOCK, FORWARDED_SIGNALS)
    pid = os.fork()
    if pid == 0:
        for server_end in (listener, conn, *jobs.values()):
            server_end.close()
        _run_child(request, fds, run)
    with contextlib.suppress(OSError):  # the child may have done it already
        os.setpgid(pid, pid)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, FORWARDED_SIGNALS)
    for fd in fds:
        os.close(fd)
    print(f"job {pid} in {request['cwd']}: einexus {' '.join(request['argv'])}", flush=True)
    try:
        _send(conn, {"pid": pid})
    except OSError:
        pass  # the job's process is gone already: the next select sees its end closed
    jobs[pid] = conn


def _reap(jobs: dict[int, socket.socket]) -> None:
    """Send each ended child's exit status to its job's process."""
    while jobs:
        pid, wait_status = os.waitpid(-1, os.WNOHANG)
        if pid == 0:
            return
        conn = jobs.pop(pid, None)
        if conn is None:
            continue
        with contextlib.suppress(OSError), conn:
            _send(conn, {"status": _exit_status(wait_status)})


def start_worker(log: str | Path) -> str:
    """Start a server for this process's jobs and point ``EINEXUS_WORKER`` at its socket, which it returns.

    It does not wait: jobs that start while the server imports run on their own. The socket lives in a
    private temporary folder (a Unix socket's path is limited to about 100 bytes, which a deep working
    directory exceeds). The server stops with ``stop_worker`` or when this process ends.
    """
    global _server
    path = os.path.join(tempfile.mkdtemp(prefix=_FOLDER_PREFIX), "socket")
    # every rule runs one thread; a fresh job sets OMP_NUM_THREADS before numpy loads OpenBLAS, and the
    # server's libraries, loaded once, must be sized as that job's would be
    env = dict(os.environ, OMP_NUM_THREADS="1")
    with open(log, "w") as out:
        process = subprocess.Popen(
            [sys.executable, "-m", "einexus.worker_main", path, str(os.getpid())],
            env=env,
            stdin=subprocess.DEVNULL,
            stdout=out,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
    _server = (process, path)
    os.environ[ENV_VAR] = path
    return path


def wait_until_serving(path: str, timeout: float = 120.0) -> bool:
    """Whether the server at ``path`` listens within ``timeout`` seconds (for tests and benchmarks)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if os.path.exists(path):
            return True
        time.sleep(0.05)
    return False


def stop_worker() -> None:
    """Stop the server ``start_worker`` started (its jobs are done); the jobs after it run on their own."""
    global _server
    if _server is None:
        return
    process, path = _server
    _server = None
    os.environ.pop(ENV_VAR, None)
    if process.poll() is None:
        process.terminate()
        with contextlib.suppress(subprocess.TimeoutExpired):
            process.wait(timeout=10)
    shutil.rmtree(os.path.dirname(path), ignore_errors=True)  # a server stopped while importing left it
