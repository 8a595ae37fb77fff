"""What a study step reads of the study it runs in (`selforacle.study.orchestrator.Study` is one): its settings,
its folder, its results store, its labelling and its executor, typed so that a step does not reach into `Any`."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any, Protocol

from selforacle.evaluation.store import ResultsStore
from selforacle.evaluation.study_results import Labelling
from selforacle.study.config import StudyConfig


class StudyContext(Protocol):
    """The study a step runs in."""

    cfg: StudyConfig
    out: Path
    store: ResultsStore
    labelling: Labelling

    def log(self, text: str) -> Any: ...

    def grid_runs(self) -> list: ...

    def run_jobs(self, jobs: list[tuple], func: Callable[..., Any], desc: str) -> None: ...

    def monitor_file(self, name: str) -> Path: ...

    def is_trained(self, name: str) -> bool: ...

    @property
    def collect_dirs(self) -> list[Path]: ...
