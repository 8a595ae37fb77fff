"""ACODS: the collision / out-of-bound detection system, with 2-D footprints.

Definitions (the same in every track and direction):

* **OBE** (out-of-bound episode): the car's centre is more than ``HALF_WIDTH + CURB_WIDTH + obe_margin`` metres
  (4.6 m by default, i.e. beyond the outer edge of the curb, so more than half of the car is off the asphalt and
  curb) from the centre line, measured perpendicular to it (|cte|).
* **Collision** (crash): the car's body, a rectangle of 4.4 m x 1.9 m around its centre, overlaps the circular
  footprint of a solid prop (tree, pine, rock, pole, sign), or one of its corners crosses a guard rail
  (mountain track, inside of the loop). A frame where both happen counts as a crash.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from selforacle.sim.scenery import BARRIER_OFFSET, Scenery
from selforacle.sim.tracks import CURB_WIDTH, HALF_WIDTH, Track
from selforacle.sim.vehicle import HALF_LENGTH, HALF_WIDTH_CAR

#: Rail thickness counted as part of the barrier [m].
RAIL_HALF_THICKNESS = 0.1


@dataclass(frozen=True)
class Check:
    """Result of one ACODS check: 'none', 'obe' or 'crash', and what was hit (prop index, -1 rail, None)."""

    kind: str
    prop: int | None = None

    @property
    def misbehaviour(self) -> bool:
        return self.kind != "none"


class Acods:
    """Detect OBEs and collisions for a car on `track` among the props of `scenery`."""

    def __init__(self, track: Track, scenery: Scenery, obe_margin: float = 0.0) -> None:
        self.track = track
        self.obe_limit = HALF_WIDTH + CURB_WIDTH + obe_margin
        props = scenery.props
        solid = props.solid()
        self._index = solid
        self._xy = np.stack([props.x[solid], props.y[solid]], axis=1)
        self._r = props.radius[solid]
        self._tree = cKDTree(self._xy) if len(solid) else None
        self._reach = math.hypot(HALF_LENGTH, HALF_WIDTH_CAR) + (float(self._r.max()) if len(solid) else 0.0)
        # the rail follows the built (normal) direction's left side; reversed, it is on the right
        self._rail_side = 0.0
        if scenery.barriers:
            self._rail_side = 1.0 if track.direction == "normal" else -1.0

    def corners_lateral(self, cte: float, heading_error: float) -> float:
        """Largest lateral offset [m] (toward the rail side) of the car's four corners."""
        c, s = math.cos(heading_error), math.sin(heading_error)
        best = -math.inf
        for lx, ly in ((HALF_LENGTH, HALF_WIDTH_CAR), (HALF_LENGTH, -HALF_WIDTH_CAR),
                       (-HALF_LENGTH, HALF_WIDTH_CAR), (-HALF_LENGTH, -HALF_WIDTH_CAR)):
            best = max(best, self._rail_side * (cte + lx * s + ly * c))
        return best

    def hit_prop(self, x: float, y: float, yaw: float) -> int | None:
        """Index (into scenery.props) of a solid prop overlapping the car's rectangle, else None."""
        if self._tree is None:
            return None
        near = self._tree.query_ball_point((x, y), self._reach)
        if not near:
            return None
        c, s = math.cos(yaw), math.sin(yaw)
        for j in near:
            dx, dy = self._xy[j, 0] - x, self._xy[j, 1] - y
            lx, ly = dx * c + dy * s, -dx * s + dy * c
            qx = min(max(lx, -HALF_LENGTH), HALF_LENGTH)
            qy = min(max(ly, -HALF_WIDTH_CAR), HALF_WIDTH_CAR)
            if (lx - qx) ** 2 + (ly - qy) ** 2 < self._r[j] ** 2:
                return int(self._index[j])
        return None

    def check(self, x: float, y: float, yaw: float, cte: float, heading_error: float) -> Check:
        """Classify the car's current pose: a crash wins over an OBE in the same frame."""
        if self._rail_side and self.corners_lateral(cte, heading_error) > BARRIER_OFFSET - RAIL_HALF_THICKNESS:
            return Check("crash", -1)
        hit = self.hit_prop(x, y, yaw)
        if hit is not None:
            return Check("crash", hit)
        if abs(cte) > self.obe_limit:
            return Check("obe")
        return Check("none")
