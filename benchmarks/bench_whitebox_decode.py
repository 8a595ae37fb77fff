"""What reading only the frames a white-box kind scores saves, on a finished study's recordings.

    .venv/bin/python -m benchmarks.bench_whitebox_decode --study DIR [--runs 3] [--kinds ensemble,attention,mcdropout]

The study scores a run by decoding and preparing the frames a monitor's `score_mask` selects and calling
`score_rows` (`study.orchestrator.score_run`). A white-box kind's mask is the scored frames and their
predecessors, not every frame. For each white-box monitor file of the study (the model that drove
each run), this times both ways on the first `--runs` grid recordings, one thread, and checks that the scores
agree. Writes benchmarks/results-whitebox-decode.md.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from benchmarks.common import publish  # noqa: E402

HEAD = ("monitor file", "runs", "frames", "frames read", "all frames s", "frames read s", "speed-up",
        "max abs difference")


def timed_scores(monitor, recording, mask: np.ndarray) -> tuple[np.ndarray, float]:
    from selforacle.data.recordings import load_frames_shared

    groups = np.zeros(len(recording), dtype=np.int64)
    started = time.perf_counter()
    batch, rows = load_frames_shared(recording, {"m": (monitor.preprocess, mask)}, workers=1)["m"]
    scores = monitor.score_rows(batch, rows, groups) if not mask.all() else monitor.score(batch, groups)
    return scores, time.perf_counter() - started


def main(argv: list[str] | None = None) -> None:
    from selforacle.data.recordings import read_recording
    from selforacle.monitors import load_monitor

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--study", type=Path, required=True, help="A finished study folder with white-box monitors.")
    ap.add_argument("--runs", type=int, default=3, help="Grid recordings per monitor file (its model's first).")
    ap.add_argument("--kinds", default="ensemble", help="White-box kinds (comma-separated).")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    rows = []
    for kind in args.kinds.split(","):
        for path in sorted((args.study / "monitors").glob(f"{kind}-*.pt")):
            model = path.stem.rsplit("-", 1)[1]
            if kind == "attention" and "derivative" in path.stem:
                continue
            monitor = load_monitor(path)
            recordings = sorted((args.study / "grid" / "recordings").glob(f"{model}-*"))[: args.runs]
            frames = read = 0
            all_s = read_s = 0.0
            worst = 0.0
            for folder in recordings:
                rec = read_recording(folder)
                groups = np.zeros(len(rec), dtype=np.int64)
                mask = monitor.score_mask(groups)
                expected, s_all = timed_scores(monitor, rec, np.ones(len(rec), dtype=bool))
                got, s_read = timed_scores(monitor, rec, mask)
                both = np.isfinite(expected) & np.isfinite(got)
                if not np.array_equal(np.isfinite(expected), np.isfinite(got)):
                    raise SystemExit(f"{path.name} {folder.name}: the two ways score different frames")
                worst = max(worst, float(np.abs(expected[both] - got[both]).max(initial=0.0)))
                frames, read, all_s, read_s = frames + len(rec), read + int(mask.sum()), all_s + s_all, read_s + s_read
            rows.append((path.name, str(len(recordings)), f"{frames:,}", f"{read:,}", f"{all_s:.1f}", f"{read_s:.1f}",
                         f"{all_s / read_s:.1f}x", f"{worst:.1e}"))
            print(rows[-1], flush=True)
    publish("whitebox-decode", "White-box kinds: decoding only the frames they read",
            f"python -m benchmarks.bench_whitebox_decode --study {args.study} --runs {args.runs} --kinds {args.kinds}",
            "Decoding, preparing and scoring a run's frames with a white-box monitor file of the study, one thread: "
            "every frame against only `score_mask`'s frames (`score_rows`). Seconds summed "
            "over the runs; the scores are compared frame by frame.", HEAD, rows)

if __name__ == "__main__":
    main()
