"""Benchmarks (scripts, not tests): each writes its figures to a results file in this folder."""
