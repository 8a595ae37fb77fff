"""DeepRoad cost: training and scoring frames/s, peak RSS of training, against SAE/VAE and the naive memory need.

Run: .venv/bin/python -m benchmarks.bench_deeproad [--train-224 150,300] [--train-120 3000] [--score-frames 200]
Memory-only run at 3,000 frames, 224x224 (VGG19 replaced by a stub; minutes instead of an hour):
     .venv/bin/python -m benchmarks.bench_deeproad --child memory 224 3000
VGG19 activations alone: .venv/bin/python -m benchmarks.bench_deeproad --child vgg-memory 224 8

Every measurement runs in its own child process, so each peak RSS (`resource.getrusage(RUSAGE_SELF).ru_maxrss`)
is that measurement's alone. Training frames are synthetic (`road_frames`), generated in chunks and prepared as
they are made, so memory holds only prepared frames (as `monitor train` does); a calibration split of 0.2 is
added on top of the `pca_frames` training frames. Stand-in weights (random VGG19): the cost is the same as with
ImageNet weights, the network is identical.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time

import numpy as np
import torch

from benchmarks.common import write_results
from selforacle.monitors import make
from selforacle.monitors.vgg import feature_dim
from selforacle.sim.synthetic import road_frames

SIZES = {"224": (224, 224), "120x90": (90, 120)}


def rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def prepared_frames(monitor, n: int, seed: int = 0) -> np.ndarray:
    """n prepared synthetic frames, generated 100 at a time (the raw 160x320 frames never all in memory)."""
    h, w, _ = monitor.preprocessing.shape
    out = np.empty((n, h, w, 3), dtype=np.uint8)
    for start in range(0, n, 100):
        chunk = road_frames(min(100, n - start), seed=seed + start)
        out[start:start + len(chunk)] = [monitor.preprocess(f) for f in chunk]
    return out


def child_train(size: str, n: int) -> dict:
    torch.set_num_threads(2)
    m = make("deeproad", standin="random-vgg19", input_size=size, pca_frames=n, calibration_split=0.2)
    frames = prepared_frames(m, int(round(n / 0.8)))
    before = rss_mb()
    t = time.perf_counter()
    m.fit(frames)
    seconds = time.perf_counter() - t
    forwards = 2 * n + m.training_["calibration_frames"]
    return {"size": size, "n": n, "frames": len(frames), "seconds": seconds, "forwards": forwards,
            "vgg_fps": forwards / seconds, "rss_before_fit_mb": before, "peak_rss_mb": rss_mb(),
            "frames_mb": frames.nbytes / 2**20, "pca_seconds": m.training_["pca_seconds"],
            "projection_seconds": m.training_["projection_seconds"], "k": m.k_,
            "explained": m.training_["explained_variance_ratio"]}


class StubFeatures(torch.nn.Module):
    """Stands in for VGG19 in the memory-only run: random features of the right length, at no compute cost."""

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.dim = dim

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        gen = torch.Generator().manual_seed(int(x[:, 0, 0, 0].sum()))
        return torch.rand(len(x), self.dim, generator=gen)


def child_memory(size: str, n: int) -> dict:
    """Peak RSS of the whole fit at n pca_frames with VGG19 replaced by a stub (the VGG19 cost is measured apart).

    Everything else runs as in a real fit: the prepared frames, the streaming PCA on full-length feature vectors,
    the projection pass, the calibration scoring and the index.
    """
    import selforacle.monitors.deeproad as deeproad

    torch.set_num_threads(2)
    m = make("deeproad", standin="random-vgg19", input_size=size, pca_frames=n, calibration_split=0.2)
    real_build = deeproad.DeepRoad._build_extractor

    def build(self):
        source = real_build(self)
        self.extractor_ = StubFeatures(feature_dim(self.height, self.width))
        return source

    deeproad.DeepRoad._build_extractor = build
    frames = np.random.default_rng(0).integers(0, 256, (int(round(n / 0.8)), m.height, m.width, 3), dtype=np.uint8)
    before = rss_mb()
    t = time.perf_counter()
    m.fit(frames)
    return {"size": size, "n": n, "frames": len(frames), "seconds": time.perf_counter() - t,
            "rss_before_fit_mb": before, "peak_rss_mb": rss_mb(), "frames_mb": frames.nbytes / 2**20}


def child_vgg_memory(size: str, batch: int) -> dict:
    """Peak RSS added by one VGG19 forward pass of `batch` frames (its activations)."""
    torch.set_num_threads(2)
    from selforacle.monitors.deeproad import parse_input_size
    from selforacle.monitors.vgg import VGG19Features

    h, w = parse_input_size(size)
    net = VGG19Features().init_random(0).eval()
    x = torch.randint(0, 256, (batch, h, w, 3), dtype=torch.uint8)
    before = rss_mb()
    net(x)
    net(x)
    return {"size": size, "batch": batch, "rss_before_mb": before, "peak_rss_mb": rss_mb(),
            "added_mb": rss_mb() - before}


def child_score(kind: str, size: str | None, n: int) -> dict:
    torch.set_num_threads(2)
    if kind == "deeproad":
        m = make("deeproad", standin="random-vgg19", input_size=size, pca_frames=40, pca_batch=20)
        m.fit(prepared_frames(m, 50, seed=10_000))
        train_fps = None
    else:
        m = make(kind, calibration_split=0.2)  # default epochs
        train = prepared_frames(m, 1000, seed=10_000)
        t = time.perf_counter()
        m.fit(train)
        train_fps = m.training_["training_frames"] / (time.perf_counter() - t)  # training frames per second
    frames = prepared_frames(m, n, seed=20_000)
    m.score(frames[:8])  # warm-up
    t = time.perf_counter()
    m.score(frames)
    return {"kind": kind, "size": size, "n": n, "score_fps": n / (time.perf_counter() - t),
            "train_fps": train_fps, "epochs": m.epochs, "peak_rss_mb": rss_mb()}


def run_child(args: list[str]) -> dict:
    out = subprocess.run([sys.executable, "-m", "benchmarks.bench_deeproad", "--child", *args],
                         check=True, capture_output=True, text=True)
    result = json.loads(out.stdout.strip().splitlines()[-1])
    print(result, flush=True)
    return result


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--train-224", default="150,300", help="pca_frames values to train at 224x224")
    parser.add_argument("--train-120", default="3000", help="pca_frames values to train at 120x90")
    parser.add_argument("--score-frames", type=int, default=200)
    parser.add_argument("--child", nargs="+", default=None, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        what, *rest = args.child
        if what == "vgg-memory":
            result = child_vgg_memory(rest[0], int(rest[1]))
        elif what == "memory":
            result = child_memory(rest[0], int(rest[1]))
        elif what == "train":
            result = child_train(rest[0], int(rest[1]))
        else:
            result = child_score(rest[0], None if rest[1] == "-" else rest[1], int(rest[2]))
        print(json.dumps(result))
        return
    command = "python -m benchmarks.bench_deeproad " + " ".join(sys.argv[1:])
    jobs = [["score", kind, "-", str(args.score_frames)] for kind in ("sae", "vae")]
    jobs += [["score", "deeproad", size, str(args.score_frames)] for size in SIZES]
    jobs += [["train", "224", n] for n in args.train_224.split(",") if n]
    jobs += [["train", "120x90", n] for n in args.train_120.split(",") if n]
    scores: list[dict] = []
    trains: list[dict] = []
    for job in jobs:  # results are rewritten after every measurement, so a long run leaves what it finished
        (scores if job[0] == "score" else trains).append(run_child(job))
        if len(scores) >= 2:
            write_results("deeproad", "DeepRoad cost and memory", command,
                          report(scores, trains, args.score_frames, len(trains) + len(scores) < len(jobs)))


def report(scores: list[dict], trains: list[dict], n_score: int, partial: bool = False) -> str:
    by = {(s["kind"], s["size"]): s for s in scores}
    sae, vae = by[("sae", None)], by[("vae", None)]
    lines = ["(PARTIAL: the run is still going or was stopped; rows below are the measurements it finished.)", ""] \
        if partial else []
    lines += ["## Scoring (batched, 2 threads, stride 1; stride N divides the DeepRoad cost by N)", "",
             f"{n_score} synthetic frames per kind.", "",
             "| monitor | input | frames/s | ms/frame | x SAE | x VAE |", "|---|---|---|---|---|---|"]
    for s in scores:
        name = "DeepRoad (stand-in weights)" if s["kind"] == "deeproad" else s["kind"].upper()
        size = s["size"] or "80x160 crop"
        lines.append(f"| {name} | {size} | {s['score_fps']:.1f} | {1e3 / s['score_fps']:.1f} | "
                     f"{sae['score_fps'] / s['score_fps']:.0f} | {vae['score_fps'] / s['score_fps']:.0f} |")
    lines += ["", f"Training on 1,000 frames (800 trained on, {sae['epochs']} epochs): SAE {800 / sae['train_fps']:.0f} s, "
                  f"VAE {800 / vae['train_fps']:.0f} s of wall time.", "",
              "## Training (2 threads; pca_frames sampled frames + 25% calibration frames)", "",
              "VGG19 forwards = 2 x pca_frames (PCA pass, then the 3-D reference points) + calibration frames.", "",
              "| input | pca_frames | k | seconds | VGG forwards/s | prepared frames MB | RSS before fit MB | "
              "peak RSS MB |", "|---|---|---|---|---|---|---|---|"]
    for t in trains:
        lines.append(f"| {t['size']} | {t['n']} | {t['k']} | {t['seconds']:.0f} | {t['vgg_fps']:.1f} | "
                     f"{t['frames_mb']:.0f} | {t['rss_before_fit_mb']:.0f} | {t['peak_rss_mb']:.0f} |")
    lines += ["", "## Naive feature matrix (all pca_frames feature vectors in memory, float32)", ""]
    for size, (h, w) in SIZES.items():
        d = feature_dim(h, w)
        lines.append(f"- {size}: {d:,} values per frame; 3,000 frames x {d:,} x 4 B = {3000 * d * 4 / 1e9:.2f} GB")
    return "\n".join(lines)


if __name__ == "__main__":
    main()
