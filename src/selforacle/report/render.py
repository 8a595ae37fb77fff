"""`render_report`: the study folder's report in each chosen format, from the stored results only."""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

from selforacle.errors import DataError
from selforacle.evaluation.store import ResultsStore
from selforacle.fileio import atomic_write_text

#: Report formats and their file names under OUT/report/.
FORMATS = {"md": "report.md", "html": "report.html"}


def render_report(out: str | os.PathLike, formats: Sequence[str] = tuple(FORMATS)) -> dict[str, Path]:
    """Write OUT/report/report.<format> for each format (and the plots, and OUT/datasheet.md) from the results
    stored in OUT/results.sqlite; returns the written reports by format."""
    from selforacle.report.html import render_html
    from selforacle.report.markdown import render_markdown, stored_grid
    from selforacle.report.tables import datasheet_markdown

    out = Path(out)
    unknown = [f for f in formats if f not in FORMATS]
    if unknown:
        raise DataError(f"unknown report format {', '.join(unknown)} (valid: {', '.join(FORMATS)})")
    database = out / "results.sqlite"
    if not database.is_file():
        raise DataError(f"{out}: no results.sqlite: not a study folder; run `selforacle study --out {out}` first")
    with ResultsStore(database) as store:
        results = store.results()
        if results is None:
            raise DataError(f"{out}: no stored results to report (a study folder from before they were stored, or "
                            f"not evaluated yet); run `selforacle study --out {out}` first, with the study's own "
                            "options: it resumes the study and stores them")
        report_dir = out / "report"
        report_dir.mkdir(parents=True, exist_ok=True)
        text = render_markdown(results, store, report_dir)
    atomic_write_text(out / "datasheet.md", datasheet_markdown(stored_grid(results)))
    written = {}
    if "md" in formats:
        written["md"] = report_dir / FORMATS["md"]
        atomic_write_text(written["md"], text)
    if "html" in formats:
        written["html"] = report_dir / FORMATS["html"]
        atomic_write_text(written["html"], render_html(text, report_dir))
    return written


def save_report_store(out: str | os.PathLike, dest: str | os.PathLike) -> Path:
    """Write `dest`: the compacted copy of OUT/results.sqlite that renders OUT's report again
    (`ResultsStore.save_for_report` keeping the timeline runs' frames and scores). A folder holding it as
    results.sqlite, with OUT/report/*.csv, renders the same report; returns `dest`."""
    database = Path(out) / "results.sqlite"
    if not database.is_file():
        raise DataError(f"{out}: no results.sqlite: not a study folder")
    with ResultsStore(database, read_only=True) as store:
        results = store.results()
        if results is None:
            raise DataError(f"{out}: no stored results to keep; run `selforacle study --out {out}` first")
        store.save_for_report(dest, [int(t["setting_id"]) for t in results["timelines"]])
    return Path(dest)
