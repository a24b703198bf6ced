"""Stored observations: a loaded observation is the computed one, bit for bit, and an evaluation gives
the same records with the store or without it."""

from __future__ import annotations

import dataclasses
import json

import numpy as np

from activegrasp.evaluation.evaluate import EvalConfig, evaluate
from activegrasp.pipeline.scene import SceneRunner, SceneSetup, scene_jobs
from activegrasp.pipeline.scene_cache import FIELDS, ObservationCache
from activegrasp.sim.camera import CameraConfig

OBJECTS = ("can_01", "box_02")


def _same_obs(a, b) -> None:
    for k in FIELDS:
        x, y = np.asarray(getattr(a, k)), np.asarray(getattr(b, k))
        assert x.dtype == y.dtype and x.shape == y.shape and np.array_equal(x, y), k


def test_a_stored_observation_is_the_computed_one(tmp_path):
    plain, stored = SceneRunner(SceneSetup()), SceneRunner(SceneSetup(), observations=str(tmp_path))
    for job in scene_jobs(OBJECTS, 1, seed=5):
        a = plain.observe(job)
        first, again = stored.observe(job), stored.observe(job)
        assert first.image is not None and again.image is None  # the second one was loaded, not cast
        for o in (first, again):
            _same_obs(a.obs, o.obs)
            assert np.array_equal(a.world_T_camera, o.world_T_camera)
            assert np.array_equal(a.settled.world_T_object, o.settled.world_T_object)
        assert again.perception_time == first.perception_time  # the time it took when it was computed
    assert len(list(tmp_path.glob("*.npz"))) == 2


def test_the_key_names_setup_object_and_seed(tmp_path):
    runner = SceneRunner(SceneSetup())
    can, box = runner.registry.get("can_01"), runner.registry.get("box_02")
    cache = ObservationCache(tmp_path, SceneSetup())
    other = ObservationCache(tmp_path, dataclasses.replace(SceneSetup(), camera=CameraConfig(noise_std=0.002)))
    keys = {cache.key(can, 1), cache.key(can, 2), cache.key(box, 1), other.key(can, 1)}
    assert len(keys) == 4
    assert cache.key(can, 1) == ObservationCache(tmp_path, SceneSetup()).key(can, 1)


def test_a_damaged_entry_is_computed_again(tmp_path):
    job = scene_jobs(OBJECTS[:1], 1, seed=0)[0]
    runner = SceneRunner(SceneSetup(), observations=str(tmp_path))
    a = runner.observe(job)
    (entry,) = tmp_path.glob("*.npz")
    entry.write_bytes(b"not an npz")
    b = runner.observe(job)
    assert b.image is not None  # computed, not loaded
    _same_obs(a.obs, b.obs)
    assert runner.observe(job).image is None  # and stored again


def test_an_evaluation_gives_the_same_records_with_stored_observations(tmp_path):
    cfg = EvalConfig(objects=OBJECTS, poses_per_object=1, planner="heuristic", seed=3)

    def records(name: str, **kw) -> list[dict]:
        evaluate(cfg, tmp_path / f"{name}.json", quiet=True, **kw)
        return [{k: v for k, v in r.items() if k != "plan_time_s"} for r in json.loads((tmp_path / f"{name}.json").read_text())["scenes"]]

    plain = records("plain")
    assert records("fill", observations=str(tmp_path / "obs")) == plain
    assert records("load", observations=str(tmp_path / "obs"), workers=2) == plain
    assert len(list((tmp_path / "obs").glob("*.npz"))) == len(plain)
