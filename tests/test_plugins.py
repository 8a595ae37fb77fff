"""Plugins: a package made here declares a monitor kind and an agent through entry points, and `monitor train`,
`sim run` and `study --quick` use them with no change to selforacle; agents also come as module:factory specs
and TorchScript files."""

from __future__ import annotations

import json
import textwrap
from pathlib import Path

import pytest
import torch
from click.testing import CliRunner

from selforacle.cli import main
from selforacle.monitors import registry
from selforacle.sim.synthetic import road_frames, write_recording

PLUGIN = '''
"""A third-party plugin: a smaller SAE and a steady driver."""
from selforacle.monitors.sae import SAE


class TinyAE(SAE):
    kind = "tinyae"

    def __init__(self, *, hidden: int = 4, epochs: int = 2, **kwargs) -> None:
        super().__init__(hidden=hidden, epochs=epochs, **kwargs)


class SteadyAgent:
    def __init__(self, speed_limit: float) -> None:
        self.speed_limit, self.resets = speed_limit, 0

    def __call__(self, frame, telemetry):
        return 0.0, 0.5 if float(telemetry["speed"]) < 10 else 0.0

    def reset(self) -> None:
        self.resets += 1


def make_agent(speed_limit: float = 30.0) -> SteadyAgent:
    return SteadyAgent(speed_limit)
'''


@pytest.fixture()
def plugin(tmp_path, monkeypatch):
    """Install the plugin the way pip would (a package and its .dist-info) on a folder added to sys.path."""
    site = tmp_path / "site"
    (site / "so_plugin_demo").mkdir(parents=True)
    (site / "so_plugin_demo" / "__init__.py").write_text(PLUGIN)
    info = site / "so_plugin_demo-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: so-plugin-demo\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(textwrap.dedent("""\
        [selforacle.monitors]
        tinyae = so_plugin_demo:TinyAE

        [selforacle.agents]
        steady = so_plugin_demo:make_agent
        """))
    monkeypatch.syspath_prepend(str(site))
    monkeypatch.setenv("PYTHONPATH", str(site) + (":" + __import__("os").environ.get("PYTHONPATH", "")))
    monkeypatch.setattr(registry, "REGISTRY", dict(registry.REGISTRY))
    monkeypatch.setattr(registry, "_plugins_loaded", False)
    return site


def invoke(*args: str):
    result = CliRunner().invoke(main, list(args), catch_exceptions=False)
    assert result.exit_code == 0, result.output
    return result


def test_registry_lists_the_plugin_kind(plugin):
    assert "tinyae" in registry.kinds()
    assert registry.spec("tinyae").entry_point == "so_plugin_demo:TinyAE"
    assert "so-plugin-demo" in registry.spec("tinyae").description


def test_monitor_train_uses_the_plugin_kind(plugin, tmp_path):
    rec = tmp_path / "nominal"
    write_recording(rec, road_frames(40, seed=2))
    out = tmp_path / "tiny.pt"
    invoke("monitor", "train", "--kind", "tinyae", "--data", str(rec), "--out", str(out))
    info = json.loads(invoke("monitor", "info", str(out), "--json").output)
    assert info["kind"] == "tinyae" and info["params"]["hidden"] == 4


def test_sim_run_uses_plugin_factory_and_torchscript_agents(plugin, tmp_path):
    from selforacle.sdc.models import build_model

    script = tmp_path / "dave2-script.pt"
    torch.jit.script(build_model("dave2").eval()).save(str(script))
    for agent in ("steady", "so_plugin_demo:make_agent", str(script)):
        out = tmp_path / f"run-{len(list(tmp_path.iterdir()))}"
        result = invoke("sim", "run", "--track", "lake", "--agent", agent, "--out", str(out), "--laps", "1",
                        "--max-seconds", "1", "--quiet", "--json")
        summary = json.loads(result.output)
        assert summary["frames"] > 0, agent
        assert (out / "driving_log.csv").is_file()


def test_unknown_agent_lists_plugins(plugin, tmp_path):
    result = CliRunner().invoke(main, ["sim", "run", "--track", "lake", "--agent", "nosuch", "--out",
                                       str(tmp_path / "x"), "--max-seconds", "1", "--quiet"])
    assert result.exit_code == 2 and "steady" in result.output and "module:factory" in result.output


@pytest.mark.slow
def test_study_quick_uses_plugin_monitor_and_agent(plugin, tmp_path, monkeypatch):
    from selforacle.study import StudyConfig

    quick = StudyConfig.quick_config.__func__
    monkeypatch.setattr(StudyConfig, "quick_config",  # 10 simulated seconds instead of 45: CPU for the suite
                        classmethod(lambda cls, out, **kw: quick(cls, out, **{"max_seconds": 10.0, **kw})))
    out = tmp_path / "study"
    # the nominal data the study would collect (a lap each way, minutes): a small recording in its place
    write_recording(out / "data" / "collect-lake", road_frames(60, seed=4))
    result = invoke("study", "--quick", "--out", str(out), "--models", "steady", "--monitors", "tinyae",
                    "--conditions", "nominal", "--workers", "1")
    assert "report:" in result.output
    assert (out / "monitors" / "tinyae.pt").is_file()
    assert any(p.name.startswith("steady-lake-nominal") for p in (out / "grid" / "recordings").iterdir())
    report = Path(result.output.split("report:")[1].strip()).read_text()
    assert "tinyae" in report.lower()
