"""The one builder of stored rows: a scene row and its grasp rows, as the store's columns name them
(:mod:`activegrasp.data.store`). ``collect``, ``evaluate`` and the active learner all build their
records here, so a field means the same wherever it is stored."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from activegrasp.data.store import ACTIVE_DEFAULTS, ARM_DEFAULTS
from activegrasp.geometry.transforms import matrix_to_quat_wxyz
from activegrasp.types import Preshape

if TYPE_CHECKING:  # this module needs no simulator: anything with these fields will do
    from activegrasp.pipeline.scene import ObservedScene
    from activegrasp.sim.trial import TrialOutcome


def scene_row(observed: ObservedScene, full_voxel: np.ndarray) -> dict:
    """The scene's row (``grasp_start`` and ``grasp_count`` are set by the store)."""
    job, settled, obs = observed.job, observed.settled, observed.obs
    return {
        "scene_index": job.index, "object": job.object_name, "object_set": observed.world.obj.set, "seed": job.seed,
        "placed_xy_yaw": settled.placed_xy_yaw, "world_T_object_true": settled.world_T_object,
        "world_T_object": obs.world_T_object, "world_T_camera": observed.world_T_camera, "size": obs.size,
        "voxel_edge": obs.voxel_edge, "voxel": obs.voxel.astype(np.uint8), "full_voxel": full_voxel.astype(np.uint8),
        "n_object_points": len(obs.points_object), "settled": int(settled.settled),
        "settle_time": observed.settle_time, "perception_time": observed.perception_time, "fault": "",
    }


def lost_scene_row(job, object_set: str, fault: str = "worker_died") -> dict:
    """The row of a scene whose process died each time it ran: recorded (so a resumed run does not
    try it again and the loss is visible), with no observation (NaN poses and size, empty grids)."""
    from activegrasp.data.store import GRID

    nan44 = np.full((4, 4), np.nan)
    return {
        "scene_index": job.index, "object": job.object_name, "object_set": object_set, "seed": job.seed,
        "placed_xy_yaw": np.full(3, np.nan), "world_T_object_true": nan44, "world_T_object": nan44,
        "world_T_camera": nan44, "size": np.full(3, np.nan), "voxel_edge": np.nan,
        "voxel": np.zeros(GRID, np.uint8), "full_voxel": np.zeros(GRID, np.uint8), "n_object_points": 0,
        "settled": 0, "settle_time": 0.0, "perception_time": 0.0, "fault": fault,
    }


def lost_grasp_row(scene_index: int, grasp_index: int, fault: str = "worker_died", active: dict | None = None) -> dict:
    """The row of a grasp trial that could not run (its process died): a failure with NaN pose."""
    return {**ACTIVE_DEFAULTS, **ARM_DEFAULTS, **(active or {}),
        "scene_row": -1, "scene_index": scene_index, "grasp_index": grasp_index,
        "config": np.full(14, np.nan), "world_T_palm": np.full((4, 4), np.nan), "palm_pos": np.full(3, np.nan),
        "palm_quat": np.full(4, np.nan), "joints": np.full(16, np.nan), "label": 0, "feasible": 0,
        "infeasible_reason": "", "lift_height": 0.0, "n_contacts": 0, "contact_links": 0, "slip": 0.0,
        "max_penetration": 0.0, "sim_time": 0.0, "unstable": 0, "fault": fault, "grasp_type": "", "planner": "",
        "face": "", "plan_time": 0.0, "trial_time": 0.0, "physics_time": 0.0,
    }


def grasp_row(scene_index: int, grasp_index: int, preshape: Preshape, outcome: TrialOutcome,
              plan_time: float, active: dict | None = None) -> dict:
    """One grasp trial's row (``scene_row`` is set by the store's writer). ``active`` holds the
    active-learning fields of a query (arm, round, query, reward, objective terms, model hash)."""
    p, out = preshape, outcome
    return {**ACTIVE_DEFAULTS, **_arm_fields(out.extras), **(active or {}),
        "scene_row": -1, "scene_index": scene_index, "grasp_index": grasp_index,
        "config": p.config, "world_T_palm": p.world_T_palm, "palm_pos": p.world_T_palm[:3, 3],
        "palm_quat": matrix_to_quat_wxyz(p.world_T_palm[:3, :3]), "joints": p.joints,
        "label": int(out.label), "feasible": int(out.feasible), "infeasible_reason": out.infeasible_reason,
        "lift_height": out.lift_height, "n_contacts": out.n_contacts, "contact_links": out.contact_links,
        "slip": out.slip, "max_penetration": out.max_penetration, "sim_time": out.sim_time,
        "unstable": int(out.unstable), "fault": out.fault, "grasp_type": out.grasp_type, "planner": p.planner,
        "face": p.meta.get("face", ""), "plan_time": plan_time, "trial_time": out.wall_time,
        "physics_time": out.physics_time,
    }


def _arm_fields(extras: dict) -> dict:
    """The arm columns from a trial on the arm (:mod:`activegrasp.sim.arm_trial`'s extras); the floating hand's defaults."""
    if "reachable" not in extras:
        return dict(ARM_DEFAULTS)
    q = np.asarray(extras.get("arm_joints") or [], dtype=float)
    contacts = ",".join(dict.fromkeys(extras.get("arm_contacts") or []))
    return {"reachable": int(bool(extras["reachable"])), "arm_joints": q if q.shape == (7,) else np.full(7, np.nan),
            "arm_contacts": contacts if len(contacts) <= 96 else contacts[:93] + "..."}


def jsonable_row(row: dict) -> dict:
    """The row with arrays as lists and numpy scalars as Python numbers (for JSON records)."""
    return {k: (v.tolist() if isinstance(v, np.ndarray) else v.item() if isinstance(v, np.generic) else v)
            for k, v in row.items()}
