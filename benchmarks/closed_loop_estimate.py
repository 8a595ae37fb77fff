"""Where the estimated safety gain of handing over parts from the driven one, measured on a finished study folder.

    PYTHONPATH=src .venv/bin/python -m benchmarks.closed_loop_estimate --study DIR [--kinds forecaster,...]

The split is `selforacle.evaluation.estimate_split`'s, which the study's report also shows; this runs it on a
folder whose closed-loop runs were stored before the closed loop kept each run's counts, reading those from the
driven runs' logs. Read only; writes benchmarks/results-closed-loop-estimate.md."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from benchmarks.common import write_results  # noqa: E402
from selforacle.data.recordings import read_log  # noqa: E402
from selforacle.errors import DataError  # noqa: E402
from selforacle.evaluation.closed_loop_results import results as closed_loop_rows  # noqa: E402
from selforacle.evaluation.estimate_split import driven_counts, estimate_split  # noqa: E402
from selforacle.evaluation.safety_cost import study_truth  # noqa: E402
from selforacle.evaluation.store import ResultsStore  # noqa: E402
from selforacle.healing import TAKEOVER_S  # noqa: E402
from selforacle.study.closed_loop import run_dir  # noqa: E402

COLUMNS = ("monitor", "epsilon", "runs", "open", "before", "driven_before", "after", "estimate_prevents",
           "estimate_too_late", "estimate_no_episode", "driven_after", "driven_after_slowing",
           "driven_after_handed_over", "driven_after_driving", "estimated_gain", "driven_gain")


def with_driven_counts(folder: Path, driven: pd.DataFrame, action: str, runs: dict[tuple, str]) -> pd.DataFrame:
    """The driven runs with their `driven_counts`, read from each run's log where the store lacks them (runs
    stored before the closed loop kept them); `runs` names each setting's recording."""
    rows = []
    for r in driven.to_dict("records"):
        if r.get("first_episode") is None or pd.isna(r.get("first_episode")):
            name = runs[(r["model"], r["track"], r["condition"], r["direction"])]
            r = {**r, **driven_counts(read_log(run_dir(folder, action, r["kind"], float(r["epsilon"]), name)))}
        rows.append(r)
    return pd.DataFrame(rows, columns=list(driven.columns))


def split_table(folder: Path, store: ResultsStore, action: str, kinds: list[str] | None) -> pd.DataFrame:
    """`estimate_split` of every driven point of the folder (or of `kinds`)."""
    results = store.results() or {}
    labelling = results["labelling"]
    infos = {m["kind"]: m for m in results.get("monitors", [])}
    driven = closed_loop_rows(store, actions=[action])
    driven = driven[driven["kind"].isin(kinds)] if kinds else driven
    if driven.empty:
        raise DataError(f"{folder}: no driven '{action}' point" + (f" of {', '.join(kinds)}" if kinds else ""))
    monitors = {k: (m["name"], int(m["filter_k"]), {float(e): float(t) for e, t in m["thetas"].items()})
                for k, m in infos.items() if k in set(driven["kind"])}
    settings = store.settings()
    keys = list(settings[["model", "track", "condition", "run"]].itertuples(index=False, name=None))
    ids = dict(zip(keys, settings["id"].astype(int), strict=True))
    runs = {k: Path(info["recording"]).name for k, info in zip(keys, settings["info"], strict=True)}
    scores = {k: store.scores(name) for k, (name, _, _) in monitors.items()}
    driven = with_driven_counts(folder, driven, action, runs)
    return estimate_split(scores, monitors, study_truth(store), driven, ids,
                          healing_frames=int(labelling["healing"]), window=int(labelling["window"]),
                          reaction=int(labelling["reaction"]),
                          takeover_s=float(results.get("takeover_s") or TAKEOVER_S))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--study", type=Path, required=True)
    p.add_argument("--kinds", default=None, help="driven kinds to split (default: every driven monitor kind)")
    p.add_argument("--action", default="handover", help="the closed loop's stored action label")
    args = p.parse_args(argv)
    study = args.study.resolve()
    store = ResultsStore(study / "results.sqlite", read_only=True)
    table = split_table(study, store, args.action, args.kinds.split(",") if args.kinds else None)[list(COLUMNS)]
    fmt = {c: (lambda v: f"{v:.0%}") for c in ("estimated_gain", "driven_gain")}
    lines = ["| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    for r in table.to_dict("records"):
        lines.append("| " + " | ".join(fmt[c](r[c]) if c in fmt else str(r[c]) for c in COLUMNS) + " |")
    body = (f"Study folder `{args.study.name}`; unexpected-condition runs of each driven '{args.action}' point. "
            "*before* / *after*: open-loop misbehaviours before / from the run's first alarm episode; *driven "
            "before* must equal *before* (the runs are the same until then). The estimate leaves a misbehaviour *too "
            "late* (inside an episode begun less than the takeover time before it) or with *no episode* around "
            "it. The driven run's misbehaviours from its first episode: while the driving model *slows* for the "
            "takeover, *handed over* to the fallback, or *driving* outside an episode. The estimate's gain is 1 - "
            "(before + estimate leaves) / open, the driven gain 1 - (driven before + driven after) / open.\n\n"
            + "\n".join(lines))
    print(body)
    command = f"PYTHONPATH=src .venv/bin/python -m benchmarks.closed_loop_estimate --study {args.study.name}" \
              + (f" --kinds {args.kinds}" if args.kinds else "")
    print(f"wrote {write_results('closed-loop-estimate', 'Estimated against driven safety gain', command, body)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
