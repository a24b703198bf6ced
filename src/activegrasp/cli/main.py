"""``activegrasp`` command line. Every command is a thin wrapper over one library function.

Conventions: ``--json`` prints one JSON object (the result summary) as the last line of stdout;
progress bars go to stderr and are quiet when stderr is not a terminal or with ``--quiet``; exit
code 0 on success, 2 on bad input (one-line message), 1 on any other failure.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from activegrasp.errors import ActiveGraspError, InputError


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2
        self.exit(2, f"{self.prog}: error: {message}\n")


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer (expected a positive integer)") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"{v} is not positive (expected a positive integer)")
    return v


def _nonneg_int(text: str) -> int:
    v = _int(text)
    if v < 0:
        raise argparse.ArgumentTypeError(f"{v} is negative (expected an integer >= 0)")
    return v


def _positive_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number (expected a positive number)") from None
    if not v > 0:
        raise argparse.ArgumentTypeError(f"{v} is not positive (expected a positive number)")
    return v


def _int(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None


def _emit(result: dict, as_json: bool, human: str) -> None:
    if as_json:
        print(json.dumps(result, default=_jsonable))
    else:
        print(human)


def _jsonable(x):
    import numpy as np

    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    return str(x)


def _common(p: argparse.ArgumentParser, seed: bool = True, workers: bool = False) -> None:
    p.add_argument("--json", action="store_true", help="print the result summary as one JSON object (last line)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    if seed:
        p.add_argument("--seed", type=_int, default=0, help="master seed (default 0)")
    if workers:
        p.add_argument("--workers", type=_positive_int, default=1, help="parallel processes (default 1)")


def _objects_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--objects-dir", default=None, help="folder of mesh objects (YCB layout or plain meshes)")
    p.add_argument("--cache-dir", default=None, help="where convex decompositions are cached (default ~/.cache/activegrasp)")


def _map_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--prior-weight", type=float, default=0.5, help="weight of log p(q | z) in the objective (default 0.5)")
    p.add_argument("--starts", type=_positive_int, default=16, help="prior samples optimised together (default 16)")
    p.add_argument("--max-iter", type=_positive_int, default=40, help="L-BFGS-B iterations (default 40)")
    p.add_argument("--position-margin", type=_positive_float, default=0.15, help="palm box: object extents / 2 + this [m]")
    p.add_argument("--max-replans", type=_positive_int, default=5, help="plans tried when the preshape collides (default 5)")


def _map_config(args):
    from activegrasp.planning.map_inference import MapConfig

    return MapConfig(prior_weight=args.prior_weight, n_starts=args.starts, max_iter=args.max_iter,
                     position_margin=args.position_margin, max_replans=args.max_replans)


def build_parser() -> argparse.ArgumentParser:
    ap = _Parser(prog="activegrasp", description="Multi-fingered active grasp learning in MuJoCo simulation.")
    sub = ap.add_subparsers(dest="command", required=True, parser_class=_Parser)

    p = sub.add_parser("objects", help="list the objects (built-in train/test sets and --objects-dir)")
    p.add_argument("--set", default="all", choices=["all", "train", "test", "dir"], help="which set (default all)")
    _objects_args(p)
    _common(p, seed=False)

    p = sub.add_parser("collect", help="collect grasp trials with a planner into an HDF5 dataset (resumable)")
    p.add_argument("--objects", default="train", help="train, test, dir, all or a comma-separated list of names")
    p.add_argument("--scenes-per-object", type=_positive_int, default=2)
    p.add_argument("--grasps-per-scene", type=_positive_int, default=3)
    p.add_argument("--planner", default="heuristic", help="grasp planner (heuristic)")
    p.add_argument("--out", required=True, help="dataset file (.h5); an existing one is resumed, never overwritten")
    _objects_args(p)
    _common(p, workers=True)

    p = sub.add_parser("info", help="summarise a dataset")
    p.add_argument("file")
    _common(p, seed=False)

    p = sub.add_parser("train", help="train the grasp model (encoder, success classifier, MDN prior) on datasets")
    p.add_argument("--data", action="append", required=True, help="dataset file (.h5); repeat for several")
    p.add_argument("--out", required=True, help="model file (.pt); curves, plot and metrics are written beside it")
    p.add_argument("--epochs", type=_positive_int, default=90, help="epochs of the classifier and the prior (default 90)")
    p.add_argument("--batch-size", type=_positive_int, default=128, help="classifier batch (default 128)")
    p.add_argument("--prior-batch-size", type=_positive_int, default=64, help="MDN batch (default 64)")
    p.add_argument("--lr", type=_positive_float, default=1e-3, help="classifier learning rate (default 1e-3, /10 at 1/3 and 2/3)")
    p.add_argument("--prior-lr", type=_positive_float, default=1e-3, help="MDN learning rate (default 1e-3)")
    p.add_argument("--ae-epochs", type=_nonneg_int, default=30, help="autoencoder pre-training epochs (default 30)")
    p.add_argument("--ae-lr", type=_positive_float, default=1e-3)
    p.add_argument("--encoder", default=None, help="reuse the frozen encoder of this model file instead of pre-training")
    p.add_argument("--heldout-fraction", type=float, default=0.2, help="share of objects held out (default 0.2)")
    p.add_argument("--heldout-objects", default="", help="comma-separated held-out objects (overrides the fraction)")
    p.add_argument("--class-weight", default="none", choices=["none", "balanced"])
    p.add_argument("--prior-data", default="success", choices=["all", "success"], help="grasps the prior is fitted to (default success)")
    p.add_argument("--exclude-infeasible", action="store_true", help="leave colliding preshapes out of training")
    p.add_argument("--device", default="cpu", help="cpu, cuda, cuda:N or auto (default cpu)")
    _common(p)

    p = sub.add_parser("plan", help="plan one grasp by MAP inference in a model (simulated scene or real cloud)")
    p.add_argument("--model", required=True, help="model file (.pt) from activegrasp train")
    p.add_argument("--object", default=None, help="a simulated scene of this object ...")
    p.add_argument("--scene-seed", type=_int, default=0, help="... placed as collect places scene seed S")
    p.add_argument("--cloud", default=None, help="... or a sensor's point cloud (.npy, .ply, .pcd) in metres")
    p.add_argument("--camera-pose", default=None, help="world_T_camera of the cloud: x,y,z,qw,qx,qy,qz or a 4x4 .npy/.txt "
                   "(without it the cloud's z axis must point up from the table)")
    p.add_argument("--execute", action="store_true", help="run the grasp trial in simulation and add the outcome")
    p.add_argument("--render", default=None, help="write a PNG of the planned grasp here")
    _objects_args(p)
    _map_args(p)
    _common(p)

    p = sub.add_parser("evaluate", help="success rates of a model or the heuristic on an object set, same scenes for all")
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--model", default=None, help="model file (.pt)")
    g.add_argument("--planner", default=None, choices=["heuristic"], help="evaluate the heuristic planner instead")
    p.add_argument("--objects", default="test", help="test, train, dir, all or a comma-separated list (default test)")
    p.add_argument("--poses-per-object", type=_positive_int, default=5)
    p.add_argument("--out", default=None, help="write the full results (every scene) to this JSON file")
    _objects_args(p)
    _map_args(p)
    _common(p, workers=True)

    p = sub.add_parser("render", help="pictures of a scene and of heuristic grasp trials (PNG)")
    p.add_argument("--object", required=True)
    p.add_argument("--scene-seed", type=_int, default=0)
    p.add_argument("--grasps", type=_positive_int, default=2, help="grasp trials to picture (default 2)")
    p.add_argument("--out", required=True, help="output folder")
    _objects_args(p)
    _common(p, seed=False)
    return ap


def cmd_train(args) -> dict:
    from activegrasp.training import TrainConfig, train_model

    config = TrainConfig(
        epochs=args.epochs, batch_size=args.batch_size, prior_batch_size=args.prior_batch_size, lr=args.lr,
        prior_lr=args.prior_lr, ae_epochs=args.ae_epochs, ae_lr=args.ae_lr, heldout_fraction=args.heldout_fraction,
        heldout_objects=tuple(s for s in args.heldout_objects.split(",") if s), class_weight=args.class_weight,
        prior_data=args.prior_data, include_infeasible=not args.exclude_infeasible, seed=args.seed, device=args.device,
    )
    return train_model(args.data, args.out, config, encoder=args.encoder, quiet=args.quiet)


def cmd_plan(args) -> dict:
    from activegrasp.plan import plan_grasp

    return plan_grasp(args.model, object_name=args.object, scene_seed=args.scene_seed, cloud=args.cloud,
                      camera_pose=args.camera_pose, objects_dir=args.objects_dir, execute=args.execute,
                      render=args.render, seed=args.seed, map_config=_map_config(args), cache_dir=args.cache_dir)


def cmd_evaluate(args) -> dict:
    from activegrasp.evaluation.evaluate import EvalConfig, evaluate
    from activegrasp.sim.objects import ObjectRegistry

    reg = ObjectRegistry.default(args.objects_dir, cache_dir=args.cache_dir)
    names = tuple(o.name for o in reg.select(args.objects))
    config = EvalConfig(objects=names, poses_per_object=args.poses_per_object,
                        planner="model" if args.model else "heuristic",
                        model_path=str(Path(args.model).resolve()) if args.model else None, seed=args.seed,
                        objects_dir=str(Path(args.objects_dir).resolve()) if args.objects_dir else None,
                        map=_map_config(args))
    if args.model:
        from activegrasp.models import load_model

        load_model(config.model_path)  # fail early on a bad model file
    return evaluate(config, args.out, workers=args.workers, quiet=args.quiet, cache_dir=args.cache_dir)


def cmd_objects(args) -> dict:
    from activegrasp.sim.objects import ObjectRegistry

    reg = ObjectRegistry.default(args.objects_dir, cache_dir=args.cache_dir)
    objs = [o for o in reg if args.set == "all" or o.set == args.set]
    return {"objects": [o.summary() for o in objs], "n_objects": len(objs)}


def cmd_collect(args) -> dict:
    from activegrasp.collect import CollectConfig, collect
    from activegrasp.sim.objects import ObjectRegistry

    out = Path(args.out)
    if out.suffix.lower() not in (".h5", ".hdf5"):
        raise InputError(f"--out {out} must end in .h5 or .hdf5")
    reg = ObjectRegistry.default(args.objects_dir, cache_dir=args.cache_dir)
    names = tuple(o.name for o in reg.select(args.objects))
    config = CollectConfig(
        objects=names,
        scenes_per_object=args.scenes_per_object,
        grasps_per_scene=args.grasps_per_scene,
        planner=args.planner,
        seed=args.seed,
        objects_dir=str(Path(args.objects_dir).resolve()) if args.objects_dir else None,
    )
    return collect(config, out, workers=args.workers, quiet=args.quiet, cache_dir=args.cache_dir)


def cmd_info(args) -> dict:
    from activegrasp.data.store import dataset_info

    return dataset_info(args.file)


def cmd_render(args) -> dict:
    from activegrasp.pictures import render_scene

    return render_scene(args.object, args.scene_seed, args.out, n_grasps=args.grasps,
                        objects_dir=args.objects_dir, cache_dir=args.cache_dir)


def _human(command: str, r: dict) -> str:
    if command == "objects":
        lines = [f"{'name':24s} {'set':5s} {'category':9s} {'extents [cm]':>20s} {'mass [kg]':>9s}"]
        for o in r["objects"]:
            ext = " x ".join(f"{e * 100:.1f}" for e in o["extents_m"])
            lines.append(f"{o['name']:24s} {o['set']:5s} {o['category']:9s} {ext:>20s} {o['mass_kg']:9.3f}")
        return "\n".join(lines)
    if command in ("collect", "info"):
        lines = [
            f"{r['path']}: {r['n_scenes']} scenes, {r['n_grasps']} grasps, {r['n_success']} successes "
            f"({r['success_rate']:.1%}; {r['success_rate_feasible']:.1%} of feasible), {r['n_infeasible']} infeasible",
        ]
        if command == "collect":
            lines.append(f"this run: {r['scenes_this_run']} scenes, {r['trials_this_run']} trials in {r['wall_time_s']:.1f} s "
                         f"with {r['workers']} worker(s)" + (f", resumed after scene {r['resumed_from_scene']}" if r["resumed_from_scene"] else ""))
        for name, o in r["objects"].items():
            lines.append(f"  {name:24s} {o['n_success']:4d}/{o['n_grasps']:<4d} success  {o['n_infeasible']:4d} infeasible")
        return "\n".join(lines)
    if command == "train":
        keys = ("roc_auc", "accuracy", "brier", "ece", "mdn_nll")
        lines = [f"model {r['model']} ({r['n_train_grasps']} training grasps on {len(r['train_objects'])} objects, "
                 f"{r['n_heldout_grasps']} held-out grasps on {len(r['heldout_objects'])} objects) in {r['wall_time_s']:.1f} s"]
        for split in ("train", "heldout"):
            if f"{split}.n" in r:
                lines.append(f"  {split:8s} " + "  ".join(f"{k} {r[f'{split}.{k}']:.3f}" for k in keys))
        lines.append(f"  curves: {r['curves_csv']}, {r['curves_png']}")
        return "\n".join(lines)
    if command == "plan":
        if r["planning_failure"]:
            return f"planning failure after {r['n_attempts']} attempts: {', '.join(r['rejected'])}"
        pos = ", ".join(f"{v:.3f}" for v in r["palm_position_world"])
        quat = ", ".join(f"{v:.3f}" for v in r["palm_quaternion_world_wxyz"])
        lines = [f"{r['grasp_type']} grasp, p(success) {r['p_success']:.3f}, log prior {r['log_prior']:.2f}, "
                 f"objective {r['objective']:.2f}, planned in {r['time_s']:.3f} s ({r['n_attempts']} attempt(s))",
                 f"  palm position [m] ({pos}), quaternion w,x,y,z ({quat})",
                 "  joints [rad] " + " ".join(f"{k}={v:.2f}" for k, v in r["joints"].items())]
        if "outcome" in r:
            o = r["outcome"]
            lines.append(f"  executed: {'SUCCESS' if o['label'] else 'failure'}, lift {o['lift_height']:.3f} m")
        if "picture" in r:
            lines.append(f"  picture: {r['picture']}")
        return "\n".join(lines)
    if command == "evaluate":
        def fmt(b):
            if not b["n"]:
                return "   -   "
            return f"{b['success_rate']:6.1%} [{b['ci95'][0]:.0%}, {b['ci95'][1]:.0%}] ({b['successes']}/{b['n']})"
        lines = [f"{'object':24s} {'success':>24s}   {'side':>24s}   {'overhead':>24s}  plan fails"]
        for name, b in [*r["objects"].items(), ("ALL", r["overall"])]:
            lines.append(f"{name:24s} {fmt(b):>24s}   {fmt(b['side']):>24s}   {fmt(b['overhead']):>24s}  {b['planning_failures']}")
        t = r["plan_time_s"]
        lines.append(f"planning time per grasp: median {t['p50']:.3f} s, 90th percentile {t['p90']:.3f} s")
        if r["overall"]["mean_predicted_success"] is not None:
            lines.append(f"mean predicted success {r['overall']['mean_predicted_success']:.3f} vs observed "
                         f"{r['overall']['observed_success_executed']:.3f} (executed grasps)")
        return "\n".join(lines)
    if command == "render":
        lines = [f"pictures in {r['out_dir']}: {', '.join(r['written'])}"]
        if r["mujoco_pictures"] != "written":
            lines.append(f"MuJoCo pictures {r['mujoco_pictures']} (set MUJOCO_GL=osmesa or egl and install the GL library)")
        for g in r["grasps"]:
            lines.append(f"  grasp {g['grasp']} ({g['grasp_type']}, {g['face']}): " + ("success" if g["success"] else
                         (g["infeasible_reason"] if not g["feasible"] else "failure")) + f", lift {g['lift_height_m']:.3f} m")
        return "\n".join(lines)
    return json.dumps(r, default=_jsonable)


COMMANDS = {"objects": cmd_objects, "collect": cmd_collect, "info": cmd_info, "train": cmd_train, "plan": cmd_plan,
            "evaluate": cmd_evaluate, "render": cmd_render}


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        result = COMMANDS[args.command](args)
    except InputError as exc:
        print(f"activegrasp {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except ActiveGraspError as exc:
        print(f"activegrasp {args.command}: failed: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"activegrasp {args.command}: interrupted; run the same command again to resume", file=sys.stderr)
        return 130
    _emit(result, args.json, _human(args.command, result))
    return 0
