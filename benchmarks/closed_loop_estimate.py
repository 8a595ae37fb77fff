"""Where the estimated safety gain of handing over parts from the driven one, measured on a finished study folder.

    PYTHONPATH=src .venv/bin/python -m benchmarks.closed_loop_estimate --study DIR [--kinds forecaster,...]

The estimate (`selforacle.evaluation.safety_cost`) assumes that a run goes on as in the open loop. Until its first
alarm episode, a driven run is its open-loop run (same seed, same frames, same alarms), so the misbehaviours
before it are the same in both; every misbehaviour the estimate counts as prevented lies after it. From there the
driving model slows for the takeover time, then the fallback drives, and the car is elsewhere than in the open
loop. Per driven 'handover' point (kind, epsilon) over its unexpected-condition runs, this splits the open-loop
misbehaviours from each run's first episode into those the estimate prevents and those it leaves, beside the
misbehaviours the driven run has there (during a handover, and while the driving model drives). Read only; writes benchmarks/results-closed-loop-estimate.md.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from benchmarks.common import write_results  # noqa: E402
from selforacle.alarms import alarms, episode_spans  # noqa: E402
from selforacle.data.recordings import read_log  # noqa: E402
from selforacle.errors import DataError  # noqa: E402
from selforacle.evaluation.closed_loop_results import results as closed_loop_rows  # noqa: E402
from selforacle.evaluation.safety_cost import run_handover, study_truth  # noqa: E402
from selforacle.evaluation.store import ResultsStore  # noqa: E402
from selforacle.healing import takeover_frames  # noqa: E402
from selforacle.labels import episodes  # noqa: E402
from selforacle.restarts import filtered  # noqa: E402
from selforacle.study.closed_loop import run_dir  # noqa: E402

COLUMNS = ("kind", "epsilon", "models", "runs", "open", "before", "driven before", "after", "estimate prevents",
           "estimate leaves: too late", "estimate leaves: no episode", "driven after", "of them slowing",
           "of them handed over", "of them driving", "estimated gain", "driven gain")
COUNTS = COLUMNS[3:15]


def first_episode(healing: np.ndarray) -> int:
    """The first frame of a driven run's first alarm episode, from its per-frame healing flags (the run's length
    when it has none)."""
    frames = np.flatnonzero(healing)
    return int(frames[0]) if len(frames) else len(healing)


def flags(log: pd.DataFrame, column: str) -> np.ndarray:
    return pd.to_numeric(log[column], errors="coerce").fillna(0).to_numpy() > 0


def starts(misbehaviour: np.ndarray) -> np.ndarray:
    """The first frame of each misbehaviour (a maximal run of misbehaviour frames)."""
    return np.asarray(episodes(np.asarray(misbehaviour, dtype=bool))[0], dtype=int)


def open_split(loss: np.ndarray, misbehaviour: np.ndarray, *, filter_k: int, theta: float, healing: int,
               takeover: int) -> tuple[int, int, int]:
    """The estimate on one open-loop run (`safety_cost.run_handover`): misbehaviours prevented, those inside an
    episode begun less than the takeover time before them (too late), and those outside every episode."""
    alarm = alarms(filtered(loss, filter_k, misbehaviour[:len(loss)]), theta)
    flags_ = misbehaviour[:len(alarm)]
    prevented = run_handover(alarm, flags_, healing_frames=healing, takeover=takeover).prevented
    first, last = episode_spans(alarm, healing)
    at = starts(flags_)
    inside = sum(bool(((first <= t) & (last >= t)).any()) for t in at)
    return prevented, inside - prevented, len(at) - inside


@dataclass(frozen=True)
class StudyView:
    """What every point's split reads of the study, loaded once: its stored results, settings, open-loop truth
    per setting and driven closed-loop runs."""

    folder: Path
    store: ResultsStore
    results: dict
    settings: pd.DataFrame
    truth: dict
    driven: pd.DataFrame

    @classmethod
    def load(cls, folder: Path, store: ResultsStore, action: str) -> StudyView:
        return cls(folder, store, store.results() or {}, store.settings(), study_truth(store),
                   closed_loop_rows(store, actions=[action]))


def point_rows(view: StudyView, kind: str, epsilon: float, action: str) -> dict[str, object]:
    """The split of one driven point over its unexpected-condition runs."""
    infos = {m["kind"]: m for m in view.results.get("monitors", [])}
    if kind not in infos:
        raise DataError(f"{view.folder}: no stored monitor of kind {kind!r} (it has {', '.join(infos)})")
    info, labelling = infos[kind], view.results["labelling"]
    theta = {float(e): float(t) for e, t in info["thetas"].items()}[float(epsilon)]
    takeover_s = float(view.results.get("takeover_s") or 1.5)
    driven = view.driven[(view.driven["kind"] == kind) & np.isclose(view.driven["epsilon"].astype(float), epsilon)
                         & (view.driven["condition"] != "nominal")]
    scores = view.store.scores(info["name"])
    totals = dict.fromkeys(COUNTS, 0)
    for row in driven.itertuples(index=False):
        sid = view.store.setting_id(row.model, row.track, row.condition, row.direction)
        truth = view.truth[sid]
        recording = view.settings.loc[view.settings["id"] == sid, "info"].iloc[0]["recording"]
        log = read_log(run_dir(view.folder, action, kind, epsilon, Path(recording).name))
        healing, fallback = flags(log, "healing"), flags(log, "fallback")
        d = first_episode(healing)
        open_starts, driven_starts = starts(truth.misbehaviour), starts(log["misbehaviour"].to_numpy())
        loss = scores[scores["setting_id"] == sid].sort_values("frame")["loss"].to_numpy(dtype=np.float64)
        prevented, late, missed = open_split(loss, truth.misbehaviour, filter_k=int(info["filter_k"]), theta=theta,
                                             healing=int(labelling["healing"]),
                                             takeover=takeover_frames(takeover_s, truth.fps))
        after = driven_starts[driven_starts >= d]
        before = int((open_starts < d).sum())
        part = {"runs": 1, "open": len(open_starts), "before": before,
                "driven before": int((driven_starts < d).sum()), "after": len(open_starts) - before,
                "estimate prevents": prevented, "estimate leaves: too late": late,
                "estimate leaves: no episode": missed - before,
                "driven after": len(after), "of them slowing": int((healing[after] & ~fallback[after]).sum()),
                "of them handed over": int(fallback[after].sum()), "of them driving": int((~healing[after]).sum())}
        for key, value in part.items():
            totals[key] += value
    models = ",".join(sorted(set(driven["model"].astype(str))))
    left = totals["before"] + totals["estimate leaves: too late"] + totals["estimate leaves: no episode"]
    gain = (lambda n: 1 - n / totals["open"]) if totals["open"] else (lambda n: float("nan"))
    return {"kind": kind, "epsilon": epsilon, "models": models, **totals, "estimated gain": gain(left),
            "driven gain": gain(totals["driven before"] + totals["driven after"])}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--study", type=Path, required=True)
    p.add_argument("--kinds", default=None, help="driven kinds to split (default: every driven monitor kind)")
    p.add_argument("--action", default="handover", help="the closed loop's stored action label")
    args = p.parse_args(argv)
    study = args.study.resolve()
    view = StudyView.load(study, ResultsStore(study / "results.sqlite", read_only=True), args.action)
    infos = {m["kind"] for m in view.results.get("monitors", [])}
    points = view.driven[view.driven["kind"].isin(infos)][["kind", "epsilon"]].drop_duplicates()
    if args.kinds:
        points = points[points["kind"].isin(args.kinds.split(","))]
    if points.empty:
        raise SystemExit(f"{study}: no driven '{args.action}' point of a stored monitor")
    rows = [point_rows(view, str(k), float(e), args.action) for k, e in points.itertuples(index=False)]
    table = pd.DataFrame(rows, columns=list(COLUMNS))
    fmt = {c: (lambda v: f"{v:.0%}") for c in ("estimated gain", "driven gain")}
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
    command = f"PYTHONPATH=src .venv/bin/python -m benchmarks.closed_loop_estimate --study {args.study}" \
              + (f" --kinds {args.kinds}" if args.kinds else "")
    print(f"wrote {write_results('closed-loop-estimate', 'Estimated against driven safety gain', command, body)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
