"""``activegrasp render``: pictures of a scene and of heuristic grasp trials (PNG)."""

from __future__ import annotations

from activegrasp.cli import _args

HELP = "pictures of a scene and of heuristic grasp trials (PNG)"


def add_arguments(p) -> None:
    p.add_argument("--object", required=True)
    p.add_argument("--scene-seed", type=_args.seed, default=0)
    p.add_argument("--grasps", type=_args.count(100), default=2, help="grasp trials to picture (default 2)")
    p.add_argument("--out", required=True, help="output folder")
    _args.objects_dir(p)
    _args.robot(p)
    _args.common(p, with_seed=False)


def run(args) -> dict:
    from activegrasp.pictures import render_scene

    return render_scene(args.object, args.scene_seed, args.out, n_grasps=args.grasps,
                        objects_dir=args.objects_dir, cache_dir=args.cache_dir, **_args.robot_settings(args))


def human(r: dict) -> str:
    lines = [f"pictures in {r['out_dir']}: {', '.join(r['written'])}"]
    if r["mujoco_pictures"] != "written":
        lines.append(f"MuJoCo pictures {r['mujoco_pictures']}; the point-cloud and voxel figures were written "
                     "(install libEGL or libOSMesa for the rest)")
    for g in r["grasps"]:
        lines.append(f"  grasp {g['grasp']} ({g['grasp_type']}, {g['face']}): " + ("success" if g["success"] else
                     (g["infeasible_reason"] if not g["feasible"] else "failure")) + f", lift {g['lift_height_m']:.3f} m")
    return "\n".join(lines)
