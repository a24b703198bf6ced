"""MAP inference, re-planning, the plan and evaluate commands, and real-cloud input."""

import json

import numpy as np
import pytest
import torch

from activegrasp.geometry.grasp import CONFIG_DIM
from activegrasp.models import GraspModel, load_model
from activegrasp.planning.map_inference import MapConfig, MapObjective, MapPlanner, optimise
from activegrasp.planning.model_planner import ModelPlanner, observation_key, plan_feasible
from activegrasp.types import Preshape
from conftest import last_json, objective_gradient_error
from conftest import run_cli as run

SIZE = np.array([0.08, 0.06, 0.18])


@pytest.fixture(scope="module")
def random_model():
    torch.manual_seed(1)
    m = GraspModel().eval()
    m.set_normalisation(torch.randn(100, 14) * 0.2, torch.rand(10, 3) * 0.2 + 0.05)
    obj = m.object_features((torch.rand(1, 32, 32, 32) > 0.9).float(), torch.tensor([SIZE.tolist()], dtype=torch.float32))
    return m, obj


@pytest.mark.parametrize("seed", range(4))
def test_plan_stays_in_bounds_and_never_loses_to_its_starts(random_model, seed):
    m, obj = random_model
    planner = MapPlanner(m, MapConfig(n_starts=4, max_iter=25))
    r = planner.plan(obj, SIZE, seed=seed)
    lo, hi = planner.bounds(SIZE)
    assert np.all(r.q >= lo) and np.all(r.q <= hi)
    assert r.value[0] >= r.start_value.max() - 1e-9
    assert np.all(r.value >= r.start_value - 1e-9)
    assert np.all(np.diff(r.value) <= 0)  # ranked best first
    np.testing.assert_allclose(r.value, r.terms["log_p_success"] + 0.5 * r.terms["log_prior"])


def test_starts_outside_the_bounds_are_clipped(random_model):
    m, obj = random_model
    planner = MapPlanner(m, MapConfig(n_starts=2, max_iter=10))
    lo, hi = planner.bounds(SIZE)
    r = optimise(planner.objective, obj, (lo, hi), np.stack([hi + 5.0, lo - 5.0]), max_iter=10)
    assert np.all(r.q >= lo) and np.all(r.q <= hi)


def test_the_optimiser_takes_any_objective(random_model):
    """A hand-written concave objective: the optimum is its known maximiser, clipped to the bounds."""
    from activegrasp.planning.map_inference import ObjectiveValue

    m, obj = random_model
    lo, hi = MapPlanner(m).bounds(SIZE)
    target = torch.from_numpy(np.clip(m.q_mean.double().numpy() + 10.0, lo, hi))

    def objective(q, _obj):
        d = -((q - target) ** 2).sum(-1)
        return ObjectiveValue(d, {"distance": -d})

    r = optimise(objective, obj, (lo, hi), np.stack([lo, hi, (lo + hi) / 2]), max_iter=100)
    np.testing.assert_allclose(r.q, np.broadcast_to(target.numpy(), r.q.shape), atol=1e-4)
    assert set(r.terms) == {"distance"} and np.all(r.terms["distance"] < 1e-6)


def test_objective_gradient_matches_finite_differences(random_model):
    m, obj = random_model
    objective = MapObjective(m, 0.5)
    rng = np.random.default_rng(0)
    for _ in range(3):
        x = m.q_mean.double().numpy() + rng.normal(size=CONFIG_DIM) * 0.1
        assert objective_gradient_error(objective, obj, x) < 1e-4


def test_plans_with_the_numpy_gradient_follow_autograds(random_model):
    """The same starts, a few iterations: the optimiser takes the same steps with either gradient."""
    m, obj = random_model
    cfg = MapConfig(n_starts=4, max_iter=5)
    fast = MapPlanner(m, cfg).plan(obj, SIZE, seed=0)
    slow = MapPlanner(m, cfg)
    slow.objective.numpy_gradient = False
    ref = slow.plan(obj, SIZE, seed=0)
    assert fast.n_evaluations == ref.n_evaluations
    np.testing.assert_allclose(fast.q, ref.q, atol=1e-6)


def test_the_planner_always_plans_with_the_current_weights(random_model):
    """Regression: the planner kept a float64 copy made once, so it planned with old weights after an
    update."""
    m0, obj = random_model
    m = GraspModel().eval()
    m.load_state_dict(m0.state_dict())
    planner = MapPlanner(m, MapConfig(n_starts=4, max_iter=20))
    before = planner.plan(obj, SIZE, seed=3)
    with torch.no_grad():  # an in-place update, as an optimiser step makes it
        for p in m.classifier.parameters():
            p.add_(0.5 * torch.randn_like(p))
    after = planner.plan(obj, SIZE, seed=3)
    fresh = MapPlanner(m, MapConfig(n_starts=4, max_iter=20)).plan(obj, SIZE, seed=3)
    assert not np.allclose(before.q, after.q)
    np.testing.assert_array_equal(after.q, fresh.q)
    m.load_state_dict(m0.state_dict())  # load_state_dict is an update too
    np.testing.assert_array_equal(planner.plan(obj, SIZE, seed=3).q, before.q)


def test_object_features_are_keyed_by_content_not_identity(random_model):
    """Regression: features were cached by ``id(obs)``, which CPython reuses for a new object after the
    old one is freed, so a new scene could get the previous scene's features."""
    from activegrasp.perception.observation import ObjectObservation

    m, _ = random_model
    planner = ModelPlanner(m, MapConfig(n_starts=2, max_iter=2))
    rng = np.random.default_rng(0)
    reused = 0
    last_id = None
    for _ in range(40):
        obs = ObjectObservation(np.eye(4), rng.uniform(0.05, 0.2, 3), rng.random((32, 32, 32)) > 0.95,
                                np.zeros((1, 3)), np.array([0, 0, 1.0]), 0.6, 0.005)
        reused += id(obs) == last_id
        last_id = id(obs)
        got = planner.object_features(obs)
        want = m.object_features(torch.from_numpy(obs.voxel.astype(np.float32))[None],
                                 torch.from_numpy(obs.size.astype(np.float32))[None])
        torch.testing.assert_close(got, want, rtol=0, atol=1e-5)
        del obs  # freed: the next observation may get its id
    assert reused > 0  # the loop did exercise id reuse
    a = ObjectObservation(np.eye(4), np.ones(3), np.zeros((32, 32, 32), bool), np.zeros((1, 3)), np.zeros(3), 0.0, 1.0)
    b = ObjectObservation(np.eye(4), np.ones(3) * 2, np.zeros((32, 32, 32), bool), np.zeros((1, 3)), np.zeros(3), 0.0, 1.0)
    assert observation_key(a) != observation_key(b)


def _fake_preshape(k):
    return Preshape(np.eye(4), np.zeros(16), np.zeros(14), "fake", "side", {"k": k})


def test_replanning_stops_at_the_first_feasible_plan():
    seen = []
    out = plan_feasible(lambda s: _fake_preshape(s), lambda p: "" if p.meta["k"] == 12 else (seen.append(p.meta["k"]) or "collides"), 10, 5)
    assert out.preshape is not None and out.preshape.meta["k"] == 12 and seen == [10, 11] and out.n_attempts == 3


def test_replanning_gives_up_after_five_attempts():
    out = plan_feasible(lambda s: _fake_preshape(s), lambda p: "preshape_collides_with_table", 0, 5)
    assert out.preshape is None and len(out.reasons) == 5


def test_plan_in_a_simulated_scene(tiny_model, tmp_path):
    path, _ = tiny_model
    planned = 0
    for obj in ("can_01", "box_02", "bottle_02"):
        r = last_json(run("plan", "--model", str(path), "--object", obj, "--scene-seed", "2", "--execute",
                          "--render", str(tmp_path / "g.png"), "--starts", "8", "--max-iter", "15", "--json"))
        if r["planning_failure"]:  # a tiny model may find nothing feasible: then it says so, after 5 plans
            assert len(r["rejected"]) == 5
            continue
        planned += 1
        for k in ("palm_position_world", "palm_quaternion_world_wxyz", "joints", "config", "p_success", "log_prior",
                  "objective", "grasp_type", "time_s", "outcome"):
            assert k in r
        assert len(r["joints"]) == 16 and len(r["config"]) == 14 and 0 <= r["p_success"] <= 1
        assert r["grasp_type"] in ("side", "overhead")
        assert abs(np.linalg.norm(r["palm_quaternion_world_wxyz"]) - 1) < 1e-9
        assert isinstance(r["outcome"]["label"], bool)
        assert r["picture"].startswith("skipped") or (tmp_path / "g.png").stat().st_size > 1000
        # the tiny model is an ensemble (train's default): what its members believe of the plan
        u = r["uncertainty"]
        assert r["model_kind"] == "ensemble" and r["n_members"] == len(u["p_success_members"]) == 5
        assert np.mean(u["p_success_members"]) == pytest.approx(r["p_success"], abs=1e-5)
        assert 0 <= u["bald"] <= np.log(2) and u["spread"] >= 0
        assert r["objective_terms"]["bald"] == pytest.approx(u["bald"], abs=1e-5)
    assert planned >= 1


@pytest.fixture(scope="module")
def sim_cloud(tmp_path_factory, registry):
    from activegrasp.sim.camera import DepthCamera
    from activegrasp.sim.scene import SimWorld

    w = SimWorld(registry.get("sugar_box"))
    w.settle(4)
    img = DepthCamera().capture(w, 0)
    d = tmp_path_factory.mktemp("clouds")
    np.save(d / "world.npy", img.points)
    cam = np.linalg.inv(img.world_T_camera)
    np.save(d / "camera.npy", img.points @ cam[:3, :3].T + cam[:3, 3])
    np.save(d / "camera_pose.npy", img.world_T_camera)
    return d


def test_plan_from_a_cloud_in_world_and_camera_frames(tiny_model, sim_cloud):
    path, _ = tiny_model
    a = last_json(run("plan", "--model", str(path), "--cloud", str(sim_cloud / "world.npy"), "--starts", "2", "--max-iter", "10", "--json"))
    b = last_json(run("plan", "--model", str(path), "--cloud", str(sim_cloud / "camera.npy"),
                      "--camera-pose", str(sim_cloud / "camera_pose.npy"), "--starts", "2", "--max-iter", "10", "--json"))
    np.testing.assert_allclose(a["object_size_m"], b["object_size_m"], atol=2e-3)


def test_perception_of_a_cloud_far_from_the_origin(sim_cloud):
    """Perception on its own: the same cloud 1.6 m away gives the same object, its frame moved by the shift.
    (The footprint's 4 mm cells are counted in the cloud's own coordinates, so the principal axis may turn by
    a few milliradians; the grid and the size are what the model sees.)"""
    from activegrasp.perception.observation import perceive

    pts = np.load(sim_cloud / "world.npy")
    shift = np.array([1.5, -0.7, -0.9])
    a, b = perceive(pts), perceive(pts + shift)
    np.testing.assert_allclose(b.world_T_object[:3, 3] - a.world_T_object[:3, 3], shift, atol=2e-3)
    np.testing.assert_allclose(b.world_T_object[:3, :3], a.world_T_object[:3, :3], atol=1e-2)
    np.testing.assert_allclose(b.size, a.size, atol=2e-3)
    assert np.mean(a.voxel != b.voxel) < 0.01 and b.voxel.sum() > 0
    np.testing.assert_allclose(b.table_offset - a.table_offset, b.table_normal @ shift, atol=1e-6)


def test_the_plan_of_a_translated_observation_is_translated_exactly(tiny_model, sim_cloud):
    """Planning is equivariant: the same observation with its frame moved 1.6 m plans the same configuration
    in the object frame, bit for bit, and a palm moved by exactly the shift, for every optimised start."""
    import dataclasses

    from activegrasp.perception.observation import perceive

    model, _ = load_model(tiny_model[0])
    a = perceive(np.load(sim_cloud / "world.npy"))
    shift = np.array([1.5, -0.7, -0.9])
    T = a.world_T_object.copy()
    T[:3, 3] += shift
    b = dataclasses.replace(a, world_T_object=T, table_offset=a.table_offset + float(a.table_normal @ shift))
    planner = ModelPlanner(model, MapConfig(n_starts=4, max_iter=10))
    pa, pb = planner.plan_one(a, 3), planner.plan_one(b, 3)
    for x, y in zip((pa, *pa.alternatives), (pb, *pb.alternatives), strict=True):
        np.testing.assert_array_equal(x.config, y.config)
        np.testing.assert_allclose(y.world_T_palm[:3, 3] - x.world_T_palm[:3, 3], shift, rtol=0, atol=1e-12)
        np.testing.assert_allclose(y.world_T_palm[:3, :3], x.world_T_palm[:3, :3], rtol=0, atol=1e-12)
        assert x.meta["objective"] == y.meta["objective"]


def test_plan_from_a_cloud_far_from_the_origin(tiny_model, sim_cloud, tmp_path):
    """End to end from a cloud file: a cloud 1.6 m from the origin plans a collision-free grasp near its object.
    (Where the plan lands is checked above on one observation; from two perceptions the optimiser, stopped at 10
    iterations, amplifies the frame's milliradians, so the two plans are not compared here.)"""
    path, _ = tiny_model
    shift = np.array([1.5, -0.7, -0.9])
    np.save(tmp_path / "far.npy", np.load(sim_cloud / "world.npy") + shift)  # table at z = -0.3
    b = last_json(run("plan", "--model", str(path), "--cloud", str(tmp_path / "far.npy"), "--starts", "4", "--max-iter", "10", "--json"))
    assert not b["planning_failure"], b
    centre = np.array(b["object_frame_world"])[:3, 3]
    assert np.linalg.norm(np.subtract(b["palm_position_world"], centre)) < 0.4  # a hand's reach of the object, not the origin


def test_cloud_file_formats_read_the_same_points(sim_cloud, tmp_path):
    import trimesh

    from activegrasp.perception.cloud_io import load_cloud

    pts = np.load(sim_cloud / "world.npy")[:500]
    trimesh.PointCloud(pts).export(tmp_path / "c.ply")
    header = "# .PCD v0.7\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH {n}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA {mode}\n"
    (tmp_path / "a.pcd").write_text(header.format(n=len(pts), mode="ascii") + "\n".join(" ".join(f"{v:.6f}" for v in p) for p in pts))
    (tmp_path / "b.pcd").write_bytes(header.format(n=len(pts), mode="binary").encode() + pts.astype("<f4").tobytes())
    for f in ("c.ply", "a.pcd", "b.pcd"):
        np.testing.assert_allclose(load_cloud(tmp_path / f), pts, atol=1e-5)


@pytest.mark.parametrize("kind, expect", [
    ("nan", "NaN"), ("shape", "(N, 3)"), ("no_table", "table"), ("no_object", "no object"), ("huge", "fits the hand"),
])
def test_bad_clouds_exit_2(kind, expect, tiny_model, tmp_path):
    path, _ = tiny_model
    rng = np.random.default_rng(0)
    table = np.column_stack([rng.uniform(-0.4, 0.4, (8000, 2)), np.full(8000, 0.6)])
    clouds = {
        "nan": np.full((100, 3), np.nan),
        "shape": np.zeros((100, 4)),
        "no_table": rng.uniform(-1, 1, (5000, 3)),
        "no_object": table,
        "huge": np.concatenate([table, np.column_stack([rng.uniform(-0.3, 0.3, (3000, 2)), np.full(3000, 0.7)])]),
    }
    np.save(tmp_path / "c.npy", clouds[kind])
    p = run("plan", "--model", str(path), "--cloud", str(tmp_path / "c.npy"), check=False)
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1 and expect in p.stderr, p.stderr


def test_plan_needs_one_scene_source_and_a_real_model(tiny_model, tmp_path):
    path, _ = tiny_model
    for args, expect in (([], "either --object"), (["--object", "mug", "--cloud", "x.npy"], "either --object")):
        p = run("plan", "--model", str(path), *args, check=False)
        assert p.returncode == 2 and expect in p.stderr
    fake = tmp_path / "fake.pt"
    fake.write_text("not a model")
    p = run("plan", "--model", str(fake), "--object", "mug", check=False)
    assert p.returncode == 2 and "not an activegrasp model" in p.stderr


def test_evaluate_compares_planners_on_identical_scenes(tiny_model, tmp_path):
    path, _ = tiny_model
    h = last_json(run("evaluate", "--planner", "heuristic", "--objects", "can_01,lego", "--poses-per-object", "2",
                      "--out", str(tmp_path / "h.json"), "--json"))
    m = last_json(run("evaluate", "--model", str(path), "--objects", "can_01,lego", "--poses-per-object", "2",
                      "--starts", "2", "--max-iter", "10", "--out", str(tmp_path / "m.json"), "--json"))
    for r in (h, m):
        o = r["overall"]
        assert o["n"] == 4 and 0 <= o["ci95"][0] <= o["ci95"][1] <= 1
        assert set(r["objects"]) == {"can_01", "lego"} and {"side", "overhead", "planning_failures"} <= set(o)
        assert {"p50", "p90"} <= set(r["plan_time_s"])
    hs = json.loads((tmp_path / "h.json").read_text())["scenes"]
    ms = json.loads((tmp_path / "m.json").read_text())["scenes"]
    assert [s["scene_seed"] for s in hs] == [s["scene_seed"] for s in ms]
    for r, scenes in ((h, hs), (m, ms)):  # the summary is the per-scene records' counts
        o = r["overall"]
        assert o["successes"] == sum(s["success"] for s in scenes)
        assert o["planning_failures"] == sum(s["planning_failure"] for s in scenes)
        assert o["side"]["n"] + o["overhead"]["n"] == sum(s["grasp_type"] != "" for s in scenes)
        for name, b in r["objects"].items():
            mine = [s for s in scenes if s["object"] == name]
            assert (b["n"], b["successes"]) == (len(mine), sum(s["success"] for s in mine))
        # over objects: an interval that resamples the 2 objects, the effective attempts at most the attempts
        assert o["n_objects"] == 2 and 0 <= o["ci95_objects"][0] <= o["success_rate"] <= o["ci95_objects"][1] <= 1
        assert 0 < o["effective_n"] <= o["n"]
        assert r["provenance"]["package_version"] and len(r["provenance"]["git_commit"] or "x" * 40) == 40
        # the field's other tests label the same trials: never a success our lift test does not give
        for t in ("six_direction", "shake"):
            assert o[f"success_{t}"]["successes"] == sum(s[t] for s in scenes) <= o["successes"]
            assert all(s["success"] or not s[t] for s in scenes)
        assert all(s["push_failed"] == "" for s in scenes if s["six_direction"])
    assert m["overall"]["mean_predicted_success"] is not None


def test_loaded_model_plans_deterministically(tiny_model):
    path, _ = tiny_model
    m, _ = load_model(path)
    obj = m.object_features(torch.zeros(1, 32, 32, 32), torch.tensor([SIZE.tolist()], dtype=torch.float32))
    a = MapPlanner(m, MapConfig(n_starts=3, max_iter=10)).plan(obj, SIZE, seed=5)
    b = MapPlanner(m, MapConfig(n_starts=3, max_iter=10)).plan(obj, SIZE, seed=5)
    assert np.array_equal(a.q, b.q)


def test_replanning_tries_the_other_optimised_starts_first():
    def propose(s):
        best = _fake_preshape(100 * s)
        best.alternatives = [_fake_preshape(100 * s + 1), _fake_preshape(100 * s + 2)]
        return best

    out = plan_feasible(propose, lambda p: "" if p.meta["k"] == 2 else "collides", 0, 5)
    assert out.preshape.meta["k"] == 2 and out.n_attempts == 1


def test_model_planner_ranks_its_alternatives(tiny_model, registry):
    from activegrasp.perception import perceive
    from activegrasp.planning.model_planner import ModelPlanner
    from activegrasp.sim.camera import DepthCamera
    from activegrasp.sim.scene import SimWorld

    m, _ = load_model(tiny_model[0])
    w = SimWorld(registry.get("box_02"))
    w.settle(0)
    img = DepthCamera().capture(w, 0)
    obs = perceive(img.points, img.world_T_camera[:3, 3])
    p = ModelPlanner(m, MapConfig(n_starts=4, max_iter=10)).plan_one(obs, seed=0)
    objs = [p.meta["objective"]] + [a.meta["objective"] for a in p.alternatives]
    assert len(objs) == 4 and objs == sorted(objs, reverse=True)


def test_evaluation_records_repeat_exactly_for_any_worker_count(tiny_model, tmp_path):
    """Regression: the same evaluation gave 46, 49 and 50 of 80 with 1 and 2 workers (features cached
    by a reused id, thread-count dependent float reductions). Now every record repeats exactly."""
    from activegrasp.evaluation.evaluate import EvalConfig, evaluate

    cfg = EvalConfig(objects=("can_01", "mug"), poses_per_object=3, planner="model", model_path=str(tiny_model[0]),
                     map=MapConfig(n_starts=4, max_iter=15))
    scenes = []
    for w in (1, 2, 1):
        evaluate(cfg, out=tmp_path / f"w{w}.json", workers=w, quiet=True)
        recs = json.loads((tmp_path / f"w{w}.json").read_text())["scenes"]
        scenes.append([{k: v for k, v in r.items() if k != "plan_time_s"} for r in recs])
    assert scenes[0] == scenes[1] == scenes[2]
    assert any(not r["planning_failure"] for r in scenes[0])


def test_heads_bound_to_one_object_equal_the_full_heads(random_model):
    """The planner's object-only precomputation (classifier object branch, prior mixture) changes no value."""
    from activegrasp.planning.map_inference import Float64Heads

    m, obj = random_model
    m64 = Float64Heads(m).get()
    obj64 = obj.double()
    q = torch.from_numpy(np.random.default_rng(0).normal(size=(32, 14))) * m64.q_std + m64.q_mean
    h = m64.at_object(obj64)
    torch.testing.assert_close(h.log_p_success(q), m64.log_p_success(q, obj64), rtol=0, atol=1e-12)
    torch.testing.assert_close(h.log_prior(q), m64.log_prior(q, obj64), rtol=0, atol=1e-10)
    with pytest.raises(ValueError, match="one object input"):
        m64.at_object(obj64.expand(2, -1))


def test_prior_starts_are_drawn_on_the_cpu_for_every_device(random_model):
    """A CPU generator seeds the prior samples whatever the model's device: the same seed, the same starts."""
    m, obj = random_model
    planner = MapPlanner(m, MapConfig(n_starts=8))
    a, b = planner.prior_starts(obj, 8, 3), planner.prior_starts(obj, 8, 3)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, planner.prior_starts(obj, 8, 4))
    if torch.cuda.is_available():  # on a GPU machine: the same starts up to float tolerance
        import copy

        mc = copy.deepcopy(m).to("cuda")
        np.testing.assert_allclose(MapPlanner(mc, MapConfig(n_starts=8)).prior_starts(obj.cuda(), 8, 3), a, atol=1e-5)


def test_the_evaluation_summary_counts_planning_failures():
    """A scene whose plan failed (every attempt collided) is a failure, counted per object and overall, and left
    out of the executed grasps' observed success and calibration."""
    from activegrasp.evaluation.evaluate import summarise

    def rec(obj, success, failed, p):
        return {"object": obj, "success": success, "planning_failure": failed, "grasp_type": "" if failed else "side",
                "fault": "", "p_success": p, "plan_time_s": 0.1, "config": None if failed else [0.0] * 14, "bald": None}

    records = [rec("a", True, False, 0.9), rec("a", False, True, None), rec("b", False, False, 0.4), rec("b", False, True, None),
               rec("b", True, False, 0.8)]
    s = summarise(records)
    o = s["overall"]
    assert o["planning_failures"] == 2 and o["n"] == 5 and o["successes"] == 2
    assert s["objects"]["a"]["planning_failures"] == 1 and s["objects"]["b"]["planning_failures"] == 1
    assert o["observed_success_executed"] == pytest.approx(2 / 3)  # the 3 executed grasps
    assert o["planned_calibration"]["n"] == 3 and o["side"]["n"] == 3


def test_an_evaluation_whose_plans_all_collide_reports_planning_failures(tiny_model, tmp_path):
    """A palm box 1 mm past the object's half extents puts every candidate into the object: every plan fails."""
    r = last_json(run("evaluate", "--model", str(tiny_model[0]), "--objects", "can_01", "--poses-per-object", "2",
                      "--starts", "2", "--max-iter", "5", "--max-replans", "2", "--position-margin", "0.001",
                      "--out", str(tmp_path / "f.json"), "--json"))
    scenes = json.loads((tmp_path / "f.json").read_text())["scenes"]
    assert sum(s["planning_failure"] for s in scenes) >= 1
    assert r["overall"]["planning_failures"] == sum(s["planning_failure"] for s in scenes)
    assert all(not s["success"] and s["n_attempts"] == 2 for s in scenes if s["planning_failure"])


def test_pinned_model_outcome_does_not_drift(tmp_path):
    """A model-planned grasp executed in the simulator, pinned like the heuristic's outcomes: a seeded untrained
    network (no training, so no BLAS-dependent fit) with a fixed standardisation plans on three scenes; the
    planned configurations, labels and lift heights are pinned (tests/data/pinned_model_outcome.json). Its prior is
    centred on the pinned heuristic grasps, so its plans are grasps of the object, not of the air."""
    import os
    from pathlib import Path

    import numpy as np
    import torch

    from activegrasp.models import GraspModel, save_model
    from activegrasp.plan import plan_grasp
    from activegrasp.planning.config import MapConfig

    torch.manual_seed(5)
    m = GraspModel(1).eval()
    rng = np.random.default_rng(0)
    heuristic = json.loads((Path(__file__).parent / "data" / "pinned_heuristic.json").read_text())["config"]  # real grasps
    q = np.asarray(heuristic, dtype=np.float32)
    m.set_normalisation(torch.from_numpy(q), torch.from_numpy(rng.uniform(0.05, 0.2, (20, 3))).float())
    path = tmp_path / "seeded.pt"
    save_model(path, m, {"prior_data": "success"}, [], {})
    got = {"config": [], "label": [], "lift_height": [], "feasible": []}
    for name, s in (("pringles_can", 0), ("sugar_box", 1), ("mug", 2)):
        r = plan_grasp(str(path), object_name=name, scene_seed=s, execute=True, map_config=MapConfig(n_starts=4, max_iter=10))
        got["config"].append(np.round(np.asarray(r["config"], dtype=float), 4).tolist() if r.get("config") is not None else None)
        o = r.get("outcome", {})
        got["label"].append(int(bool(o.get("label", False))))
        got["feasible"].append(int(not r["planning_failure"]))
        got["lift_height"].append(round(float(o.get("lift_height", 0.0)), 3))
    pinned_file = Path(__file__).parent / "data" / "pinned_model_outcome.json"
    if os.environ.get("ACTIVEGRASP_REPIN"):
        pinned_file.write_text(json.dumps(got, indent=1))
    pinned = json.loads(pinned_file.read_text())
    assert got["label"] == pinned["label"] and got["feasible"] == pinned["feasible"]
    for a, b in zip(got["config"], pinned["config"], strict=True):
        assert (a is None) == (b is None) and (a is None or np.allclose(a, b, atol=2e-4)), "the model's plans drifted"
    # configurations: the same to 4 digits here (AMD EPYC) as pinned (Intel) and under ATEN_CPU_CAPABILITY=default|avx2,
    # OPENBLAS_CORETYPE=Sandybridge|Prescott; lift heights 1e-3 apart with Sandybridge's kernels (contact simulation)
    from test_collect import LIFT_ATOL

    assert np.allclose(got["lift_height"], pinned["lift_height"], atol=LIFT_ATOL), "the model's trials drifted"
