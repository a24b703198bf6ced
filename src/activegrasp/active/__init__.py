"""Active grasp learning: the three query arms, the bandit, the oracle and Algorithm 1."""

from activegrasp.active.arms import ARMS, ArmConfig, Query, QueryArms, UncertaintyObjective, squash
from activegrasp.active.bandit import STRATEGIES, Bandit
from activegrasp.active.config import ActiveConfig
from activegrasp.active.control import run_control
from activegrasp.active.journal import summarise_run
from activegrasp.active.loop import run_active
from activegrasp.active.oracle import ActiveWorker, Oracle, SimOracle

__all__ = [
    "ARMS",
    "STRATEGIES",
    "ActiveConfig",
    "ActiveWorker",
    "ArmConfig",
    "Bandit",
    "Oracle",
    "Query",
    "QueryArms",
    "SimOracle",
    "UncertaintyObjective",
    "run_active",
    "run_control",
    "squash",
    "summarise_run",
]
