"""The paper's experiment in simulation (``activegrasp experiment``), one linear pipeline of stages.

    1. heuristic data: 10 sets on the training objects                      heuristic/set_NN.h5
    2. for each learning seed k:
         initial model on sets 0-4 (the frozen encoder is seed 0's, one per
           experiment: seed k > 0 trains only its heads on it)              models/initial_sK.pt
         passive "more data" model on all 10 sets (the initial model's
           frozen encoder, so the two differ only in what the heads saw)    models/passive_sK.pt
         active learning from the initial model (its training split for
           the full updates)                                                 active_sK/
         the no-query control: the active run's update schedule with the
           queries removed (heuristic grasps of the training split)         control_sK/
    3. evaluation of the heuristic planner and every model on every test set (the paper's 8, the
       built-in novel set, every object of --objects-dir), identical scenes for every method
                                                                             eval/<set>/<method>[_sK].json
       label efficiency, every seed: the active round checkpoints, and
       passive models given the same numbers of extra heuristic grasps      label_efficiency/
       the seed spread's sources, each varied alone around the seed-0
       passive model (encoder seed: encoders of their own, the seeds share
       one; heads seed, planner seed, test scenes)                         variance/
       the prior weight of the MAP objective swept for the passive and
       active models (seed 0)                                                sweep/*.json
       bandit ablations: active learning from the seed-0 initial model with
       round-robin, random and each arm alone in place of the recipe's        ablation_<strategy>/
    4. entropy of the active queries against the heuristic data, pictures, the report.

Every path and stage key comes from :mod:`activegrasp.experiment.layout`; every stage's record says
what it is (kind, test set, method, seed), so the report reads records, never file names. Every stage is
cached: a finished stage is recorded in ``stages.json`` and never redone; a killed stage resumes
(collection and active learning at the last committed scene or query) or is redone (training and
evaluation write their files atomically at the end). A folder made with other settings, or holding
files this command did not write, is refused; the one setting that may grow is ``--seeds``.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import sys
import time
from pathlib import Path

from activegrasp.errors import DatasetError, InputError
from activegrasp.experiment.config import (
    EXPERIMENT_FORMAT,
    EXPERIMENT_FORMAT_VERSION,
    ExperimentConfig,
)
from activegrasp.experiment.layout import (
    FINISHED,
    LEARNED,
    MACHINES,
    META_KINDS,
    SECONDARY_SET,
    VARIANCE_SOURCES,
    Layout,
)
from activegrasp.experiment.reading import read_json
from activegrasp.experiment.reuse import ReusedPart
from activegrasp.outputs import OwnedFolder, write_text_atomic
from activegrasp.portable import folder_refs, portable, portable_tree, with_refs
from activegrasp.provenance import code_of, machine_key, provenance
from activegrasp.runtime import Runtime


def _more_seeds(have: dict, want: dict) -> dict | None:
    """The experiment's identity when two differ only in the seeds: the larger count (seeds may grow). A folder made
    before identities named objects folders by reference (an absolute path) is the same experiment when that path's
    folder has the reference wanted."""
    have = with_refs(have)
    if have == want:
        return want
    if isinstance(have.get("seeds"), int) and isinstance(want.get("seeds"), int) and {**have, "seeds": want["seeds"]} == want:
        return {**want, "seeds": max(have["seeds"], want["seeds"])}
    return None


class _Folder:
    """The experiment folder (an :class:`~activegrasp.outputs.OwnedFolder` marked by ``experiment.json``)
    and its record of finished stages. Checked at construction, written only by ``open()`` (once every
    other input was checked too)."""

    def __init__(self, layout: Layout, config: ExperimentConfig) -> None:
        self.owned = OwnedFolder(layout.root, layout.meta.name, EXPERIMENT_FORMAT, EXPERIMENT_FORMAT_VERSION,
                                 "activegrasp experiment", key="config")
        self.owned.check(config.resolved(), grow=_more_seeds, extra={"provenance": provenance()})
        self.seeds = int(self.owned.identity["seeds"])
        self.stages_file = layout.stages
        self.stages = _read_stages(self.stages_file)

    def open(self) -> None:
        self.owned.open()

    def done(self, stage: str) -> bool:
        return stage in self.stages

    def finish(self, stage: str, record: dict) -> None:
        self.stages[stage] = record
        _write_json(self.stages_file, self.stages)

    def forget(self, stage: str) -> None:
        self.stages.pop(stage)
        _write_json(self.stages_file, self.stages)


def _read_stages(path: Path) -> dict:
    """The finished stages (name -> record), or a one-line error naming a damaged file."""
    if not path.is_file():
        return {}
    stages = read_json(path, hint="remove it to redo every stage, or restore it")
    if not all(isinstance(v, dict) for v in stages.values()):
        raise InputError(f"{path} is damaged (not a mapping of stage records); remove it to redo every stage, or restore it")
    return stages


def _write_json(path: Path, obj) -> None:
    write_text_atomic(path, json.dumps(obj, indent=1, default=str))  # insertion order: stages in the order they ran


def run_experiment(config: ExperimentConfig, out: str | Path, workers: int = 1, quiet: bool = False,
                   cache_dir: str | None = None, backend=None, device: str = "cpu", runtime: Runtime | None = None,
                   reuse: str | Path | None = None) -> dict:
    """Run (or resume) the whole experiment into ``out``; returns the stages' records and the report.
    ``runtime`` (or the loose arguments) says where: the simulated trials on local processes or Ray,
    the training, planning and active learning on ``device`` (cpu or cuda). ``reuse``: an earlier part's
    folder of the same experiment and code, whose shared stages (the heuristic data and evaluations, seed 0's
    initial model when the seeds share its encoder) are copied, not rebuilt (:mod:`activegrasp.experiment.reuse`)."""
    rt = (runtime or Runtime(workers, backend, device, cache_dir, quiet)).resolved()
    exp = _Experiment(config, Path(out), rt, reuse)  # every input checked before anything is written
    with rt.session():
        return exp.run()


class _Experiment:
    """One experiment: its settings, folder and test sets; one method per stage."""

    def __init__(self, config: ExperimentConfig, out: Path, rt: Runtime, reuse: str | Path | None = None) -> None:
        from activegrasp.experiment.report import check_report_outputs
        from activegrasp.planning.config import MapConfig
        from activegrasp.provenance import machine
        from activegrasp.sim.catalogue import ObjectRegistry

        self.config, self.rt, self.sz = config, rt, config.sizes
        self.layout = Layout(out)
        self.folder = _Folder(self.layout, config)
        import torch  # noqa: F401 - loaded before the machine is read: its kernels and threads are part of it

        self.code, self.machine = code_of(provenance()), machine()
        self.machine_key = machine_key(self.machine)
        self.reuse = None if reuse is None else ReusedPart(reuse, config.resolved(), self.code)
        self.objects_refs = folder_refs(config.objects_dir, config.train_objects_dir)
        registry = ObjectRegistry.default(config.objects_dir, cache_dir=rt.cache_dir)
        self.train_objects = self.sz.train_objects or tuple(registry.names("train"))
        self.train_dir = config.train_objects_dir  # heuristic data and active queries simulate in this setup
        self.test_sets: dict[str, tuple[tuple[str, ...], str | None]] = {
            "builtin": (self.sz.test_objects or tuple(registry.names("test")), None),
            "novel": (self.sz.novel_objects or tuple(registry.names("novel")), None)}
        if config.objects_dir:
            in_dir = registry.names("dir")
            names = config.test_objects or tuple(in_dir)
            missing = [o for o in names if o not in in_dir]
            if missing:
                raise InputError(f"--test-objects: {', '.join(missing[:5])} not in --objects-dir {config.objects_dir} "
                                 f"(it holds {len(in_dir)} objects; `activegrasp objects --set dir --objects-dir DIR` lists them)")
            self.test_sets["meshes"] = (tuple(names), config.objects_dir)
        for objs, _ in self.test_sets.values():
            for name in objs:
                registry.get(name)  # unknown names fail before any work
        self.left_out: dict[str, list[str]] = {}  # training scans left out: the test objects each resembles
        if self.train_dir:
            self.train_objects = self._scans(registry)
        overlap = sorted(set(self.train_objects) & {o for objs, _ in self.test_sets.values() for o in objs})
        if overlap:
            raise InputError(f"test objects {', '.join(overlap)} are in training")
        self.world = {"robot": config.robot, "robots_dir": config.robots_dir}  # who grasps, in every stage that simulates
        self.recipe = config.recipe_settings
        # one planner for every model and evaluation of the experiment
        self.map_config = MapConfig(n_starts=self.sz.map_starts, max_iter=self.sz.map_iter, pessimism=self.recipe.pessimism,
                                    n_candidates=self.recipe.n_candidates)
        self.planner = dataclasses.asdict(self.map_config)  # recorded in every checkpoint: how its models are planned with
        check_report_outputs(out)  # the report written at the end would be refused: say so before the work

    def _scans(self, registry) -> tuple[str, ...]:
        """The training objects of ``--train-objects-dir``: none named as a test or catalogue object (refused), none
        resembling a test object by its shape (left out, :mod:`activegrasp.sim.resemblance`)."""
        from activegrasp.sim.mesh_objects import load_objects_dir
        from activegrasp.sim.resemblance import resemblances

        scans = load_objects_dir(self.train_dir, cache_dir=self.rt.cache_dir)
        clash = sorted({o.name for o in scans} & set(registry.names()))
        if clash:
            raise InputError(f"--train-objects-dir {self.train_dir}: {', '.join(clash[:5])} also named in the test sets or "
                             "the built-in catalogue; rename them (a test object may not be in training)")
        tests = [registry.get(n) for objs, _ in self.test_sets.values() for n in objs]
        self.left_out = resemblances(scans, tests)
        kept = tuple(o.name for o in scans if o.name not in self.left_out)
        if not kept:
            raise InputError(f"--train-objects-dir {self.train_dir}: every object resembles a test object by its shape")
        if self.left_out:
            self.say("left out of training, resembling a test object: " + ", ".join(
                f"{a} ~ {'/'.join(b)}" for a, b in sorted(self.left_out.items())))
        return kept

    # ---- bookkeeping
    def say(self, msg: str) -> None:
        if not self.rt.quiet:
            print(f"[experiment {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)

    def stage(self, name: str, fn, files=None, **what) -> dict:
        """Run stage ``name`` unless it is finished; its record gets ``what`` (kind, set, method, seed), the code
        and the machine that ran it. ``files(record)``: the stage's files (relative to the folder), for a stage that
        ``--reuse`` may copy from an earlier part."""
        if self.folder.done(name):
            return self.folder.stages[name]
        if FINISHED in self.folder.stages:  # a stage to run (more seeds): unfinished until the end of this run
            self.folder.forget(FINISHED)
        if files is not None and self.reuse is not None and (record := self.reuse.take(name, files, self.layout.root)) is not None:
            record = portable(record, self.layout.root, self.objects_refs)
            self.folder.finish(name, record)
            self.say(f"{name} reused from {self.reuse.root}")
            return record
        self.say(f"{name} ...")
        t0, written_after = time.perf_counter(), time.time_ns() - 10**9
        record = {**fn(), **what}  # what the stage is wins over its summary's own keys
        record["wall_time_s"] = round(time.perf_counter() - t0, 2)
        record["code"], record["machine"] = self.code, self.machine_key
        self.make_portable(written_after)
        self.folder.finish(name, portable(record, self.layout.root, self.objects_refs))
        self.say(f"{name} done in {record['wall_time_s']:.0f} s")
        return record

    def make_portable(self, written_after: int) -> None:
        """The stage's JSON records name paths relative to the folder and objects folders by reference
        (:mod:`activegrasp.portable`): the lower layers record the paths they were given, meaningless elsewhere."""
        portable_tree(self.layout.root, self.objects_refs, written_after, skip=("observations", "encoders"))

    def seed_of(self, k: int) -> int:
        from activegrasp.rng import child_seed

        return child_seed(self.config.seed, 0x1EA2, k) % (2**31)

    def evaluate(self, objects, objects_dir, poses: int, model_path: str | None, out: Path, map_config=None,
                 scene_seed: int | None = None, planner_seed: int = 0, observations: Path | None = None) -> dict:
        from activegrasp.evaluation.evaluate import EvalConfig, evaluate

        ec = EvalConfig(objects=tuple(objects), poses_per_object=poses, planner="heuristic" if model_path is None else "model",
                        model_path=model_path, seed=self.config.seed if scene_seed is None else scene_seed,
                        objects_dir=objects_dir, map=map_config or self.map_config, planner_seed=planner_seed,
                        **self.world)
        out.parent.mkdir(parents=True, exist_ok=True)
        return _eval_summary(evaluate(ec, out, device=self.rt.device, quiet=True,
                                      observations=str(observations or self.layout.observations),
                                      **self.rt.sim))

    def train_config(self, k: int):
        """How every model of seed ``k`` is trained (initial, passive, the label-efficiency and variance models, the
        screen's fresh fits): the experiment's epochs and planner, a held-out fifth of the training objects, seed ``k``'s seed."""
        from activegrasp.training import TrainConfig

        return TrainConfig(epochs=self.sz.epochs, ae_epochs=self.sz.ae_epochs, ensemble=self.recipe.ensemble, planner=self.planner,
                           seed=self.seed_of(k), heldout_fraction=0.2, device=self.rt.device)

    def active_config(self, k: int, **changes):
        from activegrasp.active import ActiveConfig

        changes.setdefault("objects_dir", self.train_dir)
        changes.setdefault("recipe", self.config.recipe)
        for setting, value in self.world.items():
            changes.setdefault(setting, value)
        return ActiveConfig(objects=changes.pop("objects", self.train_objects), rounds=self.sz.rounds, queries_per_round=self.sz.queries_per_round,
                            full_update_every=self.sz.full_update_every, seed=self.seed_of(k), map=self.map_config, **changes)

    # ---- the stages
    def run(self) -> dict:
        self.folder.open()
        seen = dict(self.folder.stages.get(MACHINES, {}).get("machines", {}))
        if self.machine_key not in seen:
            self.folder.finish(MACHINES, {"kind": MACHINES, "machines": {**seen, self.machine_key: self.machine}})
        self.sets = self.heuristic_data()
        self.initial_sets = [str(p) for p in self.sets[: self.sz.initial_sets]]
        part, seeds = self.config.part, range(self.folder.seeds)
        chains = list(seeds) if part is None else [int(part[5:])] if part.startswith("seed-") else []
        if part == "ablations":  # the ablations start from the seed-0 initial model: rebuilt from its seed
            self.learning(0, methods=("initial",))
        if part == "variance":  # around the seed-0 passive model
            self.learning(0, methods=("initial", "passive"))
        for k in chains:
            self.learning(k)
        if chains:
            for set_name in self.test_sets:
                self.evaluations(set_name, chains)
            for k in chains:
                self.label_efficiency(k)
        if part in (None, "variance"):
            self.variance()
        if 0 in chains:
            self.sweep()
        if part in (None, "ablations"):
            self.ablations()
        if chains or part == "ablations":
            self.entropy(chains)
        if 0 in chains:
            self.pictures()
        done = [k for k, v in self.folder.stages.items() if v.get("kind") not in META_KINDS]
        if self.folder.stages.get(FINISHED, {}).get("stages") != done:
            self.folder.finish(FINISHED, {"kind": FINISHED, "stages": done})
        from activegrasp.experiment.report import write_report

        report = write_report(self.layout.root)
        return {"out": str(self.layout.root), "part": part, "stages": self.folder.stages, "report": report}

    def heuristic_data(self) -> list[Path]:
        from activegrasp.collect import CollectConfig, collect
        from activegrasp.rng import child_seed

        sets = [self.layout.heuristic_set(i) for i in range(self.sz.n_sets)]
        sets[0].parent.mkdir(exist_ok=True)
        for i, path in enumerate(sets):
            cfg = CollectConfig(objects=self.set_objects(i), scenes_per_object=self.sz.scenes_per_object, objects_dir=self.train_dir,
                                grasps_per_scene=self.sz.grasps_per_scene, seed=child_seed(self.config.seed, 0x5E7, i) % (2**31),
                                **self.world)
            self.stage(self.layout.heuristic_stage(i), lambda cfg=cfg, path=path: _summary(collect(cfg, path, quiet=True, **self.rt.sim)),
                       files=lambda rec, path=path: [path.relative_to(self.layout.root)], kind="heuristic", set_index=i,
                       **({"left_out_resembling_test": self.left_out} if self.left_out else {}))
        return sets

    def set_objects(self, i: int) -> tuple[str, ...]:
        """The training objects of heuristic set ``i``: all of them, or ``objects_per_set`` consecutive ones
        of a seeded order of the catalogue, each set starting where the one before it ended."""
        import numpy as np

        from activegrasp.rng import child_seed

        k, objs = self.sz.objects_per_set, self.train_objects
        if k is None or k >= len(objs):
            return objs
        order = np.random.default_rng(child_seed(self.config.seed, 0x0B5E7) % (2**31)).permutation(len(objs))
        return tuple(objs[order[(i * k + j) % len(objs)]] for j in range(k))

    def learning(self, k: int, methods: tuple[str, ...] = LEARNED) -> None:
        """Seed ``k``'s initial and passive models, its active run and its no-query control (``methods``: the
        first of these only, for a part that needs them)."""
        from activegrasp.active import SimOracle, run_active, run_control
        from activegrasp.training import train_model

        L = self.layout
        L.models_dir.mkdir(exist_ok=True)
        initial, passive = L.model("initial", k), L.model("passive", k)
        tc = self.train_config(k)
        own = k == 0 or self.config.encoders == "per-seed"
        if not own:  # one encoder per experiment (seed 0's): the seeds differ in their heads, and a part rebuilds it
            self.learning(0, methods=("initial",))
        shared = None if own else str(L.model("initial", 0))
        shared_stage = k == 0 and self.config.encoders == "shared"  # the seed-0 initial model other parts rebuild

        def model_files(rec: dict) -> list:
            return [initial.relative_to(L.root), L.encoders.relative_to(L.root) / f"encoder_{rec.get('encoder')}.pt"]

        self.stage(L.learn_stage("initial", k), lambda: _train_summary(train_model(self.initial_sets, initial, tc, encoder=shared, quiet=True,
                                                                                   encoder_store=L.encoders)),
                   files=model_files if shared_stage else None, kind="learn", method="initial", seed_index=k)
        if "passive" not in methods:
            return
        self.stage(L.learn_stage("passive", k), lambda: _train_summary(
            train_model([str(p) for p in self.sets], passive, tc, encoder=str(initial), quiet=True, encoder_store=L.encoders)),
            kind="learn", method="passive", seed_index=k)
        if "active" not in methods:
            return
        acfg = self.active_config(k)

        def active() -> dict:  # the seed-0 run's observations are kept: the ablations query the same scenes
            with SimOracle(acfg.setup, observations=str(L.observations) if k == 0 else None, **self.rt.sim) as oracle:
                return run_active(acfg, initial, self.initial_sets, L.run_dir("active", k), oracle, quiet=True, device=self.rt.device)

        self.stage(L.learn_stage("active", k), active, kind="learn", method="active", seed_index=k)
        self.stage(L.learn_stage("control", k), lambda: run_control(acfg, initial, self.initial_sets, L.run_dir("control", k),
                                                                     quiet=True, device=self.rt.device),
                   kind="learn", method="control", seed_index=k)

    def evaluations(self, set_name: str, seeds) -> None:
        """Every method of ``seeds`` on one test set, the same scenes for all (the heuristic planner in every
        part: the merge checks that its records agree)."""
        objects, objects_dir = self.test_sets[set_name]
        poses = self.config.poses_of(set_name)
        runs = [("heuristic", None)] + [(m, k) for m in LEARNED for k in seeds]
        for method, k in runs:
            model = None if k is None else str(self.layout.model(method, k))
            out = self.layout.eval_file(set_name, method, k)
            self.stage(self.layout.eval_stage(set_name, method, k),
                       lambda model=model, out=out: self.evaluate(objects, objects_dir, poses, model, out),
                       files=(lambda rec, out=out: [out.relative_to(self.layout.root)]) if k is None else None,
                       kind="eval", test_set=set_name, method=method, seed_index=k)

    def quarters(self) -> list[int]:
        return sorted({max(1, (self.sz.rounds * j) // 4) for j in (1, 2, 3)} - {self.sz.rounds})

    def label_efficiency(self, k: int) -> None:
        """Test success against the number of training grasps, on every test set: seed ``k``'s active round
        checkpoints (a recipe whose final fit is fresh: the initial data plus the run's first queries fitted as the
        passive models are), and passive models given the same numbers of extra heuristic grasps (seed ``k``'s
        encoder and seed), each trained once (in the secondary set's stage) and evaluated on every set."""
        from activegrasp.rng import child_seed
        from activegrasp.training import train_model

        L = self.layout
        L.label_dir().mkdir(exist_ok=True)
        M = self.sz.queries_per_round
        sets = [SECONDARY_SET, *(s for s in self.test_sets if s != SECONDARY_SET)]
        tc = self.train_config(k)
        fresh = self.active_config(k).recipe_settings.final_fit == "fresh"
        for r in self.quarters():
            n = r * M
            ckpt = L.label_model(k, n, "active") if fresh else L.run_dir("active", k) / "checkpoints" / f"round_{r:04d}.pt"

            def active_n(ckpt=ckpt, n=n, set_name=SECONDARY_SET) -> dict:
                if fresh and set_name == SECONDARY_SET:  # fitted here, as passive_n's model is
                    first_queries(L.run_dir("active", k) / "active.h5", n, L.label_queries(k, n))
                    train_model([*self.initial_sets, str(L.label_queries(k, n))], ckpt, tc, encoder=str(L.model("initial", k)),
                                quiet=True, encoder_store=L.encoders)
                objects, objects_dir = self.test_sets[set_name]
                return self.evaluate(objects, objects_dir, self.config.poses_of(set_name), str(ckpt),
                                     L.label_file("active", k, n, set_name))

            for set_name in sets:
                self.stage(L.label_stage("active", k, n, set_name), functools.partial(active_n, set_name=set_name),
                           kind="label", method="active", seed_index=k, test_set=set_name, extra_grasps=n)
        for r in [*self.quarters(), self.sz.rounds]:
            n_extra = r * M
            model = L.label_model(k, n_extra)

            def passive_n(n_extra=n_extra, model=model, set_name=SECONDARY_SET) -> dict:
                if set_name == SECONDARY_SET:  # trained here (again, on a resume: the same bits from the same seed)
                    extra = L.label_extra_data(k, n_extra)
                    _subset_dataset(self.sets[self.sz.initial_sets:], n_extra, child_seed(self.config.seed, 0x5AB, k, n_extra) % (2**31),
                                    extra)
                    train_model([*self.initial_sets, str(extra)], model, tc, encoder=str(L.model("initial", k)), quiet=True,
                                encoder_store=L.encoders)
                objects, objects_dir = self.test_sets[set_name]
                return self.evaluate(objects, objects_dir, self.config.poses_of(set_name), str(model),
                                     L.label_file("passive", k, n_extra, set_name))

            for set_name in sets:
                self.stage(L.label_stage("passive", k, n_extra, set_name), functools.partial(passive_n, set_name=set_name),
                           kind="label", method="passive", seed_index=k, test_set=set_name, extra_grasps=n_extra)

    def variance(self) -> None:
        """Where the seed spread comes from: around the seed-0 passive model, each source varied alone over
        the experiment's seeds (variant 0 is the seed-0 passive model's own evaluation)."""
        from activegrasp.rng import child_seed
        from activegrasp.training import train_model

        if self.folder.seeds < 2:
            return
        L = self.layout
        objects, objects_dir = self.test_sets[SECONDARY_SET]
        poses = self.config.poses_of(SECONDARY_SET)
        base = str(L.model("passive", 0))
        for source in VARIANCE_SOURCES:
            for k in range(1, self.folder.seeds):
                def run(source=source, k=k) -> dict:
                    out = L.variance_file(source, k)
                    if source in ("encoder", "heads"):
                        model = L.variance_model(source, k)
                        tc = self.train_config(0 if source == "encoder" else k)
                        encoder = L.model("initial", 0)
                        model.parent.mkdir(exist_ok=True)
                        if source == "encoder":  # an encoder of its own: the initial model of seed k as it would be alone
                            encoder = L.variance_encoder_model(k)
                            train_model(self.initial_sets, encoder, dataclasses.replace(tc, seed=self.seed_of(k)), quiet=True,
                                        encoder_store=L.encoders)
                        train_model([str(p) for p in self.sets], model, tc, encoder=str(encoder), quiet=True, encoder_store=L.encoders)
                        return self.evaluate(objects, objects_dir, poses, str(model), out)
                    if source == "planner":
                        return self.evaluate(objects, objects_dir, poses, base, out, planner_seed=k)
                    return self.evaluate(objects, objects_dir, poses, base, out,
                                         scene_seed=child_seed(self.config.seed, 0x5CE4E, k) % (2**31))

                self.stage(L.variance_stage(source, k), run, kind="variance", source=source, seed_index=k, test_set=SECONDARY_SET)

    def sweep(self) -> None:
        """The prior weight of the MAP objective (paper: 0.5), for the seed-0 passive and active models."""
        objects, objects_dir = self.test_sets[SECONDARY_SET]
        for w in self.sz.prior_weights:
            if w == self.map_config.prior_weight:
                continue  # the main evaluation
            sweep_map = dataclasses.replace(self.map_config, prior_weight=w)
            for method in ("passive", "active"):
                out = self.layout.sweep_file(method, w)
                self.stage(self.layout.sweep_stage(method, w), lambda out=out, method=method, sweep_map=sweep_map: self.evaluate(
                    objects, objects_dir, self.config.poses_of(SECONDARY_SET), str(self.layout.model(method, 0)), out, sweep_map),
                    kind="sweep", method=method, prior_weight=w, test_set=SECONDARY_SET)

    def ablations(self) -> None:
        """The seed-0 active run with another query strategy in place of the recipe's (UCB but for ensemble-uncertainty)."""
        from activegrasp.active import SimOracle, run_active

        L = self.layout
        objects, objects_dir = self.test_sets[SECONDARY_SET]
        acfg0 = self.active_config(0)
        for strategy in self.ablation_strategies():
            run_dir = L.run_dir(f"ablation_{strategy}", 0)

            def ablation(strategy=strategy, run_dir=run_dir) -> dict:
                with SimOracle(acfg0.setup, observations=str(L.observations), **self.rt.sim) as oracle:
                    record = run_active(dataclasses.replace(acfg0, strategy=strategy), L.model("initial", 0), self.initial_sets,
                                        run_dir, oracle, quiet=True, device=self.rt.device)
                ev = self.evaluate(objects, objects_dir, self.config.poses_of(SECONDARY_SET), str(run_dir / "final.pt"),
                                   L.ablation_file(strategy))
                return {"strategy": strategy, "run_dir": str(run_dir), "arms": record["arms"],
                        "query_success_rate": record["query_success_rate"], "eval": ev}

            self.stage(L.ablation_stage(strategy), ablation, kind="ablation", test_set=SECONDARY_SET)

    def ablation_strategies(self) -> tuple[str, ...]:
        return ablation_strategies(self.config.recipe, self.sz.ablations)

    def runs_with_queries(self, chains) -> dict[str, Path]:
        runs = {self.layout.learn_stage("active", k): self.layout.run_dir("active", k) for k in chains}
        if self.config.part in (None, "ablations"):
            runs.update({self.layout.ablation_stage(s): self.layout.run_dir(f"ablation_{s}", 0) for s in self.ablation_strategies()})
        return runs

    def entropy(self, chains) -> None:
        from activegrasp.evaluation.entropy import entropy_table, read_configs

        runs = self.runs_with_queries(chains)

        def entropy_stage() -> dict:
            import numpy as np

            ref = np.concatenate([read_configs(p) for p in self.sets])
            res = {}
            for name, run_dir in runs.items():
                data = read_configs(run_dir / "active.h5")
                try:
                    res[name] = entropy_table(data, ref, subsets=4, seed=self.config.seed)
                except DatasetError as exc:  # too few queries for a 14-D fit: say so in the report
                    res[name] = {"skipped": str(exc)}
            res["heuristic_all"] = entropy_table(ref)
            _write_json(self.layout.entropy, res)
            return {"file": str(self.layout.entropy), "runs": sorted(runs)}

        if self.folder.done("entropy") and self.folder.stages["entropy"].get("runs") != sorted(runs):
            self.folder.stages.pop("entropy")  # seeds or ablations added since: the table covers every run
        self.stage("entropy", entropy_stage, kind="entropy")

    def pictures(self) -> None:
        """The active model's planned grasp on each paper test object (pose 0), and the first query of each
        arm (the paper's Fig. 5); skipped, and said so, without a GL backend."""

        def pictures_stage() -> dict:
            from activegrasp.active.journal import _stored_rows
            from activegrasp.models import load_model
            from activegrasp.pictures import preshape_picture
            from activegrasp.pipeline.scene import SceneRunner, SceneSetup, scene_jobs
            from activegrasp.planning.model_planner import ModelPlanner, plan_feasible
            from activegrasp.sim.render import gl_available
            from activegrasp.types import Preshape

            problem = gl_available()
            if problem:
                return {"skipped": problem}
            figs, written = self.layout.figures, []
            runner = SceneRunner(SceneSetup(**self.world), self.rt.cache_dir, str(self.layout.observations))
            mc = self.map_config
            planner = ModelPlanner(load_model(self.layout.model("active", 0))[0], mc)
            for job in scene_jobs(tuple(self.test_sets["builtin"][0]), 1, self.config.seed):
                seen = runner.observe(job)
                att = plan_feasible(lambda s, seen=seen: planner.plan_one(seen.obs, s), lambda p, seen=seen: runner.check(seen, p),
                                    seen.streams.planner % (2**31), mc.max_replans)
                if att.preshape is None:
                    continue
                label = "success" if runner.execute(seen, att.preshape).label else "failure"
                name = f"planned_{job.object_name}.png"
                preshape_picture(seen.world, seen.trial, seen.settled, att.preshape, figs / name, seen.obs.world_T_object[:3, 3],
                                 f"{job.object_name}: active model, {att.preshape.grasp_type} grasp, "
                                 f"p(success) {att.preshape.meta['p_success']:.2f}, {label}")
                written.append(name)
            rows = _stored_rows(self.layout.run_dir("active", 0) / "active.h5")
            acfg0 = self.active_config(0)
            for arm in acfg0.arm_names:
                hits = [t for t in range(len(rows["arm"])) if rows["arm"][t] == arm]
                if not hits:
                    continue
                t = hits[0]
                seen = runner.observe(acfg0.job(t))
                p = Preshape(rows["world_T_palm"][t], rows["joints"][t], rows["config"][t], arm, rows["grasp_type"][t])
                name = f"query_{arm}.png"
                preshape_picture(seen.world, seen.trial, seen.settled, p, figs / name, seen.obs.world_T_object[:3, 3],
                                 f"query {t} ({arm}) on {rows['object'][t]}: reward {rows['reward'][t]:.3f}, "
                                 f"p(success) {rows['p_success'][t]:.2f}, {'success' if rows['label'][t] else 'failure'}")
                written.append(name)
            return {"written": written}

        self.stage("pictures", pictures_stage, kind="pictures")


def _subset_dataset(sources: list[Path], n_grasps: int, seed: int, out: Path) -> None:
    """Write a dataset of whole scenes drawn at random (seeded) from ``sources`` until it holds at
    least ``n_grasps`` grasps (the passive side of the label-efficiency curve)."""
    import numpy as np

    tables = _scene_tables(sources)
    pool = [(i, s) for i, (sc, _) in enumerate(tables) for s in range(len(sc["object"]))]
    picks, total = [], 0
    for k in np.random.default_rng(seed).permutation(len(pool)):
        if total >= n_grasps:
            break
        picks.append(pool[k])
        total += int(tables[pool[k][0]][0]["grasp_count"][pool[k][1]])
    _write_scenes(tables, picks, {"subset_of": [str(p) for p in sources], "n_grasps_at_least": n_grasps, "seed": seed}, out)


def first_queries(source: Path, n: int, out: Path) -> None:
    """Write the first ``n`` queries of an active run's ``active.h5`` (one scene each, in query order) as a dataset:
    what the run had labelled after ``n`` queries."""
    tables = _scene_tables([source])
    if not 0 < n <= len(tables[0][0]["object"]):
        raise InputError(f"{source} holds {len(tables[0][0]['object'])} queries; {n} asked for")
    _write_scenes(tables, [(0, s) for s in range(n)], {"first_queries_of": str(source), "n_queries": n}, out)


def _scene_tables(sources: list[Path]) -> list[tuple[dict, dict]]:
    from activegrasp.data.store import open_for_reading, read_table

    tables = []
    for p in sources:
        with open_for_reading(p) as f:
            tables.append((read_table(f, "scenes"), read_table(f, "grasps")))
    return tables


def _write_scenes(tables: list[tuple[dict, dict]], picks: list[tuple[int, int]], config: dict, out: Path) -> None:
    """The scenes ``picks`` ((source, scene) in order) with their grasps, as one dataset at ``out``, committed once at
    the end (a killed run left none of its scenes; a finished one is left as it is)."""
    from activegrasp.data.store import GraspStore

    with GraspStore.open(out, config) as store:
        scenes, grasps = [], []
        for i, s in picks[store.n_scenes:]:
            sc, g = tables[i]
            start, count = int(sc["grasp_start"][s]), int(sc["grasp_count"][s])
            row = store.n_scenes + len(scenes)
            grasps.append([{c: g[c][j] for c in g} | {"scene_row": row} for j in range(start, start + count)])
            scenes.append({c: sc[c][s] for c in sc})
        store.append_scenes(scenes, grasps)


def _summary(info: dict) -> dict:
    return {k: info[k] for k in ("path", "n_scenes", "n_grasps", "n_success", "n_infeasible", "success_rate")} | \
        {"time_parts_s": {"simulation": info["wall_time_s"]}}  # trials, their perception and the heuristic, in the workers


def _train_summary(s: dict) -> dict:
    out = {k: s.get(k) for k in ("model", "n_members", "heldout.roc_auc", "heldout.ece", "heldout.member_roc_auc_mean",
                                 "heldout.bald_mean", "n_train_grasps", "curves_png", "encoder")}
    out["model_kind"] = s.get("kind")
    out["time_parts_s"] = {"training": round(s["autoencoder_time_s"] + s["heads_time_s"], 2), "saving": round(s["saving_time_s"], 2)}
    out["autoencoder_time_s"] = round(s["autoencoder_time_s"], 2)
    return out


def _eval_summary(r: dict) -> dict:
    o = r["overall"]
    return {"successes": o["successes"], "n": o["n"], "success_rate": o["success_rate"], "ci95": o["ci95"],
            "ci95_objects": o["ci95_objects"], "effective_n": o["effective_n"], "design_effect": o["design_effect"],
            "n_objects": o["n_objects"], "results_file": r.get("results_file"),
            # the workers plan and simulate side by side: their planning seconds, summed (not wall time)
            "worker_time_s": {"planning": round(r["plan_time_s"]["mean"] * o["n"], 2)}}


def ablation_strategies(recipe_name: str, ablations: tuple[str, ...]) -> tuple[str, ...]:
    """The scale's ablations, and with the ensemble recipes (at the scales that ablate) their new arms alone; with a
    recipe whose own strategy is not UCB (``ensemble-uncertainty``), UCB first, and never the recipe's own."""
    from activegrasp.active.recipes import recipe

    own = recipe(recipe_name).strategy
    many = len(ablations) > 1
    extra = ("bald", "thompson") if recipe_name != "paper" and many else ()
    ucb = ("ucb",) if own != "ucb" and many else ()
    return tuple(s for s in (*ucb, *ablations, *extra) if s != own)
