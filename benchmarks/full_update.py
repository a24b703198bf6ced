"""Does the active learner's full update train as well as training on the same data from scratch
(issue 19)? From a paper-scale initial model, the heads are fitted to the initial sets plus two more
heuristic sets (new data, as a full update sees it) three ways: the paper recipe's full update (5
epochs at 1e-5, batch 16), the ensemble recipe's (warm start, 30 epochs on the passive step schedule
from 1e-3, bootstrap members) and fresh heads with the passive model's full schedule (90 epochs);
held-out objects (the initial model's own held-out split) judge them.

    python benchmarks/full_update.py RUN_DIR MODEL [--out benchmarks/results/full_update.json]
"""
import argparse
import copy
import time
from pathlib import Path

import numpy as np
import torch

from _common import write
from activegrasp.models import GraspModel, load_model
from activegrasp.training.data import load_grasp_data
from activegrasp.training.heads import HeadUpdateConfig, head_metrics, update_heads
from activegrasp.training.train import head_data


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run_dir", help="a folder with heuristic_0.h5 ... heuristic_6.h5 (ensemble_paper.py's)")
    ap.add_argument("model", help="the initial model (trained on heuristic_0..4)")
    ap.add_argument("--out", default="benchmarks/results/full_update.json")
    args = ap.parse_args()
    torch.set_num_threads(2)
    model, info = load_model(args.model)
    sets = [str(Path(args.run_dir) / f"heuristic_{i}.h5") for i in range(7)]
    data = load_grasp_data(sets)
    held = info["config"]["heldout_objects_resolved"]
    tr = np.flatnonzero(~np.isin(data.grasp_object, held))
    ho = np.flatnonzero(np.isin(data.grasp_object, held))
    obj_all = model.object_features(torch.from_numpy(data.voxels).float(), torch.from_numpy(data.sizes))
    prior_data = info["config"].get("prior_data", "success")
    train, heldout = head_data(data, tr, obj_all, prior_data), head_data(data, ho, obj_all, prior_data)
    res = {"model": args.model, "kind": model.kind, "n_members": model.n_members, "n_train": int(len(tr)), "n_heldout": int(len(ho)),
           "heldout_objects": held, "before": head_metrics(model, heldout, "heldout")}
    ways = {
        "paper_full_update": HeadUpdateConfig(epochs=5, lr=1e-5, prior_lr=1e-5, batch_size=16, prior_batch_size=16, seed=1),
        "ensemble_full_update": HeadUpdateConfig(epochs=30, lr=1e-3, prior_lr=1e-3, batch_size=128, prior_batch_size=64,
                                                 schedule="step", bootstrap=True, seed=1),
        "fresh_heads_passive_schedule": HeadUpdateConfig(epochs=90, lr=1e-3, prior_lr=1e-3, batch_size=128, prior_batch_size=64,
                                                         schedule="step", bootstrap=True, seed=1),
    }
    for name, upd in ways.items():
        if name.startswith("fresh"):
            torch.manual_seed(1)
            m = GraspModel(model.n_members)
            m.encoder.load_state_dict(model.encoder.state_dict())
            for b in ("q_mean", "q_std", "size_mean", "size_std"):
                getattr(m, b).copy_(getattr(model, b))
            m.eval()
        else:
            m = copy.deepcopy(model)
        t0 = time.perf_counter()
        update_heads(m, train, upd)
        res[name] = {**head_metrics(m, heldout, "heldout"), "time_s": round(time.perf_counter() - t0, 1)}
    write(args.out, res)


if __name__ == "__main__":
    main()
