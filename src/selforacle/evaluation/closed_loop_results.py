"""Reading the closed-loop results back from the results store (the step `selforacle.study.closed_loop` writes them).

Kept below the study so that the report can read them without importing the study.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import pandas as pd

#: Prefix of the closed-loop steps in the results store.
STEP = "closed-loop"

RESULT_COLUMNS = ("action", "monitor", "kind", "epsilon", "model", "track", "condition", "direction", "frames",
                  "misbehaviours", "open_misbehaviours", "healing_frames", "episodes", "minutes", "distance_m",
                  "open_frames", "open_distance_m", "fps")


def results(store: Any, actions: Sequence[str] | None = None) -> pd.DataFrame:
    """One row per stored closed-loop run (`RESULT_COLUMNS`), in the order they finished."""
    rows = []
    steps = store.steps()
    for key, info in zip(steps.get("key", ()), steps.get("info", ()), strict=True):
        if not key.startswith(f"{STEP}/") or (actions is not None and info.get("action") not in actions):
            continue
        fps = float(info.get("fps") or 12.0)
        rows.append({**{c: info.get(c) for c in RESULT_COLUMNS},
                     "misbehaviours": int(info["obes"]) + int(info["crashes"]),
                     "minutes": int(info["frames"]) / fps / 60.0})
    return pd.DataFrame(rows, columns=list(RESULT_COLUMNS))
