"""The scene pipeline (settle -> observe -> plan -> execute -> rows) and the executors that run it
in parallel. Names are re-exported lazily, so ``activegrasp.pipeline.executor`` alone pulls in no
MuJoCo (a cluster driver can import it without the simulator)."""

import importlib

_EXPORTS = {
    "Executor": "executor", "LocalExecutor": "executor", "make_executor": "backends", "Backend": "executor",
    "RayExecutor": "ray_executor",
    "grasp_row": "rows", "jsonable_row": "rows", "scene_row": "rows",
    "ObservedScene": "scene", "SceneRunner": "scene", "SceneSetup": "scene", "SceneJob": "jobs", "scene_jobs": "jobs",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(importlib.import_module(f"activegrasp.pipeline.{_EXPORTS[name]}"), name)
    raise AttributeError(f"module 'activegrasp.pipeline' has no attribute {name!r}")
