"""The paper's recipe stays the paper's: a tiny active run (fake oracle, synthetic heuristic data, a
seeded one-network model: no physics, so that nothing but the learner's code decides the records)
gives the records stored in ``data/paper_recipe_active.json``, which were written by the code before
the default recipe of issue 19 existed (commit after issue 18). Regenerate only on purpose:
``ACTIVEGRASP_REGENERATE=1 pytest tests/test_paper_recipe.py``."""

import json
import os
from pathlib import Path

import numpy as np
import pytest
import torch

from activegrasp.active import ActiveConfig, run_active
from activegrasp.data.store import GraspStore
from activegrasp.geometry.grasp import grasp_type, pose_from_config
from activegrasp.models import GraspModel, load_model, save_model
from activegrasp.pipeline.jobs import SceneJob
from activegrasp.pipeline.rows import grasp_row
from activegrasp.planning.map_inference import MapConfig
from activegrasp.types import Preshape
from test_active import FakeOracle, FakeOutcome

GOLDEN = Path(__file__).parent / "data" / "paper_recipe_active.json"
OBJECTS = ("a", "b", "c")


def _synthetic_data(path: Path) -> None:
    """3 objects x 3 scenes x 6 grasps: random configurations labelled by the fake oracle's rule."""
    rng = np.random.default_rng(0)
    oracle = FakeOracle()
    with GraspStore.open(path, {"synthetic": "paper recipe test"}) as store:
        for i in range(9):
            job = SceneJob(i, OBJECTS[i % 3], i // 3, 1000 + i)
            srow, obs = oracle.observe([job])[0]
            rows = []
            for g in range(6):
                q = np.concatenate([rng.uniform(-0.1, 0.1, 3), rng.uniform(-3, 3, 3), rng.uniform(0, 1.5, 8)])
                T, joints = pose_from_config(q)
                p = Preshape(obs.world_T_object @ T, joints, q, "heuristic", grasp_type(obs.world_T_object @ T))
                rows.append(grasp_row(i, g, p, FakeOutcome(label=bool(joints[-4] > 1.0)), 0.0))
            store.append_scene(srow, rows)


def _model(path: Path, data: Path) -> None:
    from activegrasp.training.data import load_grasp_data

    d = load_grasp_data([str(data)])
    torch.manual_seed(11)
    m = GraspModel(1).eval()
    m.set_normalisation(torch.from_numpy(d.configs), torch.from_numpy(d.sizes))
    save_model(path, m, {"prior_data": "success", "train_objects": list(OBJECTS), "include_infeasible": True}, [], {})


def _records(tmp_path: Path) -> dict:
    data, model = tmp_path / "heur.h5", tmp_path / "init.pt"
    _synthetic_data(data)
    _model(model, data)
    cfg = ActiveConfig(objects=OBJECTS, rounds=4, queries_per_round=4, full_update_every=2, epochs=2, seed=3,
                       map=MapConfig(n_starts=3, max_iter=8))
    run_active(cfg, model, [str(data)], tmp_path / "run", FakeOracle(), quiet=True)
    log = [json.loads(x) for x in (tmp_path / "run" / "bandit.jsonl").read_text().splitlines()]
    final, _ = load_model(tmp_path / "run" / "final.pt")
    probe_q = torch.from_numpy(np.random.default_rng(5).normal(size=(6, 14)) * 0.5).float()
    with torch.no_grad():
        probe = final.p_success(probe_q + final.q_mean, torch.zeros(1, 103)).tolist()
    import h5py

    with h5py.File(tmp_path / "run" / "active.h5", "r") as f:
        q = f["grasps"]["config"][:].tolist()
    from activegrasp.geometry.grasp import pose_from_config as _pose

    scores = [sorted(v for v in x["ucb_scores_before"].values() if v is not None) for x in log]
    margins = {"label": float(min(abs(_pose(np.asarray(c))[1][12] - 1.0) for c in q)),  # the fake oracle's threshold
               "arm": min((s[-1] - s[-2] for s, x in zip(scores, log, strict=True)
                           if len(s) == len(x["ucb_scores_before"]) > 1), default=float("inf"))}  # UCB's best - second
    return {"margins": margins, "arms": [x["arm"] for x in log], "objects": [x["object"] for x in log], "labels": [x["label"] for x in log],
            "rewards": [x["reward"] for x in log], "p_success": [x["p_success"] for x in log], "configs": q,
            "final_probe_p_success": probe}


def test_the_paper_recipe_gives_the_records_it_gave_before(tmp_path):
    got = _records(tmp_path)
    if os.environ.get("ACTIVEGRASP_REGENERATE"):
        GOLDEN.write_text(json.dumps(got, indent=1))
        pytest.skip("golden records regenerated")
    want = json.loads(GOLDEN.read_text())
    # the exact lists are exact only where no decision is near a tie: every label's joint is at least 1e-3 from
    # the oracle's threshold and every arm's UCB score 1e-3 above the next (measured: 0.096 and 0.017; another
    # CPU's or kernel's arithmetic moves these records by ~2e-6, ATEN_CPU_CAPABILITY=default)
    margins = got.pop("margins")
    want.pop("margins", None)
    assert margins["label"] > 1e-3 and margins["arm"] > 1e-3, f"a decision of the golden run is near a tie: {margins}"
    assert got["arms"] == want["arms"] and got["objects"] == want["objects"] and got["labels"] == want["labels"]
    # float tolerances: other CPUs may sum in another order (last bits), nothing more
    np.testing.assert_allclose(got["rewards"], want["rewards"], atol=1e-4)
    np.testing.assert_allclose(got["p_success"], want["p_success"], atol=1e-4)
    np.testing.assert_allclose(got["configs"], want["configs"], atol=1e-4)
    np.testing.assert_allclose(got["final_probe_p_success"], want["final_probe_p_success"], atol=1e-4)


def test_the_paper_recipe_learns_colliding_queries_as_failures(tmp_path):
    """The paper's pipeline labels a colliding query a failure without re-planning, and learns from it: the
    golden run above never collides, this one does (a fake oracle whose palms past x = 0 are in the object)."""
    import h5py

    from test_active import COLLIDE_X

    class Colliding(FakeOracle):
        def label(self, jobs, preshapes):
            self.labelled += len(jobs)
            return [FakeOutcome(label=False, feasible=False, infeasible_reason="in the object") if T[0, 3] > COLLIDE_X
                    else FakeOutcome(label=bool(joints[12] > 1.0)) for T, joints, *_ in preshapes]

        def label_first_free(self, jobs, candidates):
            raise AssertionError("the paper recipe does not look for a free alternative")

    data, model = tmp_path / "heur.h5", tmp_path / "init.pt"
    _synthetic_data(data)
    _model(model, data)
    cfg = ActiveConfig(objects=OBJECTS, rounds=4, queries_per_round=4, full_update_every=2, epochs=2, seed=3,
                       map=MapConfig(n_starts=3, max_iter=8))
    run_active(cfg, model, [str(data)], tmp_path / "run", Colliding(), quiet=True)
    with h5py.File(tmp_path / "run" / "active.h5", "r") as f:
        feasible, label = f["grasps"]["feasible"][:], f["grasps"]["label"][:]
    ups = [json.loads(x) for x in (tmp_path / "run" / "updates.jsonl").read_text().splitlines()]
    assert (feasible == 0).any() and (feasible == 1).any() and not label[feasible == 0].any()
    assert all(u["n_new"] == 4 for u in ups)  # every query a label, the colliding ones as failures
