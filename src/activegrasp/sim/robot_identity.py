"""A robot checked and named for the records: :func:`check_robot` refuses in one line what would fail later (before
anything is written), :func:`robot_identity` puts the robot and its models by content in a config's settings."""

from __future__ import annotations

import functools

from activegrasp.errors import InputError
from activegrasp.sim.robot_models import model_file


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
