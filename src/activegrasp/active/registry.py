"""The registry of query arms: one place that the bandit, the CLI's choices, the ablations and the
report read. No torch at import: the CLI lists the arms without loading a network.

An arm is a class ``Arm(arms: QueryArms)`` with ``name`` and ``query(obj, size, seed) -> Query``;
registering an :class:`ArmSpec` (its name, the ``--strategy`` that plays it alone, where its class
lives, whether it needs an ensemble) is all a new arm needs: see ``arm_bald.py`` for one in a file
of its own.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass

from activegrasp.errors import ParameterError


@dataclass(frozen=True)
class ArmSpec:
    name: str  # stored in the run's data and logs
    alone: str  # the --strategy that plays this arm alone
    target: str  # "module:Class" of its implementation
    needs_ensemble: bool  # its objective reads the members of an ensemble
    description: str


_ARMS: dict[str, ArmSpec] = {}
MAX_NAME = 16


def register(spec: ArmSpec) -> ArmSpec:
    """Add an arm (a name or a strategy taken by another arm is refused)."""
    if not spec.name or len(spec.name.encode()) > MAX_NAME:
        raise ParameterError("arm", f"name {spec.name!r} must be 1 to {MAX_NAME} bytes (the run's data store it at that width)")
    taken = {s.alone for s in _ARMS.values() if s.name != spec.name}
    if spec.alone in taken or spec.alone in BASE_STRATEGIES:
        raise ParameterError("arm", f"strategy name {spec.alone!r} of arm {spec.name!r} is taken")
    _ARMS[spec.name] = spec
    return spec


def unregister(name: str) -> None:
    _ARMS.pop(name, None)


def spec(name: str) -> ArmSpec:
    if name not in _ARMS:
        raise ParameterError("arm", f"must be one of {', '.join(_ARMS)}, got {name!r}")
    return _ARMS[name]


def names() -> tuple[str, ...]:
    """Every registered arm, in registration order."""
    return tuple(_ARMS)


def load(name: str) -> type:
    module, cls = spec(name).target.split(":")
    return getattr(importlib.import_module(module), cls)


BASE_STRATEGIES = ("ucb", "round-robin", "random", "uncertainty+success")
MIXED = {"uncertainty+success": (("max_uncertainty", 3), ("max_success", 1))}
"""Fixed mixtures: each arm in turn for its count of pulls (3 max-uncertainty queries, then the planner's own grasp)."""


def strategies() -> tuple[str, ...]:
    """The bandit's strategies: UCB, the two baselines, the fixed mixtures, and each registered arm alone."""
    return (*BASE_STRATEGIES, *(s.alone for s in _ARMS.values()))


def arms_played(strategy: str) -> tuple[str, ...]:
    """The arms a strategy must have: the one of a single-arm strategy, those of a mixture, none for the others."""
    alone = arm_alone(strategy)
    return (alone,) if alone is not None else tuple(a for a, _ in MIXED.get(strategy, ()))


def arm_alone(strategy: str) -> str | None:
    """The arm a single-arm strategy plays (None for ucb, round-robin, random)."""
    return next((s.name for s in _ARMS.values() if s.alone == strategy), None)


PAPER_ARMS = ("max_success", "max_uncertainty", "explore")
register(ArmSpec("max_success", "success", "activegrasp.active.arms:MaxSuccess", False,
                 "MAP inference: argmax log p(success | q, z) + w log p(q | z), the planner's objective"))
register(ArmSpec("max_uncertainty", "uncertainty", "activegrasp.active.arms:MaxUncertainty", False,
                 "argmax 0.5 sigmoid(log p(q | z)) + min(p, 1 - p): the paper's (aleatoric) uncertainty"))
register(ArmSpec("explore", "explore", "activegrasp.active.arms:Explore", False,
                 "the least likely of 50 prior samples"))
register(ArmSpec("bald", "bald", "activegrasp.active.arm_bald:Bald", True,
                 "argmax BALD(q) (the ensemble's mutual information) inside the prior's support"))
register(ArmSpec("thompson", "thompson", "activegrasp.active.arm_thompson:Thompson", True,
                 "MAP inference in one randomly drawn ensemble member (Thompson sampling)"))
