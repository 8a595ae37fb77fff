"""Rendering the study report from its stored results: report/report.md, report/report.html (self-contained) and
the plots (PNG and SVG), plus datasheet.md. Reads only the results store and the files the evaluation wrote
(`selforacle.evaluation.study_results`); never recomputes a metric and never imports `selforacle.study`.
"""

from __future__ import annotations

from selforacle.report.render import FORMATS, render_report

__all__ = ["FORMATS", "render_report"]
