"""Algorithm 1 of the paper: active grasp learning, one linear loop (CleanRL style).

    for each round r of N:
        for each of its M queries t:             (a new random training object every 5 queries)
            a fresh scene of the object is placed, settled and seen   (the oracle, in workers)
            the bandit picks an arm; the arm plans the query; the bandit gets the arm's reward
        the simulated trials label the round's queries                (the oracle, in workers)
        update the classifier and the prior: E epochs on this round's queries, or on the initial
        model's heuristic training split and all active data every K-th round (encoder and
        standardisation frozen; the initial model's held-out grasps never enter)
        checkpoint

Colliding queries are stored and count as failures (no re-planning), as in the authors' pipeline.
The driver plans; labels come back in job order; everything random comes from the run's seed, so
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

from activegrasp.active.arms import ARMS, ArmConfig, QueryArms
from activegrasp.active.bandit import STRATEGIES, Bandit
from activegrasp.active.oracle import Oracle
from activegrasp.active.run_folder import RunFolder, RunFolderError
from activegrasp.data.store import GraspStore, open_for_reading, read_table
from activegrasp.errors import ParameterError
from activegrasp.geometry.grasp import grasp_type, pose_from_config
from activegrasp.models.grasp_model import GraspModel, load_model, resolve_device, save_model
from activegrasp.pipeline.executor import WorkerDied
from activegrasp.pipeline.jobs import SceneJob
from activegrasp.pipeline.rows import grasp_row, lost_grasp_row, lost_scene_row
from activegrasp.planning.map_inference import MapConfig, one_thread
from activegrasp.planning.model_planner import ObjectFeatures
from activegrasp.rng import child_seed
from activegrasp.sim.trial import TrialOutcome
from activegrasp.training.data import file_sha256, load_grasp_data
from activegrasp.training.heads import HeadData, HeadUpdateConfig, update_heads
from activegrasp.types import Preshape

KEY_OBJECT, KEY_SCENE, KEY_UPDATE = 0xB10C, 0x5CE7E, 0x0DA7E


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

    def __post_init__(self) -> None:
        for k in ("rounds", "queries_per_round", "full_update_every", "epochs", "batch_size", "object_every"):
            v = getattr(self, k)
            if not isinstance(v, int) or v < 1:
                raise ParameterError(k, f"must be a positive integer, got {v!r}")
        if self.rounds * self.queries_per_round > 10**6:
            raise ParameterError("rounds", f"x queries_per_round is {self.rounds * self.queries_per_round}; at most 1000000")
        if not (math.isfinite(self.lr) and self.lr > 0):
            raise ParameterError("lr", f"must be a positive finite number, got {self.lr}")
        if self.strategy not in STRATEGIES:
            raise ParameterError("strategy", f"must be one of {', '.join(STRATEGIES)}, got {self.strategy!r}")
        if not self.objects:
            raise ParameterError("objects", "selects no object")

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
               quiet: bool = False, device: str | torch.device = "cpu") -> dict:
    """Run (or resume) Algorithm 1 into the run folder ``out``; returns the run's summary. ``device``
    runs the encoder and the head updates (cpu or cuda); the queries are planned on the CPU in float64."""
    t_start = time.perf_counter()
    device = resolve_device(device)
    N, M, K = config.rounds, config.queries_per_round, config.full_update_every
    init_model, info, identity, run, feats, (heur_q, heur_y, heur_obj) = _start_run(config, model_path, data_paths, out, device)
    prior_data = info["config"].get("prior_data", "success")

    with GraspStore.open(run.file("active.h5"), identity) as store:
        n_done = store.n_grasps
        # ---- resume: the model of the last completed round, the bandit replayed from the stored rows
        k = run.completed_checkpoints()
        if not (k * M <= n_done <= min(N, k + 1) * M):
            raise RunFolderError(f"{run.path}: {n_done} queries stored but {k} round checkpoints; the folder was damaged")
        model = load_model(run.checkpoint(k), device)[0] if k else init_model
        rows = _stored_rows(run.file("active.h5"), with_voxels=True) if n_done else {}
        bandit = Bandit(config.strategy, config.ucb_c, config.seed)
        log_lines = []
        for t in range(n_done):
            row = {c: rows[c][t] for c in ("round", "object", "arm", "reward", "objective", "p_success", "log_prior")}
            if row["arm"] == "":  # a query whose scene was lost with its worker: no arm was pulled
                continue
            if bandit.select() != row["arm"]:
                raise RunFolderError(f"{run.path}: stored query {t} does not replay (arm {row['arm']}); the folder was damaged")
            log_lines.append(_log_line(t, row, bandit.scores(), bandit.counts, config.strategy, rows["label"][t], rows["feasible"][t]))
            bandit.update(row["arm"], float(row["reward"]))
        _rewrite_jsonl(run.file("bandit.jsonl"), log_lines)
        scene_obj = {}  # active scene row -> object input, for the updates
        if n_done:
            kept = np.flatnonzero(rows["fault"] != "worker_died")
            scene_obj_all = feats.of(rows["scene_voxel"][kept], rows["scene_size"][kept])
            scene_obj = {int(i): scene_obj_all[j : j + 1] for j, i in enumerate(kept)}

        for r in range(k, N):
            # ---- the round's queries: observe, choose an arm, plan (driver), label (workers)
            arms = QueryArms(model, config.map, config.arms)
            features = ObjectFeatures(model)
            mhash = model_hash(model)
            todo = list(range(max(n_done, r * M), (r + 1) * M))
            jobs = [config.job(t) for t in todo]
            seen = oracle.observe(jobs) if jobs else []
            planned, lost = [], {}
            for t, job, seen_t in zip(todo, jobs, seen, strict=True):
                if isinstance(seen_t, WorkerDied):  # its scene killed the worker twice: recorded, no arm pulled
                    lost[t] = job
                    continue
                srow, obs = seen_t
                arm = bandit.select()
                scores, counts = bandit.scores(), dict(bandit.counts)
                query = arms.query(arm, features(obs), obs.size, job.streams.planner % (2**31))
                bandit.update(arm, query.reward)
                object_T_palm, joints = pose_from_config(query.q)
                world_T_palm = obs.world_T_object @ object_T_palm
                p = Preshape(world_T_palm, joints, query.q, arm, grasp_type(world_T_palm))
                planned.append((t, job, srow, obs, query, p, scores, counts))
            outcomes = oracle.label([job for _, job, *_ in planned], [(p.world_T_palm, p.joints) for *_, p, _, _ in planned]) if planned else []
            by_query = {item[0]: (item, out_) for item, out_ in zip(planned, outcomes, strict=True)}
            with open(run.file("bandit.jsonl"), "a") as log:
                for t in todo:  # in query order, so the store and the log are the same for any worker count
                    if t in lost:
                        active = {"round": r, "query": t, "model_hash": mhash}
                        row = lost_grasp_row(t, 0, active=active)
                        row["scene_row"] = store.n_scenes
                        store.append_scene(lost_scene_row(lost[t], object_set=""), [row])
                        continue
                    (t, job, srow, obs, query, p, scores, counts), out_ = by_query[t]
                    if isinstance(out_, WorkerDied):  # the trial killed its worker twice: a recorded loss
                        out_ = TrialOutcome(label=False, feasible=False, fault="worker_died", grasp_type=p.grasp_type)
                    active = {"arm": query.arm, "round": r, "query": t, "reward": query.reward, "objective": query.objective,
                              "log_p_success": query.log_p_success, "log_prior": query.log_prior,
                              "p_success": query.p_success, "model_hash": mhash}
                    row = grasp_row(t, 0, p, out_, query.time_s, active)
                    row["scene_row"] = store.n_scenes
                    store.append_scene(srow, [row])
                    if out_.fault != "worker_died":
                        scene_obj[t] = features(obs)
                    log.write(json.dumps(_log_line(t, {**active, "object": job.object_name}, scores, counts, config.strategy,
                                                   row["label"], row["feasible"])) + "\n")
                    log.flush()
            n_done = (r + 1) * M

            # ---- update the heads: this round's queries, or every K-th round all heuristic + active data
            rows = _stored_rows(run.file("active.h5"))
            full = (r + 1) % K == 0
            sel = np.arange(n_done) if full else np.arange(r * M, n_done)
            sel = sel[rows["fault"][sel] != "worker_died"]  # a lost trial has no label to learn from
            obj = torch.cat([scene_obj[int(i)] for i in sel])
            q, y = rows["config"][sel], rows["label"][sel]
            if full:
                q, y = np.concatenate([heur_q, q]), np.concatenate([heur_y, y])
                obj = torch.cat([heur_obj, obj])
            _update(model, q, obj, y, r, config, prior_data, device)
            save_model(run.checkpoint(r + 1), model, {**info["config"], "active": identity["config"]},
                       info["datasets"], {"round": r + 1, "n_active": n_done, "update": "full" if full else "round",
                                          "n_update_grasps": int(len(y))})
            if not quiet:
                print(f"round {r + 1}/{N}: {bandit.summary()}", file=sys.stderr, flush=True)

    rows = _stored_rows(run.file("active.h5"))
    if k < N or not run.file("final.pt").is_file():
        save_model(run.file("final.pt"), model, {**info["config"], "active": identity["config"]}, info["datasets"],
                   {"rounds": N, "n_active": N * M})
    summary = summarise_run(rows, config)
    run.write_json("arms.json", summary["arms"])
    run.write_json("rounds.json", summary["per_round"])
    summary.update({"out": str(run.path), "final_model": str(run.file("final.pt")), "wall_time_s": time.perf_counter() - t_start})
    return summary


def _start_run(config: ActiveConfig, model_path, data_paths: list[str], out, device: torch.device, **marks):
    """What a run (active or control) is, and its folder: a folder of another run (or of anything else) is
    refused, a damaged dataset before the folder is made. Returns the initial model, its checkpoint info,
    the run's identity, the folder, the frozen encoder's features and the heuristic training split."""
    init_model, info = load_model(model_path, device)
    identity = {**marks, "config": json.loads(json.dumps(dataclasses.asdict(config))),
                "initial_model_weights": model_hash(init_model),  # the weights, not the file's timings
                "heuristic_data_sha256": [file_sha256(Path(p)) for p in data_paths]}
    heur = load_grasp_data(data_paths)
    run = RunFolder(out)
    run.open(identity)
    feats = _Features(init_model)  # the encoder is frozen: the same for every checkpoint
    return init_model, info, identity, run, feats, _training_split(heur, info, feats)


def _training_split(heur, info: dict, feats: _Features) -> tuple[np.ndarray, np.ndarray, torch.Tensor]:
    """The heuristic grasps the initial model trained on (its training objects; feasible ones unless it
    trained on infeasible grasps too): the full updates see no held-out grasp. Returns the grasps'
    configurations, labels and object inputs. A checkpoint that does not name its training objects
    (not made by ``activegrasp train``) has all the grasps used."""
    cfg = info.get("config", {})
    keep = np.ones(len(heur.labels), dtype=bool)
    if cfg.get("train_objects"):
        keep &= np.isin(heur.grasp_object, list(cfg["train_objects"]))
    if not cfg.get("include_infeasible", False):
        keep &= heur.feasible
    idx = np.flatnonzero(keep)
    obj = feats.of(heur.voxels, heur.sizes)[torch.from_numpy(heur.grasp_scene[idx])]
    return heur.configs[idx], heur.labels[idx], obj


def _update(model: GraspModel, q: np.ndarray, obj: torch.Tensor, y: np.ndarray, r: int, config: ActiveConfig,
            prior_data: str, device: torch.device) -> None:
    """Round ``r``'s update of the heads (Algorithm 1's schedule: E epochs at the constant rate)."""
    upd = HeadUpdateConfig(epochs=config.epochs, lr=config.lr, prior_lr=config.lr, batch_size=config.batch_size,
                           prior_batch_size=config.batch_size, schedule="constant",
                           seed=child_seed(config.seed, KEY_UPDATE, r) % (2**63))
    with one_thread():
        update_heads(model, _head_data(q, obj, y, prior_data, device), upd)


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
    device = resolve_device(device)
    N, M, K = config.rounds, config.queries_per_round, config.full_update_every
    init_model, info, identity, run, _, (heur_q, heur_y, heur_obj) = _start_run(config, model_path, data_paths, out, device,
                                                                               control=True)
    prior_data = info["config"].get("prior_data", "success")
    k = run.completed_checkpoints()
    model = load_model(run.checkpoint(k), device)[0] if k else init_model
    for r in range(k, N):
        full = (r + 1) % K == 0
        if full:
            sel = np.arange(len(heur_y))
        else:
            rng = np.random.default_rng(child_seed(config.seed, KEY_CONTROL, r))
            sel = np.sort(rng.choice(len(heur_y), size=min(M, len(heur_y)), replace=False))
        _update(model, heur_q[sel], heur_obj[torch.from_numpy(sel)], heur_y[sel], r, config, prior_data, device)
        save_model(run.checkpoint(r + 1), model, {**info["config"], "control": identity["config"]}, info["datasets"],
                   {"round": r + 1, "n_active": 0, "update": "full" if full else "round", "n_update_grasps": int(len(sel))})
        if not quiet:
            print(f"control round {r + 1}/{N}: {'full' if full else 'round'} update on {len(sel)} grasps", file=sys.stderr, flush=True)
    if k < N or not run.file("final.pt").is_file():
        save_model(run.file("final.pt"), model, {**info["config"], "control": identity["config"]}, info["datasets"],
                   {"rounds": N, "n_active": 0})
    return {"out": str(run.path), "final_model": str(run.file("final.pt")), "rounds": N,
            "n_training_split_grasps": int(len(heur_y)), "wall_time_s": time.perf_counter() - t_start}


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


def _rewrite_jsonl(path: Path, lines: list[dict]) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w") as f:
        for line in lines:
            f.write(json.dumps(line) + "\n")
    os.replace(tmp, path)


def summarise_run(rows: dict[str, np.ndarray], config: ActiveConfig) -> dict:
    """Paper Table I per arm (mean reward, mean query time, pulls) plus each arm's query success, and
    the per-round pulls and successes. For the uncertainty arm: how often its optimum sits on the kink
    of g (|p - 0.5| < 0.01) and how often f is saturated (sigmoid(log prior) > 0.99)."""
    arm, label = rows["arm"], rows["label"].astype(int)
    out = {}
    for a in ARMS:
        sel = arm == a
        out[a] = {"pulls": int(sel.sum()),
                  "mean_reward": float(rows["reward"][sel].mean()) if sel.any() else None,
                  "mean_query_time_s": float(rows["plan_time"][sel].mean()) if sel.any() else None,
                  "median_query_time_s": float(np.median(rows["plan_time"][sel])) if sel.any() else None,
                  "query_success_rate": float(label[sel].mean()) if sel.any() else None,
                  "mean_predicted_success": float(rows["p_success"][sel].mean()) if sel.any() else None,
                  "infeasible": int((rows["feasible"][sel] == 0).sum())}
    u = arm == "max_uncertainty"
    if u.any():
        out["max_uncertainty"]["at_kink_share"] = float(np.mean(np.abs(rows["p_success"][u] - 0.5) < 0.01))
        out["max_uncertainty"]["prior_saturated_share"] = float(np.mean(rows["log_prior"][u] > math.log(99)))
    per_round = []
    for r in sorted(set(rows["round"].tolist())):
        s = rows["round"] == r
        per_round.append({"round": int(r), **{f"{a}_pulls": int((arm[s] == a).sum()) for a in ARMS},
                          **{f"{a}_successes": int(label[s & (arm == a)].sum()) for a in ARMS}})
    return {"arms": out, "per_round": per_round, "n_queries": int(len(arm)), "query_success_rate": float(label.mean()),
            "strategy": config.strategy}
