"""How the active learner asks and learns: the paper's recipe and the ensemble recipe (issue 19).

``paper``: the paper's method exactly. Each arm's own reward (squashed objective plus offset), paid
when the query is planned; colliding queries are labelled failures without re-planning; the round
update is ``epochs`` Adam steps at ``lr`` on the round's queries, every ``full_update_every``-th round
the same on the heuristic training split plus all queries; the paper's three arms.

``ensemble``: what the paper's run showed missing, fixed.

* **Queries worth a label.** Each query sends its arm's ranked alternatives to the oracle, which
  checks them for collisions in the scene (as test plans are) and executes the first free one; a
  query with none free is recorded but is not a label. Alternatives closer than ``min_distance``
  (RMS over the 14 standardised dimensions) to an earlier query on the same object in the round go
  last: no near-duplicates.
* **Rewards on one scale.** Every arm is paid the surprise of its label under the model before the
  update, |y - p|, in [0, 1] for all arms (0 for a query that found no free grasp), once the round's
  labels are in (delayed rewards, see :mod:`activegrasp.active.bandit`).
* **Updates that learn.** The round update trains ``round_epochs`` epochs at ``round_lr`` on the
  round's labels plus ``replay`` times as many grasps drawn from everything labelled before (so it
  moves the model where the new data are without forgetting); the full update trains on all the
  data with the passive model's step schedule (``full_lr``, divided by 10 at 1/3 and 2/3 of
  ``full_epochs``), each ensemble member on its own bootstrap resample.
* **All registered arms**, the ensemble's BALD and Thompson among them.
"""

from __future__ import annotations

from dataclasses import dataclass

from activegrasp.errors import ParameterError


@dataclass(frozen=True)
class ActiveRecipe:
    name: str
    reward: str  # "arm": each arm's own reward at planning time; "surprise": |label - p| after labelling
    collision_check: bool  # queries re-planned through their alternatives until collision-free
    n_candidates: int  # alternatives sent to the oracle per query
    min_distance: float  # standardised RMS distance to the round's earlier queries on the object (0: off)
    round_epochs: int | None  # None: the config's epochs (paper)
    round_lr: float | None  # None: the config's lr (paper)
    replay: int  # grasps replayed from earlier data per new label in a round update
    full_schedule: str  # "constant" (config.epochs at config.lr) or "step" (the passive schedule)
    full_epochs: int | None
    full_lr: float | None
    all_arms: bool  # every registered arm (else the paper's three)


RECIPES = {
    "paper": ActiveRecipe("paper", "arm", False, 1, 0.0, None, None, 0, "constant", None, None, False),
    "ensemble": ActiveRecipe("ensemble", "surprise", True, 8, 0.5, 5, 1e-3, 4, "step", 30, 1e-3, True),
}
DEFAULT = "ensemble"


def recipe(name: str) -> ActiveRecipe:
    if name not in RECIPES:
        raise ParameterError("recipe", f"must be one of {', '.join(RECIPES)}, got {name!r}")
    return RECIPES[name]
