"""The screen's variants (each the recipe with one change on) and where their files go in a screen folder."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from activegrasp.active.recipes import FALLBACK_SAMPLES
from activegrasp.errors import InputError

UPDATE_FIELDS = frozenset({"round_epochs", "round_lr", "replay", "full_schedule", "full_epochs", "full_lr", "patience",
                           "query_share", "max_query_weight", "common_draws", "full_start"})
"""Recipe fields that change how the model learns (not which queries it asks): a variant that changes one has a
no-query control of its own. (``judge_scenes`` changes the full updates too, but the control has no oracle to judge
with: a judged variant's control is the default's.)"""
STOP_BELOW = 0.05
RANDOM_PRIOR_SCALE = 1.0
"""beta of the ``random-prior`` variant: untrained, a random prior network's logits differ by about one between
members (ours, not tuned: Osband et al. choose it by validation)."""
DEFAULT = "default"


@dataclass(frozen=True)
class Variant:
    name: str
    description: str
    strategy: str | None = None  # None: the recipe's
    changes: dict = field(default_factory=dict)  # recipe fields changed (recipes.CHANGEABLE)
    train_changes: dict = field(default_factory=dict)  # TrainConfig fields changed: the variant's own initial model

    @property
    def own_initial(self) -> bool:
        """The variant starts from an initial model of its own: the part's, refitted with ``train_changes``."""
        return bool(self.train_changes)

    @property
    def own_control(self) -> bool:
        return bool(set(self.changes) & UPDATE_FIELDS) or self.own_initial


VARIANTS = {v.name: v for v in (
    Variant(DEFAULT, "the recipe as it is (the part's own active run and control)"),
    Variant("uncertainty", "max uncertainty alone", strategy="uncertainty"),
    Variant("bald", "BALD alone (the ensemble's mutual information)", strategy="bald"),
    Variant("round-robin", "the arms in turn (the authors' code's default)", strategy="round-robin"),
    Variant("uncertainty+success", "max uncertainty, every fourth query the planner's own grasp", strategy="uncertainty+success"),
    Variant("softrank", "each query's alternatives tried in an order drawn with P ~ rank^-1 (stochastic acquisition's "
            "softrank, Kirsch et al. 2023), not best first", changes={"softrank": 1.0}),
    Variant("judged", "full updates keep their best epoch on the planner's own grasps in 16 held-out scenes, labelled before "
            "each (judge.py); the queries leave those objects out", changes={"judge_scenes": 16}),
    Variant("judge-reward", "the bandit paid by each label's first-order gain on the planner's own grasps in 16 held-out "
            "scenes labelled every full round (judge_gain.py), ranked in its round, not by its surprise; the updates the "
            "default's (the judge set watched, not selected on); the queries leave those objects out",
            changes={"judge_scenes": 16, "judge_selects": False, "reward": "judge-gain"}),
    Variant("shrink-perturb", "full updates start from the heads shrunk and perturbed (Ash & Adams 2020)",
            changes={"full_start": "shrink"}),
    Variant("fresh-heads", "full updates start from new heads (a fixed budget of the recipe's full epochs)",
            changes={"full_start": "fresh"}),
    Variant("fallback", f"a query whose alternatives all collide labelled on the first free of {FALLBACK_SAMPLES} prior "
            "samples ranked by the planner's objective, not dropped (most such queries are on flat objects: plates, "
            "trays, discs, 6-29 % of whose heuristic grasps are free)", changes={"fallback_samples": FALLBACK_SAMPLES}),
    Variant("random-prior", f"every member a randomized prior function (Osband et al. 2018): its logit plus "
            f"{RANDOM_PRIOR_SCALE:g} times a fixed random network's, from an initial model refitted so (the part's "
            "encoder, data and settings)", train_changes={"random_prior_scale": RANDOM_PRIOR_SCALE}),
    # combinations of what led after seed 1: uncertainty+success's queries as data, fallback's labels on every query
    # (under 1 % without a free grasp), random-prior's online model
    Variant("uncertainty+success+fallback", "uncertainty+success and fallback together", strategy="uncertainty+success",
            changes={"fallback_samples": FALLBACK_SAMPLES}),
    Variant("uncertainty+success+fallback+random-prior", "uncertainty+success, fallback and random-prior together",
            strategy="uncertainty+success", changes={"fallback_samples": FALLBACK_SAMPLES},
            train_changes={"random_prior_scale": RANDOM_PRIOR_SCALE}),
    # on parts of the recipe the screen chose (ensemble-uncertainty): the recipe it replaced, as a variant
    Variant("ensemble", "the UCB bandit over every arm, and a query whose alternatives all collide dropped: the ensemble "
            "recipe, the default before the screen (a change only on parts of another recipe)", strategy="ucb",
            changes={"fallback_samples": 0}),
)}


def variant_names(text: str | None) -> tuple[str, ...] | None:
    """``--variants a,b``, the default first (None: every variant that changes the parts' recipe, :func:`changing`)."""
    if text is None:
        return None
    names = [s.strip() for s in text.split(",") if s.strip()]
    bad = [n for n in names if n not in VARIANTS]
    if bad or not names:
        raise InputError(f"--variants names {', '.join(bad) or 'nothing'}; the variants are {', '.join(VARIANTS)}")
    return tuple(dict.fromkeys([DEFAULT, *names]))


def run_dir(out: Path, k: int, name: str) -> Path:
    return out / f"s{k}" / name


def eval_file(out: Path, k: int, name: str, set_name: str, model: str) -> Path:
    return run_dir(out, k, name) / "eval" / set_name / f"{model}.json"


def changing(recipe_name: str, names: tuple[str, ...] | None) -> tuple[str, ...]:
    """Of ``names`` (None: every variant), the default and those that change recipe ``recipe_name``; naming one that
    changes nothing of it (its row would be the default's, e.g. ``fallback`` on ensemble-uncertainty) is refused."""
    from activegrasp.active.recipes import recipe

    base = recipe(recipe_name)

    def changes(v: Variant) -> bool:
        rec = recipe(recipe_name, v.changes)
        return v.name == DEFAULT or bool(v.train_changes) or rec != base or (v.strategy or base.strategy) != base.strategy

    if names is None:
        return tuple(n for n, v in VARIANTS.items() if changes(v))
    same = [n for n in names if not changes(VARIANTS[n])]
    if same:
        raise InputError(f"--variants {','.join(same)} change nothing of the parts' recipe {recipe_name} (their rows would "
                         f"be the default's); the variants that change it: {', '.join(changing(recipe_name, None))}")
    return names
