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


def _layout(tmp_path: Path) -> Path:
    """A copy of Menagerie's layout to spoil: the XML files copied, their assets linked."""
    out = tmp_path / "robots"
    for folder in ("wonik_allegro", "kuka_iiwa_14"):
        (out / folder).mkdir(parents=True)
        for f in (ROBOTS_DIR / folder).glob("*.xml"):
            shutil.copy(f, out / folder / f.name)
        (out / folder / "assets").symlink_to(ROBOTS_DIR / folder / "assets")
    return out


@needs_models
@pytest.mark.parametrize("spoil, says", [
    (lambda d: shutil.rmtree(d / "kuka_iiwa_14"), "holds no kuka_iiwa_14/iiwa14.xml"),
    (lambda d: (d / "kuka_iiwa_14" / "iiwa14.xml").write_text("<mujoco><worldbody><body>"), "is not a model MuJoCo compiles"),
    (lambda d: (d / "wonik_allegro" / "right_hand.xml").write_text(
        (d / "wonik_allegro" / "right_hand.xml").read_text().replace('"thj3"', '"thumb_last"')), "has no joint 'thj3'"),
    (lambda d: (d / "kuka_iiwa_14" / "iiwa14.xml").write_text(
        (d / "kuka_iiwa_14" / "iiwa14.xml").read_text().replace('name="attachment_site"', 'name="flange"')),
     "has no site 'attachment_site'"),
], ids=["no-arm-folder", "arm-does-not-compile", "hand-lacks-a-joint", "flange-without-site"])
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
    from activegrasp.sim.trial import TrialConfig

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
    with pytest.raises(InputError, match="shake"):
        ArmTrial(world, TrialConfig(hold_test="shake"))
