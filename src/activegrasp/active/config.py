"""Algorithm 1's settings (:class:`ActiveConfig`) and the named random streams of an active run."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from activegrasp.active import registry
from activegrasp.active.arms import ArmConfig
from activegrasp.active.recipes import recipe as get_recipe
from activegrasp.errors import ParameterError
from activegrasp.pipeline.jobs import SceneJob
from activegrasp.planning.map_inference import MapConfig
from activegrasp.rng import child_seed

KEY_OBJECT, KEY_SCENE, KEY_UPDATE, KEY_REPLAY, KEY_PROBE, KEY_RESTART = 0xB10C, 0x5CE7E, 0x0DA7E, 0x4E91A, 0x940BE, 0x5E7A27


N_PROBE = 256


@dataclass(frozen=True)
class ActiveConfig:
    """Algorithm 1's settings (defaults: the paper's)."""

    objects: tuple[str, ...]
    rounds: int = 128
    queries_per_round: int = 16
    full_update_every: int = 4
    epochs: int = 5
    lr: float = 1e-5
    batch_size: int = 16
    strategy: str | None = None  # None: the recipe's (ucb for every recipe so far)
    ucb_c: float = math.sqrt(2)
    object_every: int = 5
    seed: int = 0
    objects_dir: str | None = None
    arms: ArmConfig = field(default_factory=ArmConfig)
    map: MapConfig = field(default_factory=MapConfig)
    recipe: str = "paper"
    arm_names: tuple[str, ...] | None = None  # None: the recipe's (paper: its three; ensemble: every registered arm)
    recipe_changes: dict = field(default_factory=dict)  # fields of the recipe changed (an ablation), see recipes.CHANGEABLE
    robot: str | None = None  # None: the built-in floating hand; else a robot from its model files (SceneSetup)
    robots_dir: str | None = None
    plan_space: str = "joints"  # with a robot: the optimising arms plan in its joints, or in the palm's pose ("palm")

    def __post_init__(self) -> None:
        if self.robot:
            from activegrasp.sim.robot_identity import check_robot

            check_robot(self.robot, self.robots_dir)
        if self.plan_space not in ("joints", "palm"):
            raise ParameterError("plan_space", f"must be joints or palm, got {self.plan_space!r}")
        rec = get_recipe(self.recipe, self.recipe_changes)
        if self.strategy is None:
            object.__setattr__(self, "strategy", rec.strategy)
        if self.arm_names is None:
            object.__setattr__(self, "arm_names", registry.names() if rec.all_arms else registry.PAPER_ARMS)
        object.__setattr__(self, "arm_names", tuple(self.arm_names))
        for a in self.arm_names:
            registry.spec(a)  # an unknown arm is refused here
        if not self.arm_names:
            raise ParameterError("arm_names", "names no arm")
        for k in ("rounds", "queries_per_round", "full_update_every", "epochs", "batch_size", "object_every"):
            v = getattr(self, k)
            if not isinstance(v, int) or v < 1:
                raise ParameterError(k, f"must be a positive integer, got {v!r}")
        if self.rounds * self.queries_per_round > 10**6:
            raise ParameterError("rounds", f"x queries_per_round is {self.rounds * self.queries_per_round}; at most 1000000")
        if not (math.isfinite(self.lr) and self.lr > 0):
            raise ParameterError("lr", f"must be a positive finite number, got {self.lr}")
        if self.strategy not in registry.strategies():
            raise ParameterError("strategy", f"must be one of {', '.join(registry.strategies())}, got {self.strategy!r}")
        missing = [a for a in registry.arms_played(self.strategy) if a not in self.arm_names]
        if missing:
            raise ParameterError("strategy", f"{self.strategy!r} plays {', '.join(missing)}, not one of this run's arms ({', '.join(self.arm_names)})")
        if not self.objects:
            raise ParameterError("objects", "selects no object")

    @property
    def recipe_settings(self):
        return get_recipe(self.recipe, self.recipe_changes)

    @property
    def setup(self):
        """The world the queries are made in (the oracle's): the objects of ``objects_dir`` besides the built-in ones."""
        from activegrasp.pipeline.scene import SceneSetup

        return SceneSetup(self.objects_dir, robot=self.robot, robots_dir=self.robots_dir)

    def job(self, t: int) -> SceneJob:
        """The scene of query ``t``: object block ``t // object_every`` picks a random object."""
        block = t // self.object_every
        rng = np.random.default_rng(child_seed(self.seed, KEY_OBJECT, block))
        name = self.objects[int(rng.integers(len(self.objects)))]
        return SceneJob(t, name, t, child_seed(self.seed, KEY_SCENE, t))
