"""The process-wide bound on robot worlds (``pipeline/scene.py``): the least recently used world of any runner goes
first, whichever runner made it, and a runner that is gone leaves nothing counted. Exercised on fake runners (the
bookkeeping only: real robot worlds need ``../shared/robots``, see test_robot.py)."""

import gc
from collections import OrderedDict

from activegrasp.pipeline import scene


class FakeRunner:
    """Stands for a SceneRunner: its ``_worlds`` mapping is all the bound touches."""

    def __init__(self):
        self._worlds = OrderedDict()
        import weakref

        weakref.finalize(self, scene._forget_runner, id(self))

    def world(self, name):
        self._worlds.setdefault(name, object())
        scene._keep_robot_world(self, name)


def test_the_robot_world_bound_counts_every_runner_of_the_process(monkeypatch):
    monkeypatch.setattr(scene, "ROBOT_WORLDS_KEPT", 3)
    monkeypatch.setattr(scene, "_ROBOT_WORLDS", OrderedDict())
    a, b = FakeRunner(), FakeRunner()
    a.world("can")
    b.world("box")
    a.world("mug")
    a.world("can")  # used again: now the most recent
    b.world("jar")  # a fourth world: the least recent of all (b's box) goes
    assert list(a._worlds) == ["can", "mug"] and list(b._worlds) == ["jar"]
    assert len(scene._ROBOT_WORLDS) == 3
    del b
    gc.collect()
    assert [k[1] for k in scene._ROBOT_WORLDS] == ["mug", "can"]  # the gone runner's world is not counted
    a.world("bowl")
    assert list(a._worlds) == ["can", "mug", "bowl"]
