"""A throwaway single-node SLURM cluster (munge, slurmctld, slurmd) on this machine, for the cluster test.

Everything SLURM writes (configuration, state, spool, logs) lives in one temporary folder, and the
daemons listen on free ports. The submitting side finds the cluster through ``SLURM_CONF``. Inside a job,
the executor's ``srun`` runs with every ``SLURM_*`` variable but the job's identity removed, SLURM_CONF
included, so slurmd runs "configless": it fetches the configuration from slurmctld and links it at
/run/slurm/conf, where ``srun`` looks when /etc/slurm/slurm.conf is absent.
"""

from __future__ import annotations

import importlib.util
import os
import shutil
import socket
import subprocess
import time
import urllib.request
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

DAEMONS = ("munged", "slurmctld", "slurmd")
CLIENTS = ("munge", "unmunge", "mungekey", "sbatch", "squeue", "sinfo", "scontrol")
MUNGE_KEY = Path("/etc/munge/munge.key")
MUNGE_RUN = Path("/run/munge")
SYSTEM_CONF = Path("/etc/slurm/slurm.conf")
CONFIGLESS_LINK = Path("/run/slurm/conf")
# No accounting database, so sacct cannot answer: the executor polls squeue, which lists a finished job
# for MinJobAge seconds (the plugin needs at least 3x its first polling interval); an hour also keeps
# every job of the test's run listed for its checks.
CONF = """\
ClusterName=einexus-test
SlurmctldHost={host}(127.0.0.1)
SlurmctldParameters=enable_configless
SlurmctldPort={ctld_port}
SlurmdPort={slurmd_port}
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
StateSaveLocation={root}/state
SlurmdSpoolDir={root}/spool
SlurmctldPidFile={root}/slurmctld.pid
SlurmdPidFile={root}/slurmd.pid
SlurmctldLogFile={root}/slurmctld.log
SlurmdLogFile={root}/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core_Memory
AccountingStorageType=accounting_storage/none
JobAcctGatherType=jobacct_gather/none
JobCompType=jobcomp/none
MpiDefault=none
ReturnToService=2
MinJobAge=3600
{node} NodeAddr=127.0.0.1 State=UNKNOWN
PartitionName=local Nodes={host} Default=YES MaxTime=INFINITE State=UP
"""


class ClusterError(RuntimeError):
    """The cluster could not be started; the message says which daemon and what its log said."""


def _which(name: str) -> str | None:
    """``name`` on PATH or in the sbin folders, which a non-login root shell may lack on PATH."""
    return shutil.which(name, path=f"{os.environ.get('PATH', '')}{os.pathsep}/usr/sbin{os.pathsep}/sbin")


def unavailable_reason() -> str | None:
    """Why this machine cannot host the cluster (None when it can): root, the binaries, the plugin."""
    missing = [name for name in DAEMONS + CLIENTS if _which(name) is None]
    if missing:
        return f"missing {', '.join(missing)}: apt-get install slurmctld slurmd slurm-client munge"
    if importlib.util.find_spec("snakemake_executor_plugin_slurm") is None:
        return 'snakemake-executor-plugin-slurm is not installed: pip install -e ".[cluster]"'
    if os.geteuid() != 0:
        return "starting slurmd and munged needs root"
    if SYSTEM_CONF.exists():
        return (
            f"{SYSTEM_CONF} exists: srun inside the test's jobs would read it instead of the test cluster's"
        )
    return None


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def _munge_works() -> bool:
    token = subprocess.run([_which("munge"), "-n"], capture_output=True)
    if token.returncode != 0:
        return False
    return subprocess.run([_which("unmunge")], input=token.stdout, capture_output=True).returncode == 0


def _spawn(cmd: list[str], log: Path, **kwargs) -> subprocess.Popen:
    """Start a daemon in the foreground (so that it stays our child), its output going to ``log``."""
    with log.open("w") as out:
        return subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT, **kwargs)


def _terminate(proc: subprocess.Popen) -> None:
    proc.terminate()
    try:
        proc.wait(timeout=30)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def _wait(check: Callable[[], bool], what: str, timeout: float, log: Path | None = None) -> None:
    deadline = time.monotonic() + timeout
    while not check():
        if time.monotonic() > deadline:
            tail = log.read_text()[-2000:] if log and log.exists() else "(no log)"
            raise ClusterError(f"{what} not ready after {timeout:.0f} s; log:\n{tail}")
        time.sleep(0.5)


@dataclass
class SlurmCluster:
    """A running cluster; ``SLURM_CONF=conf`` points SLURM's clients (and the jobs they submit) at it."""

    root: Path
    host: str
    conf: Path
    processes: list[subprocess.Popen] = field(default_factory=list)

    @property
    def env(self) -> dict[str, str]:
        return {**os.environ, "SLURM_CONF": str(self.conf)}

    def client(self, *args: str) -> str:
        """Run a SLURM client command against this cluster and return its stdout."""
        proc = subprocess.run(
            [_which(args[0]), *args[1:]], capture_output=True, text=True, env=self.env, timeout=60
        )
        if proc.returncode != 0:
            raise ClusterError(f"{' '.join(args)} failed: {proc.stderr.strip()}")
        return proc.stdout

    def jobs(self) -> list[tuple[str, str, str]]:
        """(name, comment, state) of every job the controller still remembers, finished ones included."""
        out = self.client("squeue", "--states=all", "--noheader", "--format=%j|%k|%T")
        return [tuple(line.split("|")) for line in out.splitlines() if line.strip()]

    def stop(self) -> None:
        """Stop the daemons this cluster started (newest first); a munged found running stays."""
        for proc in reversed(self.processes):
            _terminate(proc)
        self.processes.clear()
        if CONFIGLESS_LINK.is_symlink() and CONFIGLESS_LINK.resolve().is_relative_to(self.root.resolve()):
            CONFIGLESS_LINK.unlink()


def _start_munge(root: Path) -> subprocess.Popen | None:
    """Start munged as user munge with the system key (made if missing); None when one already works."""
    if _munge_works():
        return None
    if not MUNGE_KEY.exists():
        subprocess.run([_which("mungekey"), "--create", "--keyfile", str(MUNGE_KEY)], check=True)
    shutil.chown(MUNGE_KEY, "munge", "munge")
    MUNGE_KEY.chmod(0o600)
    MUNGE_RUN.mkdir(mode=0o755, exist_ok=True)
    shutil.chown(MUNGE_RUN, "munge", "munge")
    log = root / "munged.out"
    proc = _spawn([_which("munged"), "--foreground"], log, user="munge", group="munge", extra_groups=[])
    _wait(_munge_works, "munged", 30, log)
    return proc


def start_cluster(root: Path) -> SlurmCluster:
    """Start munge (if needed), slurmctld and slurmd with a configuration in ``root``; wait for the node."""
    root.mkdir(parents=True, exist_ok=True)
    for sub in ("state", "spool"):
        (root / sub).mkdir(exist_ok=True)
    host = socket.gethostname().split(".")[0]
    detected = subprocess.run([_which("slurmd"), "-C"], capture_output=True, text=True, check=True)
    node = detected.stdout.splitlines()[0]  # NodeName=<host> CPUs=... RealMemory=..., as slurmd sees it
    conf = root / "slurm.conf"
    ctld_port = _free_port()
    conf.write_text(
        CONF.format(host=host, root=root, node=node, ctld_port=ctld_port, slurmd_port=_free_port())
    )
    cluster = SlurmCluster(root, host, conf)
    try:
        munged = _start_munge(root)
        if munged is not None:
            cluster.processes.append(munged)
        daemons = {
            "slurmctld": ["-D", "-i", "-f", str(conf)],
            "slurmd": ["-D", "-N", host, "--conf-server", f"127.0.0.1:{ctld_port}"],
        }
        for daemon, args in daemons.items():
            cluster.processes.append(_spawn([_which(daemon), *args], root / f"{daemon}.out", env=cluster.env))
        _wait(lambda: _node_state(cluster) == "idle", "the node", 90, root / "slurmd.log")
    except (ClusterError, OSError, subprocess.CalledProcessError) as err:
        cluster.stop()
        raise ClusterError(str(err)) from err
    return cluster


def _node_state(cluster: SlurmCluster) -> str:
    for proc in cluster.processes:
        if proc.poll() is not None:
            raise ClusterError(f"{proc.args[0]} exited with {proc.returncode}; see {cluster.root}")
    try:
        return cluster.client("sinfo", "--noheader", "--Node", "--format=%t").strip()
    except ClusterError:
        return "unreachable"


@dataclass
class TrackingServer:
    """An MLflow tracking server, as the README starts one on a login node; ``uri`` is what jobs use."""

    uri: str
    process: subprocess.Popen
    log: Path

    def wait_ready(self, timeout: float = 180) -> None:
        """Wait until it answers (a fresh store's schema migration takes a while); /health ignores Host."""

        def healthy() -> bool:
            if self.process.poll() is not None:
                raise ClusterError(f"mlflow server exited with {self.process.returncode}")
            try:
                with urllib.request.urlopen(f"{self.uri}/health", timeout=5) as response:
                    return response.status == 200
            except OSError:
                return False

        _wait(healthy, "mlflow server", timeout, self.log)

    def stop(self) -> None:
        _terminate(self.process)


def start_tracking_server(root: Path, host: str, mlflow: Path) -> TrackingServer:
    """Start ``mlflow server`` on a sqlite store in ``root``, to be reached by ``host`` name as compute
    nodes would reach a login node; returns at once, so that other work overlaps its start-up."""
    port = _free_port()
    store = f"sqlite:///{root / 'mlflow.db'}"
    # The server refuses Host headers other than localhost and private IPs unless they are allowed.
    cmd = [str(mlflow), "server", "--backend-store-uri", store, "--host", "127.0.0.1", "--port", str(port)]
    cmd += ["--workers", "1", "--allowed-hosts", f"{host}:{port}"]
    log = root / "mlflow-server.log"
    return TrackingServer(f"http://{host}:{port}", _spawn(cmd, log), log)
