"""Full updates judged on the planner's own grasps (the recipe's ``judge_scenes``; issue 31's variant 6).

The held-out split the ``finetune`` updates watch is heuristic grasps: the wrong judge of what the planner
needs, since the planner executes where the model is most wrong in its favour (the optimiser's curse). Here,
before every full update, the current planner (the ``max_success`` arm: the planner's own objective, its
pessimism included) plans one grasp in each of ``judge_scenes`` fresh scenes of the initial model's
held-out objects, objects no query and no update sees; the oracle labels each on its first collision-free
alternative, and the labels join the judge set (every judged round's so far). The full update then keeps,
of the weights it started from and those after each of its epochs, the classifier with the lowest
log-loss on the judge set (model selection; with the ``finetune`` schedule, its early stopping). The prior
is not judged: the planner's grasps are not a sample of the prior's support. The judge set's success per
round is the planner's learning curve on held-out objects (``judge.jsonl``, one line per judged grasp).

The judge's labels are labels too: 16 scenes every 4th round are 512 simulated grasps over 2,048 queries,
none of them trained on.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from activegrasp.errors import ParameterError
from activegrasp.geometry.grasp import pose_from_config
from activegrasp.jsonl import append_jsonl, read_jsonl, rewrite_jsonl
from activegrasp.pipeline.executor import WorkerDied
from activegrasp.pipeline.jobs import SceneJob
from activegrasp.rng import child_seed

KEY_JUDGE = 0x1D6E


class Judge:
    """The judge set of an active run's folder (``judge.jsonl``): made round by round, resumed with the run."""

    def __init__(self, path: Path, config, heldout_objects: list[str], completed_rounds: int) -> None:
        if not heldout_objects:
            raise ParameterError("judge_scenes", "needs held-out objects, and the initial model holds none out (train it "
                                                 "with a held-out fraction > 0)")
        self.path, self.config, self.objects = path, config, sorted(heldout_objects)
        self.n = config.recipe_settings.judge_scenes
        lines = read_jsonl(path, torn_tail_ok=True)
        per_round: dict[int, int] = {}
        for x in lines:
            per_round[x["round"]] = per_round.get(x["round"], 0) + 1
        # a round judged in full before a kill is kept (its model is the checkpoint the run resumes from)
        self.lines = [x for x in lines if x["round"] <= completed_rounds and per_round[x["round"]] == self.n]
        rewrite_jsonl(path, self.lines)

    def jobs(self, r: int) -> list[SceneJob]:
        """Round ``r``'s judge scenes: a seeded held-out object each, and a scene of its own."""
        out = []
        for j in range(self.n):
            seed = child_seed(self.config.seed, KEY_JUDGE, r, j)
            name = self.objects[int(np.random.default_rng(seed).integers(len(self.objects)))]
            out.append(SceneJob(j, name, r * self.n + j, seed))
        return out

    def judged(self, r: int) -> bool:
        return any(x["round"] == r for x in self.lines)

    def judge(self, r: int, oracle, arms, features, times, n_candidates: int) -> None:
        """Round ``r``'s judge scenes seen, planned by the current planner and labelled (unless a resumed run has them)."""
        if self.judged(r):
            return
        jobs = self.jobs(r)
        with times("perception"):
            seen = oracle.observe(jobs)
        plans = []
        with times("planning"):
            for job, s in zip(jobs, seen, strict=True):
                if isinstance(s, WorkerDied):
                    plans.append(None)
                    continue
                obs = s[1]
                obj = features(obs)
                plans.append((obs, obj, arms.query("max_success", obj, obs.size, job.streams.planner % (2**31),
                                                   None if arms.joints is None else obs.world_T_object)))
        live = [i for i, p in enumerate(plans) if p is not None]
        lists = []
        for i in live:
            obs, _, query = plans[i]
            n = 1 if query.candidates is None else min(max(n_candidates, 1), len(query.candidates))
            lists.append([_world_pose(obs, query.candidates[c] if query.candidates is not None else query.q) for c in range(n)])
        with times("simulation"):
            outs = dict(zip(live, oracle.label_first_free([jobs[i] for i in live], lists), strict=True)) if live else {}
        for j, job in enumerate(jobs):
            line = {"round": r, "scene": j, "object": job.object_name, "feasible": 0, "label": 0}
            out = outs.get(j)
            if plans[j] is not None and out is not None and not isinstance(out, WorkerDied) and out[0] >= 0:
                obs, obj, query = plans[j]
                chosen = query.choose(out[0])
                line.update({"feasible": int(out[1].feasible), "label": int(out[1].label), "q": [float(v) for v in chosen.q],
                             "obj": [float(v) for v in obj.reshape(-1)], "p_success": chosen.p_success})
            append_jsonl(self.path, line)
            self.lines.append(line)

    def data(self) -> tuple[np.ndarray, np.ndarray, torch.Tensor]:
        """The judge set so far, as the updates take grasps: (q, labels, object inputs) of its executed grasps."""
        rows = [x for x in self.lines if x["feasible"] and "q" in x]
        if not rows:
            return np.zeros((0, 14)), np.zeros(0, dtype=np.int64), torch.zeros(0, 0)
        return (np.array([x["q"] for x in rows], dtype=np.float64), np.array([x["label"] for x in rows], dtype=np.int64),
                torch.tensor([x["obj"] for x in rows], dtype=torch.float32))

    def round_facts(self, r: int) -> dict:
        """Round ``r``'s judged grasps: how many, executed, and the planner's success on them."""
        xs = [x for x in self.lines if x["round"] == r]
        ex = [x for x in xs if x["feasible"]]
        return {"judge_scenes": len(xs), "judge_executed": len(ex),
                "judge_success": float(np.mean([x["label"] for x in xs])) if xs else None,
                "judge_predicted": float(np.mean([x["p_success"] for x in ex])) if ex else None,
                "judge_set": len(self.data()[1])}


def _world_pose(obs, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(world_T_palm, joints) of configuration ``q`` in the observed scene."""
    object_T_palm, joints = pose_from_config(q)
    return obs.world_T_object @ object_T_palm, joints
