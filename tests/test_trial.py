"""The label oracle: known-good grasps succeed, known-bad ones fail, the same input gives the same outcome."""

import numpy as np
import pytest

from activegrasp.geometry.transforms import make_transform
from activegrasp.sim.objects import ObjectSpec, box_parts
from activegrasp.sim.scene import SimWorld
from activegrasp.sim.trial import HAND_LINKS, GraspTrial, TrialConfig
from conftest import power_grasp


def _links(outcome):
    return {n for i, n in enumerate(HAND_LINKS) if outcome.contact_links >> i & 1}


def test_power_grasp_lifts_a_can(can_world):
    world, scene = can_world
    T, j = power_grasp(world.obj.extents)
    out = GraspTrial(world).run(scene, T, j)
    assert out.feasible and out.label and not out.unstable
    assert out.lift_height > 0.13
    assert "th_distal" in _links(out) and len(_links(out)) >= 3  # thumb opposing at least two fingers
    assert out.slip < 0.04
    assert out.max_penetration < 0.005


def test_fingertip_pinch_lifts_a_small_box():
    world, scene, T, j = _pinch(0.1, 0.8)
    out = GraspTrial(world).run(scene, T, j)
    assert out.label, out
    links = _links(out)
    assert "th_distal" in links and links <= {"ff_distal", "mf_distal", "rf_distal", "th_distal"}  # fingertips only


def test_palm_far_away_never_succeeds(can_world):
    world, scene = can_world
    T, j = power_grasp(world.obj.extents)
    T[0, 3] -= 0.30
    out = GraspTrial(world).run(scene, T, j)
    assert out.feasible and not out.label
    assert abs(out.lift_height) < 0.01 and out.n_contacts == 0


def test_preshape_inside_table_is_infeasible(can_world):
    world, scene = can_world
    T, j = power_grasp(world.obj.extents)
    T[:3, 3] = (-0.15, 0.1, 0.6 - 0.01)
    out = GraspTrial(world).run(scene, T, j)
    assert not out.feasible and not out.label
    assert out.infeasible_reason == "preshape_collides_with_table"
    assert out.sim_time == 0.0


def test_preshape_inside_object_is_infeasible(can_world):
    world, scene = can_world
    T, j = power_grasp(world.obj.extents)
    T[:3, 3] = scene.world_T_object[:3, 3] + (0, 0, 0.05)
    out = GraspTrial(world).run(scene, T, j)
    assert not out.feasible and out.infeasible_reason.endswith("object")


def test_approach_path_collision_is_infeasible(can_world):
    world, scene = can_world
    # palm just above the can top, facing +x: the approach from -x sweeps the fingers through the can
    R = np.column_stack([[1, 0, 0], [0, 0, 1], [0, -1, 0]])
    T = make_transform(R, np.array([0.06, 0.06, 0.6 + 0.10]))
    j = np.clip(np.zeros(16), 0.263 * (np.arange(16) == 12), None)
    assert GraspTrial(world, TrialConfig(approach_distance=0.0)).check_collision(T, j) == ""  # the preshape is free
    reason = GraspTrial(world, TrialConfig(approach_distance=0.2)).check_collision(T, j)
    assert reason == "approach_collides_with_object"


def test_same_input_same_outcome_bit_for_bit(can_world):
    world, scene = can_world
    T, j = power_grasp(world.obj.extents)
    a = GraspTrial(world).run(scene, T, j).as_dict()
    b = GraspTrial(world).run(scene, T, j).as_dict()
    for k in ("physics_time", "wall_time"):
        a.pop(k), b.pop(k)
    assert a == b


def test_trial_rejects_bad_preshape(can_world):
    from activegrasp.errors import InputError

    world, scene = can_world
    with pytest.raises(InputError):
        GraspTrial(world).run(scene, np.eye(3), np.zeros(16))
    T, j = power_grasp(world.obj.extents)
    j[0] = np.nan
    with pytest.raises(InputError):
        GraspTrial(world).run(scene, T, j)


def test_hand_that_does_not_close_never_succeeds(can_world):
    world, scene = can_world
    T, j = power_grasp(world.obj.extents)
    out = GraspTrial(world, TrialConfig(close_speed=0.0, thumb_close_speed=0.0, squeeze_offset=0.0)).run(scene, T, j)
    assert out.feasible and not out.label and out.lift_height < 0.05


def test_success_threshold_cannot_exceed_the_lift():
    from activegrasp.errors import InputError

    with pytest.raises(InputError):
        TrialConfig(lift_height=0.08, success_lift=0.10)


def test_hand_object_contacts_use_the_objects_friction(registry):
    """Regression: hand geoms had friction 1.0 and MuJoCo takes the larger coefficient, so every
    hand-object contact had mu = 1.0 whatever the object's own 0.5-1.0. Checked on the contact data."""
    import dataclasses

    import mujoco

    low = dataclasses.replace(registry.get("can_00"), friction=0.55)
    world = SimWorld(low)
    scene = world.settle(0, xy_yaw=np.zeros(3))
    T, j = power_grasp(low.extents)
    seen = {"hand_object": [], "object_table": []}

    def on_moment(moment, w):
        if moment != "closed":
            return
        d = w.data
        for c in d.contact[: d.ncon]:
            hand = w.hand_geom_mask[c.geom1] or w.hand_geom_mask[c.geom2]
            obj = w.object_geom_mask[c.geom1] or w.object_geom_mask[c.geom2]
            table = w.table_geom in (c.geom1, c.geom2)
            if hand and obj:
                seen["hand_object"].append(c.friction.copy())
            elif obj and table:
                seen["object_table"].append(c.friction.copy())

    GraspTrial(world).run(scene, T, j, on_moment=on_moment)
    assert seen["hand_object"], "the grasp made no hand-object contact"
    for f in seen["hand_object"]:
        assert f[0] == pytest.approx(low.friction) and f[2] == pytest.approx(0.02)
    for f in seen["object_table"]:
        assert f[0] == pytest.approx(max(low.friction, 0.6))
    assert mujoco.mjtCone.mjCONE_ELLIPTIC == world.model.opt.cone


def test_unstable_physics_is_recorded_and_never_a_success(can_world):
    """A trial whose physics is flagged unstable (here: any penetration counts) is labelled failure."""
    world, scene = can_world
    T, j = power_grasp(world.obj.extents)
    out = GraspTrial(world, TrialConfig(unstable_penetration=1e-9)).run(scene, T, j)
    assert out.feasible and out.unstable and not out.label and out.lift_height == 0.0
    assert out.fault == "unstable"


def test_a_trial_over_its_simulated_time_budget_is_stopped_and_never_a_success(can_world):
    """The same power grasp lifts the can; with a budget shorter than its phases it is stopped at the
    budget and recorded as over budget, a failure."""
    world, scene = can_world
    T, j = power_grasp(world.obj.extents)
    ok = GraspTrial(world).run(scene, T, j)
    assert ok.label and ok.fault == "" and ok.sim_time < TrialConfig().sim_time_budget
    out = GraspTrial(world, TrialConfig(sim_time_budget=1.0)).run(scene, T, j)
    assert out.feasible and out.fault == "over_budget" and not out.label and not out.unstable
    assert 0.9 < out.sim_time <= 1.0 + 1e-9
    from activegrasp.errors import InputError

    with pytest.raises(InputError, match="sim_time_budget"):
        TrialConfig(sim_time_budget=0)


@pytest.mark.parametrize("hold_test", ["shake", "2g"])
def test_stricter_hold_tests_are_never_more_lenient_and_leave_the_world_as_it_was(can_world, hold_test):
    world, scene = can_world
    T, j = power_grasp(world.obj.extents)
    base = GraspTrial(world).run(scene, T, j).as_dict()
    strict = GraspTrial(world, TrialConfig(hold_test=hold_test)).run(scene, T, j)
    assert strict.feasible and not strict.unstable
    assert strict.label <= base["label"] and strict.lift_height <= base["lift_height"] + 0.005
    assert strict.sim_time > 0.5 * base["sim_time"]  # the hold ran
    assert not world.data.xfrc_applied.any()  # the extra weight is gone after the trial
    again = GraspTrial(world).run(scene, T, j).as_dict()
    for k in ("physics_time", "wall_time"):
        again.pop(k), base.pop(k)
    assert again == base  # the default trial is unchanged by the variant run before it


def test_hold_test_names_are_checked():
    from activegrasp.errors import InputError

    with pytest.raises(InputError, match="hold_test"):
        TrialConfig(hold_test="wobble")


def test_labels_need_hand_contact_and_repeat(registry):
    """Oracle self-test on heuristic grasps: no success without hand-object contact at the end, and
    the same grasp gives the same label and lift on repeat."""
    from activegrasp.collect import CollectConfig, CollectWorker
    from activegrasp.pipeline.scene import SceneJob

    w = CollectWorker(CollectConfig(objects=("can_01",), scenes_per_object=1, grasps_per_scene=1))
    for s in range(2):
        o = w.scenes.observe(SceneJob(0, "can_01", s, 500 + s))
        for p in w.planner.plan(o.obs, 4, seed=s):
            a, b = w.scenes.execute(o, p), w.scenes.execute(o, p)
            assert (a.label, a.lift_height, a.n_contacts) == (b.label, b.lift_height, b.n_contacts)
            assert not a.label or a.n_contacts > 0



@pytest.mark.slow
def test_labels_with_the_timestep_halved_agree_within_the_stated_band(registry):
    """Label trust: halving the physics timestep changes few labels (band: >= 90 % agreement on
    feasible heuristic grasps; measured 95.8 % of 455 by benchmarks/label_trust.py)."""
    from activegrasp.collect import CollectConfig, CollectWorker
    from activegrasp.pipeline.scene import scene_jobs

    names = tuple(registry.names("train"))[:8]
    w = CollectWorker(CollectConfig(objects=names[:1], scenes_per_object=1, grasps_per_scene=1))
    same = []
    for job in scene_jobs(names, 1, seed=91):
        o = w.scenes.observe(job)
        for p in w.planner.plan(o.obs, 6, o.streams.planner):
            base = w.scenes.execute(o, p)
            if not base.feasible:
                continue
            m = o.world.model
            dt = m.opt.timestep
            m.opt.timestep = dt / 2
            try:
                same.append(w.scenes.execute(o, p).label == base.label)
            finally:
                m.opt.timestep = dt
    assert len(same) >= 15
    assert np.mean(same) >= 0.90, f"{np.mean(same):.3f} of {len(same)}"


def test_the_success_rule_pins_its_lift_threshold():
    """The default threshold is 0.10 m (METHOD section 6): a rise just below it fails, just above it
    succeeds; touching and faults as stated."""
    from activegrasp.sim.trial import success_rule

    cfg = TrialConfig()
    assert not success_rule(cfg, 0.095, True) and success_rule(cfg, 0.105, True)
    assert not success_rule(cfg, 0.15, False) and not success_rule(cfg, 0.15, True, "unstable")


def test_a_grasp_lifted_less_than_the_threshold_fails(can_world):
    """A real trial: the same power grasp is a success with the threshold just under its measured rise
    and a failure with it just over (the trial compares the rise it measured, not the commanded lift)."""
    world, scene = can_world
    T, j = power_grasp(world.obj.extents)
    base = GraspTrial(world).run(scene, T, j)
    assert base.label and 0.10 < base.lift_height < 0.15
    under = GraspTrial(world, TrialConfig(success_lift=base.lift_height - 0.003)).run(scene, T, j)
    over = GraspTrial(world, TrialConfig(success_lift=base.lift_height + 0.003)).run(scene, T, j)
    assert under.label and not over.label
    assert abs(over.lift_height - base.lift_height) < 1e-9  # the same physics, judged by another threshold


def _pinch(mass: float, friction: float):
    obj = ObjectSpec("pinch_box", "train", "box", box_parts(0.04, 0.04, 0.06), mass, friction)
    world = SimWorld(obj)
    scene = world.settle(0, xy_yaw=np.zeros(3))
    R = np.column_stack([[0, 0, -1], [1, 0, 0], [0, -1, 0]])  # palm down, thumb towards +x
    T = make_transform(R, np.array([0, -0.0375, 0.66 + 0.10]))
    j = np.zeros(16)
    j[[1, 5, 9]] = 1.3
    j[12], j[13] = 1.396, 1.0
    return world, scene, T, j


def test_the_stricter_hold_tests_drop_a_marginal_pinch_and_keep_a_firm_one():
    """The hold test is part of the label: a fingertip pinch of a 150 g box at friction 0.5 holds
    still but drops when shaken or doubled in weight; at 120 g and friction 0.7 it holds in all three."""
    world, scene, T, j = _pinch(0.15, 0.5)
    marginal = {h: GraspTrial(world, TrialConfig(hold_test=h)).run(scene, T, j) for h in ("static", "shake", "2g")}
    assert marginal["static"].label
    assert not marginal["shake"].label and not marginal["2g"].label
    assert marginal["shake"].slip > 0.05 and marginal["2g"].slip > 0.05  # it slid out of the hand
    world, scene, T, j = _pinch(0.12, 0.7)
    assert all(GraspTrial(world, TrialConfig(hold_test=h)).run(scene, T, j).label for h in ("static", "shake", "2g"))


def test_the_second_labels_drop_a_marginal_pinch_and_keep_a_firm_one():
    """The extra tests label the same trial after its hold: the marginal pinch that the stricter holds drop fails
    the six pushes (slid out by more than 10 cm) and the shake; the firm one holds under both, barely moved."""
    cfg = TrialConfig(extra_tests=("six_direction", "shake"))
    world, scene, T, j = _pinch(0.15, 0.5)
    marginal = GraspTrial(world, cfg).run(scene, T, j)
    assert marginal.label and not marginal.extras["six_direction"] and not marginal.extras["shake"]
    assert marginal.extras["push_moved"] >= cfg.push_limit
    world, scene, T, j = _pinch(0.12, 0.7)
    firm = GraspTrial(world, cfg).run(scene, T, j)
    assert firm.label and firm.extras["six_direction"] and firm.extras["shake"]
    assert firm.extras["push_moved"] < 0.5 * cfg.push_limit and firm.extras["push_failed"] == ""


def test_the_second_labels_leave_the_trial_and_the_world_as_they_were(can_world):
    world, scene = can_world
    T, j = power_grasp(world.obj.extents)
    base = GraspTrial(world).run(scene, T, j)
    after = world.data.qpos.copy()
    tested = GraspTrial(world, TrialConfig(extra_tests=("six_direction", "shake"))).run(scene, T, j)
    assert tested.extras["shake"]  # (the 690 g can slides out of this power grasp pushed by its weight along +x)
    assert tested.extras["push_failed"] == "+x" and not tested.extras["six_direction"]
    a, b = base.as_dict(), tested.as_dict()
    for k in ("physics_time", "wall_time"):
        a.pop(k), b.pop(k)
    assert a == b  # our label and every measured quantity: the same trial
    np.testing.assert_array_equal(world.data.qpos, after)  # left where the hold ended
    assert not world.data.xfrc_applied.any() and world.model.opt.gravity[2] < -9
    T[0, 3] -= 0.30  # the hand closes on air: fails the lift, holds under no test, is never pushed
    missed = GraspTrial(world, TrialConfig(extra_tests=("six_direction",))).run(scene, T, j)
    assert not missed.label and missed.extras["six_direction"] is False and np.isnan(missed.extras["push_moved"])


def test_extra_test_names_are_checked_and_the_cli_knows_them_all():
    from activegrasp.cli._args import extra_tests
    from activegrasp.errors import InputError
    from activegrasp.sim.trial import EXTRA_TESTS

    for bad in (("wobble",), ("shake", "shake")):
        with pytest.raises(InputError, match="extra_tests"):
            TrialConfig(extra_tests=bad)
    assert extra_tests(",".join(EXTRA_TESTS)) == EXTRA_TESTS and extra_tests("none") == ()


def test_no_fingertip_ends_a_closing_phase_below_the_table(registry):
    """Palm-down grasps low over flat objects (fingers that reach the table while closing): a closing
    link stops on the table as on the object, so no hand point ends the close-and-squeeze phase more
    than MuJoCo's soft-contact depth (2 mm) below the table top, over many trials."""
    rng = np.random.default_rng(0)
    clearances = []
    for name in ("lego", "novel_plate_00", "sugar_box"):
        world = SimWorld(registry.get(name))
        trial = GraspTrial(world)
        for s in range(2):
            scene = world.settle(s, xy_yaw=np.array([rng.uniform(-0.05, 0.05), rng.uniform(-0.05, 0.05), rng.uniform(0, np.pi)]))
            c = scene.world_T_object[:3, 3]
            top = world.config.table_height + world.obj.extents[2]
            for _ in range(25):
                a = rng.uniform(0, 2 * np.pi)
                x, y = np.array([0, 0, -1.0]), np.array([np.cos(a), np.sin(a), 0])
                z = np.cross(x, y)
                pos = np.array([c[0], c[1], top + rng.uniform(0.015, 0.06)]) - 0.05 * z
                j = np.zeros(16)
                j[[0, 4, 8]] = rng.uniform(-0.3, 0.28, 3)
                j[[1, 5, 9]] = rng.uniform(-0.2, 0.3, 3)
                j[12], j[13] = rng.uniform(0.263, 0.7), rng.uniform(-0.1, 0.4)
                out = trial.run(scene, make_transform(np.column_stack([x, y, z]), pos), j)
                if out.feasible:
                    clearances.append(out.table_clearance)
    clearances = np.array(clearances)
    assert len(clearances) >= 60
    assert (clearances < 0.002).mean() >= 0.1  # many reached the table: the test is not vacuous
    assert clearances.min() > -0.002, f"a hand point ended {-1e3 * clearances.min():.1f} mm below the table"
