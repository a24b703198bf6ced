"""Shared fixtures. Tests that need the YCB meshes of ../shared skip when they are absent."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
YCB_DIR = REPO.parent / "shared" / "objects" / "ycb"


SHARED_FIXTURES = ("tiny_experiment", "finished_tiny_experiment")
"""Session fixtures too costly to build once per pytest-xdist worker: their tests run on one worker."""


def pytest_collection_modifyitems(config, items):
    for item in items:
        if set(SHARED_FIXTURES) & set(getattr(item, "fixturenames", ())):
            item.add_marker(pytest.mark.xdist_group("tiny_experiment"))


@pytest.fixture(scope="session")
def registry():
    from activegrasp.sim.catalogue import ObjectRegistry

    return ObjectRegistry.default()


@pytest.fixture(scope="session")
def ycb_objects(tmp_path_factory):
    if not YCB_DIR.is_dir():
        pytest.skip("../shared/objects/ycb is not here")
    from activegrasp.sim.mesh_objects import load_objects_dir

    return load_objects_dir(YCB_DIR, cache_dir=tmp_path_factory.mktemp("cache"))


@pytest.fixture(scope="session")
def can_world(registry):
    from activegrasp.sim.scene import SimWorld

    w = SimWorld(registry.get("can_00"))
    return w, w.settle(0, xy_yaw=np.zeros(3))


def power_grasp(obj_extents, table_height=0.6):
    """A hand-designed side power grasp: palm facing +x, thumb up, fingers wrapping the object."""
    from activegrasp.geometry.transforms import make_transform

    R = np.column_stack([[1, 0, 0], [0, 0, 1], [0, -1, 0]])
    T = make_transform(R, np.array([-obj_extents[0] / 2 - 0.02, 0.06, table_height + obj_extents[2] / 2]))
    j = np.zeros(16)
    j[12], j[13] = 1.2, 0.3
    return T, j


@pytest.fixture(scope="session")
def tiny_dataset(tmp_path_factory):
    """A real heuristic dataset: 4 objects x 2 scenes x 4 grasps (both labels present)."""
    from activegrasp.collect import CollectConfig, collect

    out = tmp_path_factory.mktemp("data") / "tiny.h5"
    collect(CollectConfig(objects=("can_01", "bottle_02", "box_02", "jar_00"), scenes_per_object=2, grasps_per_scene=4, seed=5), out, quiet=True)
    return out


@pytest.fixture(scope="session")
def tiny_model(tiny_dataset, tmp_path_factory):
    from activegrasp.training import TrainConfig, train_model

    out = tmp_path_factory.mktemp("model") / "tiny.pt"
    summary = train_model([str(tiny_dataset)], out, TrainConfig(epochs=4, ae_epochs=1, heldout_objects=("jar_00",)), quiet=True)
    return out, summary


@pytest.fixture(scope="session")
def tiny_experiment(tmp_path_factory):
    """The tiny experiment, run once without interruption: (folder, the summary, wall time [s]). Tests
    that change it work on a copy; the crash tests compare killed runs with it."""
    out = tmp_path_factory.mktemp("exp") / "tiny"
    t0 = time.perf_counter()
    r = last_json(run_cli("experiment", "--scale", "tiny", "--out", str(out), "--quiet", "--json"))
    return out, r, time.perf_counter() - t0


@pytest.fixture(scope="session")
def finished_tiny_experiment(tiny_experiment):
    """The folder of a finished tiny experiment."""
    return tiny_experiment[0]


@dataclass
class CliResult:
    returncode: int
    stdout: str
    stderr: str
    escaped: BaseException | None = None  # an exception that left main(): a traceback a user would see


def cli_in_process(argv: list[str], cwd: str | Path | None = None) -> CliResult:
    """Run ``activegrasp ARGV`` in this process through ``cli.main`` (what the console script calls), with
    stdout and stderr captured and the process-wide state it touches restored: the exit code, the output
    and the files are a user's, without the 4-5 s of a fresh interpreter's imports. An exception that
    escapes ``main`` is returned as ``escaped`` (a user would see its traceback) with exit code 1."""
    import contextlib
    import io
    import os
    import signal

    from activegrasp.cli.main import main

    out, err = io.StringIO(), io.StringIO()
    handler = signal.getsignal(signal.SIGINT)
    old_cwd = os.getcwd()
    escaped = None
    try:
        if cwd is not None:
            os.chdir(cwd)
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = main([str(a) for a in argv])
            except SystemExit as exc:  # argparse: usage errors exit 2
                code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
            except Exception as exc:  # noqa: BLE001 - reported to the test as a traceback would be
                escaped, code = exc, 1
    finally:
        os.chdir(old_cwd)
        signal.signal(signal.SIGINT, handler)
        from activegrasp.pipeline import executor

        executor.clear_interrupt()
    return CliResult(code, out.getvalue(), err.getvalue(), escaped)


def run_cli(*args, check=True, subprocess_=False):
    """Run ``activegrasp ARGS`` as a user would: in this process through the CLI's entry point (default),
    or as ``python -m activegrasp`` in a subprocess (``subprocess_=True``: signals, environment, a fresh
    interpreter)."""
    if subprocess_:
        p = subprocess.run([sys.executable, "-m", "activegrasp", *args], capture_output=True, text=True)
    else:
        p = cli_in_process(list(args))
        assert p.escaped is None, repr(p.escaped)
    if check:
        assert p.returncode == 0, p.stderr
    return p


def last_json(p):
    """The JSON summary: the last line of stdout."""
    return json.loads(p.stdout.strip().splitlines()[-1])


def objective_gradient_error(objective, obj, x: np.ndarray) -> float:
    """Relative error of an objective's autograd gradient at (14,) ``x`` against finite differences
    (SciPy's ``check_grad``), scaled by max(1, |gradient|)."""
    import torch
    from scipy.optimize import check_grad

    o = obj.double()

    def f(v):
        with torch.no_grad():
            return float(objective(torch.from_numpy(v)[None], o).value[0])

    def g(v):
        q = torch.from_numpy(v)[None].requires_grad_()
        (grad,) = torch.autograd.grad(objective(q, o).value.sum(), q)
        return grad[0].numpy()

    return check_grad(f, g, x, epsilon=1e-6) / max(1.0, float(np.linalg.norm(g(x))))


TINY_PARTS = ("experiment", "--scale", "tiny", "--seeds", "2", "--quiet", "--json")


@pytest.fixture(scope="session")
def parts(tmp_path_factory):
    """The parts of a tiny experiment of two seeds, built once by the one worker of the xdist group ``parts``
    (test_parts, test_screen): seed-0 and seed-1, one after the other; seed-1 again reusing seed-0's shared stages
    (``reused``) and again in a fresh interpreter whose torch runs its portable kernels (``other``: another machine's
    arithmetic)."""
    root = tmp_path_factory.mktemp("parts")
    out = {}
    for p in ("seed-0", "seed-1"):
        out[p] = last_json(run_cli(*TINY_PARTS, "--part", p, "--out", str(root / p)))
    out["reused"] = last_json(run_cli(*TINY_PARTS, "--part", "seed-1", "--reuse", str(root / "seed-0"), "--out", str(root / "reused")))
    env = {**os.environ, "ATEN_CPU_CAPABILITY": "default", "OMP_NUM_THREADS": "1"}
    p = subprocess.run([sys.executable, "-m", "activegrasp", *TINY_PARTS, "--part", "seed-1", "--out", str(root / "other")], env=env,
                       capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    out["other"] = last_json(p)
    return root, out
