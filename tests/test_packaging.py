"""Packaging a user can depend on: a torch range (pip leaves an installed torch alone), the files a package ships."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
import torch
from packaging.requirements import Requirement
from packaging.version import Version

ROOT = Path(__file__).resolve().parent.parent
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())


def requirement(name: str) -> Requirement:
    reqs = [Requirement(r) for r in PYPROJECT["project"]["dependencies"]]
    return next(r for r in reqs if r.name == name)


def test_torch_is_a_range_that_holds_the_installed_torch():
    spec = requirement("torch").specifier
    assert not any(s.operator in ("==", "===") for s in spec), "torch must not be pinned to one version"
    assert Version("2.4") in spec and Version("2.13.0") in spec and Version("2.3") not in spec
    assert Version(torch.__version__.split("+")[0]) in spec


def test_albumentations_is_gone_and_nothing_imports_it():
    names = {Requirement(r).name for r in PYPROJECT["project"]["dependencies"]}
    assert "albumentations" not in names
    sources = "\n".join(p.read_text() for p in (ROOT / "src").rglob("*.py"))
    assert "import albumentations" not in sources and "from albumentations" not in sources


def test_package_files_exist():
    for name in ("LICENSE", "CITATION.cff", "CHANGELOG.md", "src/selforacle/py.typed"):
        assert (ROOT / name).is_file(), name
    assert "MIT License" in (ROOT / "LICENSE").read_text()
    citation = (ROOT / "CITATION.cff").read_text()
    assert "Misbehaviour Prediction for Autonomous Driving Systems" in citation and "Stocco" in citation


@pytest.mark.skipif(importlib.util.find_spec("setuptools") is None, reason="needs setuptools for an offline build")
def test_pip_install_keeps_the_installed_torch():
    """Offline: with --no-index pip can only succeed if every requirement, torch included, is already met."""
    out = subprocess.run([sys.executable, "-m", "pip", "install", "--dry-run", "--no-index", "--no-build-isolation",
                          "-e", str(ROOT)], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-2000:]
    would = [line for line in out.stdout.splitlines() if line.startswith("Would install")]
    assert would and "torch" not in would[0] and "selforacle" in would[0]
