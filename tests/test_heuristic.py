"""The heuristic planner: faces, palm frames, joint ranges, determinism."""

import numpy as np
import pytest

from activegrasp.geometry.grasp import pose_from_config
from activegrasp.geometry.transforms import invert_transform
from activegrasp.hand_spec import JOINT_LOWER, JOINT_UPPER
from activegrasp.perception import perceive
from activegrasp.planning import HeuristicPlanner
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
    assert {p.meta["face"] for p in shapes} == {"top"} and {p.grasp_type for p in shapes} == {"overhead"}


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
        assert p.joints[12] == pytest.approx(1.396)  # thumb j0 1.55 clipped to the model limit
        assert np.all(p.joints[[2, 3, 6, 7, 10, 11, 14, 15]] == 0)
        # the stored 14-D config maps back to the same world palm pose
        obj_T_palm, j16 = pose_from_config(p.config)
        np.testing.assert_allclose(obs.world_T_object @ obj_T_palm, p.world_T_palm, atol=1e-9)
        np.testing.assert_allclose(j16, p.joints, atol=1e-12)
        # palm normal points at the object
        to_obj = obs.world_T_object[:3, 3] - p.world_T_palm[:3, 3]
        assert R[:, 0] @ to_obj > 0
    assert {p.grasp_type for p in a} == {"side", "overhead"}
    assert invert_transform(obs.world_T_object).shape == (4, 4)
