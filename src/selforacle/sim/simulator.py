"""The simulator: vehicle, track, conditions, ACODS with automatic restart, and (optionally) the renderer.

One `step` is one camera frame (1/fps s, physics in `substeps` finer steps). After a misbehaviour (OBE or
crash) the car stops; every frame from the detection to the restart, inclusive, is flagged. After
`restart_pause_s` the car is put back on the centre line at the nearest point, facing the driving direction,
at rest, and the run goes on (the restart frame is the last flagged one; ``telemetry['restarted']`` is True).

Under a stressor (`selforacle.sim.conditions.STRESSORS`) the image stays nominal: `speed` scales the car's
ground speed over its speedometer's reading (`Environment.speed_factor`), `delay` applies each substep the
latest steering command issued at least `Environment.steering_delay_s` before it (a delay line of commands).
The delay is the latency of the automated driving system's command path: a command given `direct` (a fallback
driver that has taken over, `selforacle.healing`) reaches the wheels at once, and the driving model's later
commands queue behind it again. `snapshot` and `restore` let a reference oracle look ahead and come back.
"""

from __future__ import annotations

import copy
import math
from collections import deque
from typing import Any

import numpy as np

from selforacle.errors import UnknownIdError
from selforacle.jpeg import QUALITY, CameraFrame
from selforacle.sim.acods import Acods
from selforacle.sim.conditions import appearance, check_condition, environment_at
from selforacle.sim.scenery import get_scenery
from selforacle.sim.tracks import check_direction, get_track
from selforacle.sim.vehicle import MPH, TOP_SPEED, VehicleState, clip, step_vehicle

#: The attributes that make up a running simulation's state (`Simulator.snapshot`); everything else is fixed at
#: construction (track, scenery, ACODS, renderer, settings).
_STATE: tuple[str, ...] = ("time_s", "frame", "obes", "crashes", "_pause_left", "_kind", "state", "_hint", "_proj",
                           "progress", "_applied", "_restarted", "_commands", "telemetry", "environment")

CAMERAS: tuple[str, ...] = ("center", "left", "right")
#: Frame size (height, width) of every camera, like Udacity's.
FRAME_SHAPE: tuple[int, int, int] = (160, 320, 3)
Frames = dict[str, np.ndarray]
Telemetry = dict[str, Any]


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2 * math.pi) - math.pi


class Simulator:
    """A car on one track under one condition.

    Parameters
    ----------
    track, condition, direction : see TRACKS, CONDITIONS, DIRECTIONS.
    seed : seed of the weather particles (the scene itself depends only on the track).
    fps : camera frames per simulated second.
    cameras : which of 'center', 'left', 'right' to render.
    render : False runs geometry and ACODS only (no Panda3D, `frames` is an empty dict).
    period_s, daynight_period_s : intensity loop and day/night cycle lengths [s].
    restart_pause_s : pause between a misbehaviour and the restart [s].
    substeps : physics steps per frame.
    obe_margin : extra distance beyond the curb before an OBE is declared [m].
    start_s : arc length of the start point along the driving direction [m].
    min_intensity, max_intensity : range of the weather's or stressor's intensity loop (1, 1: always full).
    jpeg_quality : the camera delivers each rendered image as the Udacity simulator does, encoded as JPEG at this
        quality and decoded again (`selforacle.jpeg.CameraFrame`, which keeps the bytes a recording writes);
        None delivers the rendered pixels.
    """

    def __init__(self, track: str = "lake", condition: str = "nominal", direction: str = "normal", seed: int = 0,
                 fps: float = 12.0, cameras: tuple[str, ...] | list[str] = ("center",), render: bool = True, *,
                 period_s: float = 60.0, daynight_period_s: float = 60.0, restart_pause_s: float = 1.0,
                 substeps: int = 4, obe_margin: float = 0.0, start_s: float = 0.0, min_intensity: float = 0.0,
                 max_intensity: float = 1.0, jpeg_quality: int | None = QUALITY) -> None:
        self.condition = check_condition(condition)
        self.direction = check_direction(direction)
        self.track = get_track(track, direction)
        self.track_name = self.track.name
        for cam in cameras:
            if cam not in CAMERAS:
                raise UnknownIdError("camera", cam, CAMERAS)
        if fps <= 0 or substeps < 1 or period_s <= 0 or daynight_period_s <= 0 or restart_pause_s < 0:
            raise ValueError("fps, substeps and periods must be positive and restart_pause_s >= 0")
        if not 0.0 <= min_intensity <= max_intensity <= 1.0:
            raise ValueError(f"need 0 <= min_intensity <= max_intensity <= 1, got {min_intensity}, {max_intensity}")
        self.intensity_range = (float(min_intensity), float(max_intensity))
        self.cameras = tuple(cameras)
        self.seed = seed
        self.fps = float(fps)
        self.dt = 1.0 / self.fps
        self.substeps = substeps
        self.period_s = period_s
        self.daynight_period_s = daynight_period_s
        self.pause_frames = max(1, int(round(restart_pause_s * self.fps)))
        self.start_s = start_s
        self.scenery = get_scenery(self.track_name)
        self.acods = Acods(self.track, self.scenery, obe_margin)
        self.render = render
        self.jpeg_quality = jpeg_quality
        self._renderer: Any = None
        self.reset()

    # ----------------------------------------------------------------- state
    def reset(self) -> tuple[Frames, Telemetry]:
        """Put the car at the start, at rest, clear counters and time; return the first observation."""
        self.time_s = 0.0
        self.frame = 0
        self.obes = 0
        self.crashes = 0
        self._pause_left = 0
        self._kind = "none"
        i = self.track.index_at(self.start_s)
        self._place(i)
        self.progress = 0.0
        self._applied = (0.0, 0.0, 0.0)
        self._restarted = False
        self._commands: deque[tuple[float, float]] = deque()  # (time issued [s], steering): the delay line
        self.telemetry = self._telemetry()
        return self.observe(), self.telemetry

    def reseed(self, seed: int) -> None:
        """Change the seed of the weather particles (takes effect from the next rendered frame)."""
        self.seed = int(seed)
        if self._renderer is not None:
            self._renderer.seed = abs(self.seed)

    def _place(self, index: int) -> None:
        t = self.track
        self.state = VehicleState(float(t.xy[index, 0]), float(t.xy[index, 1]), float(t.yaw[index]), 0.0, 0.0)
        self._hint = index
        self._proj = t.project(self.state.x, self.state.y, index)

    @property
    def laps_completed(self) -> int:
        """Whole laps driven so far (progress along the driving direction / lap length)."""
        return max(0, int(math.floor(self.progress / self.track.length + 1e-9)))

    def _telemetry(self) -> Telemetry:
        env = environment_at(self.condition, self.time_s, period_s=self.period_s,
                             daynight_period_s=self.daynight_period_s, min_intensity=self.intensity_range[0],
                             max_intensity=self.intensity_range[1])
        self.environment = env
        st, t, p = self.state, self.track, self._proj
        z = float(t.z[p.index])
        kind = self._kind
        return {
            "frame": self.frame, "time_s": self.time_s, "speed": st.speed / MPH,
            "x": st.x, "y": st.y, "z": z, "yaw": st.yaw, "position": (st.x, st.y, z),
            "ground_speed": st.speed * env.speed_factor / MPH, "cte": p.cte, "s": p.s, "progress": self.progress, "heading_error": _wrap(st.yaw - float(t.yaw[p.index])),
            "lap": self.laps_completed + 1, "laps_completed": self.laps_completed,
            "crashed": int(kind == "crash"), "obe": int(kind == "obe"), "misbehaviour": int(kind != "none"),
            "restarted": self._restarted, "obes": self.obes, "crashes": self.crashes,
            "intensity": env.intensity, "daylight": env.daylight, "rate": env.rate,
            "condition": self.condition, "track": self.track_name, "direction": self.direction,
            "steering": self._applied[0], "throttle": self._applied[1], "brake": self._applied[2],
        }

    def snapshot(self) -> dict[str, Any]:
        """The simulation's whole mutable state (pose, time, counters, ACODS pause, delay line), for `restore`."""
        return {name: copy.copy(getattr(self, name)) for name in _STATE}

    def restore(self, snapshot: dict[str, Any]) -> None:
        """Go back to a `snapshot`: the frames and telemetry that follow are those that followed it."""
        for name in _STATE:
            setattr(self, name, copy.copy(snapshot[name]))

    # ----------------------------------------------------------------- stepping
    def advance(self, steering: float, throttle: float, brake: float = 0.0, *, direct: bool = False) -> Telemetry:
        """Advance one frame of physics and ACODS without rendering; return the telemetry. `direct`: the steering
        bypasses the stressor's delay line (a fallback driver's command)."""
        steering, throttle, brake = clip(steering, -1, 1), clip(throttle, -1, 1), clip(brake, 0, 1)
        self._applied = (steering, throttle, brake)
        issued = self.time_s
        if direct:
            self._commands.clear()
            issued_at = -math.inf  # due at once, and kept until a later command is due
        else:
            issued_at = issued
        self._commands.append((issued_at, steering))
        self.frame += 1
        self.time_s = self.frame * self.dt
        self._restarted = False
        if self._pause_left > 0:
            self._pause_left -= 1
            if self._pause_left == 0:
                self._place(self._proj.index)
                self._restarted = True
        else:
            self._physics(issued, throttle, brake)
        self.telemetry = self._telemetry()
        if self._restarted:
            self._kind = "none"
        return self.telemetry

    def _delayed_steering(self, at: float, delay: float) -> float:
        """The latest steering command issued at or before `at - delay` (the oldest one kept if none is)."""
        due = at - delay + 1e-9
        commands = self._commands
        while len(commands) > 1 and commands[1][0] <= due:
            commands.popleft()  # a later command is already due: the older one will never be applied again
        return commands[0][1]

    def _physics(self, issued: float, throttle: float, brake: float) -> None:
        t = self.track
        h = self.dt / self.substeps
        env = self.environment
        delay, factor = env.steering_delay_s, env.speed_factor
        for j in range(self.substeps):
            steering = self._delayed_steering(issued + j * h, delay)
            self.state = step_vehicle(self.state, steering, throttle, brake, h, TOP_SPEED, factor)
            proj = t.project(self.state.x, self.state.y, self._hint)
            ds = (proj.s - self._proj.s + t.length / 2) % t.length - t.length / 2
            self.progress += ds
            self._proj, self._hint = proj, proj.index
            heading_error = _wrap(self.state.yaw - float(t.yaw[proj.index]))
            check = self.acods.check(self.state.x, self.state.y, self.state.yaw, proj.cte, heading_error)
            if check.misbehaviour:
                self._kind = check.kind
                if check.kind == "crash":
                    self.crashes += 1
                else:
                    self.obes += 1
                self.state = VehicleState(self.state.x, self.state.y, self.state.yaw, 0.0, 0.0)
                self._pause_left = self.pause_frames
                return

    def observe(self) -> Frames:
        """Render the cameras at the current pose (an empty dict when render=False)."""
        if not self.render:
            return {}
        if self._renderer is None:
            from selforacle.sim.renderer import Renderer

            self._renderer = Renderer(self.track_name, self.cameras, seed=self.seed)
        look = appearance(self.environment)
        st, p = self.state, self._proj
        grade = float(self.track.grade[p.index])
        frames = self._renderer.render(st.x, st.y, float(self.track.z[p.index]), st.yaw, math.atan(grade), look,
                                       self.environment, self.frame)
        if self.jpeg_quality is None:
            return frames
        return {cam: CameraFrame.of(image, self.jpeg_quality) for cam, image in frames.items()}

    def step(self, steering: float, throttle: float, brake: float = 0.0, *, direct: bool = False
             ) -> tuple[Frames, Telemetry]:
        """Advance one frame and render it: returns (frames: camera -> uint8 (160, 320, 3) RGB, telemetry);
        `direct` as in `advance`."""
        telemetry = self.advance(steering, throttle, brake, direct=direct)
        return self.observe(), telemetry

    def close(self) -> None:
        """Release the renderer's offscreen buffer."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __enter__(self) -> Simulator:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
