"""Agents from outside SelfOracle: entry points, `module:factory` specs, TorchScript and ONNX files.

An agent spec (for `sim run --agent`, `drive --agent`, `sdc grid --models`, `study --models`) is, besides the
built-in model names and `sdc train` files that `selforacle.sdc.agent.load_agent` reads:

- a name in the `selforacle.agents` entry-point group (``mycar = "mypkg.agents:make_car"``);
- ``module:factory``, an importable callable;
- a TorchScript file (`torch.jit.save`) of a driving network with the built-in models' contract: input
  (N, 3, 66, 200) float32 YUV in [0, 255] (DAVE-2's preprocessing), output the steering, shape (N,) or (N, 1);
- an ONNX file (`*.onnx`) of such a network, channels first or last, run on onnxruntime
  (`selforacle.sdc.agent.OnnxAgent`).

A factory is called as ``factory(speed_limit=...)`` (or with no arguments when it takes none) and returns an agent:
a callable ``agent(frame, telemetry) -> (steering, throttle)``, optionally with ``reset()``.
"""

from __future__ import annotations

import importlib
import importlib.metadata
import inspect
import re
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

from selforacle.errors import DataError

#: Entry-point group through which other packages add driving agents.
ENTRY_POINT_GROUP = "selforacle.agents"
_FACTORY = re.compile(r"^[A-Za-z_][\w.]*:[A-Za-z_][\w.]*$")


def plugin_agents() -> dict[str, importlib.metadata.EntryPoint]:
    """Installed agent plugins: entry-point name -> entry point (nothing imported yet)."""
    return {ep.name: ep for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP)}


def is_factory_spec(spec: str) -> bool:
    """True for 'package.module:callable' (and not for a path such as C:/model.pt)."""
    return bool(_FACTORY.match(spec)) and not Path(spec).exists()


def is_torchscript(path: Path) -> bool:
    """A TorchScript archive: a zip file with a code/ folder (torch.save files have none)."""
    if not zipfile.is_zipfile(path):
        return False
    with zipfile.ZipFile(path) as archive:
        return any("/code/" in name or name.startswith("code/") for name in archive.namelist())


def call_factory(factory: Callable[..., Any], what: str, speed_limit: float) -> Any:
    """factory(speed_limit=...) when it takes that argument, else factory(); it must return a callable agent."""
    if not callable(factory):
        raise DataError(f"agent {what!r} is not callable")
    try:
        params = inspect.signature(factory).parameters
    except (TypeError, ValueError):
        params = {}
    takes = "speed_limit" in params or any(p.kind == p.VAR_KEYWORD for p in params.values())
    agent = factory(speed_limit=speed_limit) if takes else factory()
    if not callable(agent):
        raise DataError(f"agent factory {what!r} returned {type(agent).__name__}, not a callable agent")
    return agent


def load_factory(spec: str) -> Callable[..., Any]:
    """Import 'module:attr' (attr may be dotted); DataError when it cannot be imported."""
    module_name, _, attr = spec.partition(":")
    try:
        obj: Any = importlib.import_module(module_name)
    except ImportError as exc:
        raise DataError(f"agent {spec!r}: cannot import {module_name} ({exc})") from None
    for part in attr.split("."):
        if not hasattr(obj, part):
            raise DataError(f"agent {spec!r}: {module_name} has no attribute {attr!r}")
        obj = getattr(obj, part)
    return obj


def plugin_or_factory_agent(spec: str, speed_limit: float) -> Any | None:
    """The agent of an entry-point name or a module:factory spec; None when `spec` is neither."""
    plugins = plugin_agents()
    if spec in plugins:
        try:
            factory = plugins[spec].load()
        except Exception as exc:  # a broken plugin is bad input, reported in one line
            raise DataError(f"agent plugin {spec!r} ({plugins[spec].value}) failed to load: {exc}") from None
        return call_factory(factory, spec, speed_limit)
    if is_factory_spec(spec):
        return call_factory(load_factory(spec), spec, speed_limit)
    return None


def agent_names() -> tuple[str, ...]:
    """Every agent name a spec may use: the built-in models and the installed plugins."""
    from selforacle.sdc.models import MODELS

    return (*MODELS, *sorted(plugin_agents()))


def check_agent_spec(spec: str) -> str:
    """`spec` if it names an agent (built-in, plugin, existing file or importable module:factory); else raise."""
    from selforacle.errors import UnknownIdError

    if spec in agent_names() or Path(spec).is_file():
        return spec
    if is_factory_spec(spec):
        load_factory(spec)
        return spec
    raise UnknownIdError("driving model", spec, (*agent_names(), "module:factory", "PATH.pt", "PATH.onnx"))


def parse_agent_list(value: str) -> tuple[str, ...]:
    """'dave2,mypkg.cars:make,model.pt' -> the checked specs."""
    return tuple(check_agent_spec(v.strip()) for v in value.split(",") if v.strip())
