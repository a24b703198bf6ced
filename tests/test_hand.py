"""The Allegro model against the reference kinematics table (ref section 7), written out here."""

import mujoco
import numpy as np
import pytest

from activegrasp.hand_spec import JOINT_NAMES

# joint: (parent body, body, pos, quat wxyz, axis, range) -- from the reference, not from hand_spec
REFERENCE = {
    "ffj0": ("palm", "ff_base", (0, 0.0435, -0.001542), (0.999048, -0.0436194, 0, 0), (0, 0, 1), (-0.47, 0.47)),
    "ffj1": ("ff_base", "ff_proximal", (0, 0, 0.0164), (1, 0, 0, 0), (0, 1, 0), (-0.196, 1.61)),
    "ffj2": ("ff_proximal", "ff_medial", (0, 0, 0.054), (1, 0, 0, 0), (0, 1, 0), (-0.174, 1.709)),
    "ffj3": ("ff_medial", "ff_distal", (0, 0, 0.0384), (1, 0, 0, 0), (0, 1, 0), (-0.227, 1.618)),
    "mfj0": ("palm", "mf_base", (0, 0, 0.0007), (1, 0, 0, 0), (0, 0, 1), (-0.47, 0.47)),
    "mfj1": ("mf_base", "mf_proximal", (0, 0, 0.0164), (1, 0, 0, 0), (0, 1, 0), (-0.196, 1.61)),
    "mfj2": ("mf_proximal", "mf_medial", (0, 0, 0.054), (1, 0, 0, 0), (0, 1, 0), (-0.174, 1.709)),
    "mfj3": ("mf_medial", "mf_distal", (0, 0, 0.0384), (1, 0, 0, 0), (0, 1, 0), (-0.227, 1.618)),
    "rfj0": ("palm", "rf_base", (0, -0.0435, -0.001542), (0.999048, 0.0436194, 0, 0), (0, 0, 1), (-0.47, 0.47)),
    "rfj1": ("rf_base", "rf_proximal", (0, 0, 0.0164), (1, 0, 0, 0), (0, 1, 0), (-0.196, 1.61)),
    "rfj2": ("rf_proximal", "rf_medial", (0, 0, 0.054), (1, 0, 0, 0), (0, 1, 0), (-0.174, 1.709)),
    "rfj3": ("rf_medial", "rf_distal", (0, 0, 0.0384), (1, 0, 0, 0), (0, 1, 0), (-0.227, 1.618)),
    "thj0": ("palm", "th_base", (-0.0182, 0.019333, -0.045987), (0.477714, -0.521334, -0.521334, -0.477714), (-1, 0, 0), (0.263, 1.396)),
    "thj1": ("th_base", "th_proximal", (-0.027, 0.005, 0.0399), (1, 0, 0, 0), (0, 0, 1), (-0.105, 1.163)),
    "thj2": ("th_proximal", "th_medial", (0, 0, 0.0177), (1, 0, 0, 0), (0, 1, 0), (-0.189, 1.644)),
    "thj3": ("th_medial", "th_distal", (0, 0, 0.0514), (1, 0, 0, 0), (0, 1, 0), (-0.162, 1.719)),
}


@pytest.fixture(scope="module")
def model(can_world):
    return can_world[0].model


def test_joint_order_is_index_middle_ring_thumb():
    assert JOINT_NAMES == tuple(REFERENCE)


@pytest.mark.parametrize("joint", list(REFERENCE))
def test_joint_matches_reference(model, joint):
    parent, body, pos, quat, axis, rng = REFERENCE[joint]
    j = model.joint(joint)
    b = model.body(body)
    assert model.body(int(b.parentid[0])).name == parent
    assert j.bodyid[0] == b.id
    np.testing.assert_allclose(model.body_pos[b.id], pos, atol=1e-9)
    q = np.asarray(quat, dtype=float)
    np.testing.assert_allclose(model.body_quat[b.id], q / np.linalg.norm(q), atol=1e-6)
    np.testing.assert_allclose(model.jnt_axis[j.id], axis, atol=1e-12)
    np.testing.assert_allclose(model.jnt_range[j.id], rng, atol=1e-12)
    act = model.actuator(f"{joint}_act")
    np.testing.assert_allclose(model.actuator_ctrlrange[act.id], rng, atol=1e-12)
    np.testing.assert_allclose(model.actuator_forcerange[act.id], (-0.7, 0.7))
    assert model.dof_damping[j.dofadr[0]] > 0


def _tip_in_palm(world, joints):
    m, d = world.model, world.data
    world.park_hand()
    d.qpos[world.hand_joint_qpos_adr] = joints
    mujoco.mj_kinematics(m, d)
    R = d.xmat[world.palm_body].reshape(3, 3)
    p = d.xpos[world.palm_body]
    return {f: R.T @ (d.site_xpos[m.site(f"{f}_tip").id] - p) for f in ("ff", "mf", "rf", "th")}


def test_fingertips_at_zero_match_reference(can_world):
    world = can_world[0]
    tips = _tip_in_palm(world, np.clip(np.zeros(16), world.hand_joint_range[:, 0], world.hand_joint_range[:, 1]))
    np.testing.assert_allclose(tips["ff"], (0, 0.0566, 0.1477), atol=6e-4)
    np.testing.assert_allclose(tips["mf"], (0, 0, 0.1505), atol=6e-4)
    np.testing.assert_allclose(tips["rf"], (0, -0.0566, 0.1477), atol=6e-4)


def test_flexion_moves_fingers_towards_palm_normal(can_world):
    world = can_world[0]
    j = np.clip(np.zeros(16), world.hand_joint_range[:, 0], world.hand_joint_range[:, 1])
    j[5] = 0.5  # mfj1
    np.testing.assert_allclose(_tip_in_palm(world, j)["mf"], (0.064, 0, 0.134), atol=1.5e-3)
    j[12] = 1.396  # thumb rotated to the palmar side
    assert _tip_in_palm(world, j)["th"][0] == pytest.approx(0.144, abs=3e-3)


def test_masses_are_realistic(model):
    hand_mass = sum(model.body_mass[b] for b in range(model.nbody) if model.body_rootid[b] == model.body("palm").id)
    assert 0.9 < hand_mass < 1.2  # palm 0.415 kg + fingers


def test_wrist_tracks_mocap_stiffly(can_world):
    world, _ = can_world
    m, d = world.model, world.data
    mujoco.mj_resetData(m, d)
    world.park_hand()
    mujoco.mj_forward(m, d)
    start = d.mocap_pos[world.mocap_id].copy()
    for k in range(200):  # 0.4 s, 0.2 m sideways and up
        d.mocap_pos[world.mocap_id] = start + (k + 1) / 200 * np.array([0.1, 0.1, 0.1])
        mujoco.mj_step(m, d)
    mujoco.mj_step(m, d, 100)
    err = np.linalg.norm(d.xpos[world.palm_body] - d.mocap_pos[world.mocap_id])
    assert err < 0.002


def test_numpy_fingertip_kinematics_match_mujoco(can_world):
    """hand_spec.fingertip_points (the planners' forward kinematics) against MuJoCo's, at random joints."""
    import mujoco

    from activegrasp.geometry.transforms import invert_transform
    from activegrasp.hand_spec import FINGERS, JOINT_LOWER, JOINT_UPPER, fingertip_points

    world, _ = can_world
    m, d = world.model, world.data
    rng = np.random.default_rng(3)
    for _ in range(5):
        q = rng.uniform(JOINT_LOWER, JOINT_UPPER)
        d.qpos[world.hand_joint_qpos_adr] = q
        mujoco.mj_kinematics(m, d)
        site_T = np.eye(4)
        site_T[:3, :3], site_T[:3, 3] = d.site_xmat[world.palm_site].reshape(3, 3), d.site_xpos[world.palm_site]
        for f, p in zip(FINGERS, fingertip_points(q), strict=True):
            g = m.geom(f"{f}_tip").id
            far = d.geom_xpos[g] + d.geom_xmat[g].reshape(3, 3)[:, 2] * m.geom_size[g, 1]
            np.testing.assert_allclose(invert_transform(site_T)[:3, :3] @ far + invert_transform(site_T)[:3, 3], p, atol=1e-6)
