"""Label trust (measured, not asserted): how far the oracle's labels can be trusted. On heuristic
grasps of the training objects: the label on repeat, with the physics timestep halved, and under the
stricter hold tests (``shake``, ``2g``) against the default static hold.

    python benchmarks/label_trust.py [--scenes 2] [--out benchmarks/results/label_trust.json]
"""

from __future__ import annotations

import argparse
import dataclasses

import numpy as np

from _common import write
from activegrasp.collect import CollectConfig, CollectWorker
from activegrasp.pipeline.scene import scene_jobs
from activegrasp.sim.catalogue import ObjectRegistry
from activegrasp.sim.trial import GraspTrial, TrialConfig


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", type=int, default=2, help="scenes per training object (6 grasps each)")
    ap.add_argument("--out", default="benchmarks/results/label_trust.json")
    args = ap.parse_args()
    names = tuple(ObjectRegistry.default().names("train"))
    w = CollectWorker(CollectConfig(objects=names[:1], scenes_per_object=1, grasps_per_scene=1))
    rows = []
    for job in scene_jobs(names, args.scenes, seed=77):
        o = w.scenes.observe(job)
        for p in w.planner.plan(o.obs, 6, o.streams.planner):
            base = w.scenes.execute(o, p)
            if not base.feasible:
                continue
            r = {"label": base.label, "repeat": w.scenes.execute(o, p).label}
            for ht in ("shake", "2g"):
                r[ht] = GraspTrial(o.world, dataclasses.replace(TrialConfig(), hold_test=ht)).run(o.settled, p.world_T_palm, p.joints).label
            m = o.world.model
            dt = m.opt.timestep
            m.opt.timestep = dt / 2
            try:
                r["half_dt"] = w.scenes.execute(o, p).label
            finally:
                m.opt.timestep = dt
            rows.append(r)
    y = np.array([r["label"] for r in rows], bool)

    def agree(k):
        v = np.array([r[k] for r in rows], bool)
        return {"agreement": round(float((v == y).mean()), 4), "successes_kept": round(float(v[y].mean()), 4) if y.any() else None,
                "new_successes": int((v & ~y).sum())}

    write(args.out, {"feasible_grasps": len(rows), "successes": int(y.sum()),
                     **{k: agree(k) for k in ("repeat", "half_dt", "shake", "2g")},
                     "bands": {"repeat_agreement": "== 1.0", "half_dt_agreement": ">= 0.90"}})


if __name__ == "__main__":
    main()
