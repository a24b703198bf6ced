"""The heuristic planner: faces, palm frames, joint ranges, determinism."""

import numpy as np
import pytest

from activegrasp.geometry.grasp import pose_from_config
from activegrasp.geometry.transforms import invert_transform
from activegrasp.hand_spec import JOINT_LOWER, JOINT_UPPER
from activegrasp.perception import perceive
from activegrasp.planning import HeuristicPlanner
from activegrasp.planning.heuristic import HeuristicConfig
from activegrasp.sim.camera import DepthCamera
from activegrasp.sim.scene import SimWorld


@pytest.fixture(scope="module")
def observed(registry):
    world = SimWorld(registry.get("sugar_box"))
    world.settle(5)
    cam = DepthCamera()
    img = cam.capture(world, 0)
    return perceive(img.points, img.world_T_camera[:3, 3]), img.world_T_camera[:3, 3]


def test_faces_top_and_the_two_facing_camera_and_robot(observed):
    obs, cam = observed
    planner = HeuristicPlanner(camera_position=cam)
    faces = planner.faces(obs)
    assert [f[0] for f in faces][0] == "top" and len(faces) == 3
    centre = obs.world_T_object[:3, 3]
    for _, c, n, _ in faces[1:]:
        assert abs(n[2]) < 1e-3
        # side faces kept are not the one farthest from the camera
        assert (cam - centre) @ n > -0.5 * np.linalg.norm(cam - centre) or (np.array([0, 0.8, c[2]]) - centre) @ n > 0


def test_short_objects_get_only_top_grasps(registry):
    world = SimWorld(registry.get("lego"))
    world.settle(1)
    img = DepthCamera().capture(world, 0)
    obs = perceive(img.points, img.world_T_camera[:3, 3])
    assert obs.size[2] < 0.03
    shapes = HeuristicPlanner(camera_position=img.world_T_camera[:3, 3]).plan(obs, 4, seed=0)
    assert {p.meta["face"] for p in shapes} == {"top_pinch"} and {p.grasp_type for p in shapes} == {"overhead"}
    paper = HeuristicPlanner(HeuristicConfig(low_pinch=False), camera_position=img.world_T_camera[:3, 3]).plan(obs, 4, seed=0)
    assert {p.meta["face"] for p in paper} == {"top"}


def test_low_objects_are_pinched_with_the_fingertips_near_the_table(registry):
    """The low-object pinch: palm down, the lowest fingertip 1-4 mm above the table (by the numpy
    kinematics), the pinch axis along the shorter side; and it lifts low objects where the paper's top
    grasp closes in the air (generated low boxes and discs that are in no test set)."""
    from activegrasp.hand_spec import FINGERTIP_CAPSULE, fingertip_points
    from activegrasp.sim.objects import ObjectSpec, box_parts, cylinder_parts
    from activegrasp.sim.trial import GraspTrial

    rng = np.random.default_rng(7)
    wins = {True: 0, False: 0}
    for i in range(4):
        h = rng.uniform(0.015, 0.03)
        parts = box_parts(rng.uniform(0.05, 0.10), rng.uniform(0.03, 0.06), h) if i % 2 else cylinder_parts(rng.uniform(0.02, 0.04), h)
        world = SimWorld(ObjectSpec(f"low_{i}", "train", "low", parts, 0.08, 0.7))
        scene = world.settle(i)
        img = DepthCamera().capture(world, i)
        obs = perceive(img.points, img.world_T_camera[:3, 3])
        trial = GraspTrial(world)
        for pinch in (True, False):
            for p in HeuristicPlanner(HeuristicConfig(low_pinch=pinch), camera_position=img.world_T_camera[:3, 3]).plan(obs, 6, seed=i):
                if not p.meta["face"].startswith("top"):
                    continue  # a side grasp (objects perceived 3 cm or taller keep their sides)
                if pinch:
                    assert p.meta["face"] == "top_pinch" and p.world_T_palm[2, 0] < -0.99
                    tips = p.world_T_palm[:3, :3] @ fingertip_points(p.joints).T + p.world_T_palm[:3, 3:4]
                    lowest = tips[2].min() - FINGERTIP_CAPSULE[1] - world.config.table_height
                    assert -0.002 < lowest < 0.006  # the perceived table is within noise of the true one
                wins[pinch] += trial.run(scene, p.world_T_palm, p.joints).label
    assert wins[True] >= 6 and wins[True] >= 3 * wins[False] + 3, wins


def test_preshapes_are_valid_and_reproducible(observed):
    obs, cam = observed
    planner = HeuristicPlanner(camera_position=cam)
    a = planner.plan(obs, 9, seed=42)
    b = planner.plan(obs, 9, seed=42)
    c = planner.plan(obs, 9, seed=43)
    assert all(np.array_equal(x.world_T_palm, y.world_T_palm) and np.array_equal(x.joints, y.joints) for x, y in zip(a, b, strict=False))
    assert not np.array_equal(a[0].world_T_palm, c[0].world_T_palm)
    for p in a:
        R = p.world_T_palm[:3, :3]
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-9)
        assert np.all(p.joints >= JOINT_LOWER - 1e-12) and np.all(p.joints <= JOINT_UPPER + 1e-12)
        assert 1.1 <= p.joints[12] <= 1.396  # thumb j0 drawn in the upper quarter of its range
        assert np.all(p.joints[[2, 3, 6, 7, 10, 11, 14, 15]] == 0)
        # the stored 14-D config maps back to the same world palm pose
        obj_T_palm, j16 = pose_from_config(p.config)
        np.testing.assert_allclose(obs.world_T_object @ obj_T_palm, p.world_T_palm, atol=1e-9)
        np.testing.assert_allclose(j16, p.joints, atol=1e-12)
        # palm normal points at the object
        to_obj = obs.world_T_object[:3, 3] - p.world_T_palm[:3, 3]
        assert R[:, 0] @ to_obj > 0
    assert {p.grasp_type for p in a} == {"side", "overhead"}
    # stand-off: the palm origin lies out along the face normal, 0.10 m (top) / 0.07 m (side) on average
    faces = planner.faces(obs)
    many = planner.plan(obs, 300, seed=7)
    d = np.array([(p.world_T_palm[:3, 3] - faces[k % 3][1]) @ faces[k % 3][2] for k, p in enumerate(many)])
    top = np.arange(300) % 3 == 0
    assert np.mean(d[top]) == pytest.approx(0.10, abs=0.01) and np.std(d[top]) == pytest.approx(0.03, abs=0.01)
    # a side face the camera sees (its cloud normal agrees with the face's): 0.07 m out from it
    seen = np.arange(300) % 3 == [k for k in (1, 2) if faces[k][0] == "side-x"][0]
    assert np.mean(d[seen]) == pytest.approx(0.07, abs=0.015)
    assert invert_transform(obs.world_T_object)[:3, :3] @ obs.world_T_object[:3, 2] == pytest.approx([0, 0, 1])


def test_thumb_j0_varies_and_never_sticks_at_a_limit(observed):
    """Regression: the heuristic pinned thumb j0 at 1.55, clipped to 1.396, so every stored value was
    the same and the model's prior collapsed in that dimension."""
    obs, cam = observed
    th = np.array([p.joints[12] for p in HeuristicPlanner(camera_position=cam).plan(obs, 200, seed=0)])
    assert th.std() > 0.05 and len(np.unique(th)) == 200
    assert np.mean(th >= 1.396 - 1e-9) == 0.0 and th.min() >= 1.1


def test_configurations_have_a_full_rank_covariance(observed):
    """Regression: top grasps had their palm normal exactly vertical, on the Euler singularity (pitch
    pi/2, yaw 0 for every one), and two dimensions collapsed. With the grasp-frame angles and the
    approach tilt, every dimension varies and the 14-D Gaussian fit has a finite entropy."""
    obs, cam = observed
    shapes = HeuristicPlanner(camera_position=cam).plan(obs, 300, seed=1)
    q = np.array([p.config for p in shapes])
    top = np.array([p.grasp_type == "overhead" for p in shapes])
    assert top.any() and (~top).any()
    for sel in (top, ~top, np.ones(len(q), bool)):
        assert np.all(np.abs(q[sel, 4]) < 1.0)  # pitch far from the singular +-pi/2
    assert np.all(q[top][:, 3:5].std(0) > 0.02)  # roll and pitch of top grasps vary (the approach tilt)
    assert q[top][:, 5].std() > 0.002  # yaw by the thumb-direction noise only: one face, one diagonal
    ev = np.linalg.eigvalsh(np.cov(q.T))
    assert ev.min() > 1e-5, ev.min()
