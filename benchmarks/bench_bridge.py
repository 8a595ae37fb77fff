"""Bridge benchmark: round trip per frame seen by a socket.io 4.x client, the server's own time, malformed floods.

    python benchmarks/bench_bridge.py [--frames 300] [--repeats 3] [--malformed 1000] [--threads 1]

Each case starts a drive server in a child process (127.0.0.1, a free port), connects one `UdacityClient`
(websocket, like the simulator), sends pre-encoded telemetry packets (160x320 JPEG frames rendered by the
embedded simulator) one at a time and waits for each reply. Round trip = emit -> reply received; server time =
decode + driving model + monitor + reply encoding, from the server's `stats` event. Cases: a trivial server
(decode only, constant agent), DAVE-2, DAVE-2 + SAE, DAVE-2 + SAE + recording; then 1,000 malformed packets in a
row followed by a good one. The cases run `--repeats` times, interleaved. DAVE-2 uses the default weights when they exist (else a 1-epoch model: the latency
does not depend on the weights); the SAE is trained for 1 epoch (the full architecture, 38400-64-38400).
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from benchmarks.common import write_results  # noqa: E402

CHILD_TRIVIAL = "--child-trivial"


def trivial_child(argv: list[str]) -> None:
    """A server whose agent is a constant (decode + protocol only): the floor for the round trip."""
    import logging

    from selforacle.bridge.server import Bridge, serve

    logging.basicConfig(level=logging.WARNING)
    port = int(argv[argv.index("--port") + 1]) if "--port" in argv else 0

    def ready(host: str, bound: int) -> None:
        print(f"listening on http://{host}:{bound}", flush=True)

    with contextlib.suppress(KeyboardInterrupt):
        serve(Bridge(lambda frame, telemetry: (0.0, 0.1)), "127.0.0.1", port, on_ready=ready)


def sim_frames(n: int) -> list[np.ndarray]:
    """n centre frames of the expert driving lake (distinct images, like a real stream)."""
    from selforacle.sim import Simulator, make_agent

    out = []
    with Simulator("lake", "nominal", cameras=("center",)) as sim:
        frames, tel = sim.reset()
        expert = make_agent("expert", sim.track)
        for _ in range(n):
            out.append(frames["center"])
            frames, tel = sim.step(*expert(frames["center"], tel))
    return out


def models(root: Path) -> tuple[str, str, str]:
    """(dave2 spec, sae file, how dave2 was obtained)."""
    import torch

    from selforacle.monitors import make
    from selforacle.sdc.weights import default_weights_path
    from selforacle.sim.synthetic import road_frames, write_recording

    torch.set_num_threads(1)
    if default_weights_path("dave2").is_file():
        dave2, how = "dave2", "default weights"
    else:
        from selforacle.sdc.training import TrainingConfig, train_and_save

        write_recording(root / "train", road_frames(40, seed=1))
        train_and_save("dave2", [root / "train"], root / "dave2.pt",
                       TrainingConfig(epochs=1, batch_size=16, progress=False, threads=1, side_cameras=False))
        dave2, how = str(root / "dave2.pt"), "1-epoch model (no default weights yet)"
    sae = make("sae", epochs=1)
    sae.fit(np.stack([sae.preprocess(f) for f in road_frames(60, seed=2)]))
    sae.save(root / "sae.pt")
    return dave2, str(root / "sae.pt"), how


def ms(values: list[float]) -> str:
    v = sorted(1e3 * x for x in values)
    return (f"{statistics.fmean(v):.1f} | {v[len(v) // 2]:.1f} | {v[min(len(v) - 1, int(0.95 * len(v)))]:.1f} | "
            f"{v[0]:.1f}")


def run_case(args: list[str], packets: list[dict], warmup: int, command: list[str] | None = None) -> dict:
    from selforacle.bridge.client import UdacityClient
    from selforacle.bridge.process import ServerProcess

    with ServerProcess(args, command=command) as server, UdacityClient(server.url) as client:
        client.connect()
        for p in packets[:warmup]:
            client.request(p)
        base = client.server_stats()
        client.rtt_seconds.clear()
        for p in packets[warmup:]:
            event, _ = client.request(p)
            assert event == "steer"
        stats = client.server_stats()
        rtt = list(client.rtt_seconds)
    n = stats["frames"] - base["frames"]
    return {"rtt": rtt, "server_ms_mean": stats["server_ms_mean"], "cpu_ms_mean": stats["server_cpu_ms_mean"],
            "frames": n}


def malformed_flood(args: list[str], good: dict, n: int) -> dict:
    """n malformed packets in a row (cycling through 8 kinds), then a good one; checks every reply."""
    from selforacle.bridge.client import UdacityClient
    from selforacle.bridge.process import ServerProcess

    half = good["image"][: len(good["image"]) // 2]
    kinds = [{**good, "image": "%%%"}, {**good, "image": half}, {**good, "speed": "NaN"}, {**good, "throttle": "inf"},
             {"image": good["image"]}, {**good, "steering_angle": "left"}, "text", {**good, "image": 12}]
    safe = nan = 0
    with ServerProcess(args) as server, UdacityClient(server.url) as client:
        client.connect()
        start = time.perf_counter()
        for i in range(n):
            event, data = client.request(kinds[i % len(kinds)])
            values = [float(v) for v in data.values()]
            nan += sum(not math.isfinite(v) for v in values)
            safe += int(event == "steer" and float(data["steering_angle"]) == 0 and float(data["throttle"]) == 0)
        seconds = time.perf_counter() - start
        event, data = client.request(good)
        served = event == "steer" and float(data["throttle"]) != 0.0
        stats = client.server_stats()
        alive = server.returncode is None
    return {"n": n, "safe": safe, "nan": nan, "seconds": seconds, "served_after": served, "alive": alive,
            "counted": stats["malformed"]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=300)
    parser.add_argument("--warmup", type=int, default=20)
    parser.add_argument("--malformed", type=int, default=1000)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    from selforacle.bridge.client import sim_telemetry

    load_before = os.getloadavg()[0]
    frames = sim_frames(60)
    tel = {"steering": 0.0, "throttle": 0.3, "speed": 20.0, "brake": 0.0, "s": 10.0, "lap": 1, "crashed": 0,
           "obes": 0, "crashes": 0, "time_s": 1.0, "cte": 0.1, "intensity": 0.0, "daylight": 1.0, "track": "lake",
           "condition": "nominal", "direction": "normal"}
    pool = [sim_telemetry(f, tel) for f in frames]
    total = args.warmup + args.frames
    packets = [pool[i % len(pool)] for i in range(total)]
    rows, notes, repeat_rows = [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        dave2, sae, how = models(root)
        threads = ["--threads", str(args.threads), "--quiet"]
        cases = [
            ("trivial server (JPEG decode, constant agent)", [], [sys.executable, str(Path(__file__).resolve()),
                                                               CHILD_TRIVIAL]),
            ("DAVE-2", ["--agent", dave2, *threads], None),
            ("DAVE-2 + SAE", ["--agent", dave2, "--monitor", sae, *threads], None),
            ("DAVE-2 + SAE + --record", ["--agent", dave2, "--monitor", sae, "--record", str(root / "rec"),
                                         *threads], None),
        ]
        results: dict[str, list[dict]] = {name: [] for name, _, _ in cases}
        for r in range(args.repeats):  # cases interleaved, so a burst of other jobs hits them alike
            for name, case_args, command in cases:
                case_args = [f"{a}-{r}" if a == str(root / "rec") else a for a in case_args]  # a new folder each
                result = run_case(case_args, packets, args.warmup, command)
                result["load"] = os.getloadavg()[0]
                results[name].append(result)
                repeat_rows.append(f"| {r + 1} | {name} | {result['load']:.1f} | "
                                   f"{1e3 * statistics.fmean(result['rtt']):.1f} | "
                                   f"{1e3 * statistics.median(result['rtt']):.1f} | {result['cpu_ms_mean']:.1f} |")
                print(repeat_rows[-1], flush=True)
        for name, runs in results.items():
            rtt = [x for run in runs for x in run["rtt"]]
            rows.append(f"| {name} | {len(rtt)} | {ms(rtt)} | "
                        f"{statistics.fmean(run['server_ms_mean'] for run in runs):.1f} | "
                        f"{statistics.fmean(run['cpu_ms_mean'] for run in runs):.1f} |")
        flood = malformed_flood(["--agent", dave2, "--monitor", sae, *threads], pool[0], args.malformed)
        print(flood, flush=True)
    load_after = os.getloadavg()[0]
    notes.append(f"DAVE-2: {how}. SAE: 1 epoch on synthetic frames (same architecture as a trained one). Server "
                 f"`--threads {args.threads}`; {args.warmup} warm-up frames per case not counted.")
    load_note = ("**The CPU was shared with other jobs**, so these figures are upper bounds"
                 if max(load_before, load_after) > 2.5 else "No other job was running")
    body = f"""
Round trip per frame seen by the client (emit `telemetry` -> `steer` received) over python-socketio 4.6.1 /
python-engineio 3.13.2 (websocket), server on eventlet in a child process, one packet in flight at a time.
Server time = decode + model + monitor + reply encoding (the server's own clock, from its `stats` event): wall
time, and the CPU time of the handler thread for the same work (a figure that other jobs on the cores inflate
much less). With `--record` the row is written after the reply, outside both times and the round trip's critical
path (it still competes for the CPU).

{load_note} (2 cores; load average {load_before:.1f} before, {load_after:.1f} after this run). {notes[0]}

All repeats together ({args.repeats} x {args.frames} frames per case):

| case | frames | round trip mean (ms) | median | p95 | min | server wall time mean (ms) | server CPU time mean (ms) |
|---|---:|---:|---:|---:|---:|---:|---:|
{chr(10).join(rows)}

Each repeat (load average = 1-minute load when the case ended):

| repeat | case | load | round trip mean (ms) | median (ms) | server CPU time mean (ms) |
|---|---|---:|---:|---:|---:|
{chr(10).join(repeat_rows)}

Malformed flood: {flood['n']} malformed packets in a row (8 kinds in turn: bad base64, truncated JPEG, NaN speed,
infinite throttle, missing fields, text steering, not an object, non-string image): {flood['safe']} answered with
steering 0 / throttle 0, {flood['nan']} non-finite values sent, server counted {flood['counted']} malformed, took
{flood['seconds']:.2f} s ({1e3 * flood['seconds'] / flood['n']:.2f} ms each); the next good packet was
{'served' if flood['served_after'] else 'NOT served'} and the server was {'still running' if flood['alive'] else 'DEAD'}.
"""
    cmd = " ".join(["python benchmarks/bench_bridge.py", *sys.argv[1:]])
    print(write_results("bridge", "Bridge benchmark: socket.io round trip per frame", cmd, body))


if __name__ == "__main__":
    if CHILD_TRIVIAL in sys.argv:
        trivial_child(sys.argv)
    else:
        main()
