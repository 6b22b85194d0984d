"""A training job SIGKILLed under Snakemake: the next ``snakemake`` call resumes it from its checkpoint.

The job is E2VID+'s training on the smoke preset, lengthened so that it checkpoints several times. The
uninterrupted run comes first, in the same working directory; then the job is forced again, killed with
SIGKILL right after its first checkpoint, and the next call must finish it with the same weights.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import time
from pathlib import Path

import pytest
import torch
import yaml
from conftest import job_process, run_snakemake, smoke_workdir, snakemake_call

TARGET = "models/reconstruction/e2vid_plus.pt"
STEPS, EVERY = 40, 4


def _weights(path: Path) -> dict[str, torch.Tensor]:
    return torch.load(path, map_location="cpu", weights_only=False)["model"]


@pytest.mark.skipif(not Path("/proc/self/cwd").exists(), reason="finds the job's process through /proc")
def test_a_sigkilled_training_job_resumes_in_the_next_call_to_the_same_weights(tmp_path):
    work = smoke_workdir(tmp_path / "work")
    config = yaml.safe_load((work / "config.yaml").read_text())
    config["presets"]["smoke"]["baselines"]["training"] |= {"steps": STEPS, "checkpoint_every": EVERY}
    (work / "config.yaml").write_text(yaml.safe_dump(config, sort_keys=False))
    proc = run_snakemake(work, TARGET, cores=1)
    assert proc.returncode == 0, proc.stderr[-4000:]
    uninterrupted = _weights(work / TARGET)

    checkpoint = work / f"{TARGET}.ckpt"
    assert not checkpoint.exists()  # a finished training removes its checkpoint
    cmd, env = snakemake_call(work, TARGET, cores=1, flags=("--forcerun", TARGET))
    snakemake = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 600
        while not checkpoint.exists() and snakemake.poll() is None and time.monotonic() < deadline:
            time.sleep(0.005)
        pid = job_process(work, b"train-reconstruction")
        assert checkpoint.exists() and pid is not None, "the job ended before its first checkpoint was seen"
        os.kill(pid, signal.SIGKILL)
        _, stderr = snakemake.communicate(timeout=300)
    finally:
        if snakemake.poll() is None:
            snakemake.kill()
    assert snakemake.returncode != 0, stderr[-4000:]
    assert not (work / TARGET).exists() and not (work / f"{TARGET}.run_id").exists()
    killed_at = torch.load(checkpoint, map_location="cpu", weights_only=False)["step"]
    assert 0 < killed_at < STEPS

    proc = run_snakemake(work, TARGET, cores=1)
    assert proc.returncode == 0, proc.stderr[-4000:]
    log = (work / "logs/baselines/train_e2vid_plus.log").read_text()
    first = re.search(rf"\| *(\d+)/{STEPS} ", log)
    assert first and int(first.group(1)) == killed_at, log[-2000:]  # the bar starts at the checkpoint
    assert not checkpoint.exists()
    resumed = _weights(work / TARGET)
    assert resumed.keys() == uninterrupted.keys()
    for key, value in uninterrupted.items():
        assert torch.equal(resumed[key], value), key
