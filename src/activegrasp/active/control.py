"""The no-query control (``run_control``): Algorithm 1's update schedule from the initial model without the
queries, each update on the heuristic grasps of the training split, over :class:`ControlJournal`."""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
import torch

from activegrasp.active.config import ActiveConfig
from activegrasp.active.journal import (
    _read_jsonl,
    _start_run,
    encoder_store,
)
from activegrasp.active.updates import _probe, _update_round
from activegrasp.jsonl import append_jsonl, rewrite_jsonl
from activegrasp.models.grasp_model import (
    load_model,
    resolve_device,
    save_model,
)
from activegrasp.rng import child_seed
from activegrasp.timing import PartTimes

KEY_CONTROL = 0xC0A7


def run_control(config: ActiveConfig, model_path: str | Path, data_paths: list[str], out: str | Path,
                quiet: bool = False, device: str | torch.device = "cpu") -> dict:
    """The no-query control of Algorithm 1: its exact update schedule from the same initial model, with
    the queries removed. Round ``r``'s update sees ``queries_per_round`` heuristic grasps of the initial
    model's training split (drawn without replacement, seeded) in place of the round's queries; every
    ``full_update_every``-th round sees the training split alone. Same epochs, rates, batch sizes and
    update seeds as ``run_active``, so active - control is what the queries add. Resumes at the last
    round checkpoint; no simulation. With the recipe's ``final_fit`` fresh the run's final model is a fit from
    scratch on the initial data plus the queries, so the control's is the initial model itself: no rounds."""
    t_start = time.perf_counter()
    run = ControlJournal(config, model_path, data_paths, out, resolve_device(device))
    for r in run.rounds_left():
        full = (r + 1) % config.full_update_every == 0
        entry = run.update(r, full, run.empty if full else run.heuristic_in_place_of_queries(r))
        if not quiet:
            print(f"control round {r + 1}/{config.rounds}: {entry['update']} update on {entry['n_grasps']} grasps", file=sys.stderr,
                  flush=True)
    return run.finish(t_start)


class ControlJournal:
    """The no-query control's run folder: its identity, the model (the last checkpoint on a resume), the
    updates' log and the checkpoints."""

    def __init__(self, config: ActiveConfig, model_path, data_paths: list[str], out, device: torch.device) -> None:
        self.config, self.device = config, device
        (self.init_model, self.info, self.identity, self.run, _, self.heur,
         self.heldout) = _start_run(config, model_path, data_paths, out, device, control=True)
        self.prior_data = self.info["config"].get("prior_data", "success")
        self.k = self.run.completed_checkpoints()
        self.n_rounds = config.rounds if config.recipe_settings.final_fit == "online" else 0  # fresh: the initial model
        self.model = load_model(self.run.checkpoint(self.k), device)[0] if self.k else self.init_model
        self.empty = tuple(x[:0] for x in self.heur)
        self.probe = _probe(config, self.heur[0], self.heur[2])
        self.times, self.store_dir = PartTimes(), encoder_store(self.run, self.init_model)
        rewrite_jsonl(self.run.file("updates.jsonl"), [x for x in _read_jsonl(self.run.file("updates.jsonl")) if x["round"] < self.k])

    def rounds_left(self) -> range:
        return range(self.k, self.n_rounds)

    def heuristic_in_place_of_queries(self, r: int) -> tuple:
        """``queries_per_round`` grasps of the training split, drawn without replacement (seeded by the round)."""
        q, y, obj = self.heur
        rng = np.random.default_rng(child_seed(self.config.seed, KEY_CONTROL, r))
        sel = np.sort(rng.choice(len(y), size=min(self.config.queries_per_round, len(y)), replace=False))
        return q[sel], y[sel], obj[torch.from_numpy(sel)]

    def update(self, r: int, full: bool, new: tuple) -> dict:
        with self.times("training"):
            entry = _update_round(self.model, r, full, self.config, self.prior_data, self.device, self.probe, new, self.empty,
                                  self.heur, self.heldout)
        append_jsonl(self.run.file("updates.jsonl"), entry)
        with self.times("saving"):
            save_model(self.run.checkpoint(r + 1), self.model, {**self.info["config"], "control": self.identity["config"]},
                       self.info["datasets"], {"round": r + 1, "n_active": 0, "update": entry["update"],
                                               "n_update_grasps": entry["n_grasps"]}, encoder_store=self.store_dir)
        return entry

    def finish(self, t_start: float) -> dict:
        run = self.run
        if self.k < self.n_rounds or not run.file("final.pt").is_file():
            save_model(run.file("final.pt"), self.model, {**self.info["config"], "control": self.identity["config"]},
                       self.info["datasets"], {"rounds": self.n_rounds, "n_active": 0},
                       encoder_store=self.store_dir)
        return {"out": str(run.path), "final_model": str(run.file("final.pt")), "rounds": self.n_rounds,
                "n_training_split_grasps": int(len(self.heur[1])), "wall_time_s": time.perf_counter() - t_start,
                "time_parts_s": self.times.as_dict()}
