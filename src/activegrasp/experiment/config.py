"""The experiment's settings: the sizes of every stage per scale, and the test sets."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from activegrasp.errors import ParameterError

SCALES = ("tiny", "small", "paper")
PRIOR_WEIGHTS = (0.0, 0.1, 0.5, 1.0, 2.0)
"""The prior weights of the MAP objective swept for the passive and active models (seed 0, built-in
test set): log p(q | z) is often +14 to +31 against log p(success) near -0.5, so the prior term can
decide a plan on its own."""
EXPERIMENT_FORMAT = "activegrasp.experiment"
EXPERIMENT_FORMAT_VERSION = 5
"""2: test sets builtin / novel / meshes (every object of --objects-dir), the no-query control, evaluations
in eval/<set>/, stage records that say what they are. 3: the 216-object training catalogue, each heuristic
set on its own share of it, the low-object pinch, table stops in the trial. 4: recipes (model kind and
planner). 5: one frozen encoder per experiment (seed 0's; the variance stage trains its own for the encoder
source), checkpoints that name their encoder, parts. Older folders are refused (rerun into a new one)."""
TEST_OBJECTS_YCB = ("001_chips_can", "019_pitcher_base", "021_bleach_cleanser", "004_sugar_box", "006_mustard_bottle",
                    "073-a_lego_duplo", "053_mini_soccer_ball", "025_mug")
"""The paper's 8 test objects as named in the YCB layout."""
ABLATIONS = ("round-robin", "random", "success", "uncertainty", "explore")
"""The bandit ablations of the ``paper`` scale: the two baselines and each arm alone."""


@dataclass(frozen=True)
class Recipe:
    """How every model of an experiment is made and planned with (the same planner settings for all)."""

    name: str
    ensemble: int  # classifier members of every trained model (1: one network)
    pessimism: float  # kappa of the planner's lower confidence bound (0: the predictive mean)
    n_candidates: int  # prior samples ranked beside the optimised starts
    description: str


RECIPES = {
    "paper": Recipe("paper", 1, 0.0, 0, "the paper's method exactly: one classifier network, MAP over log p(success) + "
                    "0.5 log p(q | z) from 16 prior samples; active learning with the paper's three arms, their own "
                    "rewards and offsets, colliding queries labelled failures, updates of 5 epochs at 1e-5"),
    "ensemble": Recipe("ensemble", 5, 1.0, 0, "5 bootstrap classifier members on the shared encoder and prior; plans "
                       "maximise the members' lower confidence bound sigmoid(mean - 1 std of their logits) + 0.5 log p(q | z); "
                       "active learning with collision-checked, diverse queries, rewards from the labels' surprise, updates "
                       "that learn (1e-3 with replay; full updates on the passive schedule) and every registered arm, BALD "
                       "and Thompson among them"),
    "teach": Recipe("teach", 5, 1.0, 0, "the ensemble recipe's models and planner; active learning whose full updates "
                    "fine-tune at 1e-4 with early stopping on the initial model's held-out objects (the weights they start "
                    "from kept when no epoch is better), queries counted up to 4 times so that they are a quarter of a full "
                    "update's grasps, queries re-planned twice when no alternative is free and learnt as failures when none "
                    "is, max-success queries in the planner's order, and the heuristic bootstrap resamples shared with the "
                    "no-query control"),
    "ensemble-uncertainty": Recipe("ensemble-uncertainty", 5, 1.0, 0, "the ensemble recipe's models, planner and updates; "
                                   "its queries max uncertainty, every fourth one the planner's own grasp (no bandit), "
                                   "and a query whose alternatives all collide labelled on the first free of 128 prior "
                                   "samples (the screen's choice, issue 31)"),
}
DEFAULT_RECIPE = "ensemble-uncertainty"


ENCODERS = ("shared", "per-seed")
"""How the learning seeds get their frozen encoder: ``shared`` (seed 0's: the seeds differ in their heads only,
so their spread leaves out the encoder's, and a part of seed K > 0 rebuilds seed 0's initial model first) or
``per-seed`` (each seed's initial model pre-trains an autoencoder of its own: the seed spread holds the encoder's,
and a part needs nothing of another; one autoencoder more per seed, about 5 minutes at the paper's scale)."""
STUDY_PARTS = ("ablations", "variance")
"""The parts of an experiment besides its seed chains (``seed-K``: the heuristic data and evaluation, seed K's
models, active run, control, their evaluations, label efficiency, and for seed 0 the prior sweep and the
pictures): ``ablations`` (the bandit ablations from the seed-0 initial model) and ``variance`` (the seed spread's
sources around the seed-0 passive model). A part rebuilds what it needs of another (the heuristic data, the
seed-0 models, the seeds' encoders) from the same seeds; the merge checks that they came out the same."""


@dataclass(frozen=True, kw_only=True)
class ScaleConfig:
    """Sizes of every stage."""

    train_objects: tuple[str, ...] | None  # None: the whole built-in training set
    test_objects: tuple[str, ...] | None  # None: the built-in test set (the paper's 8)
    scenes_per_object: int
    grasps_per_scene: int
    n_sets: int
    initial_sets: int
    epochs: int
    ae_epochs: int
    rounds: int
    queries_per_round: int
    full_update_every: int
    poses_per_object: int  # of the paper's 8 test objects
    map_starts: int = 16
    map_iter: int = 40
    ablations: tuple[str, ...] = ()  # strategies run in place of the recipe's (seed 0), evaluated on the built-in test set
    novel_objects: tuple[str, ...] | None = None  # None: the whole built-in novel set
    poses_large: int = 5  # poses per object of the novel and mesh sets (many objects: objects, not poses, resolve)
    seeds: int = 1  # learning seeds when --seeds is not given
    prior_weights: tuple[float, ...] = PRIOR_WEIGHTS  # the sweep of the MAP prior weight (seed 0)
    objects_per_set: int | None = None  # training objects in each heuristic set (None: all); the sets rotate
    # through a seeded order of the catalogue, so that 10 sets of a fixed size cover all of it


SCALE_PRESETS = {
    # the test suite's: under 2 minutes on 2 cores
    "tiny": ScaleConfig(train_objects=("can_01", "bottle_02", "box_02", "jar_00"), test_objects=("pringles_can", "sugar_box"),
                        scenes_per_object=1, grasps_per_scene=3, n_sets=4, initial_sets=2, epochs=4, ae_epochs=1, rounds=3,
                        queries_per_round=6, full_update_every=2, poses_per_object=1, map_starts=4, map_iter=10,
                        ablations=("round-robin",), novel_objects=("novel_can_00", "novel_plate_01"), poses_large=1,
                        prior_weights=(0.0, 0.5)),
    # make demo's: a few minutes on 2 cores
    "small": ScaleConfig(train_objects=None, test_objects=None, scenes_per_object=1, grasps_per_scene=12, n_sets=10,
                         initial_sets=5, epochs=50, ae_epochs=8, rounds=6, queries_per_round=8, full_update_every=3,
                         poses_per_object=3, novel_objects=("novel_box_00", "novel_can_01", "novel_bar_00", "novel_plate_01"),
                         poses_large=2, objects_per_set=44, prior_weights=(0.5,)),
    # the paper's sizes: 10 sets of 924 grasps (9,240; the paper 8,988: 132 objects x 1 scene x 7 grasps,
    # each object of the 216 in about 6 sets), 128 x 16 queries, 25 poses per paper test object and
    # method (200 attempts per method, the paper 40), 5 poses of every novel and mesh object, 5 seeds
    "paper": ScaleConfig(train_objects=None, test_objects=None, scenes_per_object=1, grasps_per_scene=7, n_sets=10,
                         initial_sets=5, epochs=90, ae_epochs=30, rounds=128, queries_per_round=16, full_update_every=4,
                         poses_per_object=25, ablations=ABLATIONS, poses_large=5, seeds=5, objects_per_set=132),
}


@dataclass(frozen=True)
class ExperimentConfig:
    scale: str = "small"
    seed: int = 0
    seeds: int | None = None  # None: the scale's (paper 5, else 1)
    objects_dir: str | None = None  # mesh objects: a third test set of every object in the folder
    test_objects: tuple[str, ...] | None = None  # a subset of the folder's objects (default: every one)
    poses: int | None = None  # poses per object of every test set (default: the scale's)
    train_objects_dir: str | None = None  # mesh objects: the training set instead of the built-in catalogue
    recipe: str = DEFAULT_RECIPE
    part: str | None = None  # None: the whole experiment; else one part of it (PARTS), merged later by `activegrasp report --merge`
    initial_sets: int | None = None  # heuristic sets of the initial model (default: the scale's; 1: the low-data setting)
    encoders: str = "shared"  # ENCODERS: seed 0's frozen encoder for every learning seed, or one of its own per seed
    robot: str | None = None  # None: the built-in floating hand; else the robot every scene of the experiment is run with
    robots_dir: str | None = None  # where its model files are (else MENAGERIE_ROOT or the mujoco-menagerie package)

    def __post_init__(self) -> None:
        if self.robot:
            from activegrasp.sim.robot_identity import check_robot

            check_robot(self.robot, self.robots_dir)
        if self.encoders not in ENCODERS:
            raise ParameterError("encoders", f"must be one of {', '.join(ENCODERS)}, got {self.encoders!r}")
        if self.part is not None:
            ok = self.part in STUDY_PARTS or (self.part.startswith("seed-") and self.part[5:].isdigit()
                                              and str(int(self.part[5:])) == self.part[5:])
            if not ok:
                raise ParameterError("part", f"must be seed-K (K from 0 to seeds - 1), {' or '.join(STUDY_PARTS)}, got {self.part!r}")
        if self.recipe not in RECIPES:
            raise ParameterError("recipe", f"must be one of {', '.join(RECIPES)}, got {self.recipe!r}")
        if self.scale not in SCALES:
            raise ParameterError("scale", f"must be one of {', '.join(SCALES)}, got {self.scale!r}")
        n_sets = SCALE_PRESETS[self.scale].n_sets
        if self.initial_sets is not None and (not isinstance(self.initial_sets, int) or not 1 <= self.initial_sets < n_sets):
            raise ParameterError("initial_sets", f"must be an integer from 1 to {n_sets - 1} (the {self.scale} scale has {n_sets} "
                                                 f"heuristic sets; passive trains on all), got {self.initial_sets!r}")
        if self.seeds is not None and (not isinstance(self.seeds, int) or not 1 <= self.seeds <= 10):
            raise ParameterError("seeds", f"must be an integer from 1 to 10, got {self.seeds!r}")
        if self.poses is not None and (not isinstance(self.poses, int) or not 1 <= self.poses <= 1000):
            raise ParameterError("poses", f"must be an integer from 1 to 1000, got {self.poses!r}")
        if self.test_objects is not None and self.objects_dir is None:
            raise ParameterError("test_objects", "names objects of --objects-dir; give --objects-dir too")
        if self.part is not None and self.part.startswith("seed-") and int(self.part[5:]) >= self.n_seeds:
            raise ParameterError("part", f"{self.part} names a seed past the experiment's {self.n_seeds} (seed-0 to seed-{self.n_seeds - 1})")
        if self.part == "variance" and self.n_seeds < 2:
            raise ParameterError("part", "variance varies each source over the seeds: it needs 2 seeds or more")
        if self.train_objects_dir is not None and self.train_objects_dir == self.objects_dir:
            raise ParameterError("train_objects_dir", "is the --objects-dir test set: train on other objects than those tested")

    @property
    def sizes(self) -> ScaleConfig:
        sz = SCALE_PRESETS[self.scale]
        return sz if self.initial_sets is None else dataclasses.replace(sz, initial_sets=self.initial_sets)

    @property
    def n_seeds(self) -> int:
        return self.sizes.seeds if self.seeds is None else self.seeds

    def poses_of(self, test_set: str) -> int:
        if self.poses is not None:
            return self.poses
        return self.sizes.poses_per_object if test_set == "builtin" else self.sizes.poses_large

    def resolved(self) -> dict:
        """The experiment's identity: its settings, the objects folders by name and content digest (wherever they lie)."""
        from activegrasp.portable import identity_ref
        from activegrasp.sim.robot_identity import robot_identity

        d = robot_identity(dataclasses.asdict(self))  # the robot and its models by content; nothing for the floating hand
        d["seeds"] = self.n_seeds
        d["objects_dir"], d["train_objects_dir"] = identity_ref(self.objects_dir), identity_ref(self.train_objects_dir)
        return {**d, "sizes": dataclasses.asdict(self.sizes), "recipe_settings": dataclasses.asdict(self.recipe_settings)}

    @property
    def recipe_settings(self) -> Recipe:
        return RECIPES[self.recipe]
