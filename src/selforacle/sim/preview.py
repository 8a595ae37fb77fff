"""Contact sheets of a condition across one intensity cycle, so a person can look at what the models see; under a
stressor, whose frames look nominal, a plot of the stressor over the cycle goes below them."""

from __future__ import annotations

import io
import os
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

from selforacle.data.recordings import atomic_write_bytes
from selforacle.sim.agent_specs import make_agent
from selforacle.sim.conditions import environment_at, is_stressor
from selforacle.sim.simulator import Simulator


def contact_sheet(track: str, condition: str, *, shots: int = 8, columns: int = 4, scale: float = 0.5,
                  period_s: float = 60.0, seed: int = 0, direction: str = "normal") -> Image.Image:
    """Frames of the centre camera at `shots` evenly spaced instants of one period, labelled, in a grid.

    The expert drives the whole period (so the views change along the track); only the shown frames are rendered.
    """
    sim = Simulator(track, condition, direction, seed=seed, cameras=("center",), render=True,
                    period_s=period_s, daynight_period_s=period_s)
    expert = make_agent("expert", sim.track, seed=seed)
    tel = sim.telemetry
    per_shot = int(round(period_s * sim.fps / shots))
    tiles = []
    try:
        for k in range(shots):
            if k:
                for _ in range(per_shot):
                    tel = sim.advance(*expert(None, tel))
            frame = sim.observe()["center"]
            img = Image.fromarray(frame)
            if scale != 1.0:
                img = img.resize((int(frame.shape[1] * scale), int(frame.shape[0] * scale)), Image.BILINEAR)
            draw = ImageDraw.Draw(img)
            label = f"t={tel['time_s']:.1f}s I={tel['intensity']:.2f} " + (
                stressor_label(sim.environment) if is_stressor(condition) else f"day={tel['daylight']:.2f}")
            draw.rectangle((0, 0, img.width, 11), fill=(0, 0, 0))
            draw.text((2, 0), label, fill=(255, 255, 255))
            tiles.append(np.asarray(img))
    finally:
        sim.close()
    rows = [np.hstack(tiles[i:i + columns]) for i in range(0, len(tiles), columns)]
    sheet = np.vstack(rows)
    title = Image.new("RGB", (sheet.shape[1], 14), (30, 30, 30))
    ImageDraw.Draw(title).text((3, 1), f"{track} / {condition} / {direction}: one {period_s:g} s cycle",
                               fill=(255, 255, 255))
    parts = [np.asarray(title), sheet]
    if is_stressor(condition):
        parts.append(stressor_plot(condition, period_s, sheet.shape[1]))
    return Image.fromarray(np.vstack(parts))


def stressor_label(env) -> str:
    """What a stressor does at this instant: the ground-speed factor or the steering delay."""
    return f"x{env.speed_factor:.2f} speed" if env.condition == "speed" else f"{1000 * env.steering_delay_s:.0f} ms"


def stressor_plot(condition: str, period_s: float, width: int) -> np.ndarray:
    """RGB array `width` pixels wide: the stressor's value over one cycle (its frames show nothing of it)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = np.linspace(0.0, period_s, 241)
    envs = [environment_at(condition, x, period_s=period_s) for x in t]
    values = [e.speed_factor if condition == "speed" else 1000 * e.steering_delay_s for e in envs]
    fig, ax = plt.subplots(figsize=(width / 100, 1.8), dpi=100)
    ax.plot(t, values, color="tab:red")
    ax.set_xlabel("simulated time [s]")
    ax.set_ylabel("ground speed / speedometer" if condition == "speed" else "steering delay [ms]", fontsize=8)
    ax.set_title(f"{condition}: the stressor over the cycle (the image stays nominal)", fontsize=9)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.canvas.draw()
    image = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
    plt.close(fig)
    if image.shape[1] != width:  # the figure's pixel width can be off by one
        image = np.asarray(Image.fromarray(image).resize((width, image.shape[0]), Image.BILINEAR))
    return image


def write_preview(track: str, condition: str, out: str | os.PathLike, **kwargs: object) -> Path:
    """Render a contact sheet and write it as PNG atomically; returns the path."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    buffer = io.BytesIO()
    contact_sheet(track, condition, **kwargs).save(buffer, format="PNG", optimize=True)  # type: ignore[arg-type]
    atomic_write_bytes(out, buffer.getvalue())
    return out
