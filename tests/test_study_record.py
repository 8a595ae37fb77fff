"""The study folders kept under docs/study-full render their reports again from what is committed: each folder
that holds a results.sqlite (the compacted store of `selforacle report --save-store`) and its report/*.csv gives
the committed report.md when rendered in a scratch copy."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from selforacle.evaluation.store import ResultsStore
from selforacle.report import render_report

ROOT = Path(__file__).resolve().parent.parent
KEPT = sorted(p.parent for p in (ROOT / "docs" / "study-full").rglob("results.sqlite"))


def _scratch_copy(folder: Path, dest: Path) -> Path:
    """The store and the report's tables of `folder` in `dest`: what renders the report, without the report."""
    (dest / "report").mkdir(parents=True)
    shutil.copy2(folder / "results.sqlite", dest / "results.sqlite")
    for table in (folder / "report").glob("*.csv"):
        shutil.copy2(table, dest / "report" / table.name)
    return dest


@pytest.mark.parametrize("folder", KEPT, ids=lambda p: str(p.relative_to(ROOT / "docs" / "study-full")))
def test_a_kept_study_folder_renders_its_committed_report_again(folder: Path, tmp_path: Path) -> None:
    committed = (folder / "report" / "report.md").read_text(encoding="utf-8")
    written = render_report(_scratch_copy(folder, tmp_path / "copy"), ("md",))["md"]
    assert written.read_text(encoding="utf-8") == committed


def test_the_check_sees_a_store_that_no_longer_gives_the_committed_report(tmp_path: Path) -> None:
    if not KEPT:
        pytest.fail("docs/study-full keeps no study folder with its store")
    copy = _scratch_copy(KEPT[0], tmp_path / "copy")
    with ResultsStore(copy / "results.sqlite") as store:
        results = store.results()
        results["monitors"][0]["name"] = "EDITED"
        store.put_results(results)
    written = render_report(copy, ("md",))["md"].read_text(encoding="utf-8")
    assert written != (KEPT[0] / "report" / "report.md").read_text(encoding="utf-8")
