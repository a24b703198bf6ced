"""Plan one grasp with a model (``activegrasp plan``): in a simulated scene or from a sensor's cloud.

With a real cloud there is no simulator to ask about collisions, so the preshape is checked against a
proxy world made from what was seen: the table plane and the convex hull of the object points
extruded down to the table.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh

from activegrasp.errors import InputError
from activegrasp.geometry.transforms import make_transform, matrix_to_quat_wxyz
from activegrasp.hand_spec import JOINT_NAMES
from activegrasp.outputs import check_output, is_png
from activegrasp.perception.cloud_io import cloud_to_world, load_cloud, parse_camera_pose
from activegrasp.perception.observation import ObjectObservation, perceive
from activegrasp.pipeline.scene import SceneJob, SceneRunner, SceneSetup
from activegrasp.planning.config import MapConfig
from activegrasp.sim.objects import ObjectSpec, Part
from activegrasp.sim.scene import SceneConfig, SimWorld
from activegrasp.sim.trial import GraspTrial


def proxy_world(obs: ObjectObservation) -> tuple[SimWorld, object]:
    """A SimWorld holding the observed table and a hull of the observed object, and its state."""
    pts = obs.points_object.copy()
    bottom = pts.copy()
    bottom[:, 2] = -obs.size[2] / 2
    hull_pts = np.concatenate([pts, bottom]) + [0.0, 0.0, obs.size[2] / 2]
    hull = trimesh.convex.convex_hull(hull_pts)  # kept in the perceived frame (bottom at z = 0)
    parts = (Part("mesh", vertices=np.asarray(hull.vertices), faces=np.asarray(hull.faces)),)
    spec = ObjectSpec("observed_object", "dir", "proxy", parts, mass=0.3)
    table_z = obs.table_offset / obs.table_normal[2]
    c = obs.world_T_object[:3, 3]
    world = SimWorld(spec, SceneConfig(table_height=float(table_z), table_center_xy=(float(c[0]), float(c[1]))))
    T = make_transform(obs.world_T_object[:3, :3], c - obs.world_T_object[:3, 2] * obs.size[2] / 2)
    return world, world.place(T)


def _result(p, obs: ObjectObservation, attempts) -> dict:
    T = p.world_T_palm
    return {
        "palm_position_world": T[:3, 3].tolist(),
        "palm_quaternion_world_wxyz": matrix_to_quat_wxyz(T[:3, :3]).tolist(),
        "joints": {n: float(v) for n, v in zip(JOINT_NAMES, p.joints, strict=False)},
        "config": p.config.tolist(),
        "p_success": p.meta["p_success"],
        "log_prior": p.meta["log_prior"],
        "log_p_success": p.meta["log_p_success"],
        "objective": p.meta["objective"],
        "grasp_type": p.grasp_type,
        "objective_terms": {k: p.meta[k] for k in ("bald", "spread", "log_p_lcb") if k in p.meta},
        "time_s": attempts.time_s,
        "n_attempts": attempts.n_attempts,
        "rejected": attempts.reasons,
        "object_frame_world": obs.world_T_object.tolist(),
        "object_size_m": obs.size.tolist(),
    }


def _uncertainty(model, planner, obs: ObjectObservation, q: np.ndarray) -> dict:
    """The model's kind and what its members believe of the planned configuration."""
    import torch

    with torch.no_grad():
        qt = torch.as_tensor(q, dtype=torch.float32, device=model.q_mean.device)[None]
        obj = planner.object_features(obs).to(model.q_mean.device)
        logits = model.member_logits(qt, obj)
        u = {k: float(v[0]) for k, v in model.uncertainty(qt, obj).items()}
    return {"model_kind": model.kind, "n_members": model.n_members,
            "uncertainty": {"bald": u["bald"], "spread": u["spread"], "entropy": u["entropy"],
                            "p_success_members": torch.sigmoid(logits[:, 0]).cpu().tolist()}}


def plan_grasp(model_path: str, object_name: str | None = None, scene_seed: int = 0, cloud: str | None = None,
               camera_pose: str | None = None, objects_dir: str | None = None, execute: bool = False,
               render: str | None = None, seed: int = 0, map_config: MapConfig | None = None,
               cache_dir: str | None = None, device: str = "cpu", robot: str | None = None,
               robots_dir: str | None = None) -> dict:
    from activegrasp.models import load_model
    from activegrasp.planning.model_planner import ModelPlanner, plan_feasible

    if (object_name is None) == (cloud is None):
        raise InputError("give either --object NAME (a simulated scene) or --cloud FILE (a sensor's point cloud)")
    if execute and cloud is not None:
        raise InputError("--execute needs a simulated scene (--object NAME), not a cloud")
    if camera_pose is not None and cloud is None:
        raise InputError("--camera-pose is the pose of a --cloud's camera; a simulated scene (--object) has its own")
    if robot is not None and cloud is not None:
        raise InputError("--robot plans in a simulated scene (--object NAME); a --cloud's scene has the floating hand")
    if robot is not None:
        from activegrasp.sim.robot_identity import check_robot

        check_robot(robot, robots_dir)
    if render is not None:
        render = check_output(render, "--render", "a PNG picture", is_png)
    map_config = map_config or MapConfig()
    model, _ = load_model(model_path, device)
    planner = ModelPlanner(model, map_config)
    scene = None
    if object_name is not None:
        runner = SceneRunner(SceneSetup(objects_dir, robot=robot, robots_dir=robots_dir), cache_dir)
        observed = runner.observe(SceneJob(0, object_name, 0, scene_seed))
        world, trial, scene, obs = observed.world, observed.trial, observed.settled, observed.obs
    else:
        pts = load_cloud(cloud)
        T = parse_camera_pose(camera_pose) if camera_pose else None
        cam_pos = None if T is None else T[:3, 3]
        obs = perceive(cloud_to_world(pts, T), cam_pos)
        world, scene = proxy_world(obs)
        trial = GraspTrial(world)

    attempts = plan_feasible(lambda s: planner.plan_one(obs, s), lambda p: trial.check_collision(p.world_T_palm, p.joints, p.meta.get("arm_joints")),
                             seed, map_config.max_replans)
    if attempts.preshape is None:
        return {"planning_failure": True, "n_attempts": attempts.n_attempts, "rejected": attempts.reasons,
                "time_s": attempts.time_s, "object_size_m": obs.size.tolist()}
    p = attempts.preshape
    result = {"planning_failure": False, **_result(p, obs, attempts), **_uncertainty(model, planner, obs, p.config)}
    if execute:
        out = trial.run(scene, p.world_T_palm, p.joints)
        result["outcome"] = out.as_dict()
    if render:
        from activegrasp.pictures import preshape_picture

        result["picture"] = preshape_picture(world, trial, scene, p, Path(render), obs.world_T_object[:3, 3],
                                             f"planned {p.grasp_type} grasp, p(success) = {p.meta['p_success']:.2f}")
    return result
