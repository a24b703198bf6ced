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
    ("activegrasp.pipeline.executor", ("mujoco", "torch", "activegrasp.pipeline.ray_executor")),
    ("activegrasp.pipeline.backends", ("mujoco", "torch", "ray")),
    ("activegrasp.sim.mesh_objects", ("torch", "activegrasp.sim.catalogue")),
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


def _import_graph(src):
    """activegrasp module -> the activegrasp modules it imports anywhere (top level or inside functions)."""
    import ast

    mods = {}
    for f in src.rglob("*.py"):
        name = ".".join(f.relative_to(src).with_suffix("").parts)
        mods[name.removesuffix(".__init__")] = f
    graph = {}
    for name, f in mods.items():
        pkg = name if f.name == "__init__.py" else name.rsplit(".", 1)[0]
        deps = set()
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.Import):
                deps |= {a.name for a in node.names if a.name in mods}
            elif isinstance(node, ast.ImportFrom):
                m = node.module or ""
                if node.level:
                    base = pkg.split(".")[: len(pkg.split(".")) - node.level + 1]
                    m = ".".join(base + ([m] if m else []))
                for a in node.names:  # `from pkg import module` names the module, else the package itself
                    deps |= {f"{m}.{a.name}"} if f"{m}.{a.name}" in mods else {m} if m in mods else set()
        deps.discard(name)
        graph[name] = deps
    return graph


def _circles(graph):
    """The strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in graph:
        if v not in index:
            visit(v)
    return out


def test_no_import_circle():
    """No two modules import each other, directly or around a circle, not even inside a function."""
    from pathlib import Path

    src = Path(__file__).resolve().parents[1] / "src"
    graph = _import_graph(src)
    assert "activegrasp.pipeline.executor" in graph and len(graph) > 50
    assert _circles(graph) == []


def test_the_circle_finder_finds_a_circle(tmp_path):
    pkg = tmp_path / "activegrasp"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("def f():\n    from activegrasp import b\n")
    (pkg / "b.py").write_text("from activegrasp.a import f\n")
    (pkg / "c.py").write_text("from activegrasp import a\n")
    assert _circles(_import_graph(tmp_path)) == [["activegrasp.a", "activegrasp.b"]]


def test_algorithm_1_is_a_short_top_loop():
    """run_active reads like the paper's Algorithm 1 (resume, replay and logs live in its journal); run_control is
    the same loop without the queries."""
    import inspect

    from activegrasp.active import run_active, run_control

    for fn, most in ((run_active, 40), (run_control, 25)):
        src = inspect.getsource(fn)
        body = src[src.index('"""', src.index('"""') + 3) + 3:]  # after the docstring
        lines = [ln for ln in body.splitlines() if ln.strip() and not ln.strip().startswith("#")]
        assert len(lines) <= most, f"{fn.__name__}: {len(lines)} lines"
