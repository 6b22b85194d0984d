"""A failed job's one-line error and its log's path are the last einexus lines on the console."""

from __future__ import annotations

from pathlib import Path

from conftest import run_snakemake, smoke_workdir

from einexus.job_errors import error_line, failed_job_logs, failure_report

SNAKEMAKE_REPORT = """Error in rule rpe_ours:
    message: None
    jobid: 12
    log: {log} (check log file(s) for error details)
    shell:
"""


def _run_log(tmp_path: Path, *job_logs: Path) -> Path:
    run_log = tmp_path / "run.snakemake.log"
    run_log.write_text("".join(SNAKEMAKE_REPORT.format(log=log) for log in job_logs))
    return run_log


def test_the_report_names_each_failed_jobs_error_line_and_log(tmp_path):
    first, second = tmp_path / "a.log", tmp_path / "b.log"
    first.write_text("loading\neinexus rpe: error: data/benchmarks/mvsec_rpe.csv: no pairs\n")
    second.write_text("Traceback (most recent call last):\n  ...\nValueError: shapes differ\n")
    run_log = _run_log(tmp_path, first, second, first)
    assert failed_job_logs([run_log]) == [first, second]  # once each, in Snakemake's order
    assert failure_report([run_log]) == [
        f"einexus rpe: error: data/benchmarks/mvsec_rpe.csv: no pairs  [log: {first}]",
        f"ValueError: shapes differ  [log: {second}]",
    ]


def test_an_empty_or_missing_job_log_says_so(tmp_path):
    empty = tmp_path / "empty.log"
    empty.write_text("")
    assert error_line(empty) == "(its log is empty)"
    assert error_line(tmp_path / "gone.log").startswith("(its log cannot be read")
    assert failure_report([tmp_path / "no_run.log"]) == []


def test_a_failed_job_ends_the_console_with_its_error_and_log(tmp_path):
    """A download that the network refuses: Snakemake reports the shell command, then the job's line."""
    work = smoke_workdir(tmp_path / "work")
    offline = ('mvsec={source: real, url: "http://127.0.0.1:9/mvsec"}', "download={retries: 0}")
    proc = run_snakemake(work, "data/rectified/mvsec/indoor_flying1.h5", config=offline)
    assert proc.returncode != 0
    ours = [line for line in proc.stderr.splitlines() if line.startswith("einexus download-mvsec")]
    assert len(ours) >= 1, proc.stderr[-3000:]
    last = ours[-1]
    assert "cannot download http://127.0.0.1:9/mvsec/" in last and "[log: logs/data/download_" in last
    tail = proc.stderr.splitlines()[proc.stderr.splitlines().index(last) :]
    assert len(tail) <= 8, tail  # only Snakemake's closing lines follow it
