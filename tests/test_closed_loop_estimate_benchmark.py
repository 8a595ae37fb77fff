"""The closed-loop estimate analysis splits each open-loop misbehaviour as the estimate counts it."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from benchmarks.closed_loop_estimate import first_episode, flags, open_split  # noqa: E402


def test_each_misbehaviour_is_prevented_too_late_or_outside_every_episode():
    loss, misbehaviour = np.zeros(400), np.zeros(400, dtype=bool)
    misbehaviour[[100, 200, 300]] = True
    loss[60:101] = 1.0   # an episode from 40 frames before the first: prevented (takeover 18)
    loss[195:201] = 1.0  # from 5 frames before the second: too late
    prevented, late, missed = open_split(loss, misbehaviour, filter_k=1, theta=0.5, healing=10, takeover=18)
    assert (prevented, late, missed) == (1, 1, 1)


def test_a_driven_run_leaves_the_open_loop_at_its_first_alarm_episode():
    log = pd.DataFrame({"healing": [0, 0, 0, 1, 1, 0], "fallback": [0, 0, 0, 0, 1, 0]})
    assert first_episode(flags(log, "healing")) == 3
    assert first_episode(flags(log.assign(healing=0), "healing")) == len(log)
