"""The paper's experiment in simulation (``activegrasp experiment``), one linear pipeline.

    1. heuristic data: 10 sets on the training objects                      heuristic/set_NN.h5
    2. for each learning seed k:
         initial model on sets 0-4                                          models/initial_sK.pt
         passive "more data" model on all 10 sets (the initial model's
           frozen encoder, so the two differ only in what the heads saw)    models/passive_sK.pt
         active learning from the initial model (its 5 sets for the
           full updates)                                                     active_sK/
    3. evaluation of the heuristic planner and every model on the test objects, identical scenes for
       every method                                                          eval/<set>_<method>.json
       the prior weight of the MAP objective swept for the passive and
       active models (seed 0, built-in test set)                             sweep/*.json
       label efficiency: the active round checkpoints, and passive models
       given the same numbers of extra heuristic grasps                      label_efficiency/
       bandit ablations: active learning from the seed-0 initial model with
       round-robin, random and each arm alone in place of UCB                 ablation_<strategy>/
    4. entropy of the active queries against the heuristic data, the bandit table, the report.

Every stage is cached: a finished stage is recorded in ``stages.json`` and never redone; a killed
stage resumes (collection and active learning at the last committed scene or query) or is redone
(training and evaluation write their files atomically at the end). A folder made with other
settings, or holding files this command did not write, is refused; the one setting that may grow is
``--seeds``: running again with more seeds adds the new seeds' stages to a finished experiment.
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from activegrasp.errors import DatasetError, InputError, ParameterError
from activegrasp.outputs import write_text_atomic

SCALES = ("tiny", "small", "paper")
PRIOR_WEIGHTS = (0.0, 0.1, 0.5, 1.0, 2.0)
"""The prior weights of the MAP objective swept for the passive and active models (seed 0, built-in
test set): log p(q | z) is often +14 to +31 against log p(success) near -0.5, so the prior term can
decide a plan on its own."""
EXPERIMENT_FORMAT = "activegrasp.experiment"
TEST_OBJECTS_YCB = ("001_chips_can", "019_pitcher_base", "021_bleach_cleanser", "004_sugar_box", "006_mustard_bottle",
                    "073-a_lego_duplo", "053_mini_soccer_ball", "025_mug")
"""The paper's 8 test objects as named in the YCB layout."""


@dataclass(frozen=True)
class ScaleConfig:
    """Sizes of every stage."""

    train_objects: tuple[str, ...] | None  # None: the whole built-in training set
    test_objects: tuple[str, ...] | None  # None: the built-in test set
    scenes_per_object: int
    grasps_per_scene: int
    n_sets: int
    initial_sets: int
    epochs: int
    ae_epochs: int
    rounds: int
    queries_per_round: int
    full_update_every: int
    poses_per_object: int
    map_starts: int = 16
    map_iter: int = 40
    ablations: tuple[str, ...] = ()  # bandit strategies run in place of UCB (seed 0), evaluated on the built-in test set


ABLATIONS = ("round-robin", "random", "success", "uncertainty", "explore")
"""The bandit ablations of the ``paper`` scale: the two baselines and each arm alone."""

SCALE_PRESETS = {
    # the test suite's: under 2 minutes on 2 cores
    "tiny": ScaleConfig(("can_01", "bottle_02", "box_02", "jar_00"), ("pringles_can", "sugar_box"), 1, 3, 4, 2,
                        4, 1, 3, 6, 2, 1, map_starts=4, map_iter=10, ablations=("round-robin",)),
    # make demo's: a few minutes on 2 cores
    "small": ScaleConfig(None, None, 1, 3, 10, 5, 30, 4, 6, 8, 3, 3),
    # the paper's sizes: 10 sets of 924 grasps (9,240; the paper 8,988), 128 x 16 queries, 25 poses per
    # test object and method (200 attempts per method, the paper 40)
    "paper": ScaleConfig(None, None, 3, 7, 10, 5, 90, 30, 128, 16, 4, 25, ablations=ABLATIONS),
}


@dataclass(frozen=True)
class ExperimentConfig:
    scale: str = "small"
    seed: int = 0
    seeds: int = 1
    objects_dir: str | None = None  # mesh objects for a second test set (e.g. the YCB meshes)
    ycb_test_objects: tuple[str, ...] = TEST_OBJECTS_YCB

    def __post_init__(self) -> None:
        if self.scale not in SCALES:
            raise ParameterError("scale", f"must be one of {', '.join(SCALES)}, got {self.scale!r}")
        if not isinstance(self.seeds, int) or not 1 <= self.seeds <= 10:
            raise ParameterError("seeds", f"must be an integer from 1 to 10, got {self.seeds!r}")

    @property
    def sizes(self) -> ScaleConfig:
        return SCALE_PRESETS[self.scale]

    def resolved(self) -> dict:
        return {**dataclasses.asdict(self), "sizes": dataclasses.asdict(self.sizes)}


class _Folder:
    """The experiment folder and its record of finished stages. Checked at construction, written only
    by ``open()`` (once every other input was checked too)."""

    def __init__(self, path: Path, config: ExperimentConfig) -> None:
        self.path = path
        self._write_meta: dict | None = None
        meta = path / "experiment.json"
        want = json.loads(json.dumps(config.resolved()))
        if path.exists() and not path.is_dir():
            raise InputError(f"--out {path} is a file, not an experiment folder")
        if path.is_dir() and any(path.iterdir()):
            if not meta.is_file():
                raise InputError(f"{path} holds files that activegrasp experiment did not write; give an empty or new folder")
            try:
                stored = json.loads(meta.read_text())
            except ValueError:
                raise InputError(f"{meta} is not a readable experiment description") from None
            if not isinstance(stored, dict) or stored.get("format") != EXPERIMENT_FORMAT or not isinstance(stored.get("config"), dict):
                raise InputError(f"{meta} is not an activegrasp experiment description")
            have = stored["config"]
            if isinstance(have.get("seeds"), int) and have["seeds"] > want["seeds"]:
                want["seeds"] = have["seeds"]  # a smaller --seeds than before: the experiment keeps its seeds
            if have != want and {**have, "seeds": want["seeds"]} == want:
                have = want  # more seeds than before: the new seeds' stages are added
                self._write_meta = want
            if have != want:
                diff = sorted(k for k in set(have) | set(want) if have.get(k) != want.get(k))
                raise InputError(f"{path} holds an experiment made with other settings (differs in: {', '.join(diff)}); "
                                 "use another --out")
        else:
            for parent in path.parents:  # a folder that can be made: not under a file
                if parent.exists():
                    if not parent.is_dir():
                        raise InputError(f"--out {path}: {parent} is a file, not a folder")
                    break
            self._write_meta = want
        self.seeds = int(want["seeds"])
        self.stages_file = path / "stages.json"
        self.stages = _read_stages(self.stages_file)

    def open(self) -> None:
        if self._write_meta is not None:
            self.path.mkdir(parents=True, exist_ok=True)
            _write_json(self.path / "experiment.json", {"format": EXPERIMENT_FORMAT, "format_version": 1, "config": self._write_meta})
            self._write_meta = None

    def done(self, stage: str) -> bool:
        return stage in self.stages

    def finish(self, stage: str, record: dict) -> None:
        self.stages[stage] = record
        _write_json(self.stages_file, self.stages)


def _read_stages(path: Path) -> dict:
    """The finished stages (name -> record), or a one-line error naming a damaged file."""
    if not path.is_file():
        return {}
    try:
        stages = json.loads(path.read_text())
    except (OSError, ValueError, UnicodeDecodeError):
        raise InputError(f"{path} is damaged (not JSON); remove it to redo every stage, or restore it") from None
    if not isinstance(stages, dict) or not all(isinstance(v, dict) for v in stages.values()):
        raise InputError(f"{path} is damaged (not a mapping of stage records); remove it to redo every stage, or restore it")
    return stages


def _write_json(path: Path, obj) -> None:
    write_text_atomic(path, json.dumps(obj, indent=1, default=str))  # insertion order: stages in the order they ran


def run_experiment(config: ExperimentConfig, out: str | Path, workers: int = 1, quiet: bool = False,
                   cache_dir: str | None = None, backend=None, device: str = "cpu") -> dict:
    """Run (or resume) the whole experiment into ``out``; returns the stages' records and the report.
    ``backend`` runs the simulated trials (local processes or Ray); ``device`` the training, planning
    and active learning (cpu or cuda)."""
    from activegrasp.pipeline.executor import Backend, backend_session

    backend = Backend.of(backend)
    with backend_session(backend, workers):
        return _run_experiment(config, out, workers, quiet, cache_dir, backend, device)


def _run_experiment(config: ExperimentConfig, out: str | Path, workers: int, quiet: bool, cache_dir: str | None,
                    backend, device: str) -> dict:
    from activegrasp.active import ActiveConfig, SimOracle, run_active
    from activegrasp.collect import CollectConfig, collect
    from activegrasp.evaluation.entropy import entropy_table, read_configs
    from activegrasp.evaluation.evaluate import EvalConfig, evaluate
    from activegrasp.evaluation.report import write_report
    from activegrasp.models.grasp_model import resolve_device
    from activegrasp.pipeline.scene import SceneSetup
    from activegrasp.planning.map_inference import MapConfig
    from activegrasp.rng import child_seed
    from activegrasp.sim.objects import ObjectRegistry
    from activegrasp.training import TrainConfig, train_model

    out = Path(out)
    device = str(resolve_device(device))  # a device that is not here is refused before any work
    folder = _Folder(out, config)
    sz = config.sizes
    registry = ObjectRegistry.default(config.objects_dir, cache_dir=cache_dir)
    train_objects = sz.train_objects or tuple(registry.names("train"))
    test_sets = {"builtin": (sz.test_objects or tuple(registry.names("test")), None)}
    if config.objects_dir:
        missing = [o for o in config.ycb_test_objects if o not in registry.names()]
        if missing:
            raise InputError(f"--objects-dir {config.objects_dir} lacks the test objects {', '.join(missing)}")
        test_sets["meshes"] = (config.ycb_test_objects, config.objects_dir)
    for name in (o for objs, _ in test_sets.values() for o in objs):
        registry.get(name)  # unknown names fail before any work
    from activegrasp.evaluation.report import check_report_outputs

    check_report_outputs(out)  # the report written at the end would be refused: say so before the work
    folder.open()

    def say(msg: str) -> None:
        if not quiet:
            print(f"[experiment {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)

    def stage(name: str, fn) -> dict:
        if folder.done(name):
            return folder.stages[name]
        say(f"{name} ...")
        t0 = time.perf_counter()
        record = fn()
        record["wall_time_s"] = round(time.perf_counter() - t0, 2)
        folder.finish(name, record)
        say(f"{name} done in {record['wall_time_s']:.0f} s")
        return record

    # ---- 1. heuristic data: 10 sets
    (out / "heuristic").mkdir(exist_ok=True)
    sets = [out / "heuristic" / f"set_{i:02d}.h5" for i in range(sz.n_sets)]
    for i, path in enumerate(sets):
        cfg = CollectConfig(objects=train_objects, scenes_per_object=sz.scenes_per_object,
                            grasps_per_scene=sz.grasps_per_scene, seed=child_seed(config.seed, 0x5E7, i) % (2**31))
        stage(f"heuristic_set_{i:02d}", lambda cfg=cfg, path=path: _summary(collect(cfg, path, workers=workers, backend=backend, quiet=True,
                                                                                      cache_dir=cache_dir)))
    initial_sets = [str(p) for p in sets[: sz.initial_sets]]

    # ---- 2. the learning stages, per seed
    (out / "models").mkdir(exist_ok=True)
    map_config = MapConfig(n_starts=sz.map_starts, max_iter=sz.map_iter)
    models: dict[str, dict[int, str]] = {"initial": {}, "passive": {}, "active": {}}
    for k in range(folder.seeds):
        seed_k = child_seed(config.seed, 0x1EA2, k) % (2**31)
        initial = out / "models" / f"initial_s{k}.pt"
        passive = out / "models" / f"passive_s{k}.pt"
        tc = TrainConfig(epochs=sz.epochs, ae_epochs=sz.ae_epochs, seed=seed_k, heldout_fraction=0.2, device=device)
        stage(f"initial_s{k}", lambda tc=tc, initial=initial: _train_summary(train_model(initial_sets, initial, tc, quiet=True)))
        stage(f"passive_s{k}", lambda tc=tc, initial=initial, passive=passive: _train_summary(
            train_model([str(p) for p in sets], passive, tc, encoder=str(initial), quiet=True)))
        acfg = ActiveConfig(objects=train_objects, rounds=sz.rounds, queries_per_round=sz.queries_per_round,
                            full_update_every=sz.full_update_every, seed=seed_k, map=map_config)
        active_dir = out / f"active_s{k}"

        def active_stage(acfg=acfg, initial=initial, active_dir=active_dir):
            with SimOracle(SceneSetup(), workers=workers, cache_dir=cache_dir, backend=backend) as oracle:
                return run_active(acfg, initial, initial_sets, active_dir, oracle, quiet=True, device=device)

        stage(f"active_s{k}", active_stage)
        models["initial"][k], models["passive"][k], models["active"][k] = str(initial), str(passive), str(active_dir / "final.pt")

    # ---- 3. evaluation: the same scenes for every method
    (out / "eval").mkdir(exist_ok=True)
    (out / "sweep").mkdir(exist_ok=True)
    methods = [("heuristic", None, None)] + [(m, k, p) for m, per in models.items() for k, p in per.items()]
    for set_name, (objects, objects_dir) in test_sets.items():
        for method, k, model_path in methods:
            tag = f"{set_name}_{method}" + ("" if k is None else f"_s{k}")
            ec = EvalConfig(objects=tuple(objects), poses_per_object=sz.poses_per_object,
                            planner="heuristic" if model_path is None else "model", model_path=model_path,
                            seed=config.seed, objects_dir=objects_dir, map=map_config)
            stage(f"eval_{tag}", lambda ec=ec, tag=tag: _eval_summary(evaluate(ec, out / "eval" / f"{tag}.json",
                                                                               workers=workers, backend=backend, device=device, quiet=True, cache_dir=cache_dir)))

    # ---- 3b. the prior weight of the MAP objective (paper: 0.5), for the passive and active models
    for w in PRIOR_WEIGHTS:
        if w == map_config.prior_weight:
            continue  # the main evaluation above
        sweep_map = dataclasses.replace(map_config, prior_weight=w)
        for method in ("passive", "active"):
            tag = f"builtin_{method}_s0_w{w:g}"
            ec = EvalConfig(objects=tuple(test_sets["builtin"][0]), poses_per_object=sz.poses_per_object, planner="model",
                            model_path=models[method][0], seed=config.seed, map=sweep_map)
            stage(f"sweep_{tag}", lambda ec=ec, tag=tag: _eval_summary(evaluate(ec, out / "sweep" / f"{tag}.json",
                                                                                 workers=workers, backend=backend, device=device, quiet=True, cache_dir=cache_dir)))

    # ---- 3c. label efficiency: test success against the number of training grasps, for the active
    # model's round checkpoints and for passive models given the same numbers of extra heuristic grasps
    (out / "label_efficiency").mkdir(exist_ok=True)
    quarter = sorted({max(1, (sz.rounds * j) // 4) for j in (1, 2, 3)} - {sz.rounds})
    for r in quarter:
        ec = EvalConfig(objects=tuple(test_sets["builtin"][0]), poses_per_object=sz.poses_per_object, planner="model",
                        model_path=str(out / "active_s0" / "checkpoints" / f"round_{r:04d}.pt"), seed=config.seed, map=map_config)
        stage(f"label_active_r{r}", lambda ec=ec, r=r: {"extra_grasps": r * sz.queries_per_round, **_eval_summary(
            evaluate(ec, out / "label_efficiency" / f"active_r{r}.json", workers=workers, backend=backend, device=device, quiet=True, cache_dir=cache_dir))})
    tc0 = TrainConfig(epochs=sz.epochs, ae_epochs=sz.ae_epochs, seed=child_seed(config.seed, 0x1EA2, 0) % (2**31), device=device)
    for r in [*quarter, sz.rounds]:
        n_extra = r * sz.queries_per_round

        def passive_n(n_extra=n_extra) -> dict:
            extra = out / "label_efficiency" / f"extra_{n_extra}.h5"
            _subset_dataset(sets[sz.initial_sets:], n_extra, child_seed(config.seed, 0x5AB, n_extra) % (2**31), extra)
            model = out / "label_efficiency" / f"passive_n{n_extra}.pt"
            train_model([*initial_sets, str(extra)], model, tc0, encoder=models["initial"][0], quiet=True)
            ec = EvalConfig(objects=tuple(test_sets["builtin"][0]), poses_per_object=sz.poses_per_object, planner="model",
                            model_path=str(model), seed=config.seed, map=map_config)
            r_eval = evaluate(ec, out / "label_efficiency" / f"passive_n{n_extra}.json", workers=workers, backend=backend, device=device, quiet=True,
                              cache_dir=cache_dir)
            return {"extra_grasps": n_extra, **_eval_summary(r_eval)}

        stage(f"label_passive_n{n_extra}", passive_n)

    # ---- 3d. bandit ablations: the seed-0 active run with another query strategy in place of UCB
    seed_0 = child_seed(config.seed, 0x1EA2, 0) % (2**31)
    acfg0 = dataclasses.replace(acfg, seed=seed_0)
    runs = {f"active_s{k}": out / f"active_s{k}" for k in range(folder.seeds)}
    if sz.ablations:
        (out / "ablation").mkdir(exist_ok=True)
    for strategy in sz.ablations:
        run_dir = out / f"ablation_{strategy}"

        def ablation_stage(strategy=strategy, run_dir=run_dir) -> dict:
            with SimOracle(SceneSetup(), workers=workers, cache_dir=cache_dir, backend=backend) as oracle:
                record = run_active(dataclasses.replace(acfg0, strategy=strategy), models["initial"][0], initial_sets,
                                    run_dir, oracle, quiet=True, device=device)
            ec = EvalConfig(objects=tuple(test_sets["builtin"][0]), poses_per_object=sz.poses_per_object, planner="model",
                            model_path=str(run_dir / "final.pt"), seed=config.seed, map=map_config)
            r_eval = evaluate(ec, out / "ablation" / f"builtin_{strategy}.json", workers=workers, backend=backend, device=device, quiet=True,
                              cache_dir=cache_dir)
            return {"strategy": strategy, "arms": record["arms"], "query_success_rate": record["query_success_rate"],
                    "eval": _eval_summary(r_eval)}

        stage(f"ablation_{strategy}", ablation_stage)
        runs[f"ablation_{strategy}"] = run_dir

    # ---- 4. entropy and the report
    def entropy_stage() -> dict:
        ref = _concat([read_configs(p) for p in sets])
        res = {}
        for name, run_dir in runs.items():
            data = read_configs(run_dir / "active.h5")
            try:
                res[name] = entropy_table(data, ref, subsets=4, seed=config.seed)
            except DatasetError as exc:  # too few queries for a 14-D fit: say so in the report
                res[name] = {"skipped": str(exc)}
        res["heuristic_all"] = entropy_table(ref)
        _write_json(out / "entropy.json", res)
        return {"file": str(out / "entropy.json"), "runs": sorted(runs)}

    if folder.done("entropy") and folder.stages["entropy"].get("runs") != sorted(runs):
        folder.stages.pop("entropy")  # seeds or ablations added since: the table covers every run
    stage("entropy", entropy_stage)

    # ---- pictures: the active model's planned grasp on each test object (pose 0), and the first
    # query of each arm (the paper's Fig. 5); skipped, and said so, without a GL backend
    def pictures_stage() -> dict:
        from activegrasp.active import ARMS
        from activegrasp.active.loop import _stored_rows
        from activegrasp.models import load_model
        from activegrasp.pictures import preshape_picture
        from activegrasp.pipeline.scene import SceneRunner, scene_jobs
        from activegrasp.planning.model_planner import ModelPlanner, plan_feasible
        from activegrasp.sim.render import gl_available
        from activegrasp.types import Preshape

        problem = gl_available()
        if problem:
            return {"skipped": problem}
        figs = out / "figures"
        written = []
        runner = SceneRunner(SceneSetup(), cache_dir)
        planner = ModelPlanner(load_model(models["active"][0])[0], map_config)
        for job in scene_jobs(tuple(test_sets["builtin"][0]), 1, config.seed):
            seen = runner.observe(job)
            att = plan_feasible(lambda s, seen=seen: planner.plan_one(seen.obs, s), lambda p, seen=seen: runner.check(seen, p),
                                seen.streams.planner % (2**31), map_config.max_replans)
            if att.preshape is None:
                continue
            label = "success" if runner.execute(seen, att.preshape).label else "failure"
            name = f"planned_{job.object_name}.png"
            preshape_picture(seen.world, seen.trial, seen.settled, att.preshape, figs / name, seen.obs.world_T_object[:3, 3],
                             f"{job.object_name}: active model, {att.preshape.grasp_type} grasp, "
                             f"p(success) {att.preshape.meta['p_success']:.2f}, {label}")
            written.append(name)
        rows = _stored_rows(out / "active_s0" / "active.h5")
        for arm in ARMS:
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

    stage("pictures", pictures_stage)
    report = write_report(out)
    return {"out": str(out), "stages": folder.stages, "report": report}


def _subset_dataset(sources: list[Path], n_grasps: int, seed: int, out: Path) -> None:
    """Write a dataset of whole scenes drawn at random (seeded) from ``sources`` until it holds at
    least ``n_grasps`` grasps (the passive side of the label-efficiency curve)."""
    import numpy as np

    from activegrasp.data.store import GraspStore, open_for_reading, read_table

    tables = []
    for p in sources:
        with open_for_reading(p) as f:
            tables.append((read_table(f, "scenes"), read_table(f, "grasps")))
    pool = [(i, s) for i, (sc, _) in enumerate(tables) for s in range(len(sc["object"]))]
    order = np.random.default_rng(seed).permutation(len(pool))
    config = {"subset_of": [str(p) for p in sources], "n_grasps_at_least": n_grasps, "seed": seed}
    with GraspStore.open(out, config) as store:
        if store.n_grasps >= n_grasps:
            return
        for k in order[store.n_scenes:]:  # resumes where a killed run stopped
            i, s = pool[k]
            sc, g = tables[i]
            start, count = int(sc["grasp_start"][s]), int(sc["grasp_count"][s])
            grasps = [{c: g[c][j] for c in g} | {"scene_row": store.n_scenes} for j in range(start, start + count)]
            store.append_scene({c: sc[c][s] for c in sc}, grasps)
            if store.n_grasps >= n_grasps:
                break


def _concat(arrays):
    import numpy as np

    return np.concatenate(arrays)


def _summary(info: dict) -> dict:
    return {k: info[k] for k in ("path", "n_scenes", "n_grasps", "n_success", "n_infeasible", "success_rate")}


def _train_summary(s: dict) -> dict:
    return {k: s.get(k) for k in ("model", "heldout.roc_auc", "heldout.ece", "n_train_grasps", "curves_png")}


def _eval_summary(r: dict) -> dict:
    o = r["overall"]
    return {"successes": o["successes"], "n": o["n"], "success_rate": o["success_rate"], "ci95": o["ci95"],
            "results_file": r.get("results_file")}
