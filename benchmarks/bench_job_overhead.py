"""What one workflow job costs before it does any work: interpreter start, imports, one MLflow run.

Every Snakemake job is a fresh ``einexus`` process, so these costs are paid once per job, whatever its
input size. On the smoke preset they are most of a job's time; on the default run they are the fixed term
of each rule's cost. Each probe is a separate ``python -c`` process, timed from outside
and repeated; the median is printed with its ratio to a bare interpreter start measured in the same run.
Then one small job, ``einexus --threads 1 mlflow-init`` (torch, numba, MLflow and its store, as a rule
starts), is timed in its own process and through the jobs' fork server (``execution.worker``,
``einexus.worker``), interleaved, with the ratio.

Usage (from the repository root)::

    python benchmarks/bench_job_overhead.py --repeats 5
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from einexus import worker

# Each probe adds one thing to the one before it, as an evaluation job's start-up does.
PROBES = {
    "python": "pass",
    "+ torch": "import torch",
    "+ mlflow": "import torch, mlflow",
    "+ evaluation step modules": "import torch, mlflow, einexus.steps.evaluate",
    "+ one MLflow run (sqlite)": (
        "import torch, mlflow, einexus.steps.evaluate\n"
        "from einexus.tracking import job_run\n"
        "with job_run('evaluate', 'probe', {'k': 1}, {'rule': 'probe'}, RUN_ID) as run:\n"
        "    run.log_metrics({'m': 1.0})\n"
    ),
}


def time_probe(code: str, env: dict[str, str]) -> float:
    """Wall seconds of one ``python -c code`` process, start to exit."""
    return time_command(["-c", code], env)


def time_command(args: list[str], env: dict[str, str], cwd: str | None = None) -> float:
    """Wall seconds of one ``python args`` process, start to exit."""
    start = time.perf_counter()
    subprocess.run([sys.executable, *args], check=True, env=env, cwd=cwd, capture_output=True)
    return time.perf_counter() - start


def time_worker(env: dict[str, str], tmp: str, repeats: int) -> dict[str, list[float]]:
    """One small job, in its own process and through a running worker, ``repeats`` times each."""
    job = ["-m", "einexus", "--threads", "1", "mlflow-init", "--artifact-root", "artifacts"]
    path = worker.start_worker(Path(tmp) / "worker.log")
    through = {**env, worker.ENV_VAR: os.environ.pop(worker.ENV_VAR)}
    if not worker.wait_until_serving(path):
        raise SystemExit(f"the worker did not start: {Path(tmp) / 'worker.log'}")
    times = {"own process": [], "through the worker": []}
    try:
        time_command(job, through, tmp)  # creates the experiments: not a job's cost
        for _ in range(repeats):
            times["own process"].append(time_command(job, env, tmp))
            times["through the worker"].append(time_command(job, through, tmp))
    finally:
        worker.stop_worker()
    return times


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        env = {**os.environ, "MLFLOW_TRACKING_URI": f"sqlite:///{Path(tmp) / 'mlflow.db'}"}
        run_id = str(Path(tmp) / "probe.run_id")
        codes = {name: code.replace("RUN_ID", repr(run_id)) for name, code in PROBES.items()}
        time_probe(codes["+ one MLflow run (sqlite)"], env)  # creates the store: not a job's cost
        times = {name: [] for name in codes}
        for _ in range(args.repeats):  # interleaved, so that a burst of load spreads over all probes
            for name, code in codes.items():
                times[name].append(time_probe(code, env))
        job_times = time_worker(env, tmp, args.repeats)
    base = statistics.median(times["python"])
    print(f"load average {os.getloadavg()[0]:.2f}, {args.repeats} repeats, medians")
    print(f"{'probe':32} {'seconds':>8} {'adds':>6} {'x python':>9}")
    previous = 0.0
    for name, values in times.items():
        median = statistics.median(values)
        print(f"{name:32} {median:8.2f} {median - previous:6.2f} {median / base:9.1f}")
        previous = median
    alone = statistics.median(job_times["own process"])
    print(f"\n{'einexus --threads 1 mlflow-init':32} {'seconds':>8} {'x own':>6}")
    for name, values in job_times.items():
        print(f"{name:32} {statistics.median(values):8.2f} {statistics.median(values) / alone:6.2f}")


if __name__ == "__main__":
    main()
