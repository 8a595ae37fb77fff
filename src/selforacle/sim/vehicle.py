"""Kinematic bicycle model of the car: steering, throttle and brake in, pose and speed out.

Steering follows the Udacity convention: positive steering turns right (clockwise seen from above).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

#: Miles per hour in metres per second.
MPH = 0.44704
#: Wheelbase [m].
WHEELBASE = 2.6
#: Maximum steering angle at steering = +-1 [rad] (25 degrees).
MAX_STEER = math.radians(25.0)
#: Top speed [m/s] (30 mph, the Udacity default).
TOP_SPEED = 30.0 * MPH
#: Acceleration at full throttle from standstill [m/s^2].
MAX_ACCEL = 3.5
#: Deceleration at full brake [m/s^2].
MAX_BRAKE = 8.0
#: Rolling resistance and drag when coasting [m/s^2].
COAST_DECEL = 0.3
#: Half the car's length and width, for collision footprints [m].
HALF_LENGTH = 2.2
HALF_WIDTH_CAR = 0.95
#: Lateral grip: the largest lateral acceleration the tyres hold [m/s^2] (1 g, dry asphalt). Beyond it the car
#: understeers: it turns no tighter than this acceleration allows. Nominal driving at 30 mph stays below it.
MAX_LATERAL_ACCEL = 9.81
#: Fastest steering change, full lock to full lock in about 0.4 s [1/s] (steering units per second).
STEER_RATE = 5.0


@dataclass
class VehicleState:
    """Pose and speed: x, y [m], yaw [rad from +x, counter-clockwise], speed [m/s], applied steering [-1, 1]."""

    x: float
    y: float
    yaw: float
    speed: float = 0.0
    steering: float = 0.0


def clip(value: float, lo: float, hi: float) -> float:
    """Clamp `value` into [lo, hi], mapping NaN to 0."""
    if value != value:  # NaN
        return 0.0
    return lo if value < lo else hi if value > hi else value


def step_vehicle(state: VehicleState, steering: float, throttle: float, brake: float, dt: float,
                 top_speed: float = TOP_SPEED, ground_factor: float = 1.0) -> VehicleState:
    """Advance the bicycle model by `dt` seconds (rear-axle reference, semi-implicit Euler).

    `ground_factor` is the car's speed over the ground per unit of `state.speed` (the speedometer's reading):
    above 1 the car moves and turns faster than its speedometer says (the `speed` stressor)."""
    steering = clip(steering, -1.0, 1.0)
    throttle = clip(throttle, -1.0, 1.0)
    brake = clip(brake, 0.0, 1.0)
    if throttle < 0:
        brake, throttle = max(brake, -throttle), 0.0
    max_delta = STEER_RATE * dt
    applied = state.steering + clip(steering - state.steering, -max_delta, max_delta)
    v = state.speed
    accel = throttle * MAX_ACCEL * max(0.0, 1.0 - v / top_speed) - COAST_DECEL * (1.0 - throttle)
    accel -= brake * MAX_BRAKE
    v = max(0.0, min(top_speed, v + accel * dt))
    ground = v * ground_factor
    turn = math.tan(applied * MAX_STEER)
    if ground * ground * abs(turn) > MAX_LATERAL_ACCEL * WHEELBASE:  # the tyres saturate: understeer
        turn = math.copysign(MAX_LATERAL_ACCEL * WHEELBASE / (ground * ground), turn)
    yaw_rate = -ground * turn / WHEELBASE
    yaw = state.yaw + yaw_rate * dt
    yaw = (yaw + math.pi) % (2 * math.pi) - math.pi
    x = state.x + ground * math.cos(yaw) * dt
    y = state.y + ground * math.sin(yaw) * dt
    return VehicleState(x, y, yaw, v, applied)
