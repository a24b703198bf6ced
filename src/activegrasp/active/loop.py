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

import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from activegrasp.active.ahead import Ahead, ObservationsAhead
from activegrasp.active.arms import QueryArms
from activegrasp.active.config import ActiveConfig
from activegrasp.active.journal import ActiveJournal, _preshape, _standardised
from activegrasp.active.oracle import Oracle
from activegrasp.models.grasp_model import (
    GraspModel,
    resolve_device,
)
from activegrasp.pipeline.executor import WorkerDied
from activegrasp.planning.model_planner import ObjectFeatures

REPLAN_STRIDE = 7919  # a re-plan's planner seed: the query's + attempt x this (the test planner's re-plans step by 1)


FALLBACK_STREAM = 104729  # the fallback's prior samples: the query's planner seed + this
SOFTRANK_STREAM = 130363  # the softrank order's draws: the query's (or re-plan's) planner seed + this


def run_active(config: ActiveConfig, model_path: str | Path, data_paths: list[str], out: str | Path, oracle: Oracle,
               quiet: bool = False, device: str | torch.device = "cpu", observe_ahead: bool = True,
               plan_in_workers: bool = True) -> dict:
    """Run (or resume) Algorithm 1 into the run folder ``out``; returns the run's summary. ``device``
    runs the encoder and the head updates (cpu or cuda); the queries are planned on the CPU in float64.
    The loop is the paper's; what a run folder remembers (resume, the bandit's replay, the logs, the
    checkpoints) is :class:`ActiveJournal`'s. ``observe_ahead``: a parallel oracle observes the next round's
    scenes during this round's update (:mod:`activegrasp.active.ahead`); ``plan_in_workers``: with rewards paid
    with the labels, its workers plan the round's queries side by side (:mod:`activegrasp.active.worker_planning`).
    The records are the same either way. The recipe's ``plan_ahead`` (another algorithm, other records) plans
    the next round during this round's update, with the model before it."""
    t_start = time.perf_counter()
    ahead = ObservationsAhead(oracle, observe_ahead and not config.recipe_settings.plan_ahead)
    plans = Ahead()  # plan_ahead: the next round's picks and plans, made during this round's update
    with ActiveJournal(config, model_path, data_paths, out, resolve_device(device)) as run:
        try:
            for r in run.rounds_left():
                _active_round(config, run, oracle, ahead, plans, r, quiet, plan_in_workers)
        finally:
            ahead.close()
            plans.close()
    return run.finish(t_start)


def _active_round(config: ActiveConfig, run: ActiveJournal, oracle: Oracle, ahead: ObservationsAhead, plans: Ahead, r: int,
                  quiet: bool, plan_in_workers: bool) -> None:
    """Round ``r`` of Algorithm 1."""
    planner = run.planning_model(r)  # the current model (plan_ahead: the one before the last update)
    arms, features = QueryArms(planner, config.map, config.arms, _kinematics(config)), ObjectFeatures(planner)
    todo = run.queries_left(r)
    picked_lost = plans.take(r)  # plan_ahead: planned during the last update
    if picked_lost is None:
        picked_lost = _pick_and_plan(config, run, oracle, ahead, arms, features, todo, plan_in_workers)
    picked, lost = picked_lost
    planned, earlier = [], run.earlier_queries(r)
    for x in picked:
        order = _candidate_order(x.query, earlier.setdefault(x.t // config.object_every, []), planner, run.rec,
                                 x.job.streams.planner + SOFTRANK_STREAM)
        planned.append((x.t, x.job, x.srow, x.obs, x.query, order, x.scores, x.counts))
    outcomes, tries = _label_round(oracle, planned, arms, features, earlier, run)  # the simulated robot labels
    full = (r + 1) % config.full_update_every == 0
    if full and run.judge is not None:  # the planner's grasps on held-out objects, before the full update they judge
        run.judge.judge(r, oracle, arms, features, run.times, run.rec.n_candidates)
    M, last = config.queries_per_round, r + 1 == config.rounds
    if not last and not run.rec.plan_ahead:  # the next round's scenes, seen by the workers while the driver learns
        ahead.start([config.job(t) for t in range((r + 1) * M, (r + 2) * M)])
    run.record_round(r, todo, lost, planned, outcomes, features, tries, planner)
    if not last and run.rec.plan_ahead:  # the next round picked and planned with the model before this update, during it
        nxt = run.hold_for_next(r + 1)
        arms_n, features_n = QueryArms(nxt, config.map, config.arms, _kinematics(config)), ObjectFeatures(nxt)
        todo_n = list(range((r + 1) * M, (r + 2) * M))
        plans.start(r + 1, lambda: _pick_and_plan(config, run, oracle, None, arms_n, features_n, todo_n, plan_in_workers),
                    name=f"plan-round-{r + 1}")
    run.update(r, full=full)  # the heads; every K-th on all data
    if not quiet:
        print(f"round {r + 1}/{config.rounds}: {run.bandit.summary()}", file=sys.stderr, flush=True)


def _pick_and_plan(config: ActiveConfig, run: ActiveJournal, oracle: Oracle, ahead: ObservationsAhead | None, arms: QueryArms,
                   features, todo: list[int], plan_in_workers: bool) -> tuple[list, dict]:
    """The queries ``todo`` of a round: their scenes seen (observed ahead where they were), an arm picked for each,
    each planned by its arm. Returns the picks (:class:`_Pick`, in query order) and the queries whose scene was lost
    with its worker (query -> job)."""
    jobs = [config.job(t) for t in todo]
    with run.times("perception"):  # the scenes settle in simulation, then the camera sees them
        seen = ahead.take(jobs) if ahead is not None else None
        if seen is None:
            seen = oracle.observe(jobs) if jobs else []
    picked, lost = [], {}
    for t, job, seen_t in zip(todo, jobs, seen, strict=True):
        if isinstance(seen_t, WorkerDied):  # its scene killed the worker twice: recorded, no arm pulled
            lost[t] = job
            continue
        srow, obs = seen_t
        arm = run.bandit.select()  # the bandit picks the arm, which plans the query
        scores, counts = run.bandit.scores(), dict(run.bandit.counts)
        query = None if run.delayed else _plan(oracle, run, arms, features, [(arm, obs, job)], False)[0]
        run.pulled(arm, query)  # (rewards paid with the labels: every arm of the round is picked before planning)
        picked.append(_Pick(t, job, srow, obs, query, scores, counts, arm))
    if run.delayed:  # the round's queries are independent: planned side by side in the oracle's workers
        for item, q in zip(picked, _plan(oracle, run, arms, features, [(x.arm, x.obs, x.job) for x in picked], plan_in_workers),
                           strict=True):
            item.query = q
    return picked, lost


@dataclass
class _Pick:
    """A query of the round once its arm is picked (its plan comes later when rewards wait for the labels)."""

    t: int
    job: object
    srow: dict
    obs: object
    query: object
    scores: dict
    counts: dict
    arm: str


def _kinematics(config: ActiveConfig):
    """The robot's kinematics when the queries are planned in its joints (``plan_space`` joints), else None."""
    if not config.robot or config.plan_space != "joints":
        return None
    from activegrasp.sim.robot import RobotKinematics

    return RobotKinematics(config.robot, config.robots_dir)


def _pose(arms: QueryArms, obs):
    """The object's perceived pose in the world for arms that plan in a robot's joints, else None."""
    return None if arms.joints is None else obs.world_T_object


def _plan(oracle: Oracle, run: ActiveJournal, arms: QueryArms, features, requests: list, in_workers: bool) -> list:
    """The queries of ``requests`` (arm, observation, job): in the oracle's workers where it has them and
    ``in_workers`` (a query whose worker died is planned here), else here one after another."""
    from activegrasp.active.worker_planning import Heads, PlanRequest

    with run.times("planning"):
        if in_workers and len(requests) > 1 and getattr(oracle, "parallel", False) and hasattr(oracle, "plan"):
            heads = Heads.of(arms.model, run.config.map, run.config.arms)
            out = oracle.plan(heads, [PlanRequest(arm, features(obs).numpy(), obs.size, job.streams.planner % (2**31),
                                                  _pose(arms, obs)) for arm, obs, job in requests])
        else:
            out = [None] * len(requests)
        return [q if q is not None and not isinstance(q, WorkerDied) else
                arms.query(arm, features(obs), obs.size, job.streams.planner % (2**31), _pose(arms, obs))
                for q, (arm, obs, job) in zip(out, requests, strict=True)]


def _label_round(oracle: Oracle, planned: list, arms: QueryArms, features, earlier: dict, run: ActiveJournal) -> tuple[list, dict]:
    """The round's labels: each query's first collision-free alternative (or, by the recipe, the query as
    planned); queries with none free planned again from new starts (``replans``), then, with
    ``fallback_samples``, labelled on the first free prior sample. Returns (index into each query's candidate
    order, or -1, and the outcome) per planned query, and query index -> the tries beyond its first plan
    (``replanned``, ``fallback``) for the queries that needed them."""
    rec, config = run.rec, run.config
    with run.times("simulation"):
        outcomes = _label(oracle, planned, rec) if planned else []

    def none_free() -> list[int]:
        return [i for i, (index, o) in enumerate(outcomes) if index < 0 and not isinstance(o, WorkerDied)]

    def relabel(redo: list[int]) -> None:
        with run.times("simulation"):
            for i, o in zip(redo, _label(oracle, [planned[i] for i in redo], rec), strict=True):
                outcomes[i] = o

    tries: dict[int, dict] = {}
    for attempt in range(1, rec.replans + 1):  # no free alternative: planned again from new starts
        redo = none_free()
        if not redo:
            break
        for i in redo:
            tries.setdefault(planned[i][0], {"replanned": True, "fallback": False})
            t, job, srow, obs, query, order, scores, counts = planned[i]
            with run.times("planning"):
                again = arms.query(query.arm, features(obs), obs.size, (job.streams.planner + attempt * REPLAN_STRIDE) % (2**31),
                                   _pose(arms, obs))
            again.time_s += query.time_s
            order = _candidate_order(again, earlier.setdefault(t // config.object_every, []), arms.model, rec,
                                     job.streams.planner + attempt * REPLAN_STRIDE + SOFTRANK_STREAM)
            planned[i] = (t, job, srow, obs, again, order, scores, counts)
        relabel(redo)
    redo = none_free()
    if rec.fallback_samples and redo:  # still none free: the first free of the prior's samples
        for i in redo:
            tries.setdefault(planned[i][0], {"replanned": False, "fallback": True})["fallback"] = True
            t, job, srow, obs, query, order, scores, counts = planned[i]
            with run.times("planning"):
                fb = arms.fallback(query, features(obs), obs.size, (job.streams.planner + FALLBACK_STREAM) % (2**31),
                                   rec.fallback_samples)
            planned[i] = (t, job, srow, obs, fb, list(range(len(fb.candidates))), scores, counts)
        relabel(redo)
    return outcomes, tries


def _candidate_order(query, earlier: list, model: GraspModel, rec, seed: int) -> list[int]:
    """The alternatives the oracle tries, in order: the arm's ranking (with the recipe's ``softrank``, an order
    drawn from it, :func:`softrank_order`), those nearer than the recipe's ``min_distance`` to an earlier query
    on this object in the round moved last; the first one is remembered for the queries after it (paper
    recipe: the arm's best alone)."""
    if query.candidates is None or rec.n_candidates <= 1:
        earlier.append(_standardised(query.q, model))
        return [0]
    idx = list(range(min(rec.n_candidates, len(query.candidates))))
    if rec.softrank > 0 and query.arm not in rec.on_policy:
        idx = softrank_order(len(idx), rec.softrank, seed % (2**63))
    if rec.min_distance > 0 and earlier and query.arm not in rec.on_policy:
        z = _standardised(query.candidates[idx], model)
        d = np.sqrt(((z[:, None, :] - np.asarray(earlier)[None]) ** 2).mean(-1)).min(1)
        idx = [i for i, di in zip(idx, d, strict=True) if di >= rec.min_distance] + \
              [i for i, di in zip(idx, d, strict=True) if di < rec.min_distance]
    earlier.append(_standardised(query.candidates[idx[0]], model))
    return idx


def softrank_order(n: int, beta: float, seed: int) -> list[int]:
    """A random order of ``n`` ranked alternatives (best first), drawn without replacement with each pick's
    probability proportional to its rank^-``beta`` among those left: stochastic acquisition's softrank (Kirsch et
    al., TMLR 2023), by the Gumbel-top-k trick (Kool et al., ICML 2019). Scale-free, so it takes every arm's
    ranking as it is: at beta 1 the arm's best of 8 comes first 37 % of the time."""
    keys = -beta * np.log(np.arange(1, n + 1)) + np.random.default_rng(seed).gumbel(size=n)
    return [int(i) for i in np.argsort(-keys, kind="stable")]


def _candidate(p) -> tuple:
    """What the oracle runs of a preshape: the palm pose, the 16 joints and the arm's planned joints (or None)."""
    seed = p.meta.get("arm_joints")
    return p.world_T_palm, p.joints, None if seed is None else np.asarray(seed, dtype=float)


def _label(oracle: Oracle, planned: list, rec) -> list[tuple[int, object]]:
    """(index into each query's candidate order, outcome) of the round's planned queries."""
    jobs = [item[1] for item in planned]
    if not rec.collision_check:
        outs = oracle.label(jobs, [_candidate(_preshape(item[3], item[4])) for item in planned])
        return [(0, o) for o in outs]
    lists = []
    for _, _, _, obs, query, order, _, _ in planned:
        lists.append([_candidate(_preshape(obs, query.choose(i))) for i in order])
    outs = oracle.label_first_free(jobs, lists)
    return [(-1, o) if isinstance(o, WorkerDied) else o for o in outs]
