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
