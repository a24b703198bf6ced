"""Algorithm 1 of the paper: active grasp learning, one linear loop (CleanRL style), with the
paper's recipe or the ensemble recipe (:mod:`activegrasp.active.recipes`).

    for each round r of N:
        for each of its M queries t:             (a new random training object every 5 queries)
            a fresh scene of the object is placed, settled and seen   (the oracle, in workers)
            the bandit picks an arm; the arm plans the query; the bandit gets the arm's reward
        the simulated trials label the round's queries                (the oracle, in workers)
        update the classifier and the prior: E epochs on this round's queries, or on the initial
        model's heuristic training split and all active data every K-th round (encoder and
        standardisation frozen; the initial model's held-out grasps never enter)
        checkpoint

Paper recipe: colliding queries are stored and count as failures (no re-planning), as in the
authors' pipeline. Ensemble recipe: the oracle runs the first collision-free alternative of each
query; a query with none is stored but is not a label; rewards come with the labels.
``run_active`` is that loop and nothing else; what a run folder remembers is :class:`ActiveJournal`'s
(and :class:`ControlJournal`'s for ``run_control``, the same loop without the queries). The driver
plans; labels come back in job order; everything random comes from the run's seed, so
the data and the model do not depend on the number of workers. Killed at any moment and run again,
the run continues from the last committed query: the bandit is rebuilt by replaying the stored
(arm, reward) history and the model is the last round's checkpoint, so it ends with the same data
and model as a run that was never stopped.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from activegrasp.active import registry
from activegrasp.active.ahead import ObservationsAhead
from activegrasp.active.arms import ArmConfig, QueryArms
from activegrasp.active.bandit import Bandit
from activegrasp.active.oracle import Oracle
from activegrasp.active.recipes import recipe as get_recipe
from activegrasp.active.run_folder import RunFolder, RunFolderError
from activegrasp.data.store import GraspStore, open_for_reading, read_table
from activegrasp.errors import ParameterError
from activegrasp.geometry.grasp import grasp_type, pose_from_config
from activegrasp.models.grasp_model import (
    ENCODER_DIR,
    GraspModel,
    find_encoder,
    load_model,
    model_encoder_digest,
    resolve_device,
    save_model,
)
from activegrasp.pipeline.executor import WorkerDied
from activegrasp.pipeline.jobs import SceneJob
from activegrasp.pipeline.rows import grasp_row, lost_grasp_row, lost_scene_row
from activegrasp.planning.map_inference import MapConfig, one_thread
from activegrasp.planning.model_planner import ObjectFeatures
from activegrasp.rng import child_seed
from activegrasp.sim.trial import TrialOutcome
from activegrasp.timing import PartTimes
from activegrasp.training.data import file_sha256, load_grasp_data
from activegrasp.training.heads import HeadData, HeadUpdateConfig, update_heads
from activegrasp.types import Preshape

KEY_OBJECT, KEY_SCENE, KEY_UPDATE, KEY_REPLAY, KEY_PROBE = 0xB10C, 0x5CE7E, 0x0DA7E, 0x4E91A, 0x940BE
N_PROBE = 256
REPLAN_STRIDE = 7919  # a re-plan's planner seed: the query's + attempt x this (the test planner's re-plans step by 1)
FALLBACK_STREAM = 104729  # the fallback's prior samples: the query's planner seed + this


@dataclass(frozen=True)
class ActiveConfig:
    """Algorithm 1's settings (defaults: the paper's)."""

    objects: tuple[str, ...]
    rounds: int = 128
    queries_per_round: int = 16
    full_update_every: int = 4
    epochs: int = 5
    lr: float = 1e-5
    batch_size: int = 16
    strategy: str = "ucb"
    ucb_c: float = math.sqrt(2)
    object_every: int = 5
    seed: int = 0
    objects_dir: str | None = None
    arms: ArmConfig = field(default_factory=ArmConfig)
    map: MapConfig = field(default_factory=MapConfig)
    recipe: str = "paper"
    arm_names: tuple[str, ...] | None = None  # None: the recipe's (paper: its three; ensemble: every registered arm)
    recipe_changes: dict = field(default_factory=dict)  # fields of the recipe changed (an ablation), see recipes.CHANGEABLE

    def __post_init__(self) -> None:
        rec = get_recipe(self.recipe, self.recipe_changes)
        if self.arm_names is None:
            object.__setattr__(self, "arm_names", registry.names() if rec.all_arms else registry.PAPER_ARMS)
        object.__setattr__(self, "arm_names", tuple(self.arm_names))
        for a in self.arm_names:
            registry.spec(a)  # an unknown arm is refused here
        if not self.arm_names:
            raise ParameterError("arm_names", "names no arm")
        for k in ("rounds", "queries_per_round", "full_update_every", "epochs", "batch_size", "object_every"):
            v = getattr(self, k)
            if not isinstance(v, int) or v < 1:
                raise ParameterError(k, f"must be a positive integer, got {v!r}")
        if self.rounds * self.queries_per_round > 10**6:
            raise ParameterError("rounds", f"x queries_per_round is {self.rounds * self.queries_per_round}; at most 1000000")
        if not (math.isfinite(self.lr) and self.lr > 0):
            raise ParameterError("lr", f"must be a positive finite number, got {self.lr}")
        if self.strategy not in registry.strategies():
            raise ParameterError("strategy", f"must be one of {', '.join(registry.strategies())}, got {self.strategy!r}")
        alone = registry.arm_alone(self.strategy)
        if alone is not None and alone not in self.arm_names:
            raise ParameterError("strategy", f"{self.strategy!r} plays {alone}, not one of this run's arms ({', '.join(self.arm_names)})")
        if not self.objects:
            raise ParameterError("objects", "selects no object")

    @property
    def recipe_settings(self):
        return get_recipe(self.recipe, self.recipe_changes)

    @property
    def setup(self):
        """The world the queries are made in (the oracle's): the objects of ``objects_dir`` besides the built-in ones."""
        from activegrasp.pipeline.scene import SceneSetup

        return SceneSetup(self.objects_dir)

    def job(self, t: int) -> SceneJob:
        """The scene of query ``t``: object block ``t // object_every`` picks a random object."""
        block = t // self.object_every
        rng = np.random.default_rng(child_seed(self.seed, KEY_OBJECT, block))
        name = self.objects[int(rng.integers(len(self.objects)))]
        return SceneJob(t, name, t, child_seed(self.seed, KEY_SCENE, t))


def model_hash(model: GraspModel) -> str:
    """16 hex digits of the SHA-256 of the model's weights."""
    h = hashlib.sha256()
    for k, v in model.state_dict().items():
        h.update(k.encode())
        h.update(v.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()[:16]


class _Features:
    """Object inputs of scenes, computed once with the frozen encoder, one scene at a time on one
    thread: exactly what the planner computed for the same scene, so a resumed run trains on the
    same numbers as an uninterrupted one."""

    def __init__(self, model: GraspModel) -> None:
        self.model = model

    def of(self, voxels: np.ndarray, sizes: np.ndarray) -> torch.Tensor:
        out = []
        with one_thread():
            for v, s in zip(voxels, sizes, strict=True):
                out.append(self.model.object_features(torch.from_numpy(v.astype(np.float32))[None],
                                                      torch.from_numpy(np.asarray(s, dtype=np.float32))[None]).cpu())
        return torch.cat(out) if out else torch.zeros(0, 103)


def _head_data(q: np.ndarray, obj: torch.Tensor, y: np.ndarray, prior_data: str, device: torch.device) -> HeadData:
    yt = torch.from_numpy(np.asarray(y, dtype=np.int64))
    prior = torch.ones_like(yt, dtype=torch.bool) if prior_data == "all" else yt == 1
    return HeadData(q=torch.from_numpy(np.asarray(q, dtype=np.float32)).to(device), obj=obj.to(device), y=yt.to(device),
                    prior=prior.to(device))


def _log_line(t: int, row: dict, scores: dict, counts: dict, strategy: str, label: int, feasible: int) -> dict:
    return {"t": t, "round": int(row["round"]), "object": row["object"], "strategy": strategy, "arm": row["arm"],
            "ucb_scores_before": {a: (None if math.isinf(s) else s) for a, s in scores.items()},
            "pulls_before": dict(counts), "reward": float(row["reward"]), "objective": float(row["objective"]),
            "p_success": float(row["p_success"]), "log_prior": float(row["log_prior"]), "label": int(label),
            "feasible": int(feasible)}


def run_active(config: ActiveConfig, model_path: str | Path, data_paths: list[str], out: str | Path, oracle: Oracle,
               quiet: bool = False, device: str | torch.device = "cpu", observe_ahead: bool = True,
               plan_in_workers: bool = True) -> dict:
    """Run (or resume) Algorithm 1 into the run folder ``out``; returns the run's summary. ``device``
    runs the encoder and the head updates (cpu or cuda); the queries are planned on the CPU in float64.
    The loop is the paper's; what a run folder remembers (resume, the bandit's replay, the logs, the
    checkpoints) is :class:`ActiveJournal`'s. ``observe_ahead``: a parallel oracle observes the next round's
    scenes during this round's update (:mod:`activegrasp.active.ahead`); ``plan_in_workers``: with rewards paid
    with the labels, its workers plan the round's queries side by side (:mod:`activegrasp.active.worker_planning`).
    The records are the same either way."""
    t_start = time.perf_counter()
    ahead = ObservationsAhead(oracle, observe_ahead)
    with ActiveJournal(config, model_path, data_paths, out, resolve_device(device)) as run:
        try:
            for r in run.rounds_left():
                _active_round(config, run, oracle, ahead, r, quiet, plan_in_workers)
        finally:
            ahead.close()
    return run.finish(t_start)


def _active_round(config: ActiveConfig, run: ActiveJournal, oracle: Oracle, ahead: ObservationsAhead, r: int, quiet: bool,
                  plan_in_workers: bool) -> None:
    """Round ``r`` of Algorithm 1."""
    arms, features = QueryArms(run.model, config.map, config.arms), ObjectFeatures(run.model)
    todo = run.queries_left(r)
    jobs = [config.job(t) for t in todo]
    with run.times("perception"):  # the scenes settle in simulation, then the camera sees them
        seen = ahead.take(jobs)
        if seen is None:
            seen = oracle.observe(jobs) if jobs else []
    picked, lost, earlier = [], {}, run.earlier_queries(r)
    for t, job, seen_t in zip(todo, jobs, seen, strict=True):
        if isinstance(seen_t, WorkerDied):  # its scene killed the worker twice: recorded, no arm pulled
            lost[t] = job
            continue
        srow, obs = seen_t
        arm = run.bandit.select()  # the bandit picks the arm, which plans the query
        scores, counts = run.bandit.scores(), dict(run.bandit.counts)
        query = None if run.delayed else _plan(oracle, run, arms, features, [(arm, obs, job)], False)[0]
        run.pulled(arm, query)  # (rewards paid with the labels: every arm of the round is picked before planning)
        picked.append([t, job, srow, obs, query, scores, counts, arm])
    if run.delayed:  # the round's queries are independent: planned side by side in the oracle's workers
        for item, q in zip(picked, _plan(oracle, run, arms, features, [(x[7], x[3], x[1]) for x in picked], plan_in_workers),
                           strict=True):
            item[4] = q
    planned = []
    for t, job, srow, obs, query, scores, counts, _ in picked:
        order = _candidate_order(query, earlier.setdefault(t // config.object_every, []), run.model, run.rec)
        planned.append((t, job, srow, obs, query, order, scores, counts))
    outcomes, tries = _label_round(oracle, planned, arms, features, earlier, run)  # the simulated robot labels
    if r + 1 < config.rounds:  # the next round's scenes, seen by the workers while the driver learns
        M = config.queries_per_round
        ahead.start([config.job(t) for t in range((r + 1) * M, (r + 2) * M)])
    run.record_round(r, todo, lost, planned, outcomes, features)
    run.update(r, full=(r + 1) % config.full_update_every == 0, **tries)  # the heads; every K-th on all data
    if not quiet:
        print(f"round {r + 1}/{config.rounds}: {run.bandit.summary()}", file=sys.stderr, flush=True)


def _plan(oracle: Oracle, run: ActiveJournal, arms: QueryArms, features, requests: list, in_workers: bool) -> list:
    """The queries of ``requests`` (arm, observation, job): in the oracle's workers where it has them and
    ``in_workers`` (a query whose worker died is planned here), else here one after another."""
    from activegrasp.active.worker_planning import Heads, PlanRequest

    with run.times("planning"):
        if in_workers and len(requests) > 1 and getattr(oracle, "parallel", False) and hasattr(oracle, "plan"):
            heads = Heads.of(run.model, run.config.map, run.config.arms)
            out = oracle.plan(heads, [PlanRequest(arm, features(obs).numpy(), obs.size, job.streams.planner % (2**31))
                                      for arm, obs, job in requests])
        else:
            out = [None] * len(requests)
        return [q if q is not None and not isinstance(q, WorkerDied) else
                arms.query(arm, features(obs), obs.size, job.streams.planner % (2**31)) for q, (arm, obs, job) in zip(out, requests, strict=True)]


def _label_round(oracle: Oracle, planned: list, arms: QueryArms, features, earlier: dict, run: ActiveJournal) -> tuple[list, dict]:
    """The round's labels: each query's first collision-free alternative (or, by the recipe, the query as
    planned); queries with none free planned again from new starts (``replans``), then, with
    ``fallback_samples``, labelled on the first free prior sample. Returns (index into each query's candidate
    order, or -1, and the outcome) per planned query, and how many were re-planned and fell back."""
    rec, config = run.rec, run.config
    with run.times("simulation"):
        outcomes = _label(oracle, planned, rec) if planned else []

    def none_free() -> list[int]:
        return [i for i, (index, o) in enumerate(outcomes) if index < 0 and not isinstance(o, WorkerDied)]

    def relabel(redo: list[int]) -> None:
        with run.times("simulation"):
            for i, o in zip(redo, _label(oracle, [planned[i] for i in redo], rec), strict=True):
                outcomes[i] = o

    n_replanned = n_fallback = 0
    for attempt in range(1, rec.replans + 1):  # no free alternative: planned again from new starts
        redo = none_free()
        if not redo:
            break
        n_replanned += len(redo) if attempt == 1 else 0
        for i in redo:
            t, job, srow, obs, query, order, scores, counts = planned[i]
            with run.times("planning"):
                again = arms.query(query.arm, features(obs), obs.size, (job.streams.planner + attempt * REPLAN_STRIDE) % (2**31))
            again.time_s += query.time_s
            order = _candidate_order(again, earlier.setdefault(t // config.object_every, []), run.model, rec)
            planned[i] = (t, job, srow, obs, again, order, scores, counts)
        relabel(redo)
    redo = none_free()
    if rec.fallback_samples and redo:  # still none free: the first free of the prior's samples
        n_fallback = len(redo)
        for i in redo:
            t, job, srow, obs, query, order, scores, counts = planned[i]
            with run.times("planning"):
                fb = arms.fallback(query, features(obs), obs.size, (job.streams.planner + FALLBACK_STREAM) % (2**31),
                                   rec.fallback_samples)
            planned[i] = (t, job, srow, obs, fb, list(range(len(fb.candidates))), scores, counts)
        relabel(redo)
    return outcomes, {"replanned": n_replanned, "fallback": n_fallback}


class ActiveJournal:
    """An active run's folder as the loop sees it: the identity that opens (or resumes) it, the store of
    the queries, the model (the last round's checkpoint on a resume), the bandit (replayed from the stored
    (arm, reward) history), the logs (``bandit.jsonl``, ``updates.jsonl``), the round updates and the
    checkpoints, and the summary at the end. Killed at any moment and opened again, it continues from the
    last committed query, so the run ends with the same data and model as one never stopped."""

    def __init__(self, config: ActiveConfig, model_path, data_paths: list[str], out, device: torch.device) -> None:
        self.config, self.device = config, device
        self.rec = config.recipe_settings
        self.delayed = self.rec.reward == "surprise"
        (self.init_model, self.info, self.identity, self.run, self.feats, self.heur,
         self.heldout) = _start_run(config, model_path, data_paths, out, device)
        self.prior_data = self.info["config"].get("prior_data", "success")
        self.probe = _probe(config, self.heur[0], self.heur[2])
        self.times, self.store_dir = PartTimes(), encoder_store(self.run, self.init_model)

    def __enter__(self) -> ActiveJournal:
        self.store = GraspStore.open(self.run.file("active.h5"), self.identity)
        try:
            self._resume()
        except BaseException:
            self.store.close()
            raise
        return self

    def __exit__(self, *exc) -> None:
        self.store.close()

    def _resume(self) -> None:
        """The model of the last completed round, the bandit replayed from the stored rows, the logs cut to them."""
        config, run, M = self.config, self.run, self.config.queries_per_round
        self.n_done = n_done = self.store.n_grasps
        self.k = k = run.completed_checkpoints()
        if not (k * M <= n_done <= min(config.rounds, k + 1) * M):
            raise RunFolderError(f"{run.path}: {n_done} queries stored but {k} round checkpoints; the folder was damaged")
        self.model = load_model(run.checkpoint(k), self.device)[0] if k else self.init_model
        rows = self.rows = _stored_rows(run.file("active.h5"), with_voxels=True) if n_done else {}
        bandit = self.bandit = Bandit(config.strategy, config.ucb_c, config.seed, arms=config.arm_names)
        log_lines = []
        self.paid = 0  # delayed rewards: queries [0, paid) have been paid
        for t in range(n_done):
            row = {c: rows[c][t] for c in ("round", "object", "arm", "reward", "objective", "p_success", "log_prior")}
            if row["arm"] != "":  # "": a query whose scene was lost with its worker: no arm was pulled
                if bandit.select() != row["arm"]:
                    raise RunFolderError(f"{run.path}: stored query {t} does not replay (arm {row['arm']}); the folder was damaged")
                log_lines.append(_log_line(t, row, bandit.scores(), bandit.counts, config.strategy, rows["label"][t], rows["feasible"][t]))
                if self.delayed:
                    bandit.pend(row["arm"])
                else:
                    bandit.update(row["arm"], float(row["reward"]))
            if self.delayed and (t + 1) % M == 0:  # a finished round: its rewards were paid at its end
                _pay(bandit, rows["arm"][t + 1 - M : t + 1], rows["reward"][t + 1 - M : t + 1])
                self.paid = t + 1
        _rewrite_jsonl(run.file("bandit.jsonl"), log_lines)
        _rewrite_jsonl(run.file("updates.jsonl"), [x for x in _read_jsonl(run.file("updates.jsonl")) if x["round"] < k])
        self.scene_obj = {}  # active scene row -> object input, for the updates
        if n_done:
            kept = np.flatnonzero(rows["fault"] != "worker_died")
            scene_obj_all = self.feats.of(rows["scene_voxel"][kept], rows["scene_size"][kept])
            self.scene_obj = {int(i): scene_obj_all[j : j + 1] for j, i in enumerate(kept)}

    def rounds_left(self) -> range:
        return range(self.k, self.config.rounds)

    def queries_left(self, r: int) -> list[int]:
        """Round ``r``'s queries not stored yet."""
        M = self.config.queries_per_round
        return list(range(max(self.n_done, r * M), (r + 1) * M))

    def earlier_queries(self, r: int) -> dict[int, list]:
        """The standardised configurations of round ``r``'s stored queries by object block (a resumed round's)."""
        M = self.config.queries_per_round
        return _round_queries(self.rows, r * M, max(self.n_done, r * M), self.config, self.model) if self.n_done > r * M else {}

    def pulled(self, arm: str, query) -> None:
        """The bandit's pull of ``arm``: its reward now (each arm's own) or when the round's labels are in."""
        if self.delayed:
            self.bandit.pend(arm)
        else:
            self.bandit.update(arm, query.reward)

    def record_round(self, r: int, todo: list[int], lost: dict, planned: list, outcomes: list, features) -> None:
        """Store round ``r``'s queries and their labels in query order (so the store and the log are the same for
        any worker count), log each decision, and pay the round's delayed rewards."""
        config, store, M = self.config, self.store, self.config.queries_per_round
        mhash = model_hash(self.model)
        by_query = {item[0]: (item, out_) for item, out_ in zip(planned, outcomes, strict=True)}
        with open(self.run.file("bandit.jsonl"), "a") as log:
            for t in todo:
                if t in lost:
                    active = {"round": r, "query": t, "model_hash": mhash}
                    row = lost_grasp_row(t, 0, active=active)
                    row["scene_row"] = store.n_scenes
                    store.append_scene(lost_scene_row(lost[t], object_set=""), [row])
                    continue
                (t, job, srow, obs, query, order, scores, counts), (index, out_) = by_query[t]
                if isinstance(out_, WorkerDied):  # the trial killed its worker twice: a recorded loss
                    out_ = TrialOutcome(label=False, feasible=False, fault="worker_died", grasp_type="")
                chosen = query.choose(order[index] if index >= 0 else order[0])
                reward = query.reward
                if self.delayed:  # the label's surprise under the model that planned it; no label, no reward
                    reward = abs(float(out_.label) - chosen.p_success) if out_.feasible and index >= 0 else 0.0
                p = _preshape(obs, chosen)
                if not out_.grasp_type:
                    out_.grasp_type = p.grasp_type
                active = {"arm": query.arm, "round": r, "query": t, "reward": reward, "objective": chosen.objective,
                          "log_p_success": chosen.log_p_success, "log_prior": chosen.log_prior,
                          "p_success": chosen.p_success, "model_hash": mhash}
                row = grasp_row(t, 0, p, out_, query.time_s, active)
                row["scene_row"] = store.n_scenes
                store.append_scene(srow, [row])
                if out_.fault != "worker_died":
                    self.scene_obj[t] = features(obs)
                log.write(json.dumps(_log_line(t, {**active, "object": job.object_name}, scores, counts, config.strategy,
                                               row["label"], row["feasible"])) + "\n")
                log.flush()
        self.n_done = n_done = (r + 1) * M
        self.rows = _stored_rows(self.run.file("active.h5"))
        if self.delayed and self.paid < n_done:  # (a round stored in full before a kill was paid in the replay)
            _pay(self.bandit, self.rows["arm"][max(self.paid, r * M) : n_done], self.rows["reward"][max(self.paid, r * M) : n_done])
            self.paid = n_done

    def update(self, r: int, full: bool, replanned: int = 0, fallback: int = 0) -> None:
        """Round ``r``'s update of the heads (this round's labels; ``full``: the heuristic training split and every
        label so far), its line in ``updates.jsonl`` and the round's checkpoint."""
        rows, rec, M, n_done = self.rows, self.rec, self.config.queries_per_round, self.n_done
        usable = rows["fault"] != "worker_died"  # a lost trial has no label to learn from
        if rec.collision_check and not rec.learn_infeasible:
            usable &= rows["feasible"] == 1  # a query with no free grasp is not a label (teach: a failure)
        new = np.arange(r * M, n_done)[usable[r * M : n_done]]
        old = np.arange(r * M)[usable[: r * M]]
        heur_obj = self.heur[2]
        with self.times("training"):
            entry = _update_round(self.model, r, full, self.config, self.prior_data, self.device, self.probe,
                                  _grasps(rows, self.scene_obj, new, heur_obj), _grasps(rows, self.scene_obj, old, heur_obj),
                                  self.heur, self.heldout)
        entry.update({"replanned": replanned, "fallback": fallback,
                      "no_free_grasp": int((rows["feasible"][r * M : n_done] == 0).sum())})
        _append_jsonl(self.run.file("updates.jsonl"), entry)
        with self.times("saving"):
            save_model(self.run.checkpoint(r + 1), self.model, {**self.info["config"], "active": self.identity["config"]},
                       self.info["datasets"], {"round": r + 1, "n_active": n_done, "update": "full" if full else "round",
                                               "n_update_grasps": int(entry["n_grasps"])}, encoder_store=self.store_dir)

    def finish(self, t_start: float) -> dict:
        """The final model (unless a finished run was opened again), ``arms.json``, ``rounds.json`` and the summary."""
        config, run = self.config, self.run
        rows = _stored_rows(run.file("active.h5"))
        if self.k < config.rounds or not run.file("final.pt").is_file():
            save_model(run.file("final.pt"), self.model, {**self.info["config"], "active": self.identity["config"]},
                       self.info["datasets"], {"rounds": config.rounds, "n_active": config.rounds * config.queries_per_round},
                       encoder_store=self.store_dir)
        summary = summarise_run(rows, config, model=self.init_model)
        run.write_json("arms.json", summary["arms"])
        run.write_json("rounds.json", summary["per_round"])
        summary["updates"] = summarise_updates(_read_jsonl(run.file("updates.jsonl")))
        summary.update({"out": str(run.path), "final_model": str(run.file("final.pt")), "wall_time_s": time.perf_counter() - t_start,
                        "time_parts_s": self.times.as_dict()})
        return summary


def encoder_store(run: RunFolder, model: GraspModel) -> Path:
    """The ``encoders/`` folder in which a run's checkpoints name their frozen encoder: the one of the folder
    above that already holds it (an experiment's), else the run's own."""
    found = find_encoder(run.file("final.pt"), model_encoder_digest(model))
    return found.parent if found is not None else run.path / ENCODER_DIR


def _grasps(rows: dict, scene_obj: dict, idx: np.ndarray, like: torch.Tensor) -> tuple:
    """(q, y, object inputs) of the stored queries ``idx``."""
    obj = torch.cat([scene_obj[int(i)] for i in idx]) if len(idx) else like[:0]
    return rows["config"][idx], rows["label"][idx], obj


def _pay(bandit: Bandit, arms: np.ndarray, rewards: np.ndarray) -> None:
    """A round's delayed rewards, in query order (lost queries pulled no arm)."""
    for a, rw in zip(arms, rewards, strict=True):
        if a != "":
            bandit.update(str(a), float(rw))


def _preshape(obs, query) -> Preshape:
    object_T_palm, joints = pose_from_config(query.q)
    world_T_palm = obs.world_T_object @ object_T_palm
    return Preshape(world_T_palm, joints, query.q, query.arm, grasp_type(world_T_palm))


def _standardised(q: np.ndarray, model: GraspModel) -> np.ndarray:
    return (np.asarray(q, dtype=np.float64) - model.q_mean.cpu().double().numpy()) / model.q_std.cpu().double().numpy()


def _round_queries(rows: dict, start: int, stop: int, config: ActiveConfig, model: GraspModel) -> dict[int, list]:
    """The standardised configurations of a resumed round's stored queries, by object block."""
    out: dict[int, list] = {}
    for t in range(start, stop):
        if rows["arm"][t] != "":
            out.setdefault(t // config.object_every, []).append(_standardised(rows["config"][t], model))
    return out


def _candidate_order(query, earlier: list, model: GraspModel, rec) -> list[int]:
    """The alternatives the oracle tries, in order: the arm's ranking, those nearer than the recipe's
    ``min_distance`` to an earlier query on this object in the round moved last; the first one is
    remembered for the queries after it (paper recipe: the arm's best alone)."""
    if query.candidates is None or rec.n_candidates <= 1:
        earlier.append(_standardised(query.q, model))
        return [0]
    idx = list(range(min(rec.n_candidates, len(query.candidates))))
    if rec.min_distance > 0 and earlier and query.arm not in rec.on_policy:
        z = _standardised(query.candidates[idx], model)
        d = np.sqrt(((z[:, None, :] - np.asarray(earlier)[None]) ** 2).mean(-1)).min(1)
        idx = [i for i, di in zip(idx, d, strict=True) if di >= rec.min_distance] + \
              [i for i, di in zip(idx, d, strict=True) if di < rec.min_distance]
    earlier.append(_standardised(query.candidates[idx[0]], model))
    return idx


def _label(oracle: Oracle, planned: list, rec) -> list[tuple[int, object]]:
    """(index into each query's candidate order, outcome) of the round's planned queries."""
    jobs = [item[1] for item in planned]
    if not rec.collision_check:
        outs = oracle.label(jobs, [((p := _preshape(item[3], item[4])).world_T_palm, p.joints) for item in planned])
        return [(0, o) for o in outs]
    lists = []
    for _, _, _, obs, query, order, _, _ in planned:
        lists.append([((p := _preshape(obs, query.choose(i))).world_T_palm, p.joints) for i in order])
    outs = oracle.label_first_free(jobs, lists)
    return [(-1, o) if isinstance(o, WorkerDied) else o for o in outs]


def _start_run(config: ActiveConfig, model_path, data_paths: list[str], out, device: torch.device, **marks):
    """What a run (active or control) is, and its folder: a folder of another run (or of anything else) is
    refused, a damaged dataset before the folder is made. Returns the initial model, its checkpoint info,
    the run's identity, the folder, the frozen encoder's features and the heuristic training split."""
    init_model, info = load_model(model_path, device)
    need = [a for a in config.arm_names if registry.spec(a).needs_ensemble]
    if need and init_model.n_members < 2 and not marks.get("control"):
        raise ParameterError("arms", f"{', '.join(need)} need an ensemble model and {model_path} is one network; train it with "
                                     "--ensemble K (K >= 2), or leave those arms out (--arms, or --recipe paper)")
    identity = {**marks, "config": json.loads(json.dumps(dataclasses.asdict(config))),
                "initial_model_weights": model_hash(init_model),  # the weights, not the file's timings
                "heuristic_data_sha256": [file_sha256(Path(p)) for p in data_paths]}
    heur = load_grasp_data(data_paths)
    run = RunFolder(out)
    run.open(identity)
    feats = _Features(init_model)  # the encoder is frozen: the same for every checkpoint
    return init_model, info, identity, run, feats, *_splits(heur, info, feats)


def _splits(heur, info: dict, feats: _Features) -> tuple[tuple, tuple]:
    """The heuristic grasps the initial model trained on (its training objects; feasible ones unless it
    trained on infeasible grasps too) and those of its held-out objects: the updates train on the first
    and never see the second, which the ``finetune`` full updates watch. Each (configurations, labels,
    object inputs). A checkpoint that does not name its training objects (not made by ``activegrasp
    train``) has all the grasps in the training split and none held out."""
    cfg = info.get("config", {})
    use = np.ones(len(heur.labels), dtype=bool) if cfg.get("include_infeasible", False) else heur.feasible.astype(bool)
    train = np.isin(heur.grasp_object, list(cfg["train_objects"])) if cfg.get("train_objects") else np.ones(len(use), dtype=bool)
    held = np.isin(heur.grasp_object, list(cfg.get("heldout_objects_resolved") or ())) & ~train
    obj_all = feats.of(heur.voxels, heur.sizes)
    out = []
    for keep in (use & train, use & held):
        idx = np.flatnonzero(keep)
        out.append((heur.configs[idx], heur.labels[idx], obj_all[torch.from_numpy(heur.grasp_scene[idx])]))
    return out[0], out[1]


def _update(model: GraspModel, q: np.ndarray, obj: torch.Tensor, y: np.ndarray, r: int, config: ActiveConfig,
            prior_data: str, device: torch.device) -> None:
    """Round ``r``'s update of the heads (Algorithm 1's schedule: E epochs at the constant rate)."""
    upd = HeadUpdateConfig(epochs=config.epochs, lr=config.lr, prior_lr=config.lr, batch_size=config.batch_size,
                           prior_batch_size=config.batch_size, schedule="constant",
                           seed=child_seed(config.seed, KEY_UPDATE, r) % (2**63))
    with one_thread():
        update_heads(model, _head_data(q, obj, y, prior_data, device), upd)


def _reorder(split: tuple) -> tuple:
    """(q, y, obj) -> (q, obj, y), the order of :func:`_head_data`."""
    return split[0], split[2], split[1]


def _cat(*parts: tuple) -> tuple:
    return (np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts]), torch.cat([p[2] for p in parts]))


def _predict(model: GraspModel, q: np.ndarray, obj: torch.Tensor, device) -> np.ndarray:
    if len(q) == 0:
        return np.zeros(0)
    with torch.no_grad(), one_thread():
        return model.p_success(torch.from_numpy(np.asarray(q, dtype=np.float32)).to(device), obj.to(device)).cpu().numpy()


def _probe(config: ActiveConfig, heur_q: np.ndarray, heur_obj: torch.Tensor) -> tuple[np.ndarray, torch.Tensor]:
    """A fixed set of the heuristic training split's grasps (seeded) on which every update's change is logged."""
    rng = np.random.default_rng(child_seed(config.seed, KEY_PROBE))
    idx = np.sort(rng.choice(len(heur_q), size=min(N_PROBE, len(heur_q)), replace=False))
    return heur_q[idx], heur_obj[torch.from_numpy(idx)]


def query_weight(n_heuristic: int, n_queries: int, rec) -> int:
    """How many times each query counts in a full update: enough for the recipe's ``query_share`` of the
    grasps, at most ``max_query_weight``, at least once."""
    if n_queries == 0 or rec.query_share <= 0:
        return 1
    need = rec.query_share * n_heuristic / ((1.0 - rec.query_share) * n_queries)
    return int(min(rec.max_query_weight, max(1, math.ceil(need))))


def _heldout_loss(model: GraspModel, heldout: tuple, device) -> float | None:
    """The classifier's log-loss on the held-out heuristic grasps (None: none held out)."""
    if not len(heldout[0]):
        return None
    p = np.clip(_predict(model, heldout[0], heldout[2], device), 1e-7, 1 - 1e-7)
    y = np.asarray(heldout[1], dtype=float)
    return float(-(y * np.log(p) + (1 - y) * np.log(1 - p)).mean())


def _update_round(model: GraspModel, r: int, full: bool, config: ActiveConfig, prior_data: str, device, probe: tuple,
                  new: tuple, old: tuple, heur: tuple, heldout: tuple | None = None) -> dict:
    """Round ``r``'s update of the heads, by the recipe; ``new`` / ``old`` are this round's and the
    earlier rounds' labels, ``heur`` the initial model's heuristic training split and ``heldout`` its
    held-out split (each (q, y, obj)). Returns the update's log line: what it trained on, how much it
    moved the predictions on the round's labels and on the fixed probe set (mean |delta p|), and the
    held-out log-loss before and after."""
    rec = config.recipe_settings
    heldout = heldout if heldout is not None else (heur[0][:0], heur[1][:0], heur[2][:0])
    before_new, before_probe = _predict(model, new[0], new[2], device), _predict(model, probe[0], probe[1], device)
    heldout_before = _heldout_loss(model, heldout, device)
    weight, curve = 1, []
    if rec.full_schedule == "constant":  # the paper's: E epochs at the constant rate
        q, y, obj = _cat(heur, old, new) if full else new
        _update(model, q, obj, y, r, config, prior_data, device)
        n_replay = 0
    else:
        held = None
        if full:
            queries = _cat(old, new)
            weight = query_weight(len(heur[0]), len(queries[0]), rec)
            q, y, obj = _cat(heur, *([queries] * weight))
            n_replay = 0
            finetune = rec.full_schedule == "finetune"
            if finetune and not len(heldout[0]):
                raise ParameterError("model", "holds no held-out objects; the finetune full updates watch them (train the "
                                              "initial model with a held-out fraction > 0)")
            upd = HeadUpdateConfig(epochs=rec.full_epochs, lr=rec.full_lr, prior_lr=rec.full_lr, batch_size=128,
                                   prior_batch_size=64, schedule="constant" if finetune else "step", bootstrap=True,
                                   common=len(heur[0]) if rec.common_draws else 0, patience=rec.patience if finetune else 0,
                                   seed=child_seed(config.seed, KEY_UPDATE, r) % (2**63))
            held = _head_data(*_reorder(heldout), prior_data, device) if finetune else None
        else:
            pool = _cat(heur, old)
            n_replay = min(len(pool[0]), rec.replay * len(new[0]))
            rng = np.random.default_rng(child_seed(config.seed, KEY_REPLAY, r))
            pick = np.sort(rng.choice(len(pool[0]), size=n_replay, replace=False))
            q, y, obj = _cat(new, (pool[0][pick], pool[1][pick], pool[2][torch.from_numpy(pick)]))
            upd = HeadUpdateConfig(epochs=rec.round_epochs, lr=rec.round_lr, prior_lr=rec.round_lr, batch_size=16,
                                   prior_batch_size=16, schedule="constant", seed=child_seed(config.seed, KEY_UPDATE, r) % (2**63))
        with one_thread():
            curve = update_heads(model, _head_data(q, obj, y, prior_data, device), upd, held)
    after_new, after_probe = _predict(model, new[0], new[2], device), _predict(model, probe[0], probe[1], device)
    y_new = np.asarray(new[1], dtype=float)
    kept = {h: next((row["epoch"] for row in curve if row.get(f"{h}_kept")), -1) for h in ("clf", "prior")}
    return {"round": r, "update": "full" if full else "round", "n_grasps": int(len(y)), "n_new": int(len(y_new)),
            "n_replay": int(n_replay), "query_weight": weight,
            "epochs_run": sum(1 for row in curve if "clf_train_loss" in row), "clf_kept_epoch": kept["clf"],
            "prior_kept_epoch": kept["prior"], "heldout_loss_before": heldout_before,
            "heldout_loss_after": _heldout_loss(model, heldout, device),
            "new_abs_dp_mean": float(np.abs(after_new - before_new).mean()) if len(y_new) else None,
            "new_abs_error_before": float(np.abs(y_new - before_new).mean()) if len(y_new) else None,
            "new_abs_error_after": float(np.abs(y_new - after_new).mean()) if len(y_new) else None,
            "probe_abs_dp_mean": float(np.abs(after_probe - before_probe).mean()) if len(before_probe) else None}


def summarise_updates(lines: list[dict]) -> dict:
    """Per kind of update: how many, and their mean change of the predictions (new labels, probe)."""
    out = {}
    for kind in ("round", "full"):
        xs = [x for x in lines if x["update"] == kind]
        if xs:
            def mean(key, xs=xs):
                v = [x[key] for x in xs if x.get(key) is not None]
                return float(np.mean(v)) if v else None
            out[kind] = {"n": len(xs), "new_abs_dp_mean": mean("new_abs_dp_mean"), "probe_abs_dp_mean": mean("probe_abs_dp_mean"),
                         "new_abs_error_before": mean("new_abs_error_before"), "new_abs_error_after": mean("new_abs_error_after")}
    return out


KEY_CONTROL = 0xC0A7


def run_control(config: ActiveConfig, model_path: str | Path, data_paths: list[str], out: str | Path,
                quiet: bool = False, device: str | torch.device = "cpu") -> dict:
    """The no-query control of Algorithm 1: its exact update schedule from the same initial model, with
    the queries removed. Round ``r``'s update sees ``queries_per_round`` heuristic grasps of the initial
    model's training split (drawn without replacement, seeded) in place of the round's queries; every
    ``full_update_every``-th round sees the training split alone. Same epochs, rates, batch sizes and
    update seeds as ``run_active``, so active - control is what the queries add. Resumes at the last
    round checkpoint; no simulation."""
    t_start = time.perf_counter()
    run = ControlJournal(config, model_path, data_paths, out, resolve_device(device))
    for r in run.rounds_left():
        full = (r + 1) % config.full_update_every == 0
        entry = run.update(r, full, run.empty if full else run.heuristic_in_place_of_queries(r))
        if not quiet:
            print(f"control round {r + 1}/{config.rounds}: {entry['update']} update on {entry['n_grasps']} grasps", file=sys.stderr,
                  flush=True)
    return run.finish(t_start)


class ControlJournal:
    """The no-query control's run folder: its identity, the model (the last checkpoint on a resume), the
    updates' log and the checkpoints."""

    def __init__(self, config: ActiveConfig, model_path, data_paths: list[str], out, device: torch.device) -> None:
        self.config, self.device = config, device
        (self.init_model, self.info, self.identity, self.run, _, self.heur,
         self.heldout) = _start_run(config, model_path, data_paths, out, device, control=True)
        self.prior_data = self.info["config"].get("prior_data", "success")
        self.k = self.run.completed_checkpoints()
        self.model = load_model(self.run.checkpoint(self.k), device)[0] if self.k else self.init_model
        self.empty = tuple(x[:0] for x in self.heur)
        self.probe = _probe(config, self.heur[0], self.heur[2])
        self.times, self.store_dir = PartTimes(), encoder_store(self.run, self.init_model)
        _rewrite_jsonl(self.run.file("updates.jsonl"), [x for x in _read_jsonl(self.run.file("updates.jsonl")) if x["round"] < self.k])

    def rounds_left(self) -> range:
        return range(self.k, self.config.rounds)

    def heuristic_in_place_of_queries(self, r: int) -> tuple:
        """``queries_per_round`` grasps of the training split, drawn without replacement (seeded by the round)."""
        q, y, obj = self.heur
        rng = np.random.default_rng(child_seed(self.config.seed, KEY_CONTROL, r))
        sel = np.sort(rng.choice(len(y), size=min(self.config.queries_per_round, len(y)), replace=False))
        return q[sel], y[sel], obj[torch.from_numpy(sel)]

    def update(self, r: int, full: bool, new: tuple) -> dict:
        with self.times("training"):
            entry = _update_round(self.model, r, full, self.config, self.prior_data, self.device, self.probe, new, self.empty,
                                  self.heur, self.heldout)
        _append_jsonl(self.run.file("updates.jsonl"), entry)
        with self.times("saving"):
            save_model(self.run.checkpoint(r + 1), self.model, {**self.info["config"], "control": self.identity["config"]},
                       self.info["datasets"], {"round": r + 1, "n_active": 0, "update": entry["update"],
                                               "n_update_grasps": entry["n_grasps"]}, encoder_store=self.store_dir)
        return entry

    def finish(self, t_start: float) -> dict:
        config, run = self.config, self.run
        if self.k < config.rounds or not run.file("final.pt").is_file():
            save_model(run.file("final.pt"), self.model, {**self.info["config"], "control": self.identity["config"]},
                       self.info["datasets"], {"rounds": config.rounds, "n_active": 0}, encoder_store=self.store_dir)
        return {"out": str(run.path), "final_model": str(run.file("final.pt")), "rounds": config.rounds,
                "n_training_split_grasps": int(len(self.heur[1])), "wall_time_s": time.perf_counter() - t_start,
                "time_parts_s": self.times.as_dict()}


def _stored_rows(path: Path, with_voxels: bool = False) -> dict[str, np.ndarray]:
    """The committed grasp rows, with their scene's object name (and voxel grid and size)."""
    with open_for_reading(path) as f:
        g = read_table(f, "grasps")
        n = int(f["commit"][0])
        s = {"object": f["scenes"]["object"][:n].astype(str), "size": f["scenes"]["size"][:n]}
        if with_voxels:
            s["voxel"] = f["scenes"]["voxel"][:n]
    g["object"] = s["object"][g["scene_row"]]
    g["scene_size"] = s["size"][g["scene_row"]]
    if with_voxels:
        g["scene_voxel"] = s["voxel"][g["scene_row"]]
    return g


def _read_jsonl(path: Path) -> list[dict]:
    if not path.is_file():
        return []
    out = []
    for line in path.read_text().splitlines():
        try:
            out.append(json.loads(line))
        except ValueError:  # a line cut by a kill: the round is redone
            break
    return out


def _append_jsonl(path: Path, line: dict) -> None:
    with open(path, "a") as f:
        f.write(json.dumps(line) + "\n")
        f.flush()


def _rewrite_jsonl(path: Path, lines: list[dict]) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w") as f:
        for line in lines:
            f.write(json.dumps(line) + "\n")
    os.replace(tmp, path)


def near_duplicates(rows: dict[str, np.ndarray], config: ActiveConfig, q_mean: np.ndarray, q_std: np.ndarray,
                    threshold: float = 0.25) -> np.ndarray:
    """(N,) whether each query lies within ``threshold`` (RMS over the 14 standardised dimensions) of
    an earlier query on the same object in the same round."""
    z = (rows["config"] - q_mean) / q_std
    out = np.zeros(len(z), dtype=bool)
    block = rows["query"] // config.object_every
    for t in range(len(z)):
        prev = [u for u in range(t) if rows["round"][u] == rows["round"][t] and block[u] == block[t] and rows["arm"][u] != ""]
        if prev and rows["arm"][t] != "":
            out[t] = np.sqrt(((z[prev] - z[t]) ** 2).mean(-1)).min() < threshold
    return out


def summarise_run(rows: dict[str, np.ndarray], config: ActiveConfig, model: GraspModel | None = None) -> dict:
    """Paper Table I per arm (mean reward, mean query time, pulls) plus each arm's query success, its
    reward range, colliding queries and (with ``model``) near-duplicate queries, and the per-round pulls
    and successes. For the uncertainty arm: how often its optimum sits on the kink of g (|p - 0.5| <
    0.01) and how often f is saturated (sigmoid(log prior) > 0.99)."""
    arm, label = rows["arm"], rows["label"].astype(int)
    dup = (near_duplicates(rows, config, model.q_mean.cpu().numpy(), model.q_std.cpu().numpy())
           if model is not None and len(arm) else np.zeros(len(arm), dtype=bool))
    out = {}
    for a in config.arm_names:
        sel = arm == a
        out[a] = {"pulls": int(sel.sum()),
                  "mean_reward": float(rows["reward"][sel].mean()) if sel.any() else None,
                  "reward_range": [float(rows["reward"][sel].min()), float(rows["reward"][sel].max())] if sel.any() else None,
                  "mean_query_time_s": float(rows["plan_time"][sel].mean()) if sel.any() else None,
                  "median_query_time_s": float(np.median(rows["plan_time"][sel])) if sel.any() else None,
                  "query_success_rate": float(label[sel].mean()) if sel.any() else None,
                  "mean_predicted_success": float(rows["p_success"][sel].mean()) if sel.any() else None,
                  "infeasible": int((rows["feasible"][sel] == 0).sum()),
                  "near_duplicates": int(dup[sel].sum())}
    u = arm == "max_uncertainty"
    if u.any() and "max_uncertainty" in out:
        out["max_uncertainty"]["at_kink_share"] = float(np.mean(np.abs(rows["p_success"][u] - 0.5) < 0.01))
        out["max_uncertainty"]["prior_saturated_share"] = float(np.mean(rows["log_prior"][u] > math.log(99)))
    per_round = []
    for r in sorted(set(rows["round"].tolist())):
        s = rows["round"] == r
        per_round.append({"round": int(r), **{f"{a}_pulls": int((arm[s] == a).sum()) for a in config.arm_names},
                          **{f"{a}_successes": int(label[s & (arm == a)].sum()) for a in config.arm_names}})
    pulled = arm != ""
    return {"arms": out, "per_round": per_round, "n_queries": int(len(arm)), "query_success_rate": float(label.mean()),
            "strategy": config.strategy, "recipe": config.recipe,
            "infeasible_share": float(np.mean(rows["feasible"][pulled] == 0)) if pulled.any() else None,
            "near_duplicate_share": float(np.mean(dup[pulled])) if pulled.any() else None}
