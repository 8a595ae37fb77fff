"""What the study does with each kind, asked of the registry and the kind's class, never of its name.

- `study_kind` says how a kind is fitted (once on the nominal frames, per driving model, from labelled runs, or
  derived from other kinds' stored values), from the registry's spec and the declarations of the kind's class
  (`Monitor.trained_on`, `trains_on_side_cameras`, `ranked`, `offers_trend`).
- A trend variant `<kind>-trend` is not scored from frames: it is the trend (`selforacle.filters.trend`) of the
  stored raw scores of `<kind>`, recalibrated on that kind's stored calibration errors (`study.trends`).
- `combo` sums a white-box trend and an autoencoder trend (`study.combination`); the white-box kinds, one monitor
  per driving model, are in `study.whitebox`.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any

from selforacle.errors import DataError
from selforacle.monitors.registry import spec, study_kinds, white_box_kinds

#: The registry's white-box kinds (one monitor per driving model in the study).
WHITEBOX_KINDS = white_box_kinds()
TREND_SUFFIX = "-trend"
REFERENCE_EPSILON = 0.05
def base_kind(kind: str) -> str:
    """'attention-derivative' -> 'attention': the kind its class declares (what its files and the store name)."""
    return str(spec(kind).load().kind)


def trend_base(kind: str) -> str | None:
    """'lstm-trend' -> 'lstm': the kind a trend variant is derived from; None for a kind that is not a trend."""
    return kind[: -len(TREND_SUFFIX)] if kind.endswith(TREND_SUFFIX) else None


#: How the study fits a kind (`StudyKind.fit`): once on the collected nominal frames, once per driving model
#: (white-box), from the labelled grid runs after scoring (the forecaster step), or from other kinds' stored values.
FIT_NOMINAL = "nominal"
FIT_PER_DRIVING_MODEL = "per-driving-model"
FIT_LABELLED_RUNS = "labelled-runs"
FIT_DERIVED = "derived"


@dataclass(frozen=True)
class StudyKind:
    """What the study does with one kind: how it is fitted, whether it trains on side-camera frames, whether it is
    ranked (a stand-in is not), whether the study scores it frame by frame."""

    id: str
    fit: str
    side_cameras: bool = False
    ranked: bool = True

    @property
    def scores_frames(self) -> bool:
        """Scored frame by frame from decoded recordings (the labelled-run and derived kinds are not)."""
        return self.fit in (FIT_NOMINAL, FIT_PER_DRIVING_MODEL)


def study_kind(kind: str) -> StudyKind:
    """The study's record of `kind`, from the registry's spec and its class's declarations (derived kinds: theirs)."""
    if kind in derived_kinds():
        return StudyKind(kind, FIT_DERIVED)
    from selforacle.monitors.base import LABELLED_RUNS

    s = spec(kind)
    cls = s.load()
    if s.white_box:
        fit = FIT_PER_DRIVING_MODEL
    else:
        fit = FIT_LABELLED_RUNS if cls.trained_on == LABELLED_RUNS else FIT_NOMINAL
    return StudyKind(kind, fit, side_cameras=bool(cls.trains_on_side_cameras), ranked=bool(cls.ranked))


@functools.cache
def trend_bases() -> tuple[str, ...]:
    """Kinds whose trend the study offers: the registry's study kinds whose class offers one (`offers_trend`), plain
    or white-box (score options other than the pixel error have no trend variant yet)."""
    return tuple(k for k in study_kinds()
                 if spec(k).load().offers_trend and (not spec(k).kwargs or k in WHITEBOX_KINDS))


def trend_kinds() -> tuple[str, ...]:
    """The trend variants `<kind>-trend` of `trend_bases`."""
    return tuple(f"{k}{TREND_SUFFIX}" for k in trend_bases())


def derived_kinds() -> tuple[str, ...]:
    """Study kinds computed from other kinds' stored values (no frame decoded): the trends and the combination."""
    return (*trend_kinds(), COMBO)


_LAZY = {"TREND_BASES": trend_bases, "TREND_KINDS": trend_kinds, "DERIVED_KINDS": derived_kinds}


def __getattr__(name: str) -> Any:
    """TREND_BASES, TREND_KINDS and DERIVED_KINDS, computed on first use: they read the kinds' classes."""
    if name in _LAZY:
        return _LAZY[name]()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def parts_of(kind: str) -> tuple[str, ...]:
    """The kinds `kind` is derived from directly: combo's two trends, a trend's base; none for a kind scored itself."""
    if kind == COMBO:
        return COMBO_PARTS
    base = trend_base(kind)
    return (base,) if base is not None else ()


def check_study_monitors(monitors: tuple[str, ...]) -> None:
    """A trend variant needs its base kind in the same study (its scores are derived from the base's); combo its parts."""
    if COMBO in monitors and not set(COMBO_PARTS) <= set(monitors):
        raise DataError(f"--monitors {COMBO} needs {' and '.join(COMBO_PARTS)} too (it combines their values)")
    for kind in monitors:
        base = trend_base(kind)
        if base is not None and base not in monitors:
            raise DataError(f"--monitors {kind} needs {base} too (its trend is derived from it)")


def kinds_for(kinds: tuple[str, ...]) -> tuple[str, ...]:
    """`kinds` and every kind they are derived from (a trend's base, combo's parts and theirs), lower stages first
    where one is derived from another: what must be loaded to run them."""
    needed: list[str] = []

    def add(kind: str) -> None:
        for part in parts_of(kind):
            add(part)
        if kind not in needed:
            needed.append(kind)

    for kind in kinds:
        add(kind)
    return tuple(needed)


#: The combination kind: the standardised sum of these two trend kinds' values (both must be in --monitors).
COMBO = "combo"
COMBO_PARTS = ("mcdropout-trend", "lstm-trend")
#: Derived kinds of the default full study: the trends of the best white-box kind and the best autoencoder in
#: a 24-run check on the mountain track, and their combination.
DEFAULT_DERIVED = (*COMBO_PARTS, COMBO)
