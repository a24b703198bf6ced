"""How the active learner asks and learns: the paper's recipe, the ensemble recipe (issue 19) and the screen's
choice, the default (issue 31).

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

``ensemble-uncertainty`` (the default): ``ensemble`` with two changes, chosen by the screen over three seeds
(``activegrasp screen``, docs/experiment.md): the queries are max uncertainty, every fourth one the planner's own grasp
(the fixed mixture ``uncertainty+success``, no bandit), and a query whose alternatives all collide is labelled on the
first free of ``fallback_samples`` prior samples ranked by the planner's objective (not dropped).

``teach``: the ensemble recipe with updates that do no harm and queries that keep their weight (issue 25).

* **Updates that do no harm.** Every full update fine-tunes the current heads (``full_lr`` constant,
  at most ``full_epochs`` epochs) and watches the initial model's held-out split of the training
  objects: it stops after ``patience`` epochs without a better held-out loss and keeps the best
  weights, the weights it started from included (the classifier and the prior each on its own loss).
* **Queries keep their weight.** In a full update each query counts up to ``max_query_weight``
  times, so that the queries make up at least ``query_share`` of the grasps while they are few; the
  final update is such a fine-tune, not a re-fit that forgets them.
* **Every query a label.** A query whose alternatives all collide is planned again from new starts
  (``replans`` times); one that still finds no free grasp is learnt as a failure, as the heuristic
  data's colliding grasps are (``fallback_samples`` > 0: before that, the first free one of that many prior
  samples ranked by the planner's objective is labelled instead). The ``on_policy`` arms' alternatives keep the planner's order (no
  diversity reordering), so their label is on the grasp the test planner would execute.
* **Common random numbers.** Each member's bootstrap resample of the heuristic grasps is drawn from
  a stream of its own, the same with and without queries, so the active run and its no-query control
  fit the same resamples of the heuristic data.

``final_fit = "fresh"`` (a change of any recipe, issue 31): the run's final model is fitted from scratch exactly as
the initial model was (its settings, encoder, seed and held-out objects) on the initial data plus the run's labels,
as the passive models are on theirs, so that active - passive at equal labels measures the queries alone; the
rounds' updates still steer the queries. Its no-query control is then the initial model itself.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from activegrasp.errors import ParameterError


@dataclass(frozen=True)
class ActiveRecipe:
    name: str
    reward: str  # "arm": each arm's own reward at planning time; "surprise": |label - p| after labelling; "judge-gain": the
    # label's first-order gain on the judge set, ranked in its round (activegrasp.active.judge_gain)
    collision_check: bool  # queries re-planned through their alternatives until collision-free
    n_candidates: int  # alternatives sent to the oracle per query
    min_distance: float  # standardised RMS distance to the round's earlier queries on the object (0: off)
    round_epochs: int | None  # None: the config's epochs (paper)
    round_lr: float | None  # None: the config's lr (paper)
    replay: int  # grasps replayed from earlier data per new label in a round update
    full_schedule: str  # "constant" (config.epochs at config.lr), "step" (the passive schedule) or "finetune"
    full_epochs: int | None
    full_lr: float | None
    all_arms: bool  # every registered arm (else the paper's three)
    patience: int = 0  # finetune: epochs without a better held-out loss before a full update stops
    query_share: float = 0.0  # full updates: the queries' least share of the grasps (by weight)
    max_query_weight: int = 1  # ... each query counted at most this many times
    replans: int = 0  # a query with no free alternative planned again from new starts, at most this often
    learn_infeasible: bool = False  # a query with no free grasp is learnt as a failure (else not a label)
    on_policy: tuple[str, ...] = ()  # arms whose alternatives keep the planner's order
    common_draws: bool = False  # bootstrap resamples of the heuristic grasps independent of the queries
    fallback_samples: int = 0  # after the re-plans: this many prior samples, the first free one labelled (0: off)
    judge_scenes: int = 0  # > 0: before each full update, the planner's grasps in this many held-out scenes labelled; the
    # full update keeps its classifier's best epoch on them (activegrasp.active.judge)
    judge_selects: bool = True  # with judge_scenes: the full updates' model selection on the judge set (False: the set is only
    # watched, and paid from with reward judge-gain)
    softrank: float = 0.0  # > 0: the alternatives tried in an order drawn with P ~ rank^-softrank (0: the arm's ranking)
    full_start: str = "warm"  # full updates start from the current heads ("warm"), them shrunk and perturbed ("shrink"), or new heads ("fresh")
    strategy: str = "ucb"  # the query strategy of a run that names none (activegrasp.active.registry.strategies)
    final_fit: str = "online"  # the run's final model: the last round's heads ("online"), or a model fitted from scratch as the
    # initial model was, on its data plus the run's labels ("fresh"; the rounds' heads still steer the queries)
    plan_ahead: bool = False  # round r + 1 planned with the model before round r's update, while that update runs
    # (activegrasp.active.ahead); needs rewards paid with the labels and no judge. Off in every recipe: measured at
    # paper scale, not level and slower on two cores (docs/benchmarks.md, "Planning a round ahead")

    def __post_init__(self) -> None:
        if self.full_schedule not in FULL_SCHEDULES:
            raise ParameterError("full_schedule", f"must be one of {', '.join(FULL_SCHEDULES)}, got {self.full_schedule!r}")
        if self.full_schedule == "finetune" and self.patience < 1:
            raise ParameterError("patience", f"must be a positive integer with the finetune schedule, got {self.patience!r}")
        if self.full_start not in FULL_STARTS:
            raise ParameterError("full_start", f"must be one of {', '.join(FULL_STARTS)}, got {self.full_start!r}")
        if self.full_start != "warm" and self.full_schedule == "constant":
            raise ParameterError("full_start", f"{self.full_start!r} needs a full schedule of its own (step or finetune), not constant")
        if self.final_fit not in FINAL_FITS:
            raise ParameterError("final_fit", f"must be one of {', '.join(FINAL_FITS)}, got {self.final_fit!r}")
        if not (math.isfinite(self.softrank) and self.softrank >= 0):
            raise ParameterError("softrank", f"must be a finite number >= 0, got {self.softrank!r}")
        if self.reward not in REWARDS:
            raise ParameterError("reward", f"must be one of {', '.join(REWARDS)}, got {self.reward!r}")
        if self.reward == "judge-gain" and not self.judge_scenes:
            raise ParameterError("reward", "judge-gain pays each label its gain on the judge set: set judge_scenes > 0")
        if self.judge_scenes and self.full_schedule == "constant":
            raise ParameterError("judge_scenes", "judges full updates with epochs to choose from (step or finetune), not constant")
        if self.plan_ahead and (self.reward != "surprise" or self.judge_scenes):
            raise ParameterError("plan_ahead", "plans a round before the last update has run: it needs rewards paid with the "
                                               f"labels (reward surprise, not {self.reward!r}) and no judge (judge_scenes 0)")
        if not 0.0 <= self.query_share < 1.0:
            raise ParameterError("query_share", f"must be in [0, 1), got {self.query_share}")
        for k in ("max_query_weight",):
            if not isinstance(getattr(self, k), int) or getattr(self, k) < 1:
                raise ParameterError(k, f"must be a positive integer, got {getattr(self, k)!r}")
        for k in ("replans", "fallback_samples", "judge_scenes"):
            if not isinstance(getattr(self, k), int) or getattr(self, k) < 0:
                raise ParameterError(k, f"must be a non-negative integer, got {getattr(self, k)!r}")


FULL_SCHEDULES = ("constant", "step", "finetune")
REWARDS = ("arm", "surprise", "judge-gain")
DELAYED = ("surprise", "judge-gain")
"""The rewards paid once the round's labels are in (the round's queries are then planned side by side)."""
FULL_STARTS = ("warm", "shrink", "fresh")
FINAL_FITS = ("online", "fresh")
SHRINK, PERTURB = 0.5, 0.01
"""``shrink``: every head weight w becomes SHRINK w + PERTURB e, e ~ N(0, 1) seeded by the update (Ash & Adams, NeurIPS
2020, propose shrink-and-perturb against warm starting; these two values are ours)."""
RECIPES = {
    "paper": ActiveRecipe("paper", "arm", False, 1, 0.0, None, None, 0, "constant", None, None, False),
    "ensemble": ActiveRecipe("ensemble", "surprise", True, 8, 0.5, 5, 1e-3, 4, "step", 30, 1e-3, True),
    "teach": ActiveRecipe("teach", "surprise", True, 8, 0.5, 3, 3e-4, 4, "finetune", 10, 1e-4, True, patience=2,
                          query_share=0.25, max_query_weight=4, replans=2, learn_infeasible=True,
                          on_policy=("max_success",), common_draws=True),
}
FALLBACK_SAMPLES = 128
"""Prior samples of ``fallback_samples`` where a recipe or a screen variant turns it on (ours: enough that a tray's,
6 % of whose heuristic grasps are free, holds a free one; scoring them is one batched forward pass, checking them the
oracle's collision test alone)."""
RECIPES["ensemble-uncertainty"] = dataclasses.replace(RECIPES["ensemble"], name="ensemble-uncertainty",
                                                      strategy="uncertainty+success", fallback_samples=FALLBACK_SAMPLES)
"""The screen's choice (issue 31): ``ensemble`` with its queries max uncertainty, every fourth the planner's own grasp
(no bandit), and a query whose alternatives all collide labelled on the first free of the prior's samples."""
DEFAULT = "ensemble-uncertainty"
SUMMARIES = {
    "ensemble-uncertainty": "the screen's choice: ensemble whose queries are max uncertainty, every fourth the planner's own "
                            "grasp, with no bandit, and a free prior sample labelled where every alternative collides",
    "ensemble": "5 bootstrap classifier members planned on their lower confidence bound; collision-checked, diverse queries "
                "chosen by the UCB bandit over every registered arm (bald and thompson need an ensemble), rewarded by the "
                "labels' surprise; updates that learn",
    "teach": "ensemble with full updates that fine-tune under early stopping on the initial model's held-out objects, "
             "queries that keep their weight, re-planned when none is free",
    "paper": "the paper's method exactly: one network, MAP, the paper's arms, rewards and updates",
}
"""One line per recipe, for the commands' help."""


def recipes_help() -> str:
    """Every recipe and its line, the default first."""
    names = [DEFAULT, *(n for n in RECIPES if n != DEFAULT)]
    return ", ".join(f"{n} ({'default, ' if n == DEFAULT else ''}{SUMMARIES[n]})" for n in names)
CHANGEABLE = ("round_epochs", "round_lr", "replay", "full_schedule", "full_epochs", "full_lr", "patience", "query_share",
              "max_query_weight", "replans", "learn_infeasible", "on_policy", "common_draws", "min_distance", "n_candidates",
              "fallback_samples", "full_start", "softrank", "judge_scenes", "judge_selects", "reward", "final_fit", "plan_ahead")
"""The fields an ablation may change (``ActiveConfig.recipe_changes``): one change of the recipe at a time."""


def recipe(name: str, changes: dict | None = None) -> ActiveRecipe:
    """The recipe ``name``, with ``changes`` (fields of :data:`CHANGEABLE`) applied."""
    if name not in RECIPES:
        raise ParameterError("recipe", f"must be one of {', '.join(RECIPES)}, got {name!r}")
    rec = RECIPES[name]
    if changes:
        bad = sorted(set(changes) - set(CHANGEABLE))
        if bad:
            raise ParameterError("recipe_changes", f"names {', '.join(bad)}; changeable: {', '.join(CHANGEABLE)}")
        changes = {k: tuple(v) if isinstance(v, list) else v for k, v in changes.items()}
        rec = dataclasses.replace(rec, **changes)
    return rec
