"""The self-healing policy: how the control changes while the oracle's alarm episode lasts.

`none` leaves the driving model's command alone, `slow` caps the speed at `SLOW_MPH`, `stop` brakes to a halt
and hands control back once the episode has ended. The policy is keyed on the oracle's episode state
(`OracleStep.healing`, see `selforacle.alarms`), so healing starts at the first alarm and ends exactly
`healing_frames` calm frames later, whatever the score does in between. The embedded simulator's runner, the
Udacity bridge and the closed-loop study all apply it through `HealingPolicy.control` (called by the one control
step, `selforacle.control.Controller.step`); nothing else edits throttle or brake for healing.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

from selforacle.errors import UnknownIdError

#: Self-healing actions during an alarm episode.
HEALING: tuple[str, ...] = ("none", "slow", "stop")
#: Speed limit while the 'slow' action is active [mph].
SLOW_MPH = 10.0


class EpisodeState(Protocol):
    """What the policy reads of an oracle's step (`selforacle.oracle.OracleStep`, which imports this module):
    whether the frame is in an alarm episode."""

    @property
    def healing(self) -> bool: ...


def check_action(action: str) -> str:
    """`action` if it is one of `HEALING`, else UnknownIdError."""
    if action not in HEALING:
        raise UnknownIdError("healing action", action, HEALING)
    return action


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
        if healing and self.action == "slow":
            limit = self.slow_mph if limit is None else min(limit, self.slow_mph)
        throttle, brake = limit_speed(float(throttle), float(speed), limit)
        return throttle, min(1.0, brake)
