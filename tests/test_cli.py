"""The command line: both entry points, and a malformed argument as a one-line error."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest


@pytest.mark.parametrize("entry", ["module", "script"])
def test_entry_points_list_every_step(entry):
    script = shutil.which("einexus", path=str(Path(sys.executable).parent))
    cmd = [sys.executable, "-m", "einexus", "--help"] if entry == "module" else [script, "--help"]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0
    for step in (
        "mlflow-init",
        "synth-calibration",
        "synth-sequence",
        "rectify",
        "benchmark",
        "figure-pairs",
    ):
        assert step in out.stdout


def test_malformed_params_is_one_line(tmp_path):
    cmd = [
        sys.executable,
        "-m",
        "einexus",
        "benchmark",
        "--params",
        "{not json",
        "--test",
        "a.h5",
        "--train",
        "b.h5",
        "--out",
        str(tmp_path / "p.csv"),
        "--train-out",
        str(tmp_path / "t.csv"),
        "--run-id",
        str(tmp_path / "r"),
    ]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    assert out.returncode == 2
    assert out.stderr.strip().splitlines() == [
        "einexus benchmark: error: --params is not valid JSON: "
        "Expecting property name enclosed in double quotes: line 1 column 2 (char 1)"
    ]
    assert not list(tmp_path.iterdir())
