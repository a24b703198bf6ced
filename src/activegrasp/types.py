"""Value types shared across layers."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class Preshape:
    """A grasp preshape: the palm frame in the world and the 16 joint angles [rad].

    ``config`` is the same grasp as the 14-D object-frame configuration (see
    :mod:`activegrasp.geometry.grasp`), in the *perceived* object frame.
    """

    world_T_palm: np.ndarray  # (4, 4)
    joints: np.ndarray  # (16,)
    config: np.ndarray  # (14,)
    planner: str
    grasp_type: str
    meta: dict = field(default_factory=dict)
    """Planner-specific numbers (``face``; ``p_success``, ``log_prior``, ``objective`` ...)."""
    alternatives: list[Preshape] = field(default_factory=list)
    """Other candidates of the same planning run, best first (a MAP run's other optimised starts),
    tried in this order when this one is infeasible."""
