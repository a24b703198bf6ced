"""An active run's folder as the loop sees it (:class:`ActiveJournal`): the identity that opens or resumes it,
the store of the queries, the model (the last round's checkpoint on a resume), the bandit replayed from the
stored (arm, reward) history, the logs, the checkpoints and the summary."""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import json
import math
import time
from pathlib import Path

import numpy as np
import torch

from activegrasp.active import registry
from activegrasp.active.bandit import Bandit
from activegrasp.active.config import ActiveConfig
from activegrasp.active.judge import Judge
from activegrasp.active.judge_gain import label_gains, rank_rewards
from activegrasp.active.recipes import DELAYED
from activegrasp.active.run_folder import RunFolder, RunFolderError
from activegrasp.active.updates import (
    _Features,
    _grasps,
    _probe,
    _splits,
    _update_round,
    summarise_updates,
)
from activegrasp.data.store import GraspStore, open_for_reading, read_table
from activegrasp.errors import ParameterError
from activegrasp.geometry.grasp import grasp_type, pose_from_config
from activegrasp.jsonl import append_jsonl, read_jsonl, rewrite_jsonl
from activegrasp.models.grasp_model import (
    ENCODER_DIR,
    GraspModel,
    find_encoder,
    load_model,
    model_encoder_digest,
    save_model,
)
from activegrasp.pipeline.executor import WorkerDied
from activegrasp.pipeline.rows import grasp_row, lost_grasp_row, lost_scene_row
from activegrasp.sim.trial import TrialOutcome
from activegrasp.timing import PartTimes
from activegrasp.training.data import file_sha256, load_grasp_data
from activegrasp.types import Preshape


def model_hash(model: GraspModel) -> str:
    """16 hex digits of the SHA-256 of the model's weights."""
    h = hashlib.sha256()
    for k, v in model.state_dict().items():
        h.update(k.encode())
        h.update(v.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()[:16]


def _log_line(t: int, row: dict, scores: dict, counts: dict, strategy: str, label: int, feasible: int) -> dict:
    return {"t": t, "round": int(row["round"]), "object": row["object"], "strategy": strategy, "arm": row["arm"],
            "ucb_scores_before": {a: (None if math.isinf(s) else s) for a, s in scores.items()},
            "pulls_before": dict(counts), "reward": float(row["reward"]), "objective": float(row["objective"]),
            "p_success": float(row["p_success"]), "log_prior": float(row["log_prior"]), "label": int(label),
            "feasible": int(feasible)}


class ActiveJournal:
    """An active run's folder as the loop sees it: the identity that opens (or resumes) it, the store of
    the queries, the model (the last round's checkpoint on a resume), the bandit (replayed from the stored
    (arm, reward) history), the logs (``bandit.jsonl``, ``updates.jsonl``), the round updates and the
    checkpoints, and the summary at the end. Killed at any moment and opened again, it continues from the
    last committed query, so the run ends with the same data and model as one never stopped."""

    def __init__(self, config: ActiveConfig, model_path, data_paths: list[str], out, device: torch.device) -> None:
        self.config, self.device = config, device
        self.model_path, self.data_paths = Path(model_path), [str(p) for p in data_paths]
        self.rec = config.recipe_settings
        self.delayed = self.rec.reward in DELAYED
        (self.init_model, self.info, self.identity, self.run, self.feats, self.heur,
         self.heldout) = _start_run(config, model_path, data_paths, out, device)
        self.prior_data = self.info["config"].get("prior_data", "success")
        self.probe = _probe(config, self.heur[0], self.heur[2])
        self.times, self.store_dir = PartTimes(), encoder_store(self.run, self.init_model)
        self._held: tuple[int, GraspModel] | None = None  # (round, the model that plans it) with plan_ahead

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
        rewrite_jsonl(run.file("bandit.jsonl"), log_lines)
        rewrite_jsonl(run.file("updates.jsonl"), [x for x in _read_jsonl(run.file("updates.jsonl")) if x["round"] < k])
        if run.file("tries.jsonl").is_file():  # the tries of the stored queries; the rest are planned again
            rewrite_jsonl(run.file("tries.jsonl"), [x for x in _read_jsonl(run.file("tries.jsonl")) if x["query"] < n_done])
        self.judge = None  # the planner's grasps on held-out objects, that the full updates are judged by
        if self.rec.judge_scenes:
            self.judge = Judge(run.file("judge.jsonl"), config, list(self.info["config"].get("heldout_objects_resolved") or ()), k)
        self.scene_obj = {}  # active scene row -> object input, for the updates
        if n_done:
            kept = np.flatnonzero(rows["fault"] != "worker_died")
            scene_obj_all = self.feats.of(rows["scene_voxel"][kept], rows["scene_size"][kept])
            self.scene_obj = {int(i): scene_obj_all[j : j + 1] for j, i in enumerate(kept)}

    def planning_model(self, r: int) -> GraspModel:
        """The model that plans round ``r``: the current one, or (recipe ``plan_ahead``) the one before the last update,
        held since that update began (:meth:`hold_for_next`) or, where the run resumes, the checkpoint before the last."""
        if not self.rec.plan_ahead or r == 0:
            return self.model
        if self._held is None or self._held[0] != r:
            j = r - 1  # round r was (or would have been) planned while update r - 1 ran, on the model before it
            self._held = (r, load_model(self.run.checkpoint(j), self.device)[0] if j else load_model(self.model_path, self.device)[0])
        return self._held[1]

    def hold_for_next(self, r: int) -> GraspModel:
        """A copy of the current model, before round ``r - 1``'s update changes it: the model that plans round ``r``
        (recipe ``plan_ahead``)."""
        self._held = (r, copy.deepcopy(self.model))
        return self._held[1]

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

    def record_round(self, r: int, todo: list[int], lost: dict, planned: list, outcomes: list, features,
                     tries: dict[int, dict] | None = None, planner: GraspModel | None = None) -> None:
        """Store round ``r``'s queries and their labels in query order (so the store and the log are the same for
        any worker count), log each decision, and pay the round's delayed rewards. ``tries``: query -> its re-plans
        and fallback, logged in ``tries.jsonl`` before the queries are stored, so that a round killed before its
        update counts them when it resumes. ``planner``: the model that planned them (None: the current one)."""
        config, store, M = self.config, self.store, self.config.queries_per_round
        if tries:
            with open(self.run.file("tries.jsonl"), "a") as log:
                log.writelines(json.dumps({"round": r, "query": t, **tries[t]}) + "\n" for t in sorted(tries))
        mhash = model_hash(self.model if planner is None else planner)
        by_query = {item[0]: (item, out_) for item, out_ in zip(planned, outcomes, strict=True)}
        seen = {t: features(by_query[t][0][3]) for t in todo if t not in lost}  # each scene's object input, once
        paid = self._gain_rewards(r, todo, lost, by_query, seen) if self.rec.reward == "judge-gain" else {}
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
                if t in paid:
                    reward = paid[t]
                elif self.delayed:  # the label's surprise under the model that planned it; no label, no reward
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
                    self.scene_obj[t] = seen[t]
                log.write(json.dumps(_log_line(t, {**active, "object": job.object_name}, scores, counts, config.strategy,
                                               row["label"], row["feasible"])) + "\n")
                log.flush()
        self.n_done = n_done = (r + 1) * M
        self.rows = _stored_rows(self.run.file("active.h5"))
        if self.delayed and self.paid < n_done:  # (a round stored in full before a kill was paid in the replay)
            _pay(self.bandit, self.rows["arm"][max(self.paid, r * M) : n_done], self.rows["reward"][max(self.paid, r * M) : n_done])
            self.paid = n_done

    def _gain_rewards(self, r: int, todo: list[int], lost: dict, by_query: dict, seen: dict) -> dict[int, float]:
        """Round ``r``'s rewards by each label's gain on the judge set (its surprise before there is one), ranked among
        the round's labels, those a resumed round stored before its kill included (:mod:`activegrasp.active.judge_gain`)."""
        M, rows = self.config.queries_per_round, self.rows
        cands = []  # (t, labelled, q, y, object input, surprise)
        for t in range(r * M, self.n_done):  # stored before a kill: ranked with the rest, already paid
            ok = bool(rows["feasible"][t] == 1 and rows["fault"][t] != "worker_died" and rows["arm"][t] != "")
            y = int(rows["label"][t])
            cands.append((t, ok, rows["config"][t], y, self.scene_obj.get(t), abs(y - float(rows["p_success"][t])) if ok else 0.0))
        for t in (t for t in todo if t not in lost):
            (_, _, _, _, query, order, _, _), (index, out_) = by_query[t]
            ok = not isinstance(out_, WorkerDied) and bool(out_.feasible) and index >= 0
            chosen = query.choose(order[index] if index >= 0 else order[0])
            y = int(out_.label) if ok else 0
            cands.append((t, ok, chosen.q, y, seen[t], abs(y - chosen.p_success) if ok else 0.0))
        labelled = np.array([c[1] for c in cands], dtype=bool)
        score = np.array([c[5] for c in cands], dtype=np.float64)
        judge = self.judge.data()
        if len(judge[1]) and labelled.any():
            use = [c for c in cands if c[1]]
            score[labelled] = label_gains(self.model, judge, (np.array([c[2] for c in use], dtype=np.float64),
                                                              np.array([c[3] for c in use]), torch.cat([c[4] for c in use])))
        return {c[0]: float(v) for c, v in zip(cands, rank_rewards(score, labelled), strict=True) if c[0] >= self.n_done}

    def update(self, r: int, full: bool) -> None:
        """Round ``r``'s update of the heads (this round's labels; ``full``: the heuristic training split and every
        label so far), its line in ``updates.jsonl`` (with the round's re-planned and fallen-back queries, from
        ``tries.jsonl``) and the round's checkpoint."""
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
                                  self.heur, self.heldout, self.judge.data() if self.judge is not None else None)
        if full and self.judge is not None:
            entry.update(self.judge.round_facts(r))
        tried = [x for x in _read_jsonl(self.run.file("tries.jsonl")) if x["round"] == r] if self.run.file("tries.jsonl").is_file() else []
        entry.update({"replanned": sum(x["replanned"] for x in tried), "fallback": sum(x["fallback"] for x in tried),
                      "no_free_grasp": int((rows["feasible"][r * M : n_done] == 0).sum())})
        append_jsonl(self.run.file("updates.jsonl"), entry)
        with self.times("saving"):
            save_model(self.run.checkpoint(r + 1), self.model, {**self.info["config"], "active": self.identity["config"]},
                       self.info["datasets"], {"round": r + 1, "n_active": n_done, "update": "full" if full else "round",
                                               "n_update_grasps": int(entry["n_grasps"])}, encoder_store=self.store_dir)

    def finish(self, t_start: float) -> dict:
        """The final model (unless a finished run was opened again), ``arms.json``, ``rounds.json`` and the summary."""
        config, run = self.config, self.run
        rows = _stored_rows(run.file("active.h5"))
        if self.k < config.rounds or not run.file("final.pt").is_file():
            self._save_final()
        summary = summarise_run(rows, config, model=self.init_model)
        run.write_json("arms.json", summary["arms"])
        run.write_json("rounds.json", summary["per_round"])
        summary["updates"] = summarise_updates(_read_jsonl(run.file("updates.jsonl")))
        summary.update({"out": str(run.path), "final_model": str(run.file("final.pt")), "wall_time_s": time.perf_counter() - t_start,
                        "time_parts_s": self.times.as_dict()})
        return summary

    def _save_final(self) -> None:
        """``final.pt``: the last round's heads, or (``final_fit`` fresh) a model fitted from scratch as the initial
        model was, on its data plus the run's labels (written atomically: a killed fit is redone)."""
        config, run = self.config, self.run
        if self.rec.final_fit == "online":
            save_model(run.file("final.pt"), self.model, {**self.info["config"], "active": self.identity["config"]},
                       self.info["datasets"], {"rounds": config.rounds, "n_active": config.rounds * config.queries_per_round},
                       encoder_store=self.store_dir)
            return
        from activegrasp.training import config_of, train_model

        held = tuple(self.info["config"].get("heldout_objects_resolved") or ())  # the initial model's split, whatever was queried
        tc = config_of(self.info["config"], device=str(self.device), **({"heldout_objects": held} if held else {}))
        with self.times("training"):
            train_model([*self.data_paths, str(run.file("active.h5"))], run.file("final.pt"), tc,
                        encoder=str(self.model_path), quiet=True, encoder_store=self.store_dir)


def encoder_store(run: RunFolder, model: GraspModel) -> Path:
    """The ``encoders/`` folder in which a run's checkpoints name their frozen encoder: the one of the folder
    above that already holds it (an experiment's), else the run's own."""
    found = find_encoder(run.file("final.pt"), model_encoder_digest(model))
    return found.parent if found is not None else run.path / ENCODER_DIR


def _pay(bandit: Bandit, arms: np.ndarray, rewards: np.ndarray) -> None:
    """A round's delayed rewards, in query order (lost queries pulled no arm)."""
    for a, rw in zip(arms, rewards, strict=True):
        if a != "":
            bandit.update(str(a), float(rw))


def _preshape(obs, query) -> Preshape:
    object_T_palm, joints = pose_from_config(query.q)
    world_T_palm = obs.world_T_object @ object_T_palm
    meta = {} if query.arm_q is None else {"arm_joints": [float(v) for v in query.arm_q]}
    return Preshape(world_T_palm, joints, query.q, query.arm, grasp_type(world_T_palm), meta)


def _standardised(q: np.ndarray, model: GraspModel) -> np.ndarray:
    return (np.asarray(q, dtype=np.float64) - model.q_mean.cpu().double().numpy()) / model.q_std.cpu().double().numpy()


def _round_queries(rows: dict, start: int, stop: int, config: ActiveConfig, model: GraspModel) -> dict[int, list]:
    """The standardised configurations of a resumed round's stored queries, by object block."""
    out: dict[int, list] = {}
    for t in range(start, stop):
        if rows["arm"][t] != "":
            out.setdefault(t // config.object_every, []).append(_standardised(rows["config"][t], model))
    return out


def _start_run(config: ActiveConfig, model_path, data_paths: list[str], out, device: torch.device, **marks):
    """What a run (active or control) is, and its folder: a folder of another run (or of anything else) is
    refused, a damaged dataset before the folder is made. Returns the initial model, its checkpoint info,
    the run's identity, the folder, the frozen encoder's features and the heuristic training split."""
    init_model, info = load_model(model_path, device)
    need = [a for a in config.arm_names if registry.spec(a).needs_ensemble]
    if need and init_model.n_members < 2 and not marks.get("control"):
        raise ParameterError("arms", f"{', '.join(need)} need an ensemble model and {model_path} is one network; train it with "
                                     "--ensemble K (K >= 2), or leave those arms out (--arms, or --recipe paper)")
    held = set(info.get("config", {}).get("heldout_objects_resolved") or ())
    if config.recipe_settings.judge_scenes and not marks.get("control") and held & set(config.objects):
        both = sorted(held & set(config.objects))
        raise ParameterError("objects", f"holds {len(both)} of the initial model's held-out objects ({', '.join(both[:3])}"
                                        f"{', ...' if len(both) > 3 else ''}), on which judge_scenes judges: query the others")
    from activegrasp.sim.robot_identity import robot_identity

    identity = {**marks, "config": json.loads(json.dumps(robot_identity(dataclasses.asdict(config)))),
                "initial_model_weights": model_hash(init_model),  # the weights, not the file's timings
                "heuristic_data_sha256": [file_sha256(Path(p)) for p in data_paths]}
    heur = load_grasp_data(data_paths)
    run = RunFolder(out)
    run.open(identity)
    feats = _Features(init_model)  # the encoder is frozen: the same for every checkpoint
    return init_model, info, identity, run, feats, *_splits(heur, info, feats)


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
    """A run's own log as it resumes: a line cut by a kill, and what follows, dropped (that round is redone)."""
    return read_jsonl(path, torn_tail_ok=True)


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
