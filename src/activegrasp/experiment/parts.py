"""Several parts of one experiment in one command (``activegrasp experiment --parts seed-0,seed-1,... --out DIR``):
each part into ``DIR/<part>``, then their merge into ``DIR/merged``.

Locally the parts run one after the other in this process, the later ones reusing the first part's shared
stages (``--reuse``); with ``--backend ray`` each part is one Ray task (of ``workers`` CPUs, simulating in
processes of its own node) and they run side by side on the cluster's nodes, each rebuilding what it shares
(``DIR`` must be a folder every node sees). Every part runs its training with ``workers`` torch threads,
wherever it runs, so that parts run side by side give the records of the same parts run one after the other
on the same kind of machine. A part that stopped is resumed by running the command again. The merge takes the
parts even from a tree with uncommitted changes (this command made them all from one tree; the report marks it).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from activegrasp.errors import InputError
from activegrasp.experiment.config import ExperimentConfig

MERGED = "merged"


def _run_part(config: ExperimentConfig, out: str, workers: int, device: str, cache_dir: str | None, reuse: str | None) -> dict:
    """One part, where it is run (this process or a Ray worker): its records' summary."""
    import time

    import torch

    from activegrasp.experiment.runner import run_experiment
    from activegrasp.runtime import Runtime

    threads, t0 = torch.get_num_threads(), time.perf_counter()
    torch.set_num_threads(workers)  # the same arithmetic wherever the part runs
    try:
        r = run_experiment(config, out, runtime=Runtime(workers, None, device, cache_dir, True), reuse=reuse)
    finally:
        torch.set_num_threads(threads)
    r["wall_time_s"] = time.perf_counter() - t0
    import os
    import sys
    import time

    ray = sys.modules.get("ray")
    node = ray.get_runtime_context().get_node_id() if ray is not None and ray.is_initialized() else None
    return {"part": config.part, "out": r["out"], "stages": len(r["stages"]), "pid": os.getpid(), "node": node,
            "finished_at": time.time(), "wall_time_s": round(r["wall_time_s"], 1)}


def run_parts(config: ExperimentConfig, parts: list[str], out: str | Path, workers: int = 1, backend=None,
              device: str = "cpu", cache_dir: str | None = None, quiet: bool = False) -> dict:
    """Run ``parts`` of the experiment ``config`` (its ``part`` unset) into ``out/<part>`` and merge them into
    ``out/merged``; returns the parts' summaries and the merge's."""
    from activegrasp.experiment.merge import merge_parts
    from activegrasp.experiment.report import check_report_outputs, write_report
    from activegrasp.pipeline.executor import Backend

    if config.part is not None:
        raise InputError("--parts runs several parts; give it without --part")
    if not parts or len(set(parts)) != len(parts):
        raise InputError(f"--parts {','.join(parts)}: give distinct parts separated by commas")
    configs = [dataclasses.replace(config, part=p) for p in parts]  # each part checked here (seed-K, ablations, variance)
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise InputError(f"--out {out} is a file; give a folder for the parts and their merge")
    if out.is_dir():
        strangers = sorted(p.name for p in out.iterdir() if p.name not in {*parts, MERGED})
        if strangers:
            raise InputError(f"--out {out} holds {strangers[0]}, which is not one of these parts; give a new folder")
    check_report_outputs(out / MERGED)
    out.mkdir(parents=True, exist_ok=True)
    backend = Backend.of(backend)
    folders = [str(out / p) for p in parts]
    if backend.name == "ray":
        from activegrasp.pipeline import ray_executor

        ray = ray_executor._ray()
        started = ray_executor.start_ray(workers * len(parts), backend.ray_address)
        try:
            task = ray.remote(num_cpus=workers)(_run_part)
            summaries = ray.get([task.remote(c, f, workers, device, cache_dir, None) for c, f in zip(configs, folders, strict=True)])
        except ray.exceptions.RayTaskError as exc:  # a part's own error (bad input, a damaged folder): its one line
            cause = exc.cause if isinstance(getattr(exc, "cause", None), Exception) else exc
            raise cause if isinstance(cause, InputError) else InputError(f"a part failed on the cluster: {cause}") from None
        finally:
            if started:
                ray_executor.stop_ray()
    else:
        summaries = []
        for k, (c, f) in enumerate(zip(configs, folders, strict=True)):
            if not quiet:
                print(f"[parts] {c.part} into {f}", flush=True)
            summaries.append(_run_part(c, f, workers, device, cache_dir, folders[0] if k else None))
    merged = merge_parts(folders, out / MERGED, allow_dirty=True)  # one tree made them all, in this command
    return {"out": str(out), "parts": summaries, "merged": merged, "report": write_report(out / MERGED)}
