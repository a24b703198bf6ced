"""What the issue-49 lever studies share: an experiment whose stages they run (resumable, recorded in its
``stages.json``), a model trained in a child process (its peak memory measured), every model evaluated on the
held-out training objects (the choice is made there) and on the test sets (reported), and the pooled table of a
lever's arms against a reference, paired over objects x seeds."""

from __future__ import annotations

import argparse
import dataclasses
import json
import resource
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path

import numpy as np

HELDOUT = "heldout"
"""The evaluation on each model's own held-out training objects (the training objects' folder, fresh poses)."""


def experiment(root: Path, scale: str, workers: int, objects_dir: str | None, **config):
    """The lever's experiment in ``root``: its settings, folder and test sets."""
    from activegrasp.experiment.config import ExperimentConfig
    from activegrasp.experiment.runner import _Experiment
    from activegrasp.runtime import Runtime

    cfg = ExperimentConfig(scale=scale, objects_dir=str(Path(objects_dir).resolve()) if objects_dir else None,
                           encoders="per-seed", **config)
    exp = _Experiment(cfg, root, Runtime(workers, quiet=False).resolved())
    exp.folder.open()
    return exp


def _train(args: tuple) -> dict:
    from activegrasp.experiment.runner import _train_summary
    from activegrasp.training import train_model

    sets, out, config, kw = args
    s = train_model(sets, out, config, quiet=True, **kw)
    return {**_train_summary(s), "heads_time_s": round(s["heads_time_s"], 2),
            "peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)}


def train(sets: list[str], out: Path, config, **kw) -> dict:
    """:func:`activegrasp.training.train_model` (with ``kw``: its encoder, its encoder store) in a child process: the
    summary and the child's peak memory [MB]."""
    out.parent.mkdir(parents=True, exist_ok=True)
    with ProcessPoolExecutor(1, mp_context=get_context("spawn")) as pool:
        return pool.submit(_train, (sets, out, config, {k: str(v) for k, v in kw.items()})).result()


def train_config(exp, k: int):
    """How the lever's models of seed ``k`` are trained: as the experiment trains its passive models, but every seed
    holding out seed 0's fifth of the training objects, so that the held-out evaluations of all seeds and arms are on
    the same objects (and pair)."""
    from activegrasp.training.train import split_objects

    held = split_objects(sorted(exp.train_objects), exp.train_config(0))[1]
    return dataclasses.replace(exp.train_config(k), heldout_objects=tuple(held))


def heldout_objects(model: Path) -> tuple[str, ...]:
    from activegrasp.models.grasp_model import read_checkpoint

    cfg = read_checkpoint(str(model), need_encoder=False)["config"]
    cfg = json.loads(cfg) if isinstance(cfg, str) else cfg
    return tuple(cfg.get("heldout_objects_resolved") or ())


def evaluations(exp, name: str, model: Path, sets: tuple[str, ...] | None = None, map_config=None,
                heldout: dict[str, tuple[tuple[str, ...], str | None]] | None = None) -> dict[str, Path]:
    """``model`` evaluated (one stage each) on its held-out training objects and every test set of ``exp`` (or
    ``sets`` of them), with the experiment's scenes and planner (or ``map_config``); set -> its record.
    ``heldout``: other held-out sets in place of the model's own (name -> objects and their folder)."""
    out = {}
    held = heldout if heldout is not None else {HELDOUT: (heldout_objects(model), exp.train_dir)}
    targets = {**{h: (objs, d, exp.sz.poses_large) for h, (objs, d) in held.items()}, **{
        s: (objs, d, exp.config.poses_of(s)) for s, (objs, d) in exp.test_sets.items()}}
    for set_name, (objects, objects_dir, poses) in targets.items():
        if sets is not None and set_name not in sets:
            continue
        f = exp.layout.root / "eval" / set_name / f"{name}.json"
        exp.stage(f"eval_{set_name}_{name}", lambda o=objects, d=objects_dir, p=poses, f=f: exp.evaluate(
            o, d, p, str(model), f, map_config=map_config), kind="eval", method=name, test_set=set_name)
        out[set_name] = f
    return out


def scenes(path: Path, seed) -> dict:
    """(seed, object, pose) -> success of an evaluation record."""
    return {(seed, sc["object"], int(sc["pose"])): bool(sc["success"]) for sc in json.loads(Path(path).read_text())["scenes"]}


def rate(keyed: dict) -> dict:
    from activegrasp.metrics import cluster_rate

    keys = list(keyed)
    return cluster_rate([keyed[k] for k in keys], [k[1] for k in keys], [repr(k[0]) for k in keys])


def against(arms: dict[str, dict], reference: str) -> dict:
    """Per arm (name -> keyed scenes of one test set): its success with the object x seed interval and, for every
    arm but ``reference``, its paired difference from it."""
    from activegrasp.metrics import paired_difference

    out = {}
    for name, keyed in arms.items():
        row = {"success": rate(keyed)}
        if name != reference and reference in arms:
            d = paired_difference(keyed, arms[reference])
            d.pop("per_object", None)
            row["minus_reference"] = d
        out[name] = row
    return out


def per_object(keyed: dict) -> dict[str, float]:
    objs = sorted({k[1] for k in keyed})
    return {o: float(np.mean([v for k, v in keyed.items() if k[1] == o])) for o in objs}


def diff_cells(d: dict | None) -> tuple[str, str, str, str]:
    """A paired difference's table cells: points, interval, p, verdict (a reference row's when None)."""
    if d is None:
        return ("-", "-", "-", "reference")
    return (f"{100 * d['difference']:+.1f}", f"[{100 * d['ci95'][0]:+.1f}, {100 * d['ci95'][1]:+.1f}]", f"{d['p_value']:.3f}",
            d["verdict"])


def write_report(out: Path, report: dict, md: str) -> None:
    """``report.json`` (with the machine), ``report.md`` and its offline ``report.html`` in ``out``."""
    from _common import write
    from activegrasp.experiment.report import _html

    out.mkdir(parents=True, exist_ok=True)
    write(out / "report.json", report)
    (out / "report.md").write_text(md)
    (out / "report.html").write_text(_html(md))


def main(doc: str, run: Callable, pool: Callable, run_options: Callable[[argparse.ArgumentParser], None],
         run_help: str = "collect, train and evaluate (resumable)") -> None:
    """A study's command line: ``run`` (``--out``, ``--scale``, ``--objects-dir``, ``--workers`` and the study's own
    ``run_options``) and ``pool FOLDER --out DIR``."""
    ap = argparse.ArgumentParser(description=doc.splitlines()[0])
    sub = ap.add_subparsers(dest="what", required=True)
    r = sub.add_parser("run", help=run_help)
    r.add_argument("--out", required=True)
    r.add_argument("--scale", default="paper", help="the experiment scale whose sizes, test sets, scenes and planner are used")
    r.add_argument("--objects-dir", default=None, help="the YCB meshes (a test set)")
    r.add_argument("--workers", type=int, default=2)
    run_options(r)
    p = sub.add_parser("pool", help="the table and report")
    p.add_argument("folder")
    p.add_argument("--out", required=True)
    args = ap.parse_args()
    (run if args.what == "run" else pool)(args)
