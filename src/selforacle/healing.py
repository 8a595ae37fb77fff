"""The self-healing policy: how the control changes while the oracle's alarm episode lasts.

`none` leaves the driving model's command alone, `slow` caps the speed at `SLOW_MPH`, `stop` brakes to a halt
and hands control back once the episode has ended. `handover` gives the wheel to a fallback driver (a human
safety driver, or a second, automated system): for the first `takeover_frames` of the episode the driving model
keeps steering under `slow` (the fallback is taking over), then the fallback drives until the episode ends and
control returns to the driving model (`Takeover` counts the episode's frames; a restart ends it). The policy is keyed on the oracle's episode state
(`OracleStep.healing`, see `selforacle.alarms`), so healing starts at the first alarm and ends exactly
`healing_frames` calm frames later, whatever the score does in between. The embedded simulator's runner, the
Udacity bridge and the closed-loop study all apply it through `HealingPolicy.control` (called by the one control
step, `selforacle.control.Controller.step`); nothing else edits throttle or brake for healing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

from selforacle.errors import UnknownIdError

#: Self-healing actions during an alarm episode.
HEALING: tuple[str, ...] = ("none", "slow", "stop", "handover")
#: Speed limit while the 'slow' action is active [mph].
SLOW_MPH = 10.0
#: Time the fallback driver needs to take over [s]. Human takeover times from highly automated driving are
#: longer and spread widely (Eriksson & Stanton 2017, Human Factors 59(4): median 2.5-3 s, range about 1.9-25.7 s
#: for non-critical requests; Zhang et al. 2019, Transportation Research Part F 64, meta-analysis of 129 studies:
#: mean 2.72 s): 1.5 s is the time of a prepared safety driver with hands near the wheel and of an automated
#: fallback that is already running, the lower end of those distributions; `--takeover-s` sets another.
TAKEOVER_S = 1.5


class EpisodeState(Protocol):
    """What the policy reads of an oracle's step (`selforacle.oracle.OracleStep`, which imports this module):
    whether the frame is in an alarm episode."""

    @property
    def healing(self) -> bool: ...

    @property
    def episode_start(self) -> bool: ...


def check_action(action: str) -> str:
    """`action` if it is one of `HEALING`, else UnknownIdError."""
    if action not in HEALING:
        raise UnknownIdError("healing action", action, HEALING)
    return action


def takeover_frames(takeover_s: float, fps: float) -> int:
    """The takeover delay in frames at `fps` (rounded; 0: the fallback drives from the episode's first frame)."""
    if not (math.isfinite(takeover_s) and takeover_s >= 0):
        raise ValueError(f"takeover time must be a number >= 0 [s], got {takeover_s}")
    return int(round(takeover_s * fps))


def limit_speed(throttle: float, speed: float, limit: float | None) -> tuple[float, float]:
    """Split a signed throttle (negative brakes) into (throttle >= 0, brake >= 0) and enforce a speed limit
    [mph]: above it, throttle 0 and brake min(1, 0.1 x (speed - limit)). `limit` None: no limit."""
    brake = 0.0
    if throttle < 0:
        brake, throttle = -throttle, 0.0
    if limit is not None and speed > limit:
        throttle = 0.0
        brake = max(brake, min(1.0, 0.1 * (speed - limit)))
    return throttle, brake


@dataclass(frozen=True)
class HealingPolicy:
    """One healing action; `control` turns the driving model's throttle into the (throttle, brake) applied."""

    action: str = "none"
    slow_mph: float = SLOW_MPH

    def __post_init__(self) -> None:
        check_action(self.action)

    def active(self, step: EpisodeState | None) -> bool:
        """True when `step` (an `OracleStep`, or None without an oracle) is in an episode and healing acts."""
        return self.action != "none" and step is not None and bool(step.healing)

    def control(self, throttle: float, speed: float, step: EpisodeState | None, *, speed_limit: float | None = None
                ) -> tuple[float, float]:
        """(throttle >= 0, brake in [0, 1]) for this frame: the model's signed `throttle` under `speed_limit`
        (None: none), changed by the policy while the oracle's episode lasts."""
        healing = self.active(step)
        if healing and self.action == "stop":
            return 0.0, 1.0
        limit = speed_limit
        if healing and self.action in ("slow", "handover"):  # handover: 'slow' until the fallback has taken over
            limit = self.slow_mph if limit is None else min(limit, self.slow_mph)
        throttle, brake = limit_speed(float(throttle), float(speed), limit)
        return throttle, min(1.0, brake)


class Takeover:
    """Who drives during `handover`: push each frame's episode flag, learn whether the fallback drives it.

    The fallback drives the frames of an episode from its `takeover_frames`-th frame (counted from 0 at the
    episode's first frame) to its last; a new episode starts the count again, and `reset` (a restart of the car)
    ends the handover with the episode.
    """

    def __init__(self, takeover_frames: int) -> None:
        if int(takeover_frames) != takeover_frames or takeover_frames < 0:
            raise ValueError(f"takeover_frames must be an integer >= 0, got {takeover_frames}")
        self.takeover_frames = int(takeover_frames)
        self._position = -1  # frames of the running episode so far, -1 outside one

    def push(self, in_episode: bool, episode_start: bool = False) -> bool:
        """Add one frame; True when the fallback drives it."""
        if not in_episode:
            self._position = -1
            return False
        self._position = 0 if episode_start or self._position < 0 else self._position + 1
        return self._position >= self.takeover_frames

    def reset(self) -> None:
        """The stream restarts: the handover (if any) ends here."""
        self._position = -1
