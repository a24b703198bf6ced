"""Imports point down: perception and geometry never pull in MuJoCo; nothing here pulls in torch."""

import subprocess
import sys

import pytest


@pytest.mark.parametrize(
    "module, forbidden",
    [
        ("activegrasp.perception", "mujoco"),
        ("activegrasp.geometry.grasp", "mujoco"),
        ("activegrasp.planning.heuristic", "mujoco"),
        ("activegrasp.data.store", "mujoco"),
        ("activegrasp.sim.trial", "torch"),
        ("activegrasp.collect", "torch"),
    ],
)
def test_layer_does_not_import(module, forbidden):
    code = f"import sys, {module}; sys.exit(1 if {forbidden!r} in sys.modules else 0)"
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0, f"{module} imports {forbidden}"
