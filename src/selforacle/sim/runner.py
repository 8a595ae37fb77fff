"""Runs of the simulator: autonomous mode (`run_simulation`) and training mode (`collect`).

A run drives until `laps` laps are done, or `max_seconds` simulated seconds (default: three times the time of
the requested laps at 30 mph, so a car that keeps failing still ends). With an online oracle attached, each
centre frame is scored before the agent acts, and the healing policy (`selforacle.healing`: 'slow' caps the
speed at `SLOW_MPH`, 'stop' brakes to a halt) acts for as long as the oracle's alarm episode lasts: from the
first alarm until `healing_frames` calm frames later; 'handover' gives the wheel to a fallback agent once the
takeover delay has passed). A restart of the car ends the episode.
"""

from __future__ import annotations

import os
import time
from dataclasses import asdict, dataclass, field
from typing import Any

from selforacle.control import Agent, Attaching, Controller, Oracle
from selforacle.errors import UnknownIdError
from selforacle.healing import (  # noqa: F401  (SLOW_MPH, HealingPolicy, limit_speed: old imports)
    SLOW_MPH,
    TAKEOVER_S,
    HealingPolicy,
    check_action,
    limit_speed,
    takeover_frames,
)
from selforacle.sim.agent_specs import make_agent
from selforacle.sim.recorder import SimRecorder
from selforacle.sim.replay import RecordedFrames
from selforacle.sim.simulator import CAMERAS, Simulator
from selforacle.sim.tracks import DIRECTIONS, lap_seconds


@dataclass
class RunSummary:
    """What a run did: frames, whole laps, OBE and crash episodes, alarms, simulated and wall time."""

    track: str
    condition: str
    direction: str
    frames: int
    laps: int
    obes: int
    crashes: int
    misbehaviour_frames: int
    alarms: int
    sim_seconds: float
    wall_seconds: float
    out_dir: str | None
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def fps(self) -> float:
        """Simulated frames per wall-clock second."""
        return self.frames / self.wall_seconds if self.wall_seconds > 0 else 0.0

    def to_dict(self) -> dict[str, Any]:
        return {**asdict(self), "fps": self.fps}


def _progress_bar(enabled: bool, total: float, desc: str) -> Any:
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="lap", bar_format="{l_bar}{bar}| {n:.2f}/{total} laps {postfix}")


def drive(sim: Simulator, agent: Agent, laps: int, *, recorder: SimRecorder | None = None,
          oracle: Oracle | None = None, healing: str = "none", speed_limit: float | None = 30.0,
          max_seconds: float | None = None, progress: Any = None, fallback: Agent | None = None,
          takeover_s: float = TAKEOVER_S, replay: RecordedFrames | None = None) -> dict[str, int]:
    """Drive `sim` with `agent` from its current state, one `Controller.step` per frame (the control step the
    bridge serves too); returns counts of frames, misbehaviour frames, alarm frames, frames in an alarm episode
    (`healing_frames`), episodes started and frames the `fallback` drove (`fallback_frames`, healing 'handover'
    after `takeover_s`). A restart of the car resets the agents, the oracle and the handover. `replay` (the
    open-loop recording of this run, `selforacle.sim.replay`) gives the frames until the healing policy first
    acts, instead of rendering them."""
    controller = Controller(agent, oracle, healing=healing, speed_limit=speed_limit, fallback=fallback,
                            takeover_frames=takeover_frames(takeover_s, sim.fps))
    if isinstance(oracle, Attaching):  # a look-ahead reference rolls the driving model out on this simulator
        oracle.attach(sim, controller)
        replay = None  # its rollouts step the simulator between the run's frames
    limit_s = max_seconds if max_seconds is not None else 3 * laps * lap_seconds(sim.track)
    start_frame, start_progress = sim.frame, sim.progress
    frames, tel = sim.observe(), sim.telemetry
    counts = {"frames": 0, "misbehaviour_frames": 0, "alarms": 0, "healing_frames": 0, "episodes": 0,
              "fallback_frames": 0}
    while True:
        control = controller.step(frames.get("center"), tel)
        if control.step is not None:
            counts["alarms"] += int(control.step.alarm)
            counts["healing_frames"] += int(control.step.healing)
            counts["episodes"] += int(control.step.episode_start)
        counts["fallback_frames"] += int(control.fallback)
        if recorder is not None:
            extra = {"fallback": control.fallback} if getattr(recorder, "fallback", False) else {}
            recorder.write(frames, tel, control.steering, control.throttle, control.brake, control.step, **extra)
        counts["frames"] += 1
        counts["misbehaviour_frames"] += int(tel["misbehaviour"])
        if replay is not None and (control.healing or control.fallback):
            replay.stop()  # from the next frame on the run may leave the recording's
        tel = sim.advance(control.steering, control.throttle, control.brake, direct=control.fallback)
        served = replay.frames(counts["frames"], tel) if replay is not None else None
        frames = served if served is not None else sim.observe()
        if tel["restarted"]:
            controller.reset()  # ends the alarm episode, forgets the agent's frame history
        done_laps = (sim.progress - start_progress) / sim.track.length
        if progress is not None and sim.frame % 12 == 0:
            progress.n = round(min(max(done_laps, 0.0), laps), 2)
            progress.set_postfix_str(f"obe {sim.obes} crash {sim.crashes}", refresh=True)
        if done_laps >= laps or (sim.frame - start_frame) * sim.dt >= limit_s:
            break
    return counts


def run_simulation(track: str, condition: str, laps: int, agent: str | Agent, out_dir: str | os.PathLike | None,
                   *, direction: str = "normal", speed_limit: float | None = 30.0, oracle: Oracle | None = None,
                   healing: str = "none", max_seconds: float | None = None, seed: int = 0,
                   cameras: tuple[str, ...] = ("center",), progress: bool = True, render: bool = True,
                   fps: float = 12.0, period_s: float = 60.0, restart_pause_s: float = 1.0,
                   model_runtime: str = "torch", fallback: str | Agent | None = None,
                   takeover_s: float = TAKEOVER_S, images: bool = True,
                   replay_from: str | os.PathLike | None = None) -> RunSummary:
    """Autonomous mode: drive `laps` laps of `track` under `condition`, recording every frame to `out_dir`.

    `agent` is a callable or a spec ('expert', 'constant:S', a driving-model name or file); `oracle` an
    `OnlineOracle` (adds loss/score/alarm columns). `out_dir=None` or `render=False` records nothing (the
    oracle, if any, needs rendering). `model_runtime` is where a driving model's network runs ('torch', 'onnx'
    or 'auto', see `selforacle.sdc.agent.load_agent`; a callable agent runs as it is). With healing 'handover',
    `fallback` (an agent or a spec like `agent`, default 'expert': the simulator's driver standing in for a human
    safety driver) drives from `takeover_s` after an episode's start to its end. `images` False records the
    driving log only. `replay_from`: the open-loop recording of this very run (same track, condition, direction,
    seed and agent, recorded by this function without an oracle), whose frames the run takes until its healing
    policy first acts (`selforacle.sim.replay`: the same frames, not rendered again). Returns a RunSummary.
    """
    check_action(healing)
    if fallback is not None and healing != "handover":
        raise ValueError("a fallback driver drives only with healing 'handover'")
    if laps < 1:
        raise ValueError(f"laps must be >= 1, got {laps}")
    if oracle is not None and not render:
        raise ValueError("an oracle scores rendered frames: use render=True")
    cams = tuple(dict.fromkeys(("center", *cameras))) if render else ()
    for cam in cams:
        if cam not in CAMERAS:
            raise UnknownIdError("camera", cam, CAMERAS)
    t0 = time.perf_counter()
    sim = Simulator(track, condition, direction, seed=seed, fps=fps, cameras=cams or ("center",), render=render,
                    period_s=period_s, daynight_period_s=period_s, restart_pause_s=restart_pause_s)
    pilot = make_agent(agent, sim.track, speed_limit=speed_limit, seed=seed, fps=fps, runtime=model_runtime)
    backup = None
    if healing == "handover":
        backup = make_agent("expert" if fallback is None else fallback, sim.track, speed_limit=speed_limit,
                            seed=seed, fps=fps, runtime=model_runtime)
    recorder = (SimRecorder(out_dir, monitor=oracle is not None, fallback=backup is not None, images=images)
                if out_dir is not None and render else None)
    bar = _progress_bar(progress, laps, f"{track}/{condition}/{direction}")
    try:
        replay = RecordedFrames(replay_from) if replay_from is not None and render else None
        counts = drive(sim, pilot, laps, recorder=recorder, oracle=oracle, healing=healing,
                       speed_limit=speed_limit, max_seconds=max_seconds, progress=bar, fallback=backup,
                       takeover_s=takeover_s, replay=replay)
    finally:
        if recorder is not None:
            recorder.close()
        if bar is not None:
            bar.close()
        sim.close()
    return RunSummary(sim.track_name, condition, direction, counts["frames"], sim.laps_completed, sim.obes,
                      sim.crashes, counts["misbehaviour_frames"], counts["alarms"], sim.time_s,
                      time.perf_counter() - t0, None if recorder is None else str(out_dir),
                      {"healing": healing, "seed": seed, "agent": repr(pilot),
                       "healing_frames": counts["healing_frames"], "episodes": counts["episodes"],
                       "fallback_frames": counts["fallback_frames"], "distance_m": sim.progress,
                       "replayed_frames": replay.served if replay is not None else 0,
                       **({"fallback": repr(backup), "takeover_s": takeover_s} if backup is not None else {})})


def both_directions_seed(seed: int, direction: str) -> int:
    """The seed of one direction of a 'both' collection: `seed` for the normal laps, seed + 1 for the reverse
    ones (so a direction collected on its own with this seed gives the same frames)."""
    return seed + DIRECTIONS.index(direction)


def collect(track: str, laps: int, out_dir: str | os.PathLike, *, direction: str = "normal", seed: int = 0,
            progress: bool = True, fps: float = 12.0) -> list[RunSummary]:
    """Training mode: the expert (with noise and edge recoveries) drives nominal laps, all three cameras.

    `direction` 'both' drives the laps in the normal direction, then in reverse, into one recording (the
    `direction` column tells them apart), each direction seeded by `both_directions_seed`.
    """
    directions = DIRECTIONS if direction == "both" else (direction,)
    recorder = SimRecorder(out_dir)
    summaries = []
    try:
        for d in directions:
            t0 = time.perf_counter()
            run_seed = both_directions_seed(seed, d) if direction == "both" else seed
            sim = Simulator(track, "nominal", d, seed=run_seed, fps=fps, cameras=CAMERAS)
            expert = make_agent("expert", sim.track, seed=run_seed, fps=fps, training=True)
            bar = _progress_bar(progress, laps, f"collect {track}/{d}")
            try:
                counts = drive(sim, expert, laps, recorder=recorder, progress=bar)
            finally:
                if bar is not None:
                    bar.close()
                sim.close()
            summaries.append(RunSummary(sim.track_name, "nominal", d, counts["frames"], sim.laps_completed,
                                        sim.obes, sim.crashes, counts["misbehaviour_frames"], 0, sim.time_s,
                                        time.perf_counter() - t0, str(out_dir)))
    finally:
        recorder.close()
    return summaries
