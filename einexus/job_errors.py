"""What each failed job said, printed at the end of a failed run (the Snakefile's ``onerror``).

Why: every job writes its output to its own log (``&> {log}``), so the one line in which ``einexus`` names
the file and the problem is not on the console. The console shows Snakemake's report of the failed shell
command instead, with the job's whole JSON params. Snakemake's own log of the run names each failed job's
log file; this reads those and repeats, for each, the job's error line and where the rest of it is.
"""

from __future__ import annotations

import re
from collections.abc import Iterable
from pathlib import Path

FAILED_JOB_LOG = re.compile(r"^\s*log: (.+?) \(check log file\(s\) for error details\)\s*$")
EINEXUS_ERROR = re.compile(r"^einexus [\w-]+: error: ")


def failed_job_logs(run_logs: Iterable[str | Path]) -> list[Path]:
    """The log files of the jobs that failed, in the order Snakemake reported them, from its run logs."""
    found: dict[Path, None] = {}
    for run_log in run_logs:
        try:
            text = Path(run_log).read_text(errors="replace")
        except OSError:
            continue
        for line in text.splitlines():
            if match := FAILED_JOB_LOG.match(line):
                for name in match.group(1).split(", "):
                    found[Path(name)] = None
    return list(found)


def error_line(job_log: Path) -> str:
    """The job's einexus error line; else its last line (a traceback's exception); else why there is none."""
    try:
        lines = [line.strip() for line in job_log.read_text(errors="replace").splitlines() if line.strip()]
    except OSError as err:
        return f"(its log cannot be read: {err.strerror})"
    errors = [line for line in lines if EINEXUS_ERROR.match(line)]
    if errors:
        return errors[-1]
    return lines[-1] if lines else "(its log is empty)"


def failure_report(run_logs: Iterable[str | Path]) -> list[str]:
    """One line per failed job: its error, then its log's path."""
    return [f"{error_line(log)}  [log: {log}]" for log in failed_job_logs(run_logs)]
