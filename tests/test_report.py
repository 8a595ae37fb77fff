"""`selforacle report`: the stored results of a small hand-made study rendered as Markdown and as one HTML page,
checked in a real headless browser when one is installed (else with html.parser, and the test says so)."""

from __future__ import annotations

import base64
import html
import json
import re
import shutil
import subprocess
import sys
import warnings
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner
from hypothesis import given
from hypothesis import strategies as st

import selforacle
from selforacle.cli import main
from selforacle.evaluation.closed_loop_results import STEP
from selforacle.evaluation.store import ResultsStore
from selforacle.evaluation.study_results import Labelling, MonitorInfo, compute_results

N = 900  # frames per run, 12 fps
#: (condition, [(first, last, crashed)]) of each run's misbehaviour episodes
RUNS = {"nominal": [], "fog": [(150, 165, True), (330, 340, False)], "snow": [(200, 214, False), (600, 610, True)]}
CI = re.compile(r"\d\.\d{3} \[\d\.\d{2}, \d\.\d{2}\]")


def _losses(rng, episodes, lead):
    loss = rng.gamma(20.0, 0.05, N)
    for first, _, _ in episodes:
        loss[max(0, first - lead):first] += np.linspace(0.0, 1.5, min(first, lead))
    return loss


@pytest.fixture(scope="module")
def study(tmp_path_factory) -> Path:
    """A study folder with stored results: three runs of one model, two monitors, cost and closed-loop steps."""
    out = tmp_path_factory.mktemp("report") / "study"
    rng = np.random.default_rng(0)
    infos = {"sae": MonitorInfo("sae", "SAE", 4, {0.05: 1.3, 0.01: 1.5}, "gamma shape=20 scale=0.05", {},
                               {"selforacle_version": "9.8.7", "seed": 42}),
             "vae": MonitorInfo("vae", "VAE", 1, {0.05: 1.35, 0.01: 1.6}, "gamma shape=20 scale=0.05", {})}
    grid = []
    with ResultsStore(out / "results.sqlite") as store:
        for condition, episodes in RUNS.items():
            m, crashed, obe = (np.zeros(N, dtype=int) for _ in range(3))
            for first, last, crash in episodes:
                m[first:last + 1] = 1
                (crashed if crash else obe)[first:last + 1] = 1
            sid = store.put_setting("dave2", "lake", condition, "normal", fps=12.0, frames=N)
            store.put_frames(sid, np.arange(N), m, crashed=crashed, obe=obe, intensity=np.linspace(0, 1, N))
            for info, lead in zip(infos.values(), (100, 40), strict=True):
                store.put_distances(sid, info.name, np.arange(N), _losses(rng, episodes, lead))
            grid.append({"model": "dave2", "track": "lake", "condition": condition, "direction": "normal", "laps": 1,
                         "frames": N, "seconds": N / 12, "obes": sum(not c for *_, c in episodes),
                         "crashes": sum(c for *_, c in episodes), "misbehaviours": len(episodes),
                         "recording": f"recordings/dave2-lake-{condition}"})
            store.mark_done(f"{STEP}/slow/sae/0.05/dave2-lake-{condition}", action="slow", kind="sae", monitor="SAE",
                            epsilon=0.05, model="dave2", track="lake", condition=condition, direction="normal",
                            frames=N, obes=0, crashes=0, open_misbehaviours=len(episodes), healing_frames=30,
                            episodes=1, distance_m=900.0, open_frames=N, open_distance_m=1000.0, fps=12.0)
        for key, seconds in (("time/simulations", 12.0), ("time/scoring", 3.0), ("cost/train/SAE", 5.0),
                             ("cost/score/SAE", 1.0), ("cost/train/VAE", 6.0)):
            store.add_seconds(key, seconds)
        store.add_invocation("selforacle study --out DIR --quick")
        config = {"models": ["dave2"], "tracks": ["lake"], "conditions": list(RUNS), "laps": 1,
                  "max_seconds": None, "quick": True}
        compute_results(store, out, infos, Labelling(), models=["dave2"], seed=0, grid=pd.DataFrame(grid),
                        config=config)
    return out


def _run_report(study: Path, *args: str):
    return CliRunner().invoke(main, ["report", str(study), *args])


def test_the_report_names_the_invocation_that_made_the_folder(study):
    assert _run_report(study, "--format", "md").exit_code == 0
    text = (study / "report" / "report.md").read_text()
    head = text.split("## Study", 1)[1].split("Labelling:", 1)[0]
    assert "`selforacle study --out DIR --quick` |" in head and f"| {selforacle.__version__} |" in head


def test_stored_results_hold_the_rows_the_report_needs(study):
    with ResultsStore(study / "results.sqlite") as store:
        results = store.results()
    assert {r["scope"] for r in results["rows"]} == {"dave2", "total"}
    per_condition = pd.DataFrame(results["per_condition"])
    assert set(per_condition["condition"]) == {"fog", "snow"} and set(per_condition["monitor"]) == {"SAE", "VAE"}
    types = pd.DataFrame(results["obe_vs_crash"]).set_index(["monitor", "type"])
    assert types.loc[("SAE", "crash"), "episodes"] == 2 and types.loc[("SAE", "OBE"), "episodes"] == 2
    assert results["closed_loop"][0]["total"]["prevented"] == pytest.approx(1.0)
    for name in ("table1", "rq2", "k_sweep", "per_condition", "obe_vs_crash", "curves"):
        assert (study / "report" / f"{name}.csv").is_file()
    assert set(pd.read_csv(study / "scores" / "sae.csv").columns) == {"run", "frame", "misbehaviour", "loss"}


def _markdown_tables(text: str) -> list[list[str]]:
    """The header cells of every table of a Markdown text."""
    heads, previous = [], ""
    for line in text.splitlines():
        if line.startswith("|") and not previous.startswith("|"):
            heads.append([c.strip() for c in line.strip()[1:-1].split("|")])
        previous = line
    return heads


class _Page(HTMLParser):
    """Table headers, images and text of a rendered page."""

    def __init__(self) -> None:
        super().__init__()
        self.heads: list[list[str]] = []
        self.images: list[str] = []
        self.text: list[str] = []
        self._in_th = False

    def handle_starttag(self, tag, attrs):
        if tag == "thead":
            self.heads.append([])
        elif tag == "th":
            self._in_th = True
            self.heads[-1].append("")
        elif tag == "img":
            self.images.append(dict(attrs)["src"])

    def handle_endtag(self, tag):
        if tag == "th":
            self._in_th = False

    def handle_data(self, data):
        self.text.append(data)
        if self._in_th:
            self.heads[-1][-1] += data


#: Headless Chromium with a fresh profile and nothing fetched from outside (the window size is added per check).
BROWSER_FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync")
#: The window widths the report must fit: a desktop window and a narrow one.
WIDTHS = (1400, 800)
#: Appended to a copy of the page: opens every collapsible section, then writes the page's and each table's
#: scroll width beside the width it has into the DOM, for --dump-dom to carry out.
MEASURE = """<script>
document.querySelectorAll('details').forEach(d => { d.open = true; });
const box = e => ({scroll: e.scrollWidth, client: e.clientWidth});
const out = {viewport: window.innerWidth, page: box(document.documentElement),
             tables: [...document.querySelectorAll('table')].map(t => box(t.parentElement))};
const pre = document.createElement('pre'); pre.id = 'widths'; pre.textContent = JSON.stringify(out);
document.body.appendChild(pre);
</script>"""


def _browser() -> str | None:
    return next((b for b in ("chromium", "chromium-browser", "google-chrome") if shutil.which(b)), None)


def _rendered_dom(page: Path) -> str:
    """The page's DOM after a headless browser rendered it, or the file itself (with a warning) without one."""
    browser = _browser()
    if browser is None:
        warnings.warn("no headless browser (chromium) on PATH: the HTML report is checked with html.parser only",
                      stacklevel=2)
        return page.read_text()
    done = subprocess.run([browser, *BROWSER_FLAGS, f"--window-size={WIDTHS[0]},1000", "--dump-dom", page.as_uri()],
                          capture_output=True, text=True, timeout=120, check=True)
    print(f"HTML report rendered by {browser}")
    return done.stdout


def test_report_renders_html_with_every_table_plot_and_interval_of_the_markdown(study):
    result = _run_report(study)
    assert result.exit_code == 0, result.output
    md, page = study / "report" / "report.md", study / "report" / "report.html"
    text = md.read_text()
    for heading in ("## Table 1", "## RQ1 per condition: strict AUC-PRC", "## RQ1 by misbehaviour type",
                    "## RQ2", "## Cost per monitor", "## Closed loop", "## Why the protocols differ",
                    "## Agreement with the paper", "| fog |", "| snow |"):
        assert heading in text
    assert "| 9.8.7 | 42 |" in text and "| n.a. | n.a. |" in text  # provenance of each monitor (VAE has none)
    images = re.findall(r"^!\[[^\]]*\]\(([^)]+)\)$", text, flags=re.M)
    assert {"per_condition.png", "obe_vs_crash.png", "curves.png", "rq2.png", "closed_loop.png"} <= set(images)
    for name in images:
        assert (study / "report" / name).is_file() and (study / "report" / name).with_suffix(".svg").is_file()
    from PIL import Image

    assert Image.open(study / "report" / "curves.png").info["dpi"][0] == pytest.approx(150, abs=1)
    assert "chance" in (study / "report" / "curves.svg").read_text()

    dom = _Page()
    dom.feed(_rendered_dom(page))
    assert dom.heads == _markdown_tables(text)  # every table of the Markdown, in order, with its columns
    assert len(dom.images) == len(images)  # every plot, embedded
    for src in dom.images:
        assert src.startswith("data:image/svg+xml;base64,") and b"<svg" in base64.b64decode(src.split(",", 1)[1])
    shown = "".join(dom.text)
    assert len(CI.findall(shown)) == len(CI.findall(text)) > 0  # the confidence intervals
    assert "src=\"http" not in page.read_text() and "href=\"http" not in page.read_text()  # self-contained
    targets = re.findall(r'href="#([^"]+)"', page.read_text())
    ids = set(re.findall(r'\bid="([^"]+)"', page.read_text()))
    assert targets and set(targets) <= ids  # no link of the page leads nowhere


def test_report_does_not_recompute_nor_load_monitors(study):
    """`selforacle report --format md` in a fresh interpreter: the metric code, the monitors, torch and the study are
    never imported, the stored rows stay as they were, and only report.md is rewritten."""
    page = study / "report" / "report.html"
    page.unlink(missing_ok=True)
    with ResultsStore(study / "results.sqlite") as store:
        before, stored = store.metrics(), store.step_info("report/results")
    code = ("import sys; from selforacle.cli import main\n"
            "try:\n    main(['report', sys.argv[1], '--format', 'md'])\nexcept SystemExit as e:\n    assert not e.code\n"
            "bad = [m for m in ('selforacle.study', 'selforacle.monitors', 'torch', "
            "'selforacle.evaluation.metrics', 'selforacle.evaluation.study_results') if m in sys.modules]\n"
            "print('IMPORTED', bad)")
    done = subprocess.run([sys.executable, "-c", code, str(study)], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    assert "IMPORTED []" in done.stdout
    assert (study / "report" / "report.md").is_file() and not page.exists()
    with ResultsStore(study / "results.sqlite") as store:
        pd.testing.assert_frame_equal(store.metrics(), before)
        assert json.dumps(store.step_info("report/results"), sort_keys=True) == json.dumps(stored, sort_keys=True)


def test_report_refuses_bad_formats_and_folders_without_results_in_one_line(study, tmp_path):
    bad = _run_report(study, "--format", "pdf")
    assert bad.exit_code == 2 and "html, md" in bad.output
    ResultsStore(tmp_path / "old" / "results.sqlite").close()  # a study folder without stored results
    result = _run_report(tmp_path / "old")
    assert result.exit_code == 2 and "run `selforacle study --out" in result.output
    assert len(result.output.strip().splitlines()) == 1
    assert _run_report(tmp_path / "nothing").exit_code == 2


@given(st.text())
def test_inline_markup_leaves_no_markup_of_the_text_unescaped(text):
    from selforacle.report.html import inline

    assert "<" not in re.sub(r"</?(strong|code|em)>", "", str(inline(text)))


def test_markdown_blocks_of_the_report_subset():
    from selforacle.report.html import parse_markdown

    blocks = parse_markdown("# T\n\nsome *x*\nmore\n\n| a | b |\n|---|---|\n| 1 | **2** |\n\n![p](p.png)\n\n- one\n- two\n")
    assert [b.kind for b in blocks] == ["heading", "paragraph", "table", "figure", "list"]
    assert blocks[1].text == "some *x* more" and blocks[2].head == ["a", "b"] and blocks[2].rows == [["1", "**2**"]]
    assert blocks[3].src == "p.png" and blocks[4].items == ["one", "two"]


def _estimated_widths(page: str) -> list[float]:
    """Without a browser: each table's narrowest width in px, as the browser's table layout would shrink it: a
    number cell does not wrap (its whole text counts), a text or header cell wraps (its longest word counts);
    0.85rem text is about 7.5 px a character, with 15 px of padding and border a cell."""
    widths = []
    for table in re.findall(r"<table.*?</table>", page, flags=re.S):
        rows = []
        for r in re.findall(r"<tr>(.*?)</tr>", table, flags=re.S):
            cells = re.findall(r"<t([hd])([^>]*)>(.*?)</t[hd]>", r, flags=re.S)
            rows.append([len(text) if 'class="num"' in attrs else max(map(len, text.split() or [""]))
                         for _, attrs, text in ((t, a, html.unescape(re.sub(r"<[^>]+>", "", c)))
                                                for t, a, c in cells)])
        columns = max(len(r) for r in rows)
        widths.append(sum(7.5 * max(r[i] for r in rows if i < len(r)) + 15 for i in range(columns)))
    return widths


def test_report_opens_with_the_summary_and_no_table_is_wider_than_the_page_at_1400_and_800_px(study, tmp_path):
    assert _run_report(study).exit_code == 0
    text = (study / "report" / "report.md").read_text()
    lines = text.splitlines()
    assert lines[0] == "# SelfOracle study report" and lines[2].startswith("- **Scope.** 3 runs")
    summary = lines[2:lines.index("", 2)]
    assert 4 <= len(summary) <= 10 and all(line.startswith("- **") for line in summary)
    assert any("Best, strict" in line and "chance AUC-PRC" in line for line in summary)
    assert any("Best per condition" in line and "fog" in line and "snow" in line for line in summary)
    assert any("Closed loop" in line for line in summary) and summary[-1].startswith("- **Time.**")
    compact = [h for h in _markdown_tables(text) if h[:3] == ["monitor", "AUC-PRC [95% CI]", "AUC-ROC [95% CI]"]]
    assert len(compact) == 3 and all(len(h) <= 8 for h in compact)  # Table 1 under each protocol, compact
    assert "<details>" in text and "| **total** |" in text
    page = (study / "report" / "report.html").read_text()
    assert page.index('class="summary"') < page.index('class="toc"') < page.index("<h2")  # the answer first
    assert page.count("<figcaption>Read: ") == len(re.findall(r"^!\[", text, flags=re.M))  # every plot explained
    browser = _browser()
    if browser is None:
        warnings.warn("no headless browser (chromium) on PATH: table widths are estimated from the text", stacklevel=1)
        assert max(_estimated_widths(page)) <= 1200  # the page's max-width
        return
    _assert_no_table_wider_than_the_page(browser, page, tmp_path)


def _assert_no_table_wider_than_the_page(browser: str, page: str, tmp_path: Path) -> None:
    """Render `page` at each of `WIDTHS` with every collapsible section open: no horizontal scroll on the page or
    a table."""
    probe = tmp_path / "report.html"
    probe.write_text(page.replace("</body>", MEASURE + "</body>"))
    for width in WIDTHS:
        done = subprocess.run([browser, *BROWSER_FLAGS, f"--window-size={width},1000",
                               f"--user-data-dir={tmp_path / f'profile-{width}'}", "--dump-dom", probe.as_uri()],
                              capture_output=True, text=True, timeout=120, check=True)
        found = re.search(r'<pre id="widths">(.*?)</pre>', done.stdout, flags=re.S)
        widths = json.loads(html.unescape(found.group(1)))
        assert widths["viewport"] == width and widths["tables"], widths
        assert widths["page"]["scroll"] <= widths["page"]["client"], widths  # no horizontal scroll bar on the page
        for table in widths["tables"]:
            assert table["scroll"] <= table["client"], widths  # nor on any table


def test_a_study_of_fifteen_monitors_and_nine_conditions_still_fits_1400_and_800_px(tmp_path):
    """The widest tables of a full study (a column per condition, long monitor names, long gamma fits)."""
    from selforacle.report.html import render_html
    from selforacle.report.tables import monitors_lines, per_condition_lines, protocol_counts_markdown

    names = [f"SAE-hgradient+anisotropy-2tailed-{i}" for i in range(15)]
    conditions = ["daynight", "rain", "snow", "fog", "daynight+rain", "daynight+snow", "daynight+fog", "speed",
                  "delay"]
    per = [{"condition": c, "monitor": m, "auc_prc": 0.123, "chance_auc_prc": 0.045, "anomalous_windows": 1234,
            "windows": 23456} for c in conditions for m in names]
    gamma = "gamma shape=52.76 scale=0.0004623 (rate=2163) on 3715 errors; KS statistic 0.096 (p=1.52e-30, fair fit)"
    monitors = [{"name": m, "kind": "sae-anisotropy", "filter_k": 12, "thetas": {"0.05": 0.03, "0.01": 0.04},
                 "gamma": gamma, "provenance": {"selforacle_version": "0.1.0", "seed": 0}} for m in names]
    rows = [{"scope": "total", "monitor": m, **{f"strict/{k}@0.05": 123456 for k in ("tp", "fp", "tn", "fn")},
             **{f"strict/{k}@0.05": 0.123 for k in ("tpr", "fpr", "precision", "f1", "f3")},
             "nominal_fpr@0.05": 0.05} for m in names]
    text = "\n".join(["# T", "", *monitors_lines(monitors), "", *per_condition_lines(per, None), "",
                       protocol_counts_markdown(rows, "strict", 0.05), ""])
    page = render_html(text, tmp_path)
    browser = _browser()
    if browser is None:
        warnings.warn("no headless browser (chromium) on PATH: table widths are estimated from the text", stacklevel=1)
        assert max(_estimated_widths(page)) <= 1200
        return
    _assert_no_table_wider_than_the_page(browser, page, tmp_path)


def test_a_saved_store_renders_the_same_report(study, tmp_path):
    kept = tmp_path / "kept"
    (kept / "report").mkdir(parents=True)
    saved = _run_report(study, "--format", "md", "--save-store", str(kept / "results.sqlite"))
    assert saved.exit_code == 0, saved.output
    for table in (study / "report").glob("*.csv"):
        shutil.copy(table, kept / "report" / table.name)
    again = _run_report(kept, "--format", "md")
    assert again.exit_code == 0, again.output
    assert (kept / "report" / "report.md").read_text() == (study / "report" / "report.md").read_text()
    refused = _run_report(study, "--format", "md", "--save-store", str(kept / "results.sqlite"))
    assert refused.exit_code != 0 and "exists" in refused.output


def test_the_saved_store_keeps_the_per_frame_rows_of_the_given_runs_only(study, tmp_path):
    with ResultsStore(study / "results.sqlite", read_only=True) as store:
        ids = [int(i) for i in store.settings()["id"]]
        store.save_for_report(tmp_path / "slim.sqlite", ids[:1])
        with pytest.raises(Exception, match="the store itself"):
            store.save_for_report(study / "other" / ".." / "results.sqlite", ids)
        full = {i: len(store.frames(i)) for i in ids}
        results, steps = store.results(), len(store.steps())
    assert not (tmp_path / "slim.sqlite-wal").exists()
    with ResultsStore(tmp_path / "slim.sqlite", read_only=True) as slim:
        assert {i: len(slim.frames(i)) for i in ids} == {i: (n if i == ids[0] else 0) for i, n in full.items()}
        assert set(slim.scores("SAE")["setting_id"]) == {ids[0]}
        assert slim.results() == results and len(slim.steps()) == steps
    assert (tmp_path / "slim.sqlite").stat().st_size < (study / "results.sqlite").stat().st_size


@given(st.text(max_size=40))
def test_a_timeline_file_name_holds_only_characters_every_file_system_and_link_accepts(label: str) -> None:
    from selforacle.report.markdown import timeline_file

    assert re.fullmatch(r"timeline-[A-Za-z0-9._+-]*\.png", timeline_file(label))


def test_a_generated_road_s_timeline_loses_its_colon_and_a_named_track_s_keeps_its_name() -> None:
    from selforacle.report.markdown import timeline_file

    assert timeline_file("epoch-road:2-fog") == "timeline-epoch-road-2-fog.png"
    assert timeline_file("dave2-lake-daynight+rain") == "timeline-dave2-lake-daynight+rain.png"
