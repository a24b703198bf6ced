"""Grasp evaluation in simulation (``activegrasp evaluate``).

Scene ``j`` of object ``o`` is placed exactly as ``activegrasp collect`` would place it with the same
seed, so every planner and model is compared on identical scenes. In each scene one grasp is planned
(re-planned up to ``max_replans`` times when the preshape or its approach collides; then a planning
failure, counted as a failed grasp) and executed by the grasp trial. The records do not depend on the
number of workers: every scene carries its own seeds and planning runs on one torch thread.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from activegrasp.errors import ParameterError
from activegrasp.metrics import cluster_rate, wilson_interval
from activegrasp.outputs import check_output, write_text_atomic
from activegrasp.pipeline.backends import make_executor
from activegrasp.pipeline.executor import Backend, WorkerDied
from activegrasp.pipeline.rows import grasp_row, jsonable_row
from activegrasp.pipeline.scene import SceneJob, SceneRunner, SceneSetup, scene_jobs
from activegrasp.planning.config import MapConfig
from activegrasp.planning.heuristic import HeuristicConfig, HeuristicPlanner
from activegrasp.sim.robot_identity import check_robot, robot_identity
from activegrasp.sim.trial import EXTRA_TESTS, TrialConfig

PLANNERS = ("heuristic", "model")
PLAN_SPACES = ("joints", "palm")
RECORD_FIELDS = ("config", "world_T_palm", "palm_pos", "palm_quat", "joints", "feasible", "lift_height",
                 "n_contacts", "contact_links", "slip", "unstable", "fault", "grasp_type", "planner")
"""The grasp-row fields kept in an evaluation record (beside its own)."""


@dataclass(frozen=True)
class EvalConfig:
    objects: tuple[str, ...]
    poses_per_object: int
    planner: str  # "heuristic" or "model"
    model_path: str | None = None
    seed: int = 0
    objects_dir: str | None = None
    map: MapConfig = field(default_factory=MapConfig)
    planner_seed: int = 0  # 0: the scene's own planner stream; else mixed into it (the same scenes, other starts)
    robot: str | None = None  # None: the built-in floating hand; else a robot from its model files (SceneSetup)
    robots_dir: str | None = None
    plan_space: str = "joints"
    """With a robot, where a model's plans are optimised: ``joints`` (the paper's: the arm's 7 joints and the 8
    preshape joints, planning/joint_space.py) or ``palm`` (the palm pose, as for the floating hand, each plan then
    checked by the arm's IK and re-planned when unreachable)."""
    extra_tests: tuple[str, ...] | None = None
    """Second labels of every executed grasp (:data:`activegrasp.sim.trial.EXTRA_TESTS`), reported beside our lift
    test's: None, every one (``six_direction`` and ``shake``, in either world); ``()`` none."""

    def __post_init__(self) -> None:
        if self.robot:
            check_robot(self.robot, self.robots_dir)
        if self.plan_space not in PLAN_SPACES:
            raise ParameterError("plan_space", f"must be one of {', '.join(PLAN_SPACES)}, got {self.plan_space!r}")
        if self.poses_per_object < 1:
            raise ParameterError("poses_per_object", f"must be a positive integer, got {self.poses_per_object}")
        if self.planner not in PLANNERS:
            raise ParameterError("planner", f"must be one of {', '.join(PLANNERS)}, got {self.planner!r}")
        if self.planner == "model" and not self.model_path:
            raise ParameterError("model_path", "is needed to evaluate a model")
        if not self.objects:
            raise ParameterError("objects", "selects no object")
        if self.extra_tests is not None:
            bad = [t for t in self.extra_tests if t not in EXTRA_TESTS]
            if bad:
                raise ParameterError("extra_tests", f"names {', '.join(bad)}; the tests are: {', '.join(EXTRA_TESTS)}")

    @property
    def tests(self) -> tuple[str, ...]:
        """The extra tests every executed grasp gets."""
        return EXTRA_TESTS if self.extra_tests is None else tuple(self.extra_tests)

    @property
    def setup(self) -> SceneSetup:
        return SceneSetup(self.objects_dir, trial=TrialConfig(extra_tests=self.tests), robot=self.robot,
                          robots_dir=self.robots_dir)

    def jobs(self) -> list[SceneJob]:
        return scene_jobs(self.objects, self.poses_per_object, self.seed)


class EvalWorker:
    """Per-process state: the scene runner plus the planner under test."""

    def __init__(self, config: EvalConfig, cache_dir: str | None = None, device: str = "cpu",
                 observations: str | None = None) -> None:
        self.config = config
        self.scenes = SceneRunner(config.setup, cache_dir, observations)
        if config.planner == "model":
            from activegrasp.models import load_model
            from activegrasp.planning.model_planner import ModelPlanner

            model, _ = load_model(config.model_path, device)
            self.planner = ModelPlanner(model, config.map)
            if config.robot and config.plan_space == "joints":
                from activegrasp.planning.joint_space import JointSpacePlanner

                self.planner = JointSpacePlanner(model, config.map, self.scenes.kinematics())
        else:
            self.planner = HeuristicPlanner(HeuristicConfig(), camera_position=config.setup.camera_position,
                                            robot_base_xy=config.setup.scene.robot_base_xy)

    def run(self, job: SceneJob) -> dict:
        from activegrasp.planning.model_planner import plan_feasible

        observed = self.scenes.observe(job)
        stream = observed.streams.planner
        if self.config.planner_seed:
            from activegrasp.rng import child_seed

            stream = child_seed(stream, self.config.planner_seed)
        attempts = plan_feasible(lambda s: self.planner.plan_one(observed.obs, s),
                                 lambda p: self.scenes.check(observed, p),
                                 stream % (2**31), self.config.map.max_replans)
        rec = {"object": job.object_name, "pose": job.scene_in_object, "scene_seed": job.seed,
               "planner": self.config.planner, "n_attempts": attempts.n_attempts, "rejected": attempts.reasons,
               "plan_time_s": attempts.time_s, "planning_failure": attempts.preshape is None}
        if attempts.preshape is None:
            rec.update({"success": False, "grasp_type": "", "p_success": None, "fault": "",
                        **{t: False for t in self.config.tests}})
            return rec
        p = attempts.preshape
        out = self.scenes.execute(observed, p)
        row = jsonable_row(grasp_row(job.index, 0, p, out, attempts.time_s))
        rec.update({k: row[k] for k in RECORD_FIELDS})
        if "arm_joints" in out.extras:  # the robot's: where its arm stood at the preshape, what of it touched
            rec.update({k: out.extras[k] for k in ("arm_joints", "arm_contacts")})
        rec.update({"success": bool(row["label"]), "p_success": p.meta.get("p_success"), "planner": self.config.planner,
                    "bald": p.meta.get("bald"), "spread": p.meta.get("spread"),
                    **{k: out.extras[k] for k in (*self.config.tests, "push_moved", "push_failed") if k in out.extras}})
        return rec


def _rate(records: list[dict], key: str = "success") -> dict:
    n = len(records)
    k = sum(bool(r[key]) for r in records)
    lo, hi = wilson_interval(k, n)
    return {"n": n, "successes": k, "success_rate": k / n if n else None, "ci95": [lo, hi]}


def planned_calibration(records: list[dict], n_bins: int = 5) -> dict | None:
    """Predicted vs achieved success on the planner's own chosen (executed) grasps: the gap, the
    expected calibration error and a reliability table in ``n_bins`` equal-width bins of the
    prediction; the mean BALD of the plans when the model is an ensemble."""
    from activegrasp.metrics import expected_calibration_error

    ex = [r for r in records if not r["planning_failure"] and r.get("p_success") is not None]
    if not ex:
        return None
    pred = np.array([r["p_success"] for r in ex], dtype=float)
    got = np.array([r["success"] for r in ex], dtype=float)
    edges = np.linspace(0, 1, n_bins + 1)
    which = np.clip(np.digitize(pred, edges[1:-1]), 0, n_bins - 1)
    bins = [{"range": [float(edges[i]), float(edges[i + 1])], "n": int((which == i).sum()),
             "predicted": float(pred[which == i].mean()), "achieved": float(got[which == i].mean())}
            for i in range(n_bins) if (which == i).any()]
    bald = [r["bald"] for r in ex if r.get("bald") is not None]
    return {"n": len(ex), "predicted": float(pred.mean()), "achieved": float(got.mean()),
            "gap": float(pred.mean() - got.mean()), "ece": expected_calibration_error(got, pred, n_bins), "bins": bins,
            "mean_bald": float(np.mean(bald)) if bald else None}


def summarise(records: list[dict]) -> dict:
    def block(rs: list[dict]) -> dict:
        b = _rate(rs)
        b["side"] = _rate([r for r in rs if r["grasp_type"] == "side"])
        b["overhead"] = _rate([r for r in rs if r["grasp_type"] == "overhead"])
        b["planning_failures"] = sum(r["planning_failure"] for r in rs)
        faults = [r.get("fault", "") for r in rs]
        b["faults"] = {k: faults.count(k) for k in sorted(set(faults) - {""})}
        pred = [r["p_success"] for r in rs if r.get("p_success") is not None]
        b["mean_predicted_success"] = float(np.mean(pred)) if pred else None
        b["observed_success_executed"] = (float(np.mean([r["success"] for r in rs if not r["planning_failure"]]))
                                          if any(not r["planning_failure"] for r in rs) else None)
        b["planned_calibration"] = planned_calibration(rs)
        for t in EXTRA_TESTS:  # success under the field's other tests, where they ran
            if rs and all(t in r for r in rs):
                b[f"success_{t}"] = _rate(rs, t)
        return b

    times = np.array([r["plan_time_s"] for r in records])
    overall = block(records)
    # the poses of one object are not independent trials: the overall rate's interval resamples objects
    clustered = cluster_rate([r["success"] for r in records], [r["object"] for r in records])
    overall.update({k: clustered[k] for k in ("ci95_objects", "design_effect", "effective_n", "n_objects")})
    for t in EXTRA_TESTS:
        if f"success_{t}" in overall:
            c = cluster_rate([r[t] for r in records], [r["object"] for r in records])
            overall[f"success_{t}"]["ci95_objects"] = c["ci95_objects"]
    per_object = {o: block([r for r in records if r["object"] == o]) for o in dict.fromkeys(r["object"] for r in records)}
    thumb = np.array([r["config"][12] for r in records if r.get("config") is not None])
    return {
        "overall": overall,
        "objects": per_object,
        "plan_time_s": {"p50": float(np.percentile(times, 50)), "p90": float(np.percentile(times, 90)),
                        "max": float(times.max()), "mean": float(times.mean())},
        "thumb_j0": ({"min": float(thumb.min()), "max": float(thumb.max()), "std": float(thumb.std()),
                      "n_distinct": int(len(np.unique(np.round(thumb, 4))))} if len(thumb) else None),
    }


def _is_result_file(p: Path) -> bool:
    """An evaluation result this command wrote (JSON with its config, overall block and scenes)."""
    try:
        if p.stat().st_size > 2**30:
            return False
        d = json.loads(p.read_text())
    except (OSError, ValueError, UnicodeDecodeError):
        return False
    return isinstance(d, dict) and {"config", "overall", "scenes"} <= set(d)


def evaluate(config: EvalConfig, out: str | Path | None = None, workers: int = 1, quiet: bool = False,
             cache_dir: str | None = None, backend: Backend | str | None = "local", device: str = "cpu",
             observations: str | None = None) -> dict:
    """Evaluate ``config``'s planner on its scenes; ``observations`` names a folder of stored observations
    (:mod:`activegrasp.pipeline.scene_cache`) that evaluations of the same scenes share: the records
    are the same with it or without."""
    from tqdm import tqdm

    t0 = time.perf_counter()
    if out is not None:  # before any work: a path holding something else is refused, not replaced
        out = check_output(out, "--out", "an evaluation result (.json)", _is_result_file)
    if config.planner == "model":
        from activegrasp.models.grasp_model import resolve_device

        device = str(resolve_device(device))  # "auto" decided once, here
    worker = EvalWorker(config, cache_dir, device, observations)  # fails early on bad objects or a bad model
    jobs = config.jobs()
    records = []
    bar = tqdm(total=len(jobs), unit="scene", file=sys.stderr, disable=quiet or not sys.stderr.isatty(), desc="evaluate")
    backend = Backend.of(backend)
    with make_executor(functools.partial(EvalWorker, config, cache_dir, device, observations), workers, backend, runner=worker,
                       gpu=device.startswith("cuda")) as ex:
        for job, rec in zip(jobs, ex.map(jobs), strict=True):
            if isinstance(rec, WorkerDied):  # a failed attempt, recorded as such
                rec = {"object": job.object_name, "pose": job.scene_in_object, "scene_seed": job.seed,
                       "planner": config.planner, "n_attempts": 0, "rejected": [], "plan_time_s": 0.0,
                       "planning_failure": False, "success": False, "grasp_type": "", "p_success": None,
                       "fault": "worker_died", **{t: False for t in config.tests}}
            records.append(rec)
            bar.update(1)
    bar.close()
    summary = summarise(records)
    from activegrasp.provenance import provenance

    result = {"config": robot_identity(dataclasses.asdict(config)), "provenance": provenance(), **summary, "wall_time_s": time.perf_counter() - t0, "workers": workers,
              "backend": backend.name}
    if out is not None:
        write_text_atomic(out, json.dumps({**result, "scenes": records}, indent=1))
        result["results_file"] = str(out)
    return result
