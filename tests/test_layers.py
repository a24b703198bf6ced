"""Imports point down (the layers of the README's Layout section): each layer, imported alone in a fresh process, pulls in none of the
heavy libraries of the layers it must not depend on."""

import subprocess
import sys

import pytest

LAYERS = [
    ("activegrasp.geometry.grasp", ("mujoco", "torch")),
    ("activegrasp.perception", ("mujoco", "torch")),
    ("activegrasp.metrics", ("mujoco", "torch")),
    ("activegrasp.rng", ("mujoco", "torch", "scipy")),
    ("activegrasp.data.store", ("mujoco", "torch")),
    ("activegrasp.planning.heuristic", ("mujoco", "torch")),
    ("activegrasp.sim", ("torch",)),
    ("activegrasp.sim.trial", ("torch",)),
    ("activegrasp.sim.render", ("torch",)),
    ("activegrasp.models", ("mujoco",)),
    ("activegrasp.training", ("mujoco", "activegrasp.evaluation", "activegrasp.pipeline", "activegrasp.sim")),
    ("activegrasp.planning.map_inference", ("mujoco", "activegrasp.sim")),
    ("activegrasp.planning.model_planner", ("mujoco", "activegrasp.sim")),
    ("activegrasp.pipeline.scene", ("torch",)),
    ("activegrasp.pipeline.executor", ("mujoco", "torch")),
    ("activegrasp.collect", ("torch",)),
    ("activegrasp.experiment.layout", ("mujoco", "torch", "numpy")),
    ("activegrasp.experiment.config", ("mujoco", "torch")),
    ("activegrasp.provenance", ("mujoco", "torch")),
    ("activegrasp.runtime", ("mujoco", "torch")),
    ("activegrasp.cli.main", ("mujoco", "torch")),  # commands import their library only when run
]


@pytest.mark.parametrize("module, forbidden", LAYERS, ids=[m for m, _ in LAYERS])
def test_layer_does_not_import(module, forbidden):
    code = f"import sys, {module}; print(','.join(m for m in {forbidden!r} if m in sys.modules))"
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip() == "", f"{module} imports {p.stdout.strip()}"


def test_every_command_has_its_own_module():
    import importlib

    from activegrasp.cli.main import COMMANDS

    for name in COMMANDS:
        mod = importlib.import_module(f"activegrasp.cli.{name}")
        assert callable(mod.add_arguments) and callable(mod.run) and callable(mod.human) and mod.HELP
