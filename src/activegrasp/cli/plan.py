"""``activegrasp plan``: one grasp by MAP inference in a model (simulated scene or real cloud)."""

from __future__ import annotations

from activegrasp.cli import _args

HELP = "plan one grasp by MAP inference in a model (simulated scene or real cloud)"


def add_arguments(p) -> None:
    p.add_argument("--model", required=True, help="model file (.pt) from activegrasp train")
    p.add_argument("--object", default=None, help="a simulated scene of this object ...")
    p.add_argument("--scene-seed", type=_args.seed, default=0, help="... placed as collect places scene seed S")
    p.add_argument("--cloud", default=None, help="... or a sensor's point cloud (.npy, .ply, .pcd) in metres")
    p.add_argument("--camera-pose", default=None, help="world_T_camera of the cloud: x,y,z,qw,qx,qy,qz or a 4x4 .npy/.txt "
                   "(without it the cloud's z axis must point up from the table)")
    p.add_argument("--execute", action="store_true", help="run the grasp trial in simulation and add the outcome")
    p.add_argument("--render", default=None, help="write a PNG of the planned grasp here")
    _args.objects_dir(p)
    _args.robot(p)
    _args.map_options(p)
    _args.device(p)
    _args.common(p)


def run(args) -> dict:
    from activegrasp.plan import plan_grasp

    r = plan_grasp(args.model, object_name=args.object, scene_seed=args.scene_seed, cloud=args.cloud,
                   camera_pose=args.camera_pose, objects_dir=args.objects_dir, execute=args.execute,
                   render=args.render, seed=args.seed, map_config=_args.map_config(args, args.model), cache_dir=args.cache_dir,
                   device=args.device, **_args.robot_settings(args))
    return {**r, "planner_from": args.planner_from}


def human(r: dict) -> str:
    if r["planning_failure"]:
        return (f"planning failure after {r['n_attempts']} attempts: {', '.join(r['rejected'])}\n"
                + _args.planner_line(r["planner_from"]))
    pos = ", ".join(f"{v:.3f}" for v in r["palm_position_world"])
    quat = ", ".join(f"{v:.3f}" for v in r["palm_quaternion_world_wxyz"])
    lines = [f"{r['grasp_type']} grasp, p(success) {r['p_success']:.3f}, log prior {r['log_prior']:.2f}, "
             f"objective {r['objective']:.2f}, planned in {r['time_s']:.3f} s ({r['n_attempts']} attempt(s))",
             f"  palm position [m] ({pos}), quaternion w,x,y,z ({quat})",
             f"  {r['model_kind']} of {r['n_members']}: BALD {r['uncertainty']['bald']:.3f} nats, members' p "
             + " ".join(f"{v:.2f}" for v in r["uncertainty"]["p_success_members"]),
             "  joints [rad] " + " ".join(f"{k}={v:.2f}" for k, v in r["joints"].items())]
    if "outcome" in r:
        o = r["outcome"]
        lines.append(f"  executed: {'SUCCESS' if o['label'] else 'failure'}, lift {o['lift_height']:.3f} m")
    if "picture" in r:
        lines.append(f"  picture: {r['picture']}")
    lines.append("  " + _args.planner_line(r["planner_from"]))
    return "\n".join(lines)
