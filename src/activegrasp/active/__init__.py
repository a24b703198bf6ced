"""Active grasp learning: the three query arms, the bandit, the oracle and Algorithm 1.

The names below load on first use (PEP 562), so that a command which reads only the arms' registry (the
CLI's parser, ``activegrasp info``) starts without importing torch and MuJoCo."""

import importlib

_WHERE = {
    "ARMS": "arms", "ArmConfig": "arms", "Query": "arms", "QueryArms": "arms", "UncertaintyObjective": "arms", "squash": "arms",
    "STRATEGIES": "bandit", "Bandit": "bandit",
    "ActiveConfig": "config",
    "run_control": "control",
    "summarise_run": "journal",
    "run_active": "loop",
    "ActiveWorker": "oracle", "Oracle": "oracle", "SimOracle": "oracle",
}
__all__ = sorted(_WHERE)


def __getattr__(name: str):
    if name not in _WHERE:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{_WHERE[name]}"), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(_WHERE))
