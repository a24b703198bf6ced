"""Property tests (hypothesis): the grasp-vector conversions, perception on arbitrary clouds, and the
dataset reader on random byte damage."""

import subprocess
import sys

import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, Phase, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from activegrasp.errors import PerceptionError  # noqa: E402
from activegrasp.geometry.grasp import config_bounds, config_from_pose, pose_from_config  # noqa: E402
from activegrasp.geometry.transforms import invert_transform  # noqa: E402

unit = st.floats(0.0, 1.0, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(st.lists(unit, min_size=14, max_size=14), st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3))
def test_configuration_to_world_and_back(u, object_xyz):
    """q -> palm pose in the object frame -> in the world -> back to q: the same configuration,
    away from the Euler singularity (pitch of the grasp frame at +-pi/2, fingers vertical)."""
    lo, hi = config_bounds(np.array([0.08, 0.08, 0.2]))
    q = lo + np.asarray(u) * (hi - lo)
    q[4] = np.clip(q[4], -1.4, 1.4)  # keep clear of the singularity
    world_T_object = np.eye(4)
    world_T_object[:3, 3] = object_xyz
    object_T_palm, joints = pose_from_config(q)
    world_T_palm = world_T_object @ object_T_palm
    back = config_from_pose(invert_transform(world_T_object) @ world_T_palm, joints)
    np.testing.assert_allclose(back[:3], q[:3], atol=1e-9)
    np.testing.assert_allclose(back[6:], q[6:], atol=1e-12)
    d = np.angle(np.exp(1j * (back[3:6] - q[3:6])))  # angles modulo 2 pi
    np.testing.assert_allclose(d, 0.0, atol=1e-7)


finite = st.floats(-3.0, 3.0, allow_nan=False, allow_infinity=False)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 3000), st.integers(0, 2**31 - 1), st.sampled_from(["uniform", "plane", "plane+box", "nan"]))
def test_perception_on_arbitrary_clouds_observes_or_says_why(n, seed, kind):
    """Any cloud gives an observation or a PerceptionError (one clear reason), never another exception."""
    from activegrasp.perception import perceive

    rng = np.random.default_rng(seed)
    pts = rng.uniform(-1, 1, size=(n, 3))
    if kind.startswith("plane") and n:
        pts[:, 2] = rng.normal(0.0, 0.001, n)
        if kind == "plane+box":
            k = n // 3
            pts[:k] = rng.uniform([-0.03, -0.03, 0.01], [0.03, 0.03, 0.15], size=(k, 3))
    if kind == "nan" and n:
        pts[rng.random(n) < 0.5] = np.nan
    try:
        obs = perceive(pts, np.array([0.5, 0.0, 0.5]))
    except PerceptionError as exc:
        assert str(exc) and "\n" not in str(exc)
        return
    assert obs.voxel.shape == (32, 32, 32) and np.all(np.isfinite(obs.size)) and np.all(obs.size > 0)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    from activegrasp.collect import CollectConfig, collect

    out = tmp_path_factory.mktemp("fuzz") / "good.h5"
    collect(CollectConfig(objects=("can_01",), scenes_per_object=1, grasps_per_scene=2, seed=0), out, quiet=True)
    return out


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture],
          phases=[Phase.explicit, Phase.reuse, Phase.generate])  # no shrinking: each example is a subprocess
@hypothesis.example(flips=[(0.055, 105), (0.6229995351159011, 182)], truncate=False)  # hung HDF5's SWMR reads
@given(st.lists(st.tuples(unit, st.integers(0, 255)), min_size=1, max_size=8), st.booleans())
def test_the_store_reader_survives_random_byte_damage(dataset, tmp_path, flips, truncate):
    """Damaged bytes (and a truncation): `info` answers within seconds, exit 0 or 2, one line on
    stderr, no traceback."""
    data = bytearray(dataset.read_bytes())
    for where, byte in flips:
        data[int(where * (len(data) - 1))] = byte
    if truncate:
        data = data[: max(1, int(flips[0][0] * len(data)))]
    bad = tmp_path / "damaged.h5"
    bad.write_bytes(bytes(data))
    p = subprocess.run([sys.executable, "-m", "activegrasp", "info", str(bad)], capture_output=True, text=True, timeout=30)
    assert p.returncode in (0, 2), p.stderr[-1500:]
    assert "Traceback" not in p.stderr and len(p.stderr.strip().splitlines()) <= 1, p.stderr[-1500:]
