"""Where everything of an experiment lives: every path and every stage key, named once.

The runner writes through this module and the report reads through it, so neither parses file names
back: an evaluation stage's record holds its test set, method and seed, and the report groups the
records by those fields. Renaming a path or a key here changes both sides at once.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

METHODS = ("heuristic", "initial", "passive", "active", "control")
"""The methods evaluated on every test set: the heuristic planner, the initial model (heuristic sets
0..initial-1), the passive model (all heuristic sets), the active model (Algorithm 1 from the initial
model) and the no-query control (Algorithm 1's update schedule from the initial model, without queries)."""
LEARNED = ("initial", "passive", "active", "control")
TEST_SETS = ("builtin", "novel", "meshes")
"""builtin: the paper's 8 test objects from primitives; novel: the built-in novel set (generated objects
of families and instances not in training); meshes: every object of --objects-dir (e.g. the YCB meshes)."""
VARIANCE_SOURCES = ("encoder", "heads", "planner", "scenes")
"""What the seed spread of a model's success is made of, each varied alone around the seed-0 passive model:
the autoencoder's seed (an encoder of its own per variant, heads seed 0; the learning seeds share seed 0's
encoder, so their spread holds no encoder share), the heads' seed (encoder of seed 0), the planner's start seed (the same
model and scenes), the test scenes (the same model)."""
SECONDARY_SET = "novel"
"""The test set of the label-efficiency curve and the seed-0 studies (prior-weight sweep, bandit ablations): the
novel set, whose 44 objects resolve differences that the paper's 8 cannot."""

FINISHED = "finished"
"""The stage record a part writes when every stage of its kind has run (what the merge requires): the stages'
names and the code that ran them."""
MACHINES = "machines"
"""The stage record of the machines that ran the folder's stages (key -> :func:`activegrasp.provenance.machine`),
kept up to date by every run; each stage record names its machine by key."""
META_KINDS = (FINISHED, MACHINES)
"""Record kinds of ``stages.json`` that are not stages."""


@dataclass(frozen=True)
class Layout:
    root: Path

    # ---- folder-level files
    @property
    def meta(self) -> Path:
        return self.root / "experiment.json"

    @property
    def stages(self) -> Path:
        return self.root / "stages.json"

    @property
    def entropy(self) -> Path:
        return self.root / "entropy.json"

    @property
    def figures(self) -> Path:
        return self.root / "figures"

    @property
    def observations(self) -> Path:
        """Stored observations of the scenes that several stages see (every test scene, the seed-0 active
        run's queries, which the ablations ask again): :mod:`activegrasp.pipeline.scene_cache`."""
        return self.root / "observations"

    @property
    def encoders(self) -> Path:
        """Every frozen encoder of the experiment's checkpoints, stored once and named by its digest
        (:func:`activegrasp.models.grasp_model.save_model`); the checkpoints hold only their heads."""
        return self.root / "encoders"

    @property
    def models_dir(self) -> Path:
        return self.root / "models"

    # ---- heuristic data
    def heuristic_set(self, i: int) -> Path:
        return self.root / "heuristic" / f"set_{i:02d}.h5"

    @staticmethod
    def heuristic_stage(i: int) -> str:
        return f"heuristic_set_{i:02d}"

    # ---- models and learning runs
    def model(self, method: str, k: int) -> Path:
        """The checkpoint a method's seed ``k`` is evaluated with."""
        if method in ("active", "control"):
            return self.run_dir(method, k) / "final.pt"
        return self.models_dir / f"{method}_s{k}.pt"

    def run_dir(self, method: str, k: int) -> Path:
        """The run folder of an active-learning run (``active``, ``control`` or ``ablation_<strategy>``)."""
        return self.root / f"{method}_s{k}" if not method.startswith("ablation_") else self.root / method

    @staticmethod
    def learn_stage(method: str, k: int) -> str:
        return f"{method}_s{k}"

    # ---- evaluations
    def eval_file(self, test_set: str, method: str, k: int | None) -> Path:
        return self.root / "eval" / test_set / (method + ("" if k is None else f"_s{k}") + ".json")

    @staticmethod
    def eval_stage(test_set: str, method: str, k: int | None) -> str:
        return f"eval_{test_set}_{method}" + ("" if k is None else f"_s{k}")

    # ---- the seed-0 studies
    def sweep_file(self, method: str, weight: float) -> Path:
        return self.root / "sweep" / f"{SECONDARY_SET}_{method}_s0_w{weight:g}.json"

    @staticmethod
    def sweep_stage(method: str, weight: float) -> str:
        return f"sweep_{SECONDARY_SET}_{method}_s0_w{weight:g}"

    def label_dir(self) -> Path:
        return self.root / "label_efficiency"

    def label_file(self, method: str, k: int, n_extra: int, test_set: str = SECONDARY_SET) -> Path:
        """(The secondary set's files keep the names they had when the curve was on that set alone.)"""
        prefix = "" if test_set == SECONDARY_SET else f"{test_set}_"
        return self.label_dir() / f"{prefix}{method}_s{k}_n{n_extra}.json"

    def label_extra_data(self, k: int, n_extra: int) -> Path:
        return self.label_dir() / f"extra_s{k}_n{n_extra}.h5"

    def label_model(self, k: int, n_extra: int, method: str = "passive") -> Path:
        return self.label_dir() / f"{method}_s{k}_n{n_extra}.pt"

    def label_queries(self, k: int, n_queries: int) -> Path:
        """The active run's first ``n_queries`` queries (a recipe whose final fit is fresh fits them so)."""
        return self.label_dir() / f"queries_s{k}_n{n_queries}.h5"

    @staticmethod
    def label_stage(method: str, k: int, n_extra: int, test_set: str = SECONDARY_SET) -> str:
        prefix = "" if test_set == SECONDARY_SET else f"{test_set}_"
        return f"label_{prefix}{method}_s{k}_n{n_extra}"

    def ablation_file(self, strategy: str) -> Path:
        return self.root / "ablation" / f"{SECONDARY_SET}_{strategy}.json"

    @staticmethod
    def ablation_stage(strategy: str) -> str:
        return f"ablation_{strategy}"

    # ---- where the seed spread comes from: one source varied at a time (seed-0 passive model)
    def variance_file(self, source: str, k: int) -> Path:
        return self.root / "variance" / f"{source}_v{k}.json"

    def variance_encoder_model(self, k: int) -> Path:
        """The initial model whose encoder (its own, of seed k) the encoder source's variant k uses."""
        return self.root / "variance" / f"initial_encoder_v{k}.pt"

    def variance_model(self, source: str, k: int) -> Path:
        return self.root / "variance" / f"passive_{source}_v{k}.pt"

    @staticmethod
    def variance_stage(source: str, k: int) -> str:
        return f"variance_{source}_v{k}"

    # ---- the report
    @property
    def report_md(self) -> Path:
        return self.root / "report.md"

    @property
    def report_html(self) -> Path:
        return self.root / "report.html"

    @property
    def report_json(self) -> Path:
        """Every number of the report, machine-readable."""
        return self.root / "report.json"


def records(stages: dict, kind: str) -> list[dict]:
    """The records of the finished stages of one kind (``eval``, ``sweep``, ``label``, ``ablation``,
    ``learn``, ``heuristic``), in the order they ran: each record says what it is."""
    return [v for v in stages.values() if isinstance(v, dict) and v.get("kind") == kind]
