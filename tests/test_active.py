"""Active learning: the bandit, the arms' objectives, Algorithm 1 with a fake oracle, and the real
``active`` command (resume after SIGKILL, worker-count invariance)."""

import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field

import h5py
import numpy as np
import pytest
import torch

from activegrasp.active import (
    ARMS,
    ActiveConfig,
    ArmConfig,
    Bandit,
    QueryArms,
    UncertaintyObjective,
    run_active,
    squash,
)
from activegrasp.active.run_folder import RunFolderError
from activegrasp.errors import ParameterError
from activegrasp.geometry.grasp import CONFIG_DIM
from activegrasp.models import GraspModel, load_model
from activegrasp.perception.observation import ObjectObservation
from activegrasp.planning.map_inference import MapConfig
from conftest import last_json, objective_gradient_error
from conftest import run_cli as run

# ------------------------------------------------------------------------------------------ bandit


@pytest.mark.parametrize("seed", range(3))
def test_ucb_pulls_the_best_arm_most_and_tries_every_arm(seed):
    rng = np.random.default_rng(seed)
    means = {"max_success": 0.3, "max_uncertainty": 0.8, "explore": 0.5}
    b = Bandit("ucb", seed=seed)
    first = [b.select() for _ in range(1)]
    for _ in range(600):
        a = b.select()
        b.update(a, float(rng.random() < means[a]))
    assert first == ["max_success"]
    assert all(n >= 1 for n in b.counts.values())
    assert max(b.counts, key=b.counts.get) == "max_uncertainty"
    assert b.counts["max_uncertainty"] > 0.6 * 600


def test_ucb_scores_follow_ucb1():
    b = Bandit("ucb", c=2.0)
    for a, r in (("max_success", 1.0), ("max_uncertainty", 0.5), ("explore", 0.25), ("max_success", 0.0)):
        assert b.select() in ARMS
        b.update(a, r)
    s = b.scores()
    assert s["max_success"] == pytest.approx(0.5 + 2.0 * math.sqrt(math.log(4) / 2))
    assert s["explore"] == pytest.approx(0.25 + 2.0 * math.sqrt(math.log(4) / 1))


def test_baseline_strategies():
    rr = Bandit("round-robin")
    seq = []
    for _ in range(6):
        seq.append(rr.select())
        rr.update(seq[-1], 0.0)
    assert seq == list(ARMS) * 2
    for strategy, arm in (("success", "max_success"), ("uncertainty", "max_uncertainty"), ("explore", "explore")):
        assert Bandit(strategy).select() == arm
    picks = []
    r1, r2 = Bandit("random", seed=4), Bandit("random", seed=4)
    for _ in range(60):
        a = r1.select()
        assert r2.select() == a
        picks.append(a)
        r1.update(a, 0.0)
        r2.update(a, 0.0)
    assert set(picks) == set(ARMS)
    mixed = Bandit("uncertainty+success")  # three max-uncertainty queries, then the planner's own grasp
    seq = []
    for _ in range(8):
        seq.append(mixed.select())
        mixed.pend(seq[-1])
    assert seq == ["max_uncertainty"] * 3 + ["max_success"] + ["max_uncertainty"] * 3 + ["max_success"]
    with pytest.raises(ParameterError, match="max_success"):
        Bandit("uncertainty+success", arms=("max_uncertainty", "explore"))


def test_squash_bases():
    assert squash(0.0, math.e) == 0.5 and squash(0.0, 1.1) == 0.5
    assert squash(10.0, math.e) == pytest.approx(1 / (1 + math.exp(-10)))
    assert squash(10.0, 1.1) == pytest.approx(1 / (1 + 1.1**-10))
    assert squash(1e6, 1.1) == 1.0 and squash(-1e6, 1.1) == 0.0


# ------------------------------------------------------------------------------------------ arms

SIZE = np.array([0.08, 0.06, 0.18])


@pytest.fixture(scope="module")
def random_model():
    torch.manual_seed(2)
    m = GraspModel().eval()
    m.set_normalisation(torch.randn(200, 14) * 0.3, torch.rand(10, 3) * 0.2 + 0.05)
    obj = m.object_features((torch.rand(1, 32, 32, 32) > 0.9).float(), torch.tensor([SIZE.tolist()], dtype=torch.float32))
    return m, obj


def test_uncertainty_objective_gradient_matches_finite_differences(random_model):
    m, obj = random_model
    objective = UncertaintyObjective(m)
    o = obj.double()
    rng = np.random.default_rng(0)
    checked = 0
    for _ in range(10):
        x = m.q_mean.double().numpy() + rng.normal(size=CONFIG_DIM) * 0.2
        with torch.no_grad():
            p = float(torch.exp(objective(torch.from_numpy(x)[None], o).terms["log_p_success"]))
        if abs(p - 0.5) < 1e-3:  # g has a kink at p = 0.5: no derivative there
            continue
        assert objective_gradient_error(objective, obj, x) < 1e-4
        checked += 1
    assert checked >= 5


@pytest.mark.parametrize("arm", ARMS)
def test_every_arm_plans_in_bounds_with_its_reward(random_model, arm):
    m, obj = random_model
    arms = QueryArms(m, MapConfig(n_starts=4, max_iter=15), ArmConfig(squash_base=1.1))
    q = arms.query(arm, obj, SIZE, seed=3)
    lo, hi = arms.map.bounds(SIZE)
    assert q.q.shape == (14,) and np.all(q.q >= lo - 1e-12) and np.all(q.q <= hi + 1e-12)
    assert np.isfinite(q.reward) and q.time_s > 0 and 0 <= q.p_success <= 1
    if arm == "max_success":
        assert q.reward == pytest.approx(squash(q.log_p_success + 0.5 * q.log_prior, 1.1) + 0.35)
    elif arm == "max_uncertainty":
        assert q.reward == pytest.approx(0.5 / (1 + math.exp(-q.log_prior)) + min(q.p_success, 1 - q.p_success) - 0.05)
    else:
        assert q.reward == pytest.approx(squash(-q.log_prior, 1.1) + 0.6)
    again = QueryArms(m, MapConfig(n_starts=4, max_iter=15), ArmConfig(squash_base=1.1)).query(arm, obj, SIZE, seed=3)
    np.testing.assert_array_equal(q.q, again.q)


def test_explore_takes_the_least_likely_prior_sample(random_model):
    m, obj = random_model
    arms = QueryArms(m, MapConfig(), ArmConfig(explore_samples=50))
    q = arms.query("explore", obj, SIZE, seed=0)
    lo, hi = arms.map.bounds(SIZE)
    samples = np.clip(arms.map.prior_starts(obj, 50, 0), lo, hi)
    with torch.no_grad():
        lp = m.double().log_prior(torch.from_numpy(samples), obj.double()).numpy()
    m.float()
    assert q.log_prior == pytest.approx(lp.min()) and np.allclose(q.q, samples[np.argmin(lp)])


# ------------------------------------------------------------------------------------------ the loop, fake oracle


@dataclass
class FakeOutcome:
    """A labelled trial without physics: success when the thumb is well opposed."""

    label: bool
    feasible: bool = True
    infeasible_reason: str = ""
    lift_height: float = 0.0
    n_contacts: int = 0
    contact_links: int = 0
    slip: float = 0.0
    max_penetration: float = 0.0
    sim_time: float = 0.0
    unstable: bool = False
    fault: str = ""
    grasp_type: str = "side"
    physics_time: float = 0.0
    wall_time: float = 0.0
    extras: dict = field(default_factory=dict)


COLLIDE_X = 0.0
"""The fake oracle's collision rule: a palm past this x [m] is in the object (about half the tiny model's plans)."""


class FakeOracle:
    """Observations of a box whose size depends on the scene seed; labels by a fixed rule."""

    def __init__(self):
        self.observed = 0
        self.labelled = 0
        self.skipped = 0

    def observe(self, jobs):
        out = []
        for job in jobs:
            rng = np.random.default_rng(job.seed % 2**32)
            size = rng.uniform(0.05, 0.2, 3)
            vox = np.zeros((32, 32, 32), bool)
            vox[3:29, 3 : 3 + int(26 * size[1] / size.max()), 3 : 3 + int(26 * size[2] / size.max())] = True
            T = np.eye(4)
            T[:3, 3] = (0, 0, 0.6 + size[2] / 2)
            obs = ObjectObservation(T, size, vox, np.zeros((1, 3)), np.array([0, 0, 1.0]), 0.6, float(size.max() / 26))
            row = {"scene_index": job.index, "object": job.object_name, "object_set": "train", "seed": job.seed,
                   "placed_xy_yaw": np.zeros(3), "world_T_object_true": T, "world_T_object": T, "world_T_camera": np.eye(4),
                   "size": size, "voxel_edge": obs.voxel_edge, "voxel": vox.astype(np.uint8), "full_voxel": vox.astype(np.uint8),
                   "n_object_points": 1, "settled": 1, "settle_time": 0.0, "perception_time": 0.0, "fault": ""}
            out.append((row, obs))
        self.observed += len(jobs)
        return out

    def label(self, jobs, preshapes):
        self.labelled += len(jobs)
        return [FakeOutcome(label=bool(joints[12] > 1.0)) for _, joints, *_ in preshapes]

    def label_first_free(self, jobs, candidates):
        """Candidates with the palm's first coordinate above COLLIDE_X collide (a fixed rule); the first free one runs."""
        self.labelled += len(jobs)
        out = []
        for cands in candidates:
            free = [i for i, (T, *_) in enumerate(cands) if T[0, 3] <= COLLIDE_X]
            self.skipped += free[0] if free else len(cands)  # alternatives that collided before the one run
            out.append((free[0], FakeOutcome(label=bool(cands[free[0]][1][12] > 1.0))) if free else
                       (-1, FakeOutcome(label=False, feasible=False, infeasible_reason="fake collision")))
        return out


def _fake_config(**kw):
    base = {"objects": ("a", "b", "c"), "rounds": 3, "queries_per_round": 4, "full_update_every": 2, "epochs": 1,
            "seed": 1, "map": MapConfig(n_starts=2, max_iter=5)}
    return ActiveConfig(**{**base, **kw})


def test_algorithm_1_with_a_fake_oracle(tiny_model, tiny_dataset, tmp_path):
    oracle = FakeOracle()
    cfg = _fake_config()
    r = run_active(cfg, tiny_model[0], [str(tiny_dataset)], tmp_path / "run", oracle, quiet=True)
    assert r["n_queries"] == 12 and oracle.observed == 12 and oracle.labelled == 12
    assert sum(a["pulls"] for a in r["arms"].values()) == 12 and all(a["pulls"] >= 1 for a in r["arms"].values())
    run_dir = tmp_path / "run"
    for name in ("run.json", "active.h5", "bandit.jsonl", "arms.json", "rounds.json", "final.pt",
                 "checkpoints/round_0001.pt", "checkpoints/round_0003.pt"):
        assert (run_dir / name).is_file(), name
    log = [json.loads(x) for x in (run_dir / "bandit.jsonl").read_text().splitlines()]
    assert [x["t"] for x in log] == list(range(12)) and {x["round"] for x in log} == {0, 1, 2}
    assert [x["arm"] for x in log[:3]] == list(ARMS)  # UCB plays each arm once first
    with h5py.File(run_dir / "active.h5", "r") as f:
        g = f["grasps"]
        assert f.attrs["format_version"] == 4
        assert [a.decode() for a in g["arm"][:]] == [x["arm"] for x in log]
        assert list(g["round"][:]) == [0] * 4 + [1] * 4 + [2] * 4 and list(g["query"][:]) == list(range(12))
        hashes = [h.decode() for h in g["model_hash"][:]]
        assert len(set(hashes[:4])) == 1 and hashes[0] != hashes[4] != hashes[8]  # the model changed each round
        assert np.all(np.isfinite(g["reward"][:]))
        labels = g["label"][:]
        assert np.array_equal(labels, (g["joints"][:, 12] > 1.0).astype(labels.dtype))
    objects = [x["object"] for x in log]
    assert len(set(objects[:5])) == 1  # one object for 5 queries
    # a finished run is not redone; a folder of another run is refused
    again = FakeOracle()
    run_active(cfg, tiny_model[0], [str(tiny_dataset)], run_dir, again, quiet=True)
    assert again.observed == 0 and again.labelled == 0
    with pytest.raises(RunFolderError, match="other settings"):
        run_active(_fake_config(seed=2), tiny_model[0], [str(tiny_dataset)], run_dir, FakeOracle(), quiet=True)
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("mine")
    with pytest.raises(RunFolderError, match="did not write"):
        run_active(cfg, tiny_model[0], [str(tiny_dataset)], foreign, FakeOracle(), quiet=True)
    assert (foreign / "notes.txt").read_text() == "mine"


def test_fake_loop_resumes_mid_round_to_the_same_run(tiny_model, tiny_dataset, tmp_path):
    """Interrupt after 6 labelled queries (mid round 2), resume: same rows, same log, same model."""
    cfg = _fake_config()
    ref = tmp_path / "ref"
    run_active(cfg, tiny_model[0], [str(tiny_dataset)], ref, FakeOracle(), quiet=True)

    class Dies(FakeOracle):
        def label(self, jobs, preshapes):
            if self.labelled >= 4:
                raise KeyboardInterrupt
            return super().label(jobs, preshapes)

    cut = tmp_path / "cut"
    with pytest.raises(KeyboardInterrupt):
        run_active(cfg, tiny_model[0], [str(tiny_dataset)], cut, Dies(), quiet=True)
    with h5py.File(cut / "active.h5", "r") as f:
        assert int(f["commit"][1]) == 4
    resumed = FakeOracle()
    run_active(cfg, tiny_model[0], [str(tiny_dataset)], cut, resumed, quiet=True)
    assert resumed.labelled == 8
    _same_run(ref, cut)


def _same_run(a, b):
    from activegrasp.data.store import TIMING_COLUMNS

    with h5py.File(a / "active.h5", "r") as fa, h5py.File(b / "active.h5", "r") as fb:
        for group in ("scenes", "grasps"):
            for k in fa[group]:
                if k in TIMING_COLUMNS:
                    continue
                assert np.array_equal(fa[group][k][:], fb[group][k][:], equal_nan=fa[group][k].dtype.kind == "f"), (group, k)
    for log in ("bandit.jsonl", "updates.jsonl"):  # neither holds a wall time: a resumed run's lines are the same
        la = [json.loads(x) for x in (a / log).read_text().splitlines()]
        lb = [json.loads(x) for x in (b / log).read_text().splitlines()]
        assert la and la == lb, log
    ma, _ = load_model(a / "final.pt")
    mb, _ = load_model(b / "final.pt")
    for k, v in ma.state_dict().items():
        assert torch.equal(v, mb.state_dict()[k]), k


# ------------------------------------------------------------------------------------------ the real command

ACTIVE_ARGS = ["--objects", "can_01,box_02", "--rounds", "3", "--queries-per-round", "3", "--full-update-every", "2",
               "--epochs", "1", "--starts", "2", "--max-iter", "5", "--object-every", "2", "--seed", "3", "--quiet"]


@pytest.fixture(scope="module")
def real_run(tiny_model, tiny_dataset, tmp_path_factory):
    out = tmp_path_factory.mktemp("active") / "ref"
    r = last_json(run("active", "--model", str(tiny_model[0]), "--data", str(tiny_dataset), "--out", str(out), *ACTIVE_ARGS, "--json"))
    return out, r


def test_the_active_command_writes_a_complete_run(real_run):
    out, r = real_run
    assert r["n_queries"] == 9
    from activegrasp.active import registry

    arms = json.loads((out / "arms.json").read_text())  # the default recipe's mixture: 3 max uncertainty, then max success
    assert set(arms) <= set(registry.names()) and sum(a["pulls"] for a in arms.values()) == 9
    pulled = {name: a["pulls"] for name, a in arms.items() if a["pulls"]}
    assert pulled == {"max_uncertainty": 7, "max_success": 2}
    for name in pulled:
        assert arms[name]["mean_query_time_s"] > 0 and np.isfinite(arms[name]["mean_reward"])


def test_the_active_command_is_identical_with_two_workers(real_run, tiny_model, tiny_dataset, tmp_path):
    ref, _ = real_run
    out = tmp_path / "w2"
    run("active", "--model", str(tiny_model[0]), "--data", str(tiny_dataset), "--out", str(out), *ACTIVE_ARGS, "--workers", "2")
    _same_run(ref, out)


@pytest.mark.parametrize("kill_after", [pytest.param(k, marks=pytest.mark.slow) for k in (1, 4, 7)])  # the CLI killed: slow; test_crash_safety kills active runs at random moments by default
def test_the_active_command_killed_and_resumed(real_run, tiny_model, tiny_dataset, tmp_path, kill_after):
    """SIGKILL once ``kill_after`` queries are committed (mid round, at a round's end, late), rerun:
    the same records, log and final model as the uninterrupted run."""
    ref, _ = real_run
    out = tmp_path / "killed"
    args = [sys.executable, "-m", "activegrasp", "active", "--model", str(tiny_model[0]), "--data", str(tiny_dataset),
            "--out", str(out), *ACTIVE_ARGS]
    proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    committed = 0
    while time.time() < deadline and proc.poll() is None:
        try:
            with h5py.File(out / "active.h5", "r", libver="latest", swmr=True) as f:
                committed = int(f["commit"][1])
        except (OSError, KeyError):
            committed = 0
        if committed >= kill_after:
            break
        time.sleep(0.02)
    assert proc.poll() is None, "the run finished before it could be killed"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    rc = subprocess.run(args, capture_output=True, text=True)
    assert rc.returncode == 0, rc.stderr
    _same_run(ref, out)


def test_full_updates_see_only_the_initial_models_training_split(tiny_model, tiny_dataset):
    """The tiny model holds out jar_00: the full updates' heuristic grasps are the other objects' feasible ones,
    and the held-out split (which the teach recipe's full updates watch) is jar_00's."""
    from activegrasp.active.updates import _Features, _splits
    from activegrasp.models.grasp_model import load_model
    from activegrasp.training.data import load_grasp_data

    model, info = load_model(tiny_model[0])
    heur = load_grasp_data([str(tiny_dataset)])
    (q, y, obj), (hq, hy, hobj) = _splits(heur, info, _Features(model))
    keep = (heur.grasp_object != "jar_00") & heur.feasible
    assert len(y) == int(keep.sum()) == tiny_model[1]["n_train_grasps"] and 0 < len(y) < len(heur.labels)
    assert np.array_equal(q, heur.configs[keep]) and np.array_equal(y, heur.labels[keep]) and obj.shape == (len(y), 103)
    held = (heur.grasp_object == "jar_00") & heur.feasible
    assert held.any() and np.array_equal(hq, heur.configs[held]) and np.array_equal(hy, heur.labels[held])
    assert hobj.shape == (int(held.sum()), 103)


def test_the_no_query_control_runs_algorithm_1s_schedule_without_queries(tiny_model, tiny_dataset, tmp_path):
    from activegrasp.active import run_control
    from activegrasp.active.journal import model_hash
    from activegrasp.models.grasp_model import load_model, read_checkpoint

    cfg = _fake_config()
    out = tmp_path / "control"
    r = run_control(cfg, tiny_model[0], [str(tiny_dataset)], out, quiet=True)
    assert r["rounds"] == 3 and r["n_training_split_grasps"] == tiny_model[1]["n_train_grasps"]
    hashes = [model_hash(load_model(out / "checkpoints" / f"round_{k:04d}.pt")[0]) for k in (1, 2, 3)]
    assert len(set(hashes)) == 3 and model_hash(load_model(tiny_model[0])[0]) not in hashes  # every update moved it
    metas = [json.loads(read_checkpoint(out / "checkpoints" / f"round_{k:04d}.pt")["metrics"]) for k in (1, 2, 3)]
    # rounds 1 and 3: queries_per_round heuristic grasps in place of the queries; round 2 (K = 2): the split
    assert [m["update"] for m in metas] == ["round", "full", "round"]
    assert [m["n_update_grasps"] for m in metas] == [4, r["n_training_split_grasps"], 4]
    assert all(m["n_active"] == 0 for m in metas)
    # killed after round 1 (later checkpoints gone), resumed: the same weights as the uninterrupted run
    cut = tmp_path / "cut"
    shutil.copytree(out, cut)
    for name in ("checkpoints/round_0002.pt", "checkpoints/round_0003.pt", "final.pt"):
        (cut / name).unlink()
    again = run_control(cfg, tiny_model[0], [str(tiny_dataset)], cut, quiet=True)
    assert model_hash(load_model(again["final_model"])[0]) == hashes[-1]
    with pytest.raises(RunFolderError, match="other settings"):  # another run's folder is refused
        run_control(_fake_config(seed=2), tiny_model[0], [str(tiny_dataset)], cut, quiet=True)
    with pytest.raises(RunFolderError, match="other settings"):  # a control folder is no active run's
        run_active(cfg, tiny_model[0], [str(tiny_dataset)], out, FakeOracle(), quiet=True)


class FakeParallelOracle(FakeOracle):
    """The fake oracle, claiming that its work runs outside the driver (so the loop observes ahead), and recording
    which jobs each observe was asked for and on which thread."""

    parallel = True

    def __init__(self):
        super().__init__()
        self.calls = []

    def observe(self, jobs):
        import threading

        self.calls.append(([j.index for j in jobs], threading.current_thread().name))
        return super().observe(jobs)


def test_observing_ahead_gives_the_same_run(tiny_model, tiny_dataset, tmp_path):
    """The next round's scenes observed during this round's update: the same rows, log and model as observing each
    round when it starts; every round after the first was observed in the background, each scene once."""
    cfg = _fake_config()
    ref, ahead = tmp_path / "ref", tmp_path / "ahead"
    run_active(cfg, tiny_model[0], [str(tiny_dataset)], ref, FakeParallelOracle(), quiet=True, observe_ahead=False)
    oracle = FakeParallelOracle()
    run_active(cfg, tiny_model[0], [str(tiny_dataset)], ahead, oracle, quiet=True)
    _same_run(ref, ahead)
    assert [c[0] for c in oracle.calls] == [[0, 1, 2, 3], [4, 5, 6, 7], [8, 9, 10, 11]]
    assert [c[1] for c in oracle.calls] == ["MainThread", "observe-ahead", "observe-ahead"]

    class DiesAhead(FakeParallelOracle):
        def observe(self, jobs):
            if jobs[0].index == 8:
                raise RuntimeError("a worker pool gave up")
            return super().observe(jobs)

    cut = tmp_path / "cut"
    with pytest.raises(RuntimeError, match="gave up"):  # an error ahead reaches the driver when it needs the scenes
        run_active(cfg, tiny_model[0], [str(tiny_dataset)], cut, DiesAhead(), quiet=True)
    run_active(cfg, tiny_model[0], [str(tiny_dataset)], cut, FakeParallelOracle(), quiet=True)
    _same_run(ref, cut)


def test_both_cores_give_the_records_of_one(tiny_model, tiny_dataset, tmp_path):
    """The real oracle on two worker processes: the round's queries planned in the workers and the next round
    observed during the update give bit for bit the rows, log and model of planning and observing in turn."""
    from activegrasp.active import SimOracle

    cfg = ActiveConfig(objects=("can_01", "box_02"), rounds=3, queries_per_round=4, full_update_every=2, epochs=1, seed=3,
                       object_every=2, recipe="ensemble", map=MapConfig(n_starts=3, max_iter=5))
    for name, both in (("turns", False), ("both", True)):
        with SimOracle(cfg.setup, workers=2) as oracle:
            run_active(cfg, tiny_model[0], [str(tiny_dataset)], tmp_path / name, oracle, quiet=True, observe_ahead=both,
                       plan_in_workers=both)
    _same_run(tmp_path / "turns", tmp_path / "both")
