"""`selforacle report STUDY_DIR`: render a study's report again from its stored results (argument parsing only).

The work happens in `selforacle.report`; nothing is recomputed and no monitor is loaded.
"""

from __future__ import annotations

import click

from selforacle.commands import exits_cleanly

#: Formats `--format` takes (comma-separated).
FORMAT_NAMES = ("html", "md")


def parse_formats(value: str) -> tuple[str, ...]:
    """'html,md' -> ('html', 'md'); a name outside `FORMAT_NAMES` is a usage error."""
    names = tuple(dict.fromkeys(v.strip().lower() for v in value.split(",") if v.strip()))
    bad = [n for n in names if n not in FORMAT_NAMES]
    if bad or not names:
        raise click.BadParameter(f"{value!r}: give one or more of {', '.join(FORMAT_NAMES)}, comma-separated",
                                 param_hint="--format")
    return names


@click.command()
@click.argument("study_dir", type=click.Path(file_okay=False))
@click.option("--format", "formats", default="html,md", show_default=True,
              help="Report formats, comma-separated: html (one self-contained report.html, plots embedded) and/or "
                   "md (report.md with PNG/SVG plots beside it).")
@click.option("--save-store", "save_store", type=click.Path(dir_okay=False), default=None,
              help="Also write this new file: a compacted copy of results.sqlite holding what renders the report "
                   "(every table; per-frame rows of the timeline runs only), small enough to keep a study folder "
                   "in git. A folder with it as results.sqlite and the report/*.csv renders the same report.")
@exits_cleanly
def report(study_dir: str, formats: str, save_store: str | None) -> None:
    """Render STUDY_DIR/report/ from the results a `selforacle study --out STUDY_DIR` stored, without recomputing."""
    from selforacle.report import render_report
    from selforacle.report.render import save_report_store

    for path in render_report(study_dir, parse_formats(formats)).values():
        click.echo(f"report: {path}")
    if save_store:
        click.echo(f"store for the report: {save_report_store(study_dir, save_store)}")
