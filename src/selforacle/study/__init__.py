"""The study: its configuration, the 72-run grid, the executors, the orchestrator and its white-box and
closed-loop steps. Nothing below this package imports from it."""

from selforacle.study.config import StudyConfig, parse_list, study_choices
from selforacle.study.orchestrator import Study, run_study

__all__ = ["Study", "StudyConfig", "parse_list", "run_study", "study_choices"]
