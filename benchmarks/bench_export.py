"""Online per-frame latency on one core: torch against onnxruntime, for the SAE monitor and the DAVE-2 model.

    .venv/bin/python -m benchmarks.bench_export [--frames 300] [--rounds 5]

Batch of one frame (the online oracle's and the driver's case), torch.set_num_threads(1) and onnxruntime with one
intra-op thread. The two runtimes alternate in `rounds` blocks so that a change of machine load hits both. Rows:
the SAE's whole scoring step from a prepared uint8 frame (torch: `monitor.score`; onnxruntime: `OnnxErrors`), and
the DAVE-2 network alone on a 66x200 YUV input. Writes benchmarks/results-export.md.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from benchmarks.common import write_results  # noqa: E402


def timed(fn, n: int) -> tuple[list[float], list[float]]:
    """Wall and process-CPU milliseconds of n calls (CPU time is what load from other jobs does not inflate)."""
    wall, cpu = [], []
    for _ in range(n):
        t, c = time.perf_counter(), time.process_time()
        fn()
        cpu.append((time.process_time() - c) * 1e3)
        wall.append((time.perf_counter() - t) * 1e3)
    return wall, cpu


def compare(name: str, torch_fn, ort_fn, frames: int, rounds: int) -> tuple[str, float, float, float, float]:
    """(name, torch wall, torch CPU, onnxruntime wall, onnxruntime CPU): medians in ms."""
    for fn in (torch_fn, ort_fn):
        timed(fn, 20)  # warm-up
    samples: dict[str, tuple[list[float], list[float]]] = {"torch": ([], []), "ort": ([], [])}
    for _ in range(rounds):
        for key, fn in (("torch", torch_fn), ("ort", ort_fn)):
            wall, cpu = timed(fn, max(1, frames // rounds))
            samples[key][0].extend(wall)
            samples[key][1].extend(cpu)
    med = {k: (statistics.median(w), statistics.median(c)) for k, (w, c) in samples.items()}
    row = (name, *med["torch"], *med["ort"])
    print(f"{name}: torch {row[1]:.3f} ms wall, {row[2]:.3f} ms CPU; onnxruntime {row[3]:.3f} ms wall, "
          f"{row[4]:.3f} ms CPU")
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=300)
    parser.add_argument("--rounds", type=int, default=5)
    args = parser.parse_args()
    import onnxruntime as ort

    from selforacle.monitors import make
    from selforacle.monitors.export import OnnxErrors, export_monitor, export_onnx
    from selforacle.sdc.agent import load_agent
    from selforacle.sdc.models import build_model
    from selforacle.sdc.weights import default_weights_path
    from selforacle.sim.synthetic import road_frames

    torch.set_num_threads(1)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        sae = make("sae", epochs=1)
        prepared = np.stack([sae.preprocess(f) for f in road_frames(60, seed=0)])
        sae.fit(prepared)
        export_monitor(sae, Path(tmp) / "sae.onnx", "onnx")
        onnx_sae = OnnxErrors(Path(tmp) / "sae.onnx", threads=1)
        one = prepared[:1]
        assert np.allclose(onnx_sae(one), sae.score(one), rtol=1e-4)
        rows.append(compare("SAE score, one prepared frame", lambda: sae.score(one), lambda: onnx_sae(one),
                            args.frames, args.rounds))

        shipped = default_weights_path("dave2").is_file()
        model = load_agent("dave2").model if shipped else build_model("dave2").eval()
        x = torch.rand(1, 3, 66, 200) * 255
        export_onnx(model, x, Path(tmp) / "dave2.onnx", input_name="yuv", output_name="steering")
        options = ort.SessionOptions()
        options.intra_op_num_threads, options.inter_op_num_threads = 1, 1
        session = ort.InferenceSession(str(Path(tmp) / "dave2.onnx"), options, providers=["CPUExecutionProvider"])
        xn = x.numpy()
        with torch.inference_mode():
            assert np.allclose(session.run(None, {"yuv": xn})[0].ravel(), model(x).numpy().ravel(), atol=1e-4)

        def dave2_torch() -> None:
            with torch.inference_mode():
                model(x)

        rows.append(compare("DAVE-2 network, one 66x200 frame", dave2_torch, lambda: session.run(None, {"yuv": xn}),
                            args.frames, args.rounds))
    load = os.getloadavg()[0]
    lines = [f"{args.frames} frames per runtime in {args.rounds} alternating blocks; 1-minute load average at the "
             f"end {load:.1f} (the machine is shared: compare the two columns of a row, not rows across runs). "
             f"onnxruntime {ort.__version__}, one intra-op thread; torch.set_num_threads(1). DAVE-2: "
             f"{'the shipped weights' if shipped else 'untrained weights (no shipped file)'}.", "",
             "Medians per frame; CPU = process CPU time of the call (robust to other jobs' load), wall = elapsed.", "",
             "| step | torch CPU | onnxruntime CPU | speed-up (CPU) | torch wall | onnxruntime wall |",
             "|---|---|---|---|---|---|"]
    for name, tw, tc, ow, oc in rows:
        lines.append(f"| {name} | {tc:.3f} ms | {oc:.3f} ms | {tc / oc:.2f}x | {tw:.3f} ms | {ow:.3f} ms |")
    print(write_results("export", "Online per-frame latency: torch vs onnxruntime (one core)",
                        "python -m benchmarks.bench_export " + " ".join(sys.argv[1:]), "\n".join(lines)))


if __name__ == "__main__":
    main()
