"""The white-box and trend monitors against the targets they were built for (issue 12), from Table 1's total rows.

Pure comparisons of stored numbers: nothing is recomputed. Each target gives the figure reached, the figure asked
for and the shortfall, so the report says plainly by how much a target was missed.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

#: Plain autoencoders: the baseline the new scores must beat. (White-box kinds are flagged by the registry and
#: stored with each monitor's `MonitorInfo.white_box`, so no second list of them is kept here.)
PLAIN = ("sae", "dae", "cae", "vae", "lstm")
#: Strict total AUC-ROC and the AUC-PRC factor over the best plain autoencoder: best new score, best white-box kind.
NEW_ROC, NEW_PRC_FACTOR = 0.85, 2.0
WHITE_BOX_ROC, WHITE_BOX_PRC_FACTOR = 0.80, 1.5
#: F3 at epsilon 0.05 under the nominal protocol (nominal-run windows as negatives).
NOMINAL_F3 = 0.90


@dataclass(frozen=True)
class Target:
    """One target: what is asked, the best monitor's figure and whether it holds."""

    what: str
    monitor: str | None
    reached: float | None
    asked: float

    @property
    def met(self) -> bool:
        return self.reached is not None and self.reached >= self.asked

    def line(self) -> str:
        if self.reached is None:
            return f"- {self.what}: no monitor of this family in the study (asked {self.asked:.3f})."
        verdict = "met" if self.met else f"**not met**, short by {self.asked - self.reached:.3f}"
        return f"- {self.what}: {self.monitor} {self.reached:.3f} (asked >= {self.asked:.3f}): {verdict}."


def _value(row: Mapping[str, Any], key: str) -> float | None:
    value = row.get(key)
    return None if value is None or (isinstance(value, float) and math.isnan(value)) else float(value)


def _best(rows: Sequence[Mapping[str, Any]], key: str) -> tuple[str | None, float | None]:
    scored = [(r["monitor"], v) for r in rows if (v := _value(r, key)) is not None]
    return max(scored, key=lambda item: item[1]) if scored else (None, None)


def family(kind: str, white_box: bool = False) -> str:
    """'plain', 'white-box', 'new' (trends and combinations) or 'other' (DeepRoad, other score options)."""
    if kind in PLAIN:
        return "plain"
    if white_box:
        return "white-box"
    if kind.endswith("-trend") or kind == "combo":
        return "new"
    return "other"


def families(monitors: Sequence[Mapping[str, Any]]) -> dict[str, str]:
    """Each stored monitor's name -> its `family`, from the `MonitorInfo` dicts of a study's results."""
    return {m["name"]: family(m["kind"], bool(m.get("white_box", False))) for m in monitors}


def targets(rows: Sequence[Mapping[str, Any]], names: Mapping[str, str]) -> list[Target]:
    """The issue-12 targets over the total rows; `names` maps each row's monitor name to its `family`."""
    total = [r for r in rows if r.get("scope") == "total" and r.get("monitor") in names]
    by_family: dict[str, list[Mapping[str, Any]]] = {}
    for r in total:
        by_family.setdefault(names[r["monitor"]], []).append(r)
    plain_name, plain_prc = _best(by_family.get("plain", []), "strict/auc_prc")
    white_box = by_family.get("white-box", [])
    new = white_box + by_family.get("new", [])
    out = []
    name, roc = _best(new, "strict/auc_roc")
    out.append(Target("Best new score (white-box, trend or combination), strict AUC-ROC", name, roc, NEW_ROC))
    if plain_prc:
        name, prc = _best(new, "strict/auc_prc")
        out.append(Target(f"Best new score, strict AUC-PRC as a multiple of the best plain autoencoder's "
                          f"({plain_name} {plain_prc:.3f})", name, None if prc is None else prc / plain_prc,
                          NEW_PRC_FACTOR))
    name, roc = _best(white_box, "strict/auc_roc")
    out.append(Target("Best white-box kind alone, strict AUC-ROC", name, roc, WHITE_BOX_ROC))
    if plain_prc:
        name, prc = _best(white_box, "strict/auc_prc")
        out.append(Target("Best white-box kind alone, strict AUC-PRC as a multiple of the best plain autoencoder's",
                          name, None if prc is None else prc / plain_prc, WHITE_BOX_PRC_FACTOR))
    name, f3 = _best(new, "nominal/f3@0.05")
    out.append(Target("Best new score under nominal negatives, F3 at epsilon 0.05", name, f3, NOMINAL_F3))
    return out


def target_lines(rows: Sequence[Mapping[str, Any]], names: Mapping[str, str]) -> list[str]:
    """The report section: one line per target, or nothing when the study has no white-box or trend monitor."""
    found = targets(rows, names)
    if all(t.reached is None for t in found):
        return []
    met = sum(t.met for t in found)
    return ["## White-box and trend monitors against their targets", "",
            f"{met} of {len(found)} targets met (strict protocol unless said; total over the driving models). "
            "Multiples compare AUC-PRC with the best plain autoencoder's in this study.", "",
            *(t.line() for t in found), ""]
