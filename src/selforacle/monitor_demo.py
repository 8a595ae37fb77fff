"""The monitor demo on frames the project makes itself: train an SAE on nominal synthetic roads, then stream
frames through the online oracle while night falls gradually, and plot error, score, threshold and alarms.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from selforacle.fileio import replacing
from selforacle.monitors import make
from selforacle.oracle import OnlineOracle
from selforacle.sim.synthetic import darken, road_frames


def nightfall(frames: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Nominal for the first third, then brightness falling linearly to 30% (night)."""
    n = len(frames)
    intensity = np.clip((np.arange(n) - n / 3) / (n * 2 / 3), 0, 1)
    out = np.stack([darken(f[None], 1 - 0.7 * a)[0] for f, a in zip(frames, intensity, strict=True)])
    return out, intensity


def run_monitor_demo(out_dir: str | Path, *, train_frames: int = 400, stream_frames: int = 240,
                     epochs: int = 20, seed: int = 0) -> dict[str, object]:
    """Train, stream, plot; return a summary with the paths written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    monitor = make("sae", epochs=epochs, seed=seed)
    frames = road_frames(train_frames + stream_frames, seed=seed + 1)  # one drive: train on its start
    train = np.stack([monitor.preprocess(f) for f in frames[:train_frames]])
    monitor.fit(train, progress=True)
    monitor_path = out / "sae-demo.pt"
    monitor.save(monitor_path)
    stream, intensity = nightfall(frames[train_frames:])
    healing_at: list[int] = []
    oracle = OnlineOracle(monitor, epsilon=0.05, on_alarm=lambda step: healing_at.append(len(steps)))
    steps = []
    for frame in stream:
        steps.append(oracle.step(frame))
    loss = np.array([s.loss for s in steps], dtype=float)
    score = np.array([np.nan if s.score is None else s.score for s in steps])
    first_alarm = next((i for i, s in enumerate(steps) if s.alarm), None)

    fig, (ax, ax2) = plt.subplots(2, 1, figsize=(9, 5), sharex=True, height_ratios=[3, 1])
    ax.plot(loss, lw=0.8, alpha=0.5, label="reconstruction error")
    ax.plot(score, lw=1.5, label=f"filtered score (k={oracle.filter.k})")
    ax.axhline(oracle.theta, color="r", ls="--", label="threshold, epsilon=0.05")
    ax.axhline(oracle.warning_theta, color="orange", ls=":", label="warning, epsilon=0.5")
    for n, i in enumerate(healing_at):
        ax.axvline(i - 1, color="k", lw=2, alpha=0.6, label="self-healing triggered" if n == 0 else None)
    ax.set_ylabel("error")
    ax.legend(fontsize=8, loc="upper left")
    ax.set_title("SelfOracle monitor demo: SAE while night falls")
    ax2.plot(intensity, color="grey")
    ax2.set_ylabel("night")
    ax2.set_xlabel("frame")
    fig.tight_layout()
    plot = out / "monitor-demo.png"
    with replacing(plot, ".png") as tmp:
        fig.savefig(tmp, dpi=100)
    plt.close(fig)
    return {"monitor": monitor_path, "plot": plot, "theta": oracle.theta, "first_alarm_frame": first_alarm,
            "condition_starts": int(stream_frames / 3), "alarm_episodes": oracle.episodes,
            "nominal_alarm_rate": float(np.mean([s.alarm for s in steps[: stream_frames // 3]]))}
