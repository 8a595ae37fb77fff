"""Shared fixtures: small synthetic recordings made by the tests themselves (never ../shared)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from selforacle.sim.synthetic import road_frames, write_recording

torch.set_num_threads(1)


@pytest.fixture(scope="session")
def nominal_frames() -> np.ndarray:
    return road_frames(160, seed=1)


@pytest.fixture(scope="session")
def nominal_recording(tmp_path_factory, nominal_frames):
    root = tmp_path_factory.mktemp("rec") / "nominal-run"
    write_recording(root, nominal_frames[:120])
    return root


@pytest.fixture(scope="session")
def test_recording(tmp_path_factory, nominal_frames):
    """Held-out frames with a misbehaviour column (all zeros)."""
    root = tmp_path_factory.mktemp("rec") / "test-run"
    write_recording(root, nominal_frames[120:], misbehaviour=np.zeros(40, dtype=int))
    return root
