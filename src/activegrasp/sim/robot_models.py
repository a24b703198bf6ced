"""Where the robots' MJCF models are found: MuJoCo Menagerie's folders, unchanged, never copied into this
repository. In this order: a ``--robots-dir`` holding Menagerie's layout (``wonik_allegro/right_hand.xml``,
``kuka_iiwa_14/iiwa14.xml``, ...), the folder ``MENAGERIE_ROOT`` names (as the ``mujoco-menagerie`` package reads
it), and the ``mujoco-menagerie`` package's cache (which downloads a model on its first use). What is missing is
said in one line with what to install or point to."""

from __future__ import annotations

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

