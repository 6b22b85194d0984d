"""Job-seconds per rule of a finished Snakemake run, from its log and the rules' ``benchmark:`` files.

Why: a run's wall time is about its job-seconds over the cores, and which rules hold them says where a
preset's budget goes (docs/scale.md). Snakemake's log names each job's rule and benchmark file; this joins
them, so that no file-name pattern has to be guessed.

    python benchmarks/rule_seconds.py .snakemake/log/2026-...snakemake.log [more logs of the same run]

Prints a Markdown table: rule, jobs, job-seconds (the benchmark's wall ``s``), share, CPU seconds and the
largest peak RSS; then the totals. A job without a benchmark file (still running, or failed) is counted
under ``missing``.
"""

from __future__ import annotations

import argparse
import re
from collections import defaultdict
from pathlib import Path

import pandas as pd

RULE = re.compile(r"^(?:local)?rule (\S+):$")
BENCHMARK = re.compile(r"^\s+benchmark: (\S+)$")


def jobs_of(log: Path) -> list[tuple[str, Path]]:
    """(rule, benchmark file) of every job that the log starts and that declares a benchmark."""
    jobs, rule = [], None
    for line in log.read_text().splitlines():
        if m := RULE.match(line):
            rule = m.group(1)
        elif (m := BENCHMARK.match(line)) and rule:
            jobs.append((rule, Path(m.group(1))))
            rule = None
    return jobs


def rule_seconds(logs: list[Path], workdir: Path) -> tuple[pd.DataFrame, int]:
    """Per rule: jobs, job-seconds, CPU seconds and peak RSS (MB); and the jobs whose file is missing."""
    totals: dict[str, dict[str, float]] = defaultdict(
        lambda: {"jobs": 0, "s": 0.0, "cpu_time": 0.0, "rss": 0.0}
    )
    seen, missing = set(), 0
    for log in logs:
        for rule, bench in jobs_of(log):
            path = workdir / bench
            if path in seen:  # a job that a later invocation of the run started again
                continue
            seen.add(path)
            if not path.exists():
                missing += 1
                continue
            row = pd.read_csv(path, sep="\t").iloc[-1]
            t = totals[rule]
            t["jobs"] += 1
            t["s"] += float(row["s"])
            t["cpu_time"] += float(row["cpu_time"])
            t["rss"] = max(t["rss"], float(row["max_rss"]))
    table = pd.DataFrame.from_dict(totals, orient="index").sort_values("s", ascending=False)
    table["share"] = 100.0 * table["s"] / table["s"].sum()
    return table, missing


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("logs", nargs="+", type=Path, help="the run's Snakemake log files")
    parser.add_argument("--workdir", type=Path, default=Path("."), help="where the run's logs/bench/ lies")
    args = parser.parse_args()
    table, missing = rule_seconds(args.logs, args.workdir)
    print("| rule | jobs | job-s | share | CPU s | peak RSS (MB) |")
    print("|---|---:|---:|---:|---:|---:|")
    for rule, r in table.iterrows():
        print(
            f"| {rule} | {int(r['jobs'])} | {r['s']:,.0f} | {r['share']:.1f}% | {r['cpu_time']:,.0f}"
            f" | {r['rss']:,.0f} |"
        )
    print(
        f"\n{int(table['jobs'].sum())} jobs, {table['s'].sum():,.0f} job-seconds, "
        f"{table['cpu_time'].sum():,.0f} CPU seconds; {missing} jobs without a benchmark file"
    )


if __name__ == "__main__":
    main()
