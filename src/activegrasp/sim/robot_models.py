"""Where the robots' MJCF models are found: MuJoCo Menagerie's folders, unchanged, never copied into this
repository. In this order: a ``--robots-dir`` holding Menagerie's layout (``wonik_allegro/right_hand.xml``,
``kuka_iiwa_14/iiwa14.xml``, ...), the folder ``MENAGERIE_ROOT`` names (as the ``mujoco-menagerie`` package reads
it), and the ``mujoco-menagerie`` package's cache (which downloads a model on its first use). What is missing is
said in one line with what to install or point to."""

from __future__ import annotations

import functools
import os
from pathlib import Path

from activegrasp.errors import InputError

HOW = ("install the models with `pip install mujoco-menagerie` (it downloads them on first use), or give "
       "--robots-dir DIR (or MENAGERIE_ROOT=DIR) with MuJoCo Menagerie's folders in it")


def model_file(folder: str, file: str, robots_dir: str | os.PathLike | None = None, download: bool = True) -> Path:
    """The path of Menagerie's ``folder/file`` (e.g. ``wonik_allegro``, ``right_hand.xml``). ``download``: let the
    ``mujoco-menagerie`` package fetch it when no folder holds it (never in tests)."""
    for root, where in ((robots_dir, "--robots-dir"), (os.environ.get("MENAGERIE_ROOT"), "MENAGERIE_ROOT")):
        if root is None or root == "":
            continue
        base = Path(root)
        if not base.is_dir():
            raise InputError(f"{where} {base} is not a folder; {HOW}")
        path = base / folder / file
        if not path.is_file():
            raise InputError(f"{where} {base} holds no {folder}/{file}; {HOW}")
        return path
    if not download:
        raise InputError(f"no robot models folder is given for {folder}/{file}; {HOW}")
    try:
        import mujoco_menagerie
    except ImportError:
        raise InputError(f"the robot model {folder}/{file} is not here; {HOW}") from None
    try:
        path = mujoco_menagerie.get(folder).path() / file
    except mujoco_menagerie.MenagerieError as exc:
        raise InputError(f"mujoco-menagerie could not give {folder} ({str(exc).splitlines()[0]}); {HOW}") from None
    if not path.is_file():
        raise InputError(f"mujoco-menagerie's {folder} holds no {file}; {HOW}")
    return path


def load_spec(path: Path):
    """``mujoco.MjSpec`` of a model file; a file MuJoCo cannot read or compile is a one-line error."""
    import mujoco

    try:
        spec = mujoco.MjSpec.from_file(str(path))
        spec.compile()
    except ValueError as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise InputError(f"{path} is not a model MuJoCo compiles ({first}); give Menagerie's unchanged file") from None
    return spec


@functools.lru_cache(maxsize=16)
def check_robot(robot: str, robots_dir: str | None = None, download: bool = True) -> tuple[str, ...]:
    """Refuse, in one line, a robot that is not here or whose files are missing, fail to compile or lack what its
    description names (before anything is written); the robot's identity (:func:`robot_identity`) when it is good."""
    from activegrasp.portable import folder_ref
    from activegrasp.sim.robot import ROBOTS, robot_spec

    spec = robot_spec(robot, robots_dir, download)  # every check of the files and the descriptions
    try:
        spec.compile()
    except ValueError as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise InputError(f"the {robot} robot does not compile from its model files ({first}); give Menagerie's "
                         "unchanged folders") from None
    r = ROBOTS[robot]
    return tuple(folder_ref(model_file(d.menagerie, d.file, robots_dir, download).parent) for d in (r.arm, r.hand))


def robot_identity(settings: dict) -> dict:
    """A config's settings as records hold them: ``robot`` and its models by name and content
    (``robot_models``: Menagerie's folders as ``NAME@sha256:...``) in place of where they were found
    (``robots_dir``), and where plans are optimised (``plan_space``); all left out for the built-in floating hand, so
    its records stay as they were."""
    out = dict(settings)
    robot, robots_dir, space = out.pop("robot", None), out.pop("robots_dir", None), out.pop("plan_space", None)
    if robot:
        out["robot"] = robot
        out["robot_models"] = list(check_robot(robot, robots_dir))
        if space is not None:
            out["plan_space"] = space
    return out
