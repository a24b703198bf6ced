"""Size-vector error per object, from one simulated view (measured, not asserted).

For every built-in object (and every mesh of ``--ycb`` when present) over a few scenes: the perceived
size vector against (a) the true extents of the object in the perceived frame and (b) the extents of
what the camera can see of it (noise-free ray hits above the table-contact band). Writes JSON.

    python benchmarks/perception_report.py [--out benchmarks/results/perception.json]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from activegrasp.geometry.transforms import invert_transform, transform_points
from activegrasp.perception import PerceptionConfig, perceive
from activegrasp.sim.camera import CameraConfig, DepthCamera
from activegrasp.sim.catalogue import ObjectRegistry
from activegrasp.sim.scene import SimWorld


def errors_for(obj, scenes: int) -> dict:
    world = SimWorld(obj)
    cam, clean_cam = DepthCamera(), DepthCamera(CameraConfig(noise_std=0.0, noise_quadratic=0.0))
    band = PerceptionConfig().min_height
    e_true, e_vis = [], []
    for s in range(scenes):
        scene = world.settle(100 + s)
        img = cam.capture(world, s)
        obs = perceive(img.points, img.world_T_camera[:3, 3])
        to_obj = invert_transform(obs.world_T_object)
        surf = transform_points(scene.world_T_object, obj.sample_surface(0.002))
        t = transform_points(to_obj, surf)
        e_true.append(obs.size - (t.max(0) - t.min(0)))
        clean = clean_cam.capture(world, 0)
        v = transform_points(to_obj, clean.points[world.object_geom_mask[clean.geom_ids]])
        v = v[v[:, 2] > -obs.size[2] / 2 + band]
        lo, hi = v.min(0), v.max(0)
        lo[2] = -obs.size[2] / 2
        e_vis.append(obs.size - (hi - lo))
    e_true, e_vis = np.array(e_true), np.array(e_vis)
    return {
        "set": obj.set,
        "true_extents_cm": [round(float(x) * 100, 1) for x in obj.extents],
        "mean_abs_error_vs_true_cm": [round(float(x) * 100, 2) for x in np.abs(e_true).mean(0)],
        "max_abs_error_vs_visible_cm": round(float(np.abs(e_vis).max()) * 100, 2),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="benchmarks/results/perception.json")
    ap.add_argument("--ycb", default=str(Path(__file__).resolve().parents[2] / "shared" / "objects" / "ycb"))
    ap.add_argument("--scenes", type=int, default=3)
    args = ap.parse_args()
    reg = ObjectRegistry.default(args.ycb if Path(args.ycb).is_dir() else None)
    report = {o.name: errors_for(o, args.scenes) for o in reg}
    worst_vis = max(r["max_abs_error_vs_visible_cm"] for r in report.values())
    summary = {"n_objects": len(report), "worst_error_vs_visible_cm": worst_vis, "objects": report}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(summary, indent=1))
    for name, r in report.items():
        print(f"{name:24s} {r['set']:5s} true {r['true_extents_cm']} |err| vs true {r['mean_abs_error_vs_true_cm']} cm, "
              f"max |err| vs visible {r['max_abs_error_vs_visible_cm']} cm")
    print(json.dumps({k: v for k, v in summary.items() if k != "objects"}))


if __name__ == "__main__":
    main()
