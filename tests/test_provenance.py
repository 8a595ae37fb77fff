"""What made a result: the commit of the code, and each invocation of a study recorded in its store and named in
its report."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import click
from click.testing import CliRunner

import selforacle
from selforacle.commands import given_command
from selforacle.evaluation.store import ResultsStore
from selforacle.provenance import source_commit, stamp
from selforacle.report.markdown import provenance_lines


def test_the_commit_is_the_checkouts_where_git_tracks_the_package_and_none_elsewhere(tmp_path):
    package = Path(selforacle.__file__).resolve().parent
    tracked = subprocess.run(["git", "-C", str(package), "ls-files", "--error-unmatch", "provenance.py"],
                             capture_output=True).returncode == 0
    if tracked:  # an editable install in a checkout: its HEAD, marked when tracked files changed
        head = subprocess.run(["git", "-C", str(package), "rev-parse", "--short", "HEAD"], capture_output=True,
                              text=True, check=True).stdout.strip()
        assert source_commit() in (head, head + "+changes")
        assert stamp()["commit"] == source_commit()
    else:
        assert source_commit() is None and "commit" not in stamp()
    copy = tmp_path / "copy"
    shutil.copytree(package, copy / "selforacle", ignore=shutil.ignore_patterns("__pycache__", "weights"))
    out = subprocess.run([sys.executable, "-c", "import selforacle.provenance as p; print(p.source_commit())"],
                         cwd=tmp_path, env={"PYTHONPATH": str(copy), "PATH": "/usr/bin:/bin"},
                         capture_output=True, text=True, check=True).stdout.strip()
    assert out == "None"


def test_the_store_keeps_every_invocation_in_order(tmp_path):
    with ResultsStore(tmp_path / "r.sqlite") as store:
        assert store.invocations() == []
        store.add_invocation("selforacle study --out DIR")
        store.add_invocation("selforacle study --out DIR --healing handover")
    with ResultsStore(tmp_path / "r.sqlite", read_only=True) as store:
        kept = store.invocations()
    assert [i["command"] for i in kept] == ["selforacle study --out DIR", "selforacle study --out DIR --healing handover"]
    assert all(i["selforacle_version"] == selforacle.__version__ and i["created_utc"] for i in kept)


@click.command()
@click.option("--out", required=True)
@click.option("--workers", type=int, default=2)
@click.option("--monitors", default=None)
@click.option("--quick", is_flag=True)
@click.option("--data", type=click.Path(path_type=Path), multiple=True)
def _cmd(out: str, workers: int, monitors: str | None, quick: bool, data: tuple[Path, ...]) -> None:
    click.echo(given_command(click.get_current_context()))


def test_the_given_command_names_the_options_set_and_hides_the_folder():
    result = CliRunner().invoke(_cmd, ["--out", "studies/today", "--monitors", "sae,lstm", "--quick"], prog_name="cmd")
    assert result.output.strip() == "selforacle --out DIR --monitors sae,lstm --quick"
    result = CliRunner().invoke(_cmd, ["--workers", "3", "--out", "x y"], prog_name="cmd")
    assert result.output.strip() == "selforacle --out DIR --workers 3"
    result = CliRunner().invoke(_cmd, ["--out", "o", "--data", "a b", "--data", "c"], prog_name="cmd")
    assert result.output.strip() == "selforacle --out DIR --data 'a b' --data c"


def test_the_study_command_records_its_command_line(tmp_path, monkeypatch):
    import selforacle.study as study_package
    from selforacle.cli import main

    seen = {}
    monkeypatch.setattr(study_package, "run_study", lambda config, command=None: seen.setdefault("command", command)
                        or tmp_path / "report.md")
    for program in ("selforacle", "python -m selforacle.cli"):
        seen.clear()
        result = CliRunner().invoke(main, ["study", "--out", str(tmp_path / "s"), "--monitors", "sae", "--laps", "1"],
                                    prog_name=program)
        assert result.exit_code == 0, result.output
        assert seen["command"] == "selforacle study --out DIR --monitors sae --laps 1"


def test_the_report_names_each_invocation_and_says_when_none_was_kept():
    invocations = [{"command": "selforacle study --out DIR", "selforacle_version": "1.2.3", "commit": "abc1234",
                    "created_utc": "2026-01-02T03:04:05Z"},
                   {"command": "selforacle study --out DIR --healing handover", "selforacle_version": "1.2.3",
                    "created_utc": "2026-01-03T03:04:05Z"}]
    text = "\n".join(provenance_lines(invocations, {}))
    assert "| 2026-01-02T03:04:05Z | 1.2.3 | abc1234 | `selforacle study --out DIR` |" in text
    assert "| not a git checkout | `selforacle study --out DIR --healing handover` |" in text
    text = "\n".join(provenance_lines([], {"selforacle_version": "0.9", "created_utc": "2025-05-05T00:00:00Z"}))
    assert "not recorded" in text and "0.9" in text and "2025-05-05T00:00:00Z" in text
