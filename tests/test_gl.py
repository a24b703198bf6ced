"""The GL backend is chosen from what loads, and nothing needs one (pictures are optional)."""

import os
import subprocess
import sys

import pytest

from activegrasp._gl import backend_loads, choose_gl_backend
from conftest import REPO


def _env(**kw):
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
    env.update(kw)
    return env


@pytest.mark.parametrize("available, expect", [
    ({"egl", "osmesa"}, "egl"), ({"osmesa"}, "osmesa"), ({"egl"}, "egl"), (set(), "disable"),
])
def test_the_first_backend_that_loads_is_chosen(available, expect):
    env = {}
    assert choose_gl_backend(env, loads=lambda b: b in available) == expect
    assert env["MUJOCO_GL"] == expect


def test_a_users_choice_wins_unless_it_cannot_load():
    env = {"MUJOCO_GL": "glfw"}
    assert choose_gl_backend(env, loads=lambda b: False) == "glfw"
    env = {"MUJOCO_GL": "egl"}
    assert choose_gl_backend(env, loads=lambda b: True) == "egl"
    env = {"MUJOCO_GL": "osmesa"}  # libOSMesa missing: `import mujoco` would fail, so no pictures instead
    assert choose_gl_backend(env, loads=lambda b: False) == "disable"


def test_import_mujoco_works_with_mujoco_gl_unset():
    """Regression: the package set MUJOCO_GL=osmesa without a GPU, and on a machine without libOSMesa
    ``import mujoco`` raised AttributeError, so nothing ran."""
    code = "import activegrasp, mujoco, os; print(os.environ['MUJOCO_GL'])"
    p = subprocess.run([sys.executable, "-c", code], env=_env(), capture_output=True, text=True, cwd=REPO)
    assert p.returncode == 0, p.stderr
    chosen = p.stdout.strip()
    assert chosen in ("egl", "osmesa", "disable")
    assert chosen == "disable" or backend_loads(chosen)


@pytest.mark.skipif(backend_loads("osmesa"), reason="libOSMesa loads here")
def test_asking_for_a_missing_osmesa_does_not_break_import():
    p = subprocess.run([sys.executable, "-c", "import activegrasp, mujoco, os; print(os.environ['MUJOCO_GL'])"],
                       env=_env(MUJOCO_GL="osmesa"), capture_output=True, text=True, cwd=REPO)
    assert p.returncode == 0 and p.stdout.strip() == "disable", p.stderr


def test_every_picture_command_works_without_a_backend(tmp_path):
    """With no GL at all the commands do their job and say the MuJoCo pictures were skipped."""
    p = subprocess.run([sys.executable, "-m", "activegrasp", "render", "--object", "can_00", "--grasps", "1",
                        "--out", str(tmp_path / "pics")], env=_env(MUJOCO_GL="disable"), capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    assert "skipped" in p.stdout and (tmp_path / "pics" / "scene_cloud.png").stat().st_size > 1000
    assert not (tmp_path / "pics" / "grasp_0.png").exists()
