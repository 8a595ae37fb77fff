"""The keys of a study's steps in its results store: what is marked done, what is timed, what each monitor cost.

One place builds them, the study writes them and the report reads them; a folder resumes on the same keys, so
their spelling is part of the folder's format.
"""

from __future__ import annotations

#: Prefix of the wall time of each study step (`time/<step>`).
TIME = "time/"
#: Steps that folders made before the study stopped timing them on their own were timed inside another step:
#: their seconds are a part of that step's, never a step beside it (the forecaster's, inside scoring).
PART_OF = {"forecaster": "scoring"}
#: Prefix of each monitor's cost (`cost/<what>/<name>`, what: train, score or decode).
COST = "cost/"
#: The fresh roads a folder was started with.
FRESH_TRACKS = "config/test-tracks"


def monitor_key(name: str) -> str:
    """A monitor file trained and registered ('sae', 'mcdropout-dave2', a forecaster fold)."""
    return f"monitor/{name}"


def score_key(name: str, run: str) -> str:
    """Monitor `name`'s values of run `run` stored."""
    return f"score/{name}/{run}"


def frames_key(run: str) -> str:
    """Run `run`'s frames and misbehaviour labels stored."""
    return f"frames/{run}"


def time_key(step: str) -> str:
    """Wall time of study step `step` ('collect', 'scoring', ...)."""
    return f"{TIME}{step}"


def cost_key(what: str, name: str) -> str:
    """Seconds monitor `name` spent on `what` ('train', 'score' or 'decode')."""
    return f"{COST}{what}/{name}"
