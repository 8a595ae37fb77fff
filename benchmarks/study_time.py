"""What a finished study cost: the wall time and peak memory of its invocation, its steps, and its cost per monitor.

    /usr/bin/time -v -o TIME.txt selforacle study --out DIR ...     # from scratch, nothing else running
    .venv/bin/python -m benchmarks.study_time DIR --time-log TIME.txt [--name paper-study] [--commit C]

Reads the steps' seconds as the study stored them (`ResultsStore(read_only=True)`), the "Cost per monitor"
table of the study's own report, and from GNU time's verbose log the command, the elapsed wall time, the CPU
share and the largest resident set of one process. Results go to benchmarks/results-<name>.md.
"""

from __future__ import annotations

import argparse
import re
from pathlib import Path

from benchmarks.bench_study import step_times
from benchmarks.common import table_body, write_results


def time_log(path: Path) -> dict[str, str]:
    """The fields of GNU time's `-v` output (name -> value)."""
    fields = {}
    for line in path.read_text(encoding="utf-8", errors="replace").splitlines():
        name, sep, value = line.strip().rpartition(": ")
        if sep and name:
            fields[name] = value.strip()
    return fields


def report_section(report: Path, heading: str) -> str:
    """The body of `## heading` in a study's report.md (empty when it has none)."""
    text = report.read_text(encoding="utf-8") if report.is_file() else ""
    match = re.search(rf"^## {re.escape(heading)}\n(.*?)(?=^## |\Z)", text, flags=re.S | re.M)
    return match.group(1).strip() if match else ""


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("study", type=Path, help="a finished study folder")
    p.add_argument("--time-log", type=Path, required=True, help="GNU time's -v output of the study's invocation")
    p.add_argument("--name", default="paper-study", help="results file: benchmarks/results-NAME.md")
    p.add_argument("--commit", default=None, help="the commit the study ran on (default: this checkout's)")
    args = p.parse_args(argv)
    timing = time_log(args.time_log)
    steps = step_times(args.study)
    rows = [[step, f"{seconds:.0f}"] for step, seconds in steps.items()]
    rows.append(["sum of the steps", f"{sum(steps.values()):.0f}"])
    wall = timing.get("Elapsed (wall clock) time (h:mm:ss or m:ss)", "n.a.")
    peak_gb = int(timing.get("Maximum resident set size (kbytes)", "0")) / 1024 ** 2
    command = timing.get("Command being timed", "").strip('"')
    command = re.sub(r"^env PYTHONPATH=\S+ ", "", command)
    command = re.sub(r"\S*python\S* -m selforacle\.cli", "selforacle", command)
    command = re.sub(r"--out \S+", "--out DIR", command)
    where = f"commit {args.commit}" if args.commit else "this checkout"
    intro = (f"`{command}` from scratch in a new folder, nothing else running, on {where}: wall time {wall} "
             f"(GNU time), CPU {timing.get('Percent of CPU this job got', 'n.a.')}, the largest process's "
             f"resident set {peak_gb:.1f} GB. Seconds per step as the study stored them:")
    costs = report_section(args.study / "report" / "report.md", "Cost per monitor")
    body = table_body(intro, ["step", "seconds"], rows)
    if costs:
        body += "\n\n## Cost per monitor\n\n" + costs
    print(body)
    path = write_results(args.name, "What a study from scratch costs", "python -m benchmarks.study_time DIR "
                         f"--time-log TIME.txt --name {args.name}" + (f" --commit {args.commit}" if args.commit else ""),
                         body)
    print(f"wrote {path}")

if __name__ == "__main__":
    main()
