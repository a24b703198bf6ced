"""The paper's robot from MuJoCo Menagerie's models (sim/robot.py): the Allegro hand on the iiwa 14's flange. Needs
the models of ../shared/robots (skipped without them; nothing is downloaded): the hand from its file agrees with the
built-in hand's kinematics, the arm's IK reaches the heuristic's palm poses and comes back through FK, and bad or
missing model files are one-line errors."""

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from activegrasp.errors import InputError
from activegrasp.sim.robot import FLIP_ELBOW

ROOT = Path(__file__).resolve().parents[1]
ROBOTS_DIR = ROOT.parent / "shared" / "robots"
needs_models = pytest.mark.skipif(not (ROBOTS_DIR / "wonik_allegro" / "right_hand.xml").is_file(),
                                  reason="no robot models in ../shared/robots")


@pytest.fixture(autouse=True)
def _no_menagerie_root(monkeypatch):
    monkeypatch.delenv("MENAGERIE_ROOT", raising=False)


@pytest.fixture(scope="module")
def kin():
    from activegrasp.sim.robot import RobotKinematics

    if not (ROBOTS_DIR / "wonik_allegro" / "right_hand.xml").is_file():
        pytest.skip("no robot models in ../shared/robots")
    return RobotKinematics(robots_dir=str(ROBOTS_DIR), download=False)


@needs_models
def test_the_hand_from_its_file_agrees_with_the_builtin_hand_where_it_should(kin):
    """Kinematics: the fingertips (far end of each tip capsule, palm frame) within 1 mm at joint vectors across the
    limits. Where they differ: the built-in hand's masses are ManiSkill's per-link values; the file's come from
    its geoms' default density."""
    import mujoco

    from activegrasp.hand_spec import JOINT_LOWER, JOINT_UPPER, JOINTS, PALM_MASS, fingertip_points
    from activegrasp.sim.robot import HAND_PREFIX

    m, d = kin.model, kin.data
    rng = np.random.default_rng(3)
    for q16 in [np.clip(np.zeros(16), JOINT_LOWER, JOINT_UPPER), JOINT_LOWER, JOINT_UPPER,
                *rng.uniform(JOINT_LOWER, JOINT_UPPER, size=(3, 16))]:
        kin.set(kin.nominal, q16)
        R, t = d.site_xmat[kin.palm_site].reshape(3, 3), d.site_xpos[kin.palm_site]
        tips = []
        for b in kin.tip_bodies:
            g = next(i for i in range(m.ngeom) if m.geom_bodyid[i] == b and m.geom_type[i] == mujoco.mjtGeom.mjGEOM_CAPSULE
                     and m.geom_contype[i])
            far = d.geom_xpos[g] + d.geom_xmat[g].reshape(3, 3)[:, 2] * m.geom_size[g][1]
            tips.append(R.T @ (far - t))
        assert np.abs(np.array(tips) - fingertip_points(q16)).max() < 1e-3
    hand_mass = sum(m.body_mass[i] for i in range(m.nbody) if m.body(i).name.startswith(HAND_PREFIX))
    builtin = PALM_MASS + sum(j.mass for j in JOINTS)
    assert 0.55 < hand_mass < 0.75 and 0.9 < builtin < 1.1  # they differ: 0.64 kg from the file, 0.99 kg built in


@needs_models
def test_ik_reaches_the_heuristics_palm_poses_and_fk_brings_them_back(kin):
    """Palm pose -> arm joints -> palm pose within 1 mm and 0.01 rad, over side and overhead grasps the heuristic
    planned in the checked-in evaluations; most of them are within the arm's reach from its base."""
    scenes = json.loads((ROOT / "benchmarks/results/decisive_default/eval/builtin/heuristic.json").read_text())["scenes"]
    poses = {t: [np.array(s["world_T_palm"]) for s in scenes if s["grasp_type"] == t and not s["planning_failure"]][:4]
             for t in ("side", "overhead")}
    reached = 0
    for family, Ts in poses.items():
        assert Ts, family
        for T in Ts:
            r = kin.solve(T, restarts=4)
            if not r.converged:
                continue
            reached += 1
            assert np.all(r.q >= kin.arm_lower - 1e-9) and np.all(r.q <= kin.arm_upper + 1e-9)
            back = kin.palm_pose(r.q)
            assert np.linalg.norm(back[:3, 3] - T[:3, 3]) < 1e-3
            cos = (np.trace(back[:3, :3].T @ T[:3, :3]) - 1) / 2
            assert np.arccos(np.clip(cos, -1, 1)) < 0.01
    assert reached >= 6


@needs_models
def test_ik_runs_mink_only_from_the_nominal_starts_after_every_dls_start_failed(kin, monkeypatch):
    """An unreachable pose (2 m above the base) costs DLS from all 2 + restarts starts and mink from the first two:
    the nominal pose and its elbow flip; a reachable one never calls mink (benchmarks/robot_reach.py --mink-starts
    measures what that costs in reach)."""
    calls = []
    real = kin.mink_ik
    monkeypatch.setattr(kin, "mink_ik", lambda T, q0, *a: calls.append(np.array(q0)) or real(T, q0, *a))
    far = np.eye(4)
    far[:3, 3] = np.array(kin.robot.base_pos) + [0.0, 0.0, 2.0]
    r = kin.solve(far, restarts=3)
    assert not r.converged and r.position_error > 0.5
    assert len(calls) == 2
    np.testing.assert_array_equal(calls[0], kin.nominal)
    np.testing.assert_array_equal(calls[1], kin.nominal * FLIP_ELBOW)
    calls.clear()
    assert kin.solve(kin.palm_pose(kin.nominal)).converged and not calls
    assert not kin.solve(far, restarts=3, mink_starts=0).converged and not calls


def _layout(tmp_path: Path) -> Path:
    """A copy of Menagerie's layout to spoil: the XML files copied, their assets linked."""
    out = tmp_path / "robots"
    for folder in ("wonik_allegro", "kuka_iiwa_14"):
        (out / folder).mkdir(parents=True)
        for f in (ROBOTS_DIR / folder).glob("*.xml"):
            shutil.copy(f, out / folder / f.name)
        (out / folder / "assets").symlink_to(ROBOTS_DIR / folder / "assets")
    return out


BAD_MODELS = [
    (lambda d: shutil.rmtree(d / "kuka_iiwa_14"), "holds no kuka_iiwa_14/iiwa14.xml"),
    (lambda d: (d / "kuka_iiwa_14" / "iiwa14.xml").write_text("<mujoco><worldbody><body>"), "is not a model MuJoCo compiles"),
    (lambda d: (d / "wonik_allegro" / "right_hand.xml").write_text(
        (d / "wonik_allegro" / "right_hand.xml").read_text().replace('"thj3"', '"thumb_last"')), "has no joint 'thj3'"),
    (lambda d: (d / "kuka_iiwa_14" / "iiwa14.xml").write_text(
        (d / "kuka_iiwa_14" / "iiwa14.xml").read_text().replace('name="attachment_site"', 'name="flange"')),
     "has no site 'attachment_site'"),
]
BAD_IDS = ["no-arm-folder", "arm-does-not-compile", "hand-lacks-a-joint", "flange-without-site"]


@needs_models
@pytest.mark.parametrize("spoil, says", BAD_MODELS, ids=BAD_IDS)
def test_bad_robot_models_are_one_line_errors(tmp_path, spoil, says):
    from activegrasp.sim.robot import robot_spec

    d = _layout(tmp_path)
    spoil(d)
    with pytest.raises(InputError) as e:
        robot_spec(robots_dir=d, download=False)
    assert says in str(e.value) and "\n" not in str(e.value)


def test_no_models_folder_says_what_to_install(tmp_path):
    from activegrasp.sim.robot import robot_spec

    with pytest.raises(InputError) as e:
        robot_spec(robots_dir=tmp_path / "absent", download=False)
    assert "pip install mujoco-menagerie" in str(e.value) and "--robots-dir" in str(e.value)
    with pytest.raises(InputError) as e:
        robot_spec(download=False)
    assert "no robot models folder" in str(e.value)
    with pytest.raises(InputError) as e:
        robot_spec("shadow-ur5", robots_dir=tmp_path, download=False)
    assert "allegro-iiwa14" in str(e.value)


@pytest.fixture(scope="module")
def robot_scene():
    from activegrasp.sim.catalogue import ObjectRegistry
    from activegrasp.sim.robot_scene import RobotWorld

    if not (ROBOTS_DIR / "wonik_allegro" / "right_hand.xml").is_file():
        pytest.skip("no robot models in ../shared/robots")
    world = RobotWorld(ObjectRegistry.default(None).get("mug"), robots_dir=ROBOTS_DIR, download=False)
    return world, world.settle(0)


def _palm_down(p, fingers=(0.0, -1.0, 0.0)):
    """Palm normal (+x) straight down, the fingers (+z) along ``fingers``."""
    z, x = np.array(fingers), np.array([0.0, 0.0, -1.0])
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, np.cross(z, x), z])
    T[:3, 3] = p
    return T


@needs_models
def test_the_robot_world_settles_an_object_and_parks_the_arm_clear_of_it(robot_scene):
    world, scene = robot_scene
    assert scene.settled and abs(scene.world_T_object[2, 3] - world.config.table_height) < 0.05
    world.restore(scene)
    from activegrasp.sim.robot_scene import _robot_hits

    assert _robot_hits(world, 0.0) == []  # parked: nothing touched
    assert world.hand_geom_mask.any() and world.arm_geom_mask.any() and not (world.hand_geom_mask & world.arm_geom_mask).any()


@needs_models
def test_a_reachable_grasp_has_an_arm_path_and_an_unreachable_or_colliding_one_its_reason(robot_scene):
    from activegrasp.sim.robot_scene import plan_arm

    world, scene = robot_scene
    obj = scene.world_T_object[:3, 3]
    world.restore(scene)
    above = _palm_down(obj + [0.0, 0.0, 0.2])
    before = world.data.qpos.copy()
    plan = plan_arm(world, above, np.zeros(16))
    assert np.array_equal(world.data.qpos, before)  # the scene is left as it was
    assert plan.feasible and len(plan.path) == 6
    assert np.linalg.norm(world.kin.palm_pose(plan.path[-1])[:3, 3] - above[:3, 3]) < 1e-3
    world.restore(scene)
    far = plan_arm(world, _palm_down(obj + [1.5, 0.0, 0.2]), np.zeros(16))
    assert far.reason == "unreachable_approach" and not far.feasible
    world.restore(scene)
    low = plan_arm(world, _palm_down([obj[0] + 0.2, obj[1], world.config.table_height + 0.01]), np.zeros(16))
    assert not low.feasible and "collides_with_table" in low.reason  # the arm's links or the hand hit the table


@needs_models
def test_the_trial_on_the_arm_moves_along_the_approach_closes_lifts_and_records_the_arm(robot_scene):
    from activegrasp.sim.arm_trial import ArmTrial

    world, scene = robot_scene
    trial = ArmTrial(world)
    obj = scene.world_T_object[:3, 3]
    above = _palm_down(obj + [0.0, 0.0, 0.2])
    palm = {}
    out = trial.run(scene, above, np.zeros(16), on_moment=lambda name, w: palm.setdefault(name, w.data.site_xpos[w.palm_site].copy()))
    assert out.feasible and out.extras["reachable"] and len(out.extras["arm_joints"]) == 7 and not out.fault
    assert not out.label  # 20 cm above the mug's base the fingers close on air: lifted, never a success
    assert np.linalg.norm(palm["preshape"] - above[:3, 3]) < 0.01  # the arm tracked the approach to the preshape
    assert abs(palm["lifted"][2] - palm["closed"][2] - 0.15) < 0.02  # and lifted the palm 0.15 m
    far = trial.run(scene, _palm_down(obj + [1.5, 0.0, 0.2]), np.zeros(16))
    assert not far.feasible and not far.label and far.infeasible_reason == "unreachable_approach"
    assert far.extras["reachable"] is False and far.extras["arm_joints"] == []


@needs_models
def test_the_arm_shakes_the_lifted_palm_sideways_and_the_second_labels_leave_the_trial_as_it_was():
    """The shake on the arm: its joints from IK at the shake's two extremes drive the palm back and forth along x
    (the arm's position control follows most of the 2 cm), a firm pinch of a 120 g box holds under it and the six
    pushes, and the extra tests change neither our label nor any measured quantity of the trial."""
    from activegrasp.geometry.transforms import make_transform
    from activegrasp.sim.arm_trial import ArmTrial
    from activegrasp.sim.objects import ObjectSpec, box_parts
    from activegrasp.sim.robot_scene import RobotWorld
    from activegrasp.sim.trial import SHAKE_AMPLITUDE, TrialConfig

    box = ObjectSpec("pinch_box", "train", "box", box_parts(0.04, 0.04, 0.06), 0.12, 0.7)
    world = RobotWorld(box, robots_dir=ROBOTS_DIR, download=False)
    scene = world.settle(0, xy_yaw=np.zeros(3))
    p = scene.world_T_object[:3, 3]
    T = make_transform(np.column_stack([[0, 0, -1], [1, 0, 0], [0, -1, 0]]), np.array([p[0], p[1] - 0.0375, 0.76]))
    j = np.zeros(16)
    j[[1, 5, 9]], j[12], j[13] = 1.3, 1.396, 1.0  # the fingertips on one side, the thumb on the other
    palm = []

    class Watched(ArmTrial):  # records the palm at every shake command
        def _lifter(self, rise):
            lift_to, sideways = super()._lifter(rise)

            def watched(dx):
                palm.append(self.world.data.site_xpos[self.world.palm_site].copy())
                sideways(dx)
            return lift_to, watched

    shaken = Watched(world, TrialConfig(hold_test="shake")).run(scene, T, j)
    assert shaken.feasible and not shaken.fault and shaken.label
    assert 1.0 * SHAKE_AMPLITUDE < np.ptp(np.array(palm)[:, 0]) < 2.2 * SHAKE_AMPLITUDE  # most of the 2 x 2 cm
    base = ArmTrial(world).run(scene, T, j)
    tested = ArmTrial(world, TrialConfig(extra_tests=("six_direction", "shake"))).run(scene, T, j)
    assert base.label and tested.extras["shake"] and tested.extras["six_direction"]
    a, b = base.as_dict(), tested.as_dict()
    for k in ("physics_time", "wall_time"):
        a.pop(k), b.pop(k)
    assert a == b and all(tested.extras[k] == v for k, v in base.extras.items())  # the same trial, the arm's records


@needs_models
def test_a_grasp_planned_in_the_arms_joints_is_checked_from_them_and_run_on_the_path_its_check_found(robot_scene,
                                                                                                      monkeypatch):
    """The arm's planned joints seed the approach's IK (the path ends on their branch of the arm, not the nominal
    pose's), and a trial after its check plans nothing again."""
    import activegrasp.sim.arm_trial as arm_trial
    from activegrasp.sim.arm_trial import ArmTrial
    from activegrasp.sim.robot_scene import plan_arm

    world, scene = robot_scene
    world.restore(scene)
    above = _palm_down(scene.world_T_object[:3, 3] + [0.0, 0.0, 0.2])
    nominal = plan_arm(world, above, np.zeros(16)).path[-1]
    kin = world.kin
    tries = [kin.dls(above, np.random.default_rng(i).uniform(kin.arm_lower, kin.arm_upper)) for i in range(8)]
    other = next(r for r in tries if r.converged and np.abs(r.q - nominal).max() > 1.0)  # another branch reaches it
    seeded = plan_arm(world, above, np.zeros(16), arm_seed=other.q)
    assert seeded.feasible and np.abs(seeded.path[-1] - other.q).max() < 0.05
    plans = []
    monkeypatch.setattr(arm_trial, "plan_arm", lambda *a: plans.append(a) or plan_arm(*a))
    trial = ArmTrial(world)
    world.restore(scene)
    assert trial.check_collision(above, np.zeros(16), arm_seed=other.q) == ""
    out = trial.run(scene, above, np.zeros(16))
    assert len(plans) == 1 and out.feasible
    np.testing.assert_allclose(out.extras["arm_joints"], seeded.path[-1])
    trial.run(scene, _palm_down(scene.world_T_object[:3, 3] + [0.0, 0.02, 0.2]), np.zeros(16))
    assert len(plans) == 2  # another grasp: planned


COMMANDS = {
    "collect": ["collect", "--objects", "mug", "--scenes-per-object", "1", "--grasps-per-scene", "1", "--out", "OUT/d.h5"],
    "evaluate": ["evaluate", "--planner", "heuristic", "--objects", "mug", "--poses-per-object", "1", "--out", "OUT/e.json"],
    "experiment": ["experiment", "--scale", "tiny", "--out", "OUT/x"],
    "render": ["render", "--object", "mug", "--grasps", "1", "--out", "OUT/pics"],
}


@needs_models
@pytest.mark.parametrize("command", list(COMMANDS))
@pytest.mark.parametrize("spoil, says", [*BAD_MODELS, (lambda d: shutil.rmtree(d), "is not a folder"),
                                         (None, "is not a robot here")], ids=[*BAD_IDS, "no-robots-dir", "unknown-robot"])
def test_the_commands_refuse_bad_robots_in_one_line_and_write_nothing(tmp_path, command, spoil, says):
    from conftest import cli_in_process

    d = _layout(tmp_path)
    if spoil is not None:
        spoil(d)
    out = tmp_path / "out"
    out.mkdir()
    argv = [a.replace("OUT", str(out)) for a in COMMANDS[command]]
    r = cli_in_process([*argv, "--robot", "allegro-iiwa14" if spoil else "shadow-ur5", "--robots-dir", d])
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and r.escaped is None and len(lines) == 1 and says in lines[0], r.stderr
    assert list(out.iterdir()) == []


@needs_models
def test_the_robot_world_settles_the_floating_worlds_scenes_bit_for_bit():
    """The same scene seeds are the same scenes in both worlds (the robot parks out of the camera's view, which sees
    the table and the object only): robot - floating comparisons are paired exactly."""
    from activegrasp.pipeline.scene import SceneRunner, SceneSetup, scene_jobs

    floating = SceneRunner(SceneSetup())
    robot = SceneRunner(SceneSetup(robot="allegro-iiwa14", robots_dir=str(ROBOTS_DIR)))
    for job in scene_jobs(("mug", "lego"), 2, 0):
        a, b = floating.observe(job), robot.observe(job)
        assert np.array_equal(a.settled.qpos[a.world.object_qpos_adr:a.world.object_qpos_adr + 7],
                              b.settled.qpos[b.world.object_qpos_adr:b.world.object_qpos_adr + 7])
        assert np.array_equal(a.obs.voxel, b.obs.voxel) and np.array_equal(a.obs.world_T_object, b.obs.world_T_object)
        assert type(b.trial).__name__ == "ArmTrial"


@needs_models
def test_robot_world_records_name_the_robot_and_its_models_and_refuse_the_floating_world(tmp_path):
    import h5py

    from activegrasp.collect import CollectConfig, collect
    from activegrasp.errors import ActiveGraspError

    cfg = CollectConfig(objects=("mug",), scenes_per_object=1, grasps_per_scene=2, robot="allegro-iiwa14",
                        robots_dir=str(ROBOTS_DIR))
    out = tmp_path / "d.h5"
    s = collect(cfg, out, quiet=True)
    assert s["n_grasps"] == 2
    with h5py.File(out) as f:
        stored = json.loads(f.attrs["config"])
        g = f["grasps"]
        reasons = [r.decode() for r in g["infeasible_reason"][:]]
        reachable, arm_q, arm_contacts = g["reachable"][:], g["arm_joints"][:], [c.decode() for c in g["arm_contacts"][:]]
    # every trial says whether the arm could execute it; a reachable one stores the 7 joints it stood at
    assert set(reachable.tolist()) <= {0, 1} and arm_q.shape == (2, 7)
    for ok, q, why in zip(reachable, arm_q, reasons, strict=True):
        assert (not ok) or (np.isfinite(q).all() and not why.startswith("unreachable"))
        assert ok or why != ""
    assert all(c == "" or c.startswith("arm_") for c in arm_contacts)
    assert stored["robot"] == "allegro-iiwa14" and "robots_dir" not in stored
    assert [m.split("@")[0] for m in stored["robot_models"]] == ["kuka_iiwa_14", "wonik_allegro"]
    assert all(r == "" or r.startswith(("unreachable_", "preshape_", "approach_")) for r in reasons)
    # the floating world's config keeps no robot keys (its stores and records as before) ...
    assert "robot" not in CollectConfig(objects=("mug",), scenes_per_object=1, grasps_per_scene=2).to_json()
    # ... and a robot-world store is not resumed by the floating world
    with pytest.raises(ActiveGraspError, match="robot"):
        collect(CollectConfig(objects=("mug",), scenes_per_object=2, grasps_per_scene=2), out, quiet=True)


@needs_models
def test_the_robot_worlds_evaluations_push_and_shake():
    from activegrasp.errors import ParameterError
    from activegrasp.evaluation.evaluate import EvalConfig

    kw = {"objects": ("mug",), "poses_per_object": 1, "planner": "heuristic", "robot": "allegro-iiwa14",
          "robots_dir": str(ROBOTS_DIR)}
    assert EvalConfig(**kw).tests == ("six_direction", "shake") == EvalConfig(**kw).setup.trial.extra_tests
    assert EvalConfig(**{**kw, "robot": None}).tests == ("six_direction", "shake")
    assert EvalConfig(**kw, extra_tests=("shake",)).setup.trial.extra_tests == ("shake",)
    with pytest.raises(ParameterError, match="wobble"):
        EvalConfig(**kw, extra_tests=("wobble",))


@needs_models
def test_a_merge_refuses_robot_world_parts_beside_floating_ones(tmp_path):
    from activegrasp.experiment.config import (
        EXPERIMENT_FORMAT,
        EXPERIMENT_FORMAT_VERSION,
        ExperimentConfig,
    )
    from activegrasp.experiment.merge import MERGED_PART, merge_parts
    from activegrasp.provenance import provenance

    def folder(name, cfg):
        f = tmp_path / name
        f.mkdir()
        meta = {"format": EXPERIMENT_FORMAT, "format_version": EXPERIMENT_FORMAT_VERSION, "config": cfg,
                "provenance": provenance(), "parts": [{"part": "seed-0", "finished": True, "covers": ["seed-0"]}]}
        (f / "experiment.json").write_text(json.dumps(meta))
        return f

    floating = folder("floating", {**ExperimentConfig(scale="tiny", seeds=2).resolved(), "part": MERGED_PART})
    robot = folder("robot", {**ExperimentConfig(scale="tiny", robot="allegro-iiwa14", robots_dir=str(ROBOTS_DIR),
                                                part="seed-1", seeds=2).resolved()})
    with pytest.raises(InputError, match=r"differs in: robot, robot_models\)"):
        merge_parts([floating, robot], tmp_path / "merged", allow_dirty=True)
    assert not (tmp_path / "merged").exists()


@needs_models
def test_the_files_hand_on_the_floating_wrist_holds_its_pose_and_runs_the_floating_trial():
    """sim/file_hand_world.py: Menagerie's hand without the arm, to tell what the hand's file changes from what
    the arm changes (benchmarks/arm_vs_floating.py)."""
    import mujoco

    from activegrasp.sim.catalogue import ObjectRegistry
    from activegrasp.sim.file_hand_world import FileHandTrial, FileHandWorld

    world = FileHandWorld(ObjectRegistry.default(None).get("mug"), robots_dir=ROBOTS_DIR, download=False)
    scene = world.settle(0)
    world.restore(scene)
    m, d = world.model, world.data
    start = d.xpos[world.palm_body].copy()
    mujoco.mj_step(m, d, 250)
    assert np.linalg.norm(d.xpos[world.palm_body] - start) < 1e-4  # welded where the mocap body holds it
    obj = scene.world_T_object[:3, 3]
    out = FileHandTrial(world).run(scene, _palm_down(obj + [0.0, 0.0, 0.2]), np.zeros(16))
    assert out.feasible and not out.label and not out.fault


@needs_models
def test_the_joint_space_configuration_map_has_the_jacobian_of_its_finite_differences(kin):
    from activegrasp.planning.joint_space import DIM, ArmConfigMap

    T = np.eye(4)
    T[:3, 3] = [0.02, -0.03, 0.65]
    cmap = ArmConfigMap(kin, T)
    rng = np.random.default_rng(0)
    for _ in range(3):
        x = np.concatenate([kin.nominal + rng.normal(0, 0.2, 7), rng.uniform(0, 0.5, 8)])
        _, J = cmap(x[None])
        fd = np.zeros_like(J[0])
        for j in range(DIM):
            e = np.zeros(DIM)
            e[j] = 1e-6
            fd[:, j] = (cmap((x + e)[None])[0][0] - cmap((x - e)[None])[0][0]) / 2e-6
        assert np.abs(J[0] - fd).max() < 1e-5 * max(1.0, np.abs(fd).max())


@needs_models
def test_planning_in_the_arms_joints_gives_reachable_preshapes_of_the_models_objective(kin, tiny_model):
    """The paper's planner: MAP over the arm's and the preshape's joints; every plan is the palm pose the arm's joints
    put it at (so reachable by construction) and no start ends worse than it began."""
    from activegrasp.models import load_model
    from activegrasp.pipeline.scene import SceneRunner, SceneSetup, scene_jobs
    from activegrasp.planning.config import MapConfig
    from activegrasp.planning.joint_space import JointSpacePlanner

    model, _ = load_model(tiny_model[0])
    runner = SceneRunner(SceneSetup(robot="allegro-iiwa14", robots_dir=str(ROBOTS_DIR)))
    planner = JointSpacePlanner(model, MapConfig(n_starts=4, max_iter=10), kin)
    seen = runner.observe(scene_jobs(("mug",), 1, 0)[0])
    p = planner.plan_one(seen.obs, 0)
    for s in (p, *p.alternatives):
        assert len(s.meta["arm_joints"]) == 7
        T = kin.palm_pose(np.array(s.meta["arm_joints"]))
        assert np.abs(T - s.world_T_palm).max() < 1e-6
    assert p.meta["objective"] >= p.meta["best_start_objective"] - 1e-9


@needs_models
def test_the_active_learners_arms_plan_in_the_robots_joints(kin, tiny_model):
    """With a robot (ActiveConfig.plan_space joints), the optimising arms' queries are planned in its joints: the
    query's pose is one the arm reaches; without the object's world pose they plan as before, in the palm's pose."""
    from activegrasp.active.arms import QueryArms
    from activegrasp.geometry.grasp import pose_from_config
    from activegrasp.models import load_model
    from activegrasp.pipeline.scene import SceneRunner, SceneSetup, scene_jobs
    from activegrasp.planning.config import MapConfig
    from activegrasp.planning.model_planner import ObjectFeatures

    model, _ = load_model(tiny_model[0])
    arms = QueryArms(model, MapConfig(n_starts=4, max_iter=10), kin=kin)
    seen = SceneRunner(SceneSetup()).observe(scene_jobs(("mug",), 1, 0)[0])
    obj = ObjectFeatures(model)(seen.obs)
    for arm in ("max_success", "max_uncertainty"):
        q = arms.query(arm, obj, seen.obs.size, 3, seen.obs.world_T_object)
        T = seen.obs.world_T_object @ pose_from_config(q.q)[0]
        assert kin.solve(T).converged
    palm = arms.query("max_success", obj, seen.obs.size, 3)
    assert QueryArms(model, MapConfig(n_starts=4, max_iter=10)).query("max_success", obj, seen.obs.size, 3).q.tolist() == palm.q.tolist()


def test_the_rotation_error_is_the_log_map_near_zero_and_at_half_turns():
    from scipy.spatial.transform import Rotation

    from activegrasp.sim.robot import rotation_error

    a, b = Rotation.random(100, random_state=1).as_matrix(), Rotation.random(100, random_state=2).as_matrix()
    assert max(np.abs(rotation_error(x, y) - Rotation.from_matrix(x @ y.T).as_rotvec()).max() for x, y in zip(a, b, strict=True)) < 1e-9
    for angle in (1e-9, 0.1, np.pi - 1e-8, np.pi):
        for axis in ([0.3, -0.5, 0.8], [1.0, 0.0, 0.0], [0.0, -1.0, 1e-3]):
            v = np.asarray(axis) / np.linalg.norm(axis) * angle  # at a half turn the axis' sign is free
            assert np.abs(np.abs(rotation_error(Rotation.from_rotvec(v).as_matrix(), np.eye(3))) - np.abs(v)).max() < 1e-6


@needs_models
def test_pictures_of_the_robot_look_at_the_grasp_from_where_the_arm_does_not_hide_it(robot_scene):
    """With the arm at a preshape, some views of the grasp are mostly arm; the picture's two views, 60 degrees apart,
    each show nearly as much of the hand and the object as the best view does. The floating world keeps its views."""
    import mujoco

    from activegrasp.sim.render import SceneRenderer, gl_available
    from activegrasp.sim.robot_scene import plan_arm
    from activegrasp.sim.scene import SimWorld

    if gl_available():
        pytest.skip("no GL backend here: " + gl_available())
    world, scene = robot_scene
    world.restore(scene)
    look = scene.world_T_object[:3, 3] + [0, 0, 0.05]
    plan = plan_arm(world, _palm_down(scene.world_T_object[:3, 3] + [0.0, 0.0, 0.12]), np.zeros(16))
    assert plan.feasible
    world.set_robot(plan.path[-1], np.zeros(16))
    mujoco.mj_forward(world.model, world.data)
    with SceneRenderer(world) as r:
        views = r.clear_azimuths(look, 0.6, -25.0, (150.0, 240.0))
        shown = {az: _pixels_shown(r, look, az, world.picture_target_geoms) for az in [*views, *np.arange(12) * 30.0]}
    world.restore(scene)
    best = max(shown.values())
    assert len(views) == 2 and abs((views[0] - views[1] + 180) % 360 - 180) >= 60
    assert min(shown.values()) < 0.5 * best  # the arm hides the grasp from somewhere
    assert all(shown[v] >= 0.8 * best for v in views)  # but not from the picture's views
    with SceneRenderer(SimWorld(world.obj)) as r:
        assert r.clear_azimuths(look, 0.6, -25.0, (150.0, 240.0)) == [150.0, 240.0]


def _pixels_shown(renderer, look, azimuth, target) -> int:
    """Pixels of the ``target`` geoms in a 320 x 240 segmentation from ``azimuth``."""
    import mujoco

    small = mujoco.Renderer(renderer.world.model, 240, 320)
    small.enable_segmentation_rendering()
    small.update_scene(renderer.world.data, renderer.free_camera(look, 0.6, float(azimuth), -25.0),
                       scene_option=renderer.opt)
    seg = small.render()
    small.close()
    return int(target[seg[..., 0][seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM)]].sum())
