"""The command line: both entry points, and a malformed argument as a one-line error."""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Annotated

import pytest

from einexus.errors import EinexusError
from einexus.options import Opt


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


def test_the_help_lists_every_command_without_importing_a_step():
    code = (
        "import sys\nfrom einexus import cli\ncli.build_parser()\n"
        "print(sorted(m for m in sys.modules if m.startswith('einexus.steps') or m == 'torch'))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"


def test_every_command_reads_its_options_from_its_step():
    from einexus import cli

    for name in cli.COMMANDS:
        sub = next(a for a in cli.build_parser(name)._actions if isinstance(a, argparse._SubParsersAction))
        step, fields = sub.choices[name].get_default("step")
        assert step is cli.step_of(name) and fields, name


CALLS: list[tuple] = []


def fake_step(
    result: Annotated[Path, "a positional argument"],
    /,
    params: dict,
    out: Path,
    method: Annotated[str, Opt(choices={"image-image": "Image-Image", "ours": "Ours"})],
    student_file: Annotated[Path | None, Opt("the student", flag="--student")],
    sequences: list[Path],
    dt_ms: int,
    raw: Sequence[Path] = (),
    not_run: Annotated[Sequence[str], Opt(repeat=True)] = (),
    *,
    measure: object = None,
) -> None:
    CALLS.append((params, result, out, method, student_file, sequences, dt_ms, raw, not_run, measure))


def test_a_step_signature_is_its_command_line():
    from einexus import cli

    parser = argparse.ArgumentParser()
    cli.step_options(parser, fake_step)
    argv = ["--params", '{"seed": 1}', "r.csv", "--out", "o.csv", "--method", "ours", "--sequences", "a", "b"]
    cli.call_step(parser.parse_args([*argv, "--dt-ms", "50", "--not-run", "x", "--not-run", "y"]))
    seqs = [Path("a"), Path("b")]
    params, *paths, method, student, sequences, dt_ms, raw, not_run, measure = CALLS.pop()
    assert params == {"seed": 1} and paths == [Path("r.csv"), Path("o.csv")] and method == "Ours"
    assert (student, sequences, dt_ms, raw, not_run, measure) == (None, seqs, 50, [], ["x", "y"], None)
    cli.call_step(parser.parse_args([*argv, "--dt-ms", "5", "--student", "s.pt", "--raw"]))
    assert CALLS.pop()[4:9] == (Path("s.pt"), seqs, 5, [], [])
    for bad in (["--method", "teacher"], ["--measure", "1"], ["--sequences"], []):
        with pytest.raises(SystemExit):
            parser.parse_args([*argv, "--dt-ms", "5", *bad] if bad else argv)
    with pytest.raises(EinexusError, match="--params must be a JSON object"):
        cli.call_step(parser.parse_args(["--params", "[]", *argv[2:], "--dt-ms", "5"]))
