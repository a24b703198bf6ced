"""The screen: changes of a recipe, each turned on alone, over learning seeds (``activegrasp screen``).

From the seed parts of one experiment (``experiment --part seed-K``, best with ``--encoders per-seed``), per
seed and per variant of :data:`VARIANTS`: the variant's active run from the part's initial model (the part's
training scenes, seed and heuristic data), its no-query control when it changes the updates, the final model
fitted from scratch exactly as the passive models are (the initial data plus the run's queries: what the
queries are worth as data), and every model evaluated on the part's test sets with the experiment's scenes.
The ``default`` variant is the part's own active run and control; what the part already evaluated (initial,
passive given 512 ... 2,048 extra random heuristic grasps, active round checkpoints) is read, not redone.

The folder holds ``screen.json`` (what it screens: the experiment's settings, the parts), ``stages.json``
(one record per finished stage: what it gave, its wall time, code and machine), ``s<K>/<variant>/`` (runs,
fitted models, evaluations), ``observations`` (the scenes seen, shared) and ``summary.json`` / ``summary.md``
(:mod:`activegrasp.experiment.screen_summary`). Killed and run again, it continues where it stopped; a variant
is more than ``STOP_BELOW`` under the default after two seeds is not run on later seeds (recorded as stopped).
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
import time
from pathlib import Path

from activegrasp.errors import InputError
from activegrasp.experiment.config import ExperimentConfig
from activegrasp.experiment.layout import FINISHED
from activegrasp.experiment.reading import read_json
from activegrasp.experiment.screen_variants import (
    DEFAULT,
    STOP_BELOW,
    VARIANTS,
    Variant,
    changing,
    eval_file,
    run_dir,
    variant_names,
)
from activegrasp.outputs import OwnedFolder, write_text_atomic
from activegrasp.portable import folder_ref, folder_refs, is_ref, portable, portable_tree, with_refs
from activegrasp.provenance import code_of, machine, machine_key, provenance

SCREEN_FORMAT, SCREEN_FORMAT_VERSION = "activegrasp.screen", 1
__all__ = ["DEFAULT", "VARIANTS", "Variant", "run_screen", "variant_names"]


class Part:
    """One finished seed part of the experiment: its settings, seed and folder."""

    def __init__(self, path: str | Path) -> None:
        self.root = Path(path)
        hint = "give the folder of a finished `activegrasp experiment --part seed-K`"
        meta = read_json(self.root / "experiment.json", hint=hint)
        stages = read_json(self.root / "stages.json", hint=hint)
        self.config_dict = meta.get("config") or {}
        part = self.config_dict.get("part")
        if not (isinstance(part, str) and part.startswith("seed-")):
            raise InputError(f"{self.root} is not a seed part (part {part!r}); {hint}")
        if FINISHED not in stages:
            raise InputError(f"{self.root} is unfinished (no {FINISHED!r} record); run its experiment command again to finish it")
        self.k = int(part[5:])
        self.stages = stages

    def settings(self) -> dict:
        """The experiment's settings but the part (its objects folders by reference)."""
        return {k: v for k, v in with_refs(self.config_dict).items() if k != "part"}

    def config(self, folders: tuple[str, ...] = ()) -> ExperimentConfig:
        """The part's settings, its objects folders found among ``folders`` by their reference."""
        fields = {f.name for f in dataclasses.fields(ExperimentConfig)}
        c = {k: (tuple(v) if isinstance(v, list) else v) for k, v in self.config_dict.items() if k in fields}
        for key in ("objects_dir", "train_objects_dir"):
            if is_ref(c.get(key)):
                found = [f for f in folders if Path(f).is_dir() and folder_ref(f) == c[key]]
                if not found:
                    raise InputError(f"{self.root} was run on the objects folder {c[key]}; give that folder with --objects-dir DIR "
                                     "(the same files: the reference is their content's digest)")
                c[key] = found[0]
        cfg = ExperimentConfig(**c)
        if json.loads(json.dumps(cfg.resolved(), sort_keys=True, default=str)) != \
                json.loads(json.dumps(with_refs(self.config_dict), sort_keys=True, default=str)):
            raise InputError(f"{self.root} was made by another version of activegrasp (its settings resolve differently here); "
                             "screen parts made by this version")
        return cfg


def _parts(paths) -> dict[int, Part]:
    parts = [Part(p) for p in paths]
    if not parts:
        raise InputError("give the folders of the experiment's seed parts")
    first = parts[0].settings()
    by_seed: dict[int, Part] = {}
    for p in parts:
        if p.settings() != first:
            diff = sorted(k for k in set(first) | set(p.settings()) if first.get(k) != p.settings().get(k))
            raise InputError(f"{p.root} is a part of another experiment (differs in: {', '.join(diff)}); screen the parts of one")
        if p.k in by_seed:
            raise InputError(f"{p.root} and {by_seed[p.k].root} are both seed {p.k}; give each seed once")
        by_seed[p.k] = p
    return dict(sorted(by_seed.items()))


class _Stages:
    """The screen's record of finished stages (append-only in effect: a stage is written once, when it ends)."""

    def __init__(self, path: Path, code: dict, machine_id: str, refs: dict[str, str] | None = None) -> None:
        self.path, self.code, self.machine, self.refs = path, code, machine_id, refs or {}
        self.records = read_json(path, hint="remove it to redo the screen") if path.is_file() else {}

    def run(self, name: str, fn, say) -> dict:
        if name in self.records:
            return self.records[name]
        say(f"{name} ...")
        t0, written_after = time.perf_counter(), time.time_ns() - 10**9
        rec = dict(fn() or {})
        rec.update(wall_time_s=round(time.perf_counter() - t0, 2), code=self.code, machine=self.machine)
        portable_tree(self.path.parent, self.refs, written_after, skip=(self.path.name,))  # the runs' records travel too
        self.records[name] = rec = portable(rec, self.path.parent, self.refs)
        write_text_atomic(self.path, json.dumps(self.records, indent=1, default=str))
        say(f"{name} done in {rec['wall_time_s']:.0f} s")
        return rec


def run_screen(parts, out: str | Path, variants: tuple[str, ...] | None = None, seeds: tuple[int, ...] | None = None,
               runtime=None, objects_dirs: tuple[str, ...] = ()) -> dict:
    """Run (or resume) the screen of ``variants`` over the seed parts ``parts`` into ``out``; returns its summary.
    ``objects_dirs``: the objects folders the parts name by reference."""
    from activegrasp.experiment.runner import _Experiment
    from activegrasp.experiment.screen_summary import write_summary
    from activegrasp.runtime import Runtime

    rt = (runtime or Runtime()).resolved()
    by_seed = _parts(p for p in parts if _is_seed_part(p))
    seeds = tuple(by_seed) if seeds is None else seeds
    missing = [k for k in seeds if k not in by_seed]
    if missing:
        raise InputError(f"--seeds {','.join(map(str, missing))}: no part of that seed given (parts: seeds "
                         f"{', '.join(map(str, by_seed))})")
    out = Path(out)
    first = next(iter(by_seed.values()))
    variants = changing(first.config(objects_dirs).recipe, variants)
    owned = OwnedFolder(out, "screen.json", SCREEN_FORMAT, SCREEN_FORMAT_VERSION, "activegrasp screen", key="experiment")
    owned.check(first.settings(), extra={"provenance": provenance()})
    records = _records_of_every_seed(out, parts, seeds, by_seed)
    exps = {k: _Experiment(by_seed[k].config(objects_dirs), by_seed[k].root, rt) for k in seeds}  # every part checked before a write
    for k, e in exps.items():
        if not e.layout.model("initial", k).is_file():
            raise InputError(f"{by_seed[k].root} lost its initial model {e.layout.model('initial', k).name}; run its part again "
                             "(or leave its seed out of --seeds: a records folder only feeds the summary)")
    owned.open()
    import torch  # noqa: F401 - loaded before the machine is read: its kernels and threads are part of it

    m = machine()
    stages = _Stages(out / "stages.json", code_of(provenance()), machine_key(m), folder_refs(*objects_dirs))
    meta = read_json(out / "screen.json", hint="remove the folder to start again")
    meta.setdefault("machines", {})[machine_key(m)] = m
    meta["parts"] = {**meta.get("parts", {}), **{str(k): os.path.relpath(by_seed[k].root.resolve(), out.resolve()).replace(os.sep, "/")
                                                  for k in seeds}}  # relative to the screen folder: the record travels
    write_text_atomic(out / "screen.json", json.dumps(meta, indent=1, default=str))

    def say(msg: str) -> None:
        if not rt.quiet:
            print(f"[screen {time.strftime('%H:%M:%S')}] {msg}", flush=True, file=sys.stderr)

    with rt.session():
        for k in seeds:
            for name in variants:
                before = _stopped(out, name, k, records) if name != DEFAULT else None
                if before:
                    why = f"more than {100 * STOP_BELOW:.0f} points under the default after seeds {', '.join(map(str, before))}"
                    stages.run(f"s{k}/{name}/stopped", lambda why=why: {"reason": why}, say)
                    continue
                _variant(exps[k], k, VARIANTS[name], out, stages, rt, say)
            write_summary(out, records)
    return write_summary(out, records)


def _is_seed_part(path) -> bool:
    meta = read_json(Path(path) / "experiment.json", hint="give a seed part's folder or a merged records folder")
    part = (meta.get("config") or {}).get("part")
    return isinstance(part, str) and part.startswith("seed-")


def _records_of_every_seed(out: Path, parts, seeds, by_seed) -> dict[int, Path]:
    """Seed -> where its part's records are read for the summary: the folders given (seed parts or merged records
    folders), else the folder the screen ran that seed from, if it is still there. A seed the screen holds whose
    records are nowhere is refused before anything runs."""
    from activegrasp.experiment.screen_summary import part_records

    given = part_records(parts, out)
    given.update({k: by_seed[k].root for k in seeds})
    meta = read_json(out / "screen.json") if (out / "screen.json").is_file() else {}
    found = dict(given)
    for k, path in ((int(k), Path(p)) for k, p in meta.get("parts", {}).items()):
        if k in found:
            continue
        if not (path / "stages.json").is_file():
            raise InputError(f"{out} holds seed {k}, whose part was read from {path} and is gone; give that part's folder "
                             "or its records (a merged records folder, e.g. a checked-in one) as a PART too")
        found[k] = path
    return found


def _stopped(out: Path, name: str, k: int, records: dict[int, Path] | None = None) -> list[int] | None:
    """The seeds after which variant ``name`` stops before seed ``k`` (two or more others done, its online model more
    than ``STOP_BELOW`` under the default's over them), or None: it runs. A seed it already began is finished."""
    from activegrasp.experiment.screen_summary import online_minus_default, variant_seeds

    done = [s for s in variant_seeds(out, name, records) if s != k]
    if len(done) < 2 or (out / "stages.json").is_file() and any(key.startswith(f"s{k}/{name}/") for key in
                                                                read_json(out / "stages.json")):
        return None
    d = online_minus_default(out, name, done, records)
    return done if d is not None and d < -STOP_BELOW else None


def _evaluated(summary: dict, record: Path) -> dict:
    """An evaluation's summary, once its outcomes are written beside its record."""
    from activegrasp.experiment.screen_summary import write_outcomes

    write_outcomes(record)
    return summary


def online_rounds(exp) -> list[int]:
    """The round checkpoints screened beside the final model: a quarter and half of the rounds (512 and 1,024
    queries at paper scale)."""
    return exp.quarters()[:2]


def _query_objects(exp, initial: Path, v: Variant) -> dict:
    """A judged variant queries the training objects but the initial model's held-out ones, which its judge plans on."""
    if not v.changes.get("judge_scenes"):
        return {}
    from activegrasp.models import load_model

    held = set(load_model(initial)[1]["config"].get("heldout_objects_resolved") or ())
    return {"objects": tuple(o for o in exp.train_objects if o not in held)}


def _variant(exp, k: int, v: Variant, out: Path, stages: _Stages, rt, say) -> None:
    from activegrasp.active import SimOracle, run_active, run_control
    from activegrasp.training import train_model

    L, d = exp.layout, run_dir(out, k, v.name)
    initial = L.model("initial", k)
    initial_sets = [str(L.heuristic_set(i)) for i in range(exp.sz.initial_sets)]
    observations = out / "observations"

    def fit(data: list[str], path: Path, encoder: Path, cfg=None) -> dict:
        """A model fitted as the part's models are (its training settings unless ``cfg``) on ``encoder``'s encoder."""
        from activegrasp.experiment.runner import _train_summary

        d.mkdir(parents=True, exist_ok=True)
        return _train_summary(train_model(data, path, cfg or exp.train_config(k), encoder=str(encoder), quiet=True,
                                          encoder_store=out / f"s{k}" / "encoders"))

    if v.own_initial:  # the part's initial model refitted with the variant's training changes (its encoder kept)
        part_initial, initial = initial, d / "initial.pt"
        cfg = dataclasses.replace(exp.train_config(k), **v.train_changes)
        stages.run(f"s{k}/{v.name}/initial", lambda: fit(initial_sets, initial, part_initial, cfg), say)
    if v.name == DEFAULT:
        active = L.run_dir("active", k)
    else:
        active = d / "active"
        acfg = exp.active_config(k, **({"strategy": v.strategy} if v.strategy else {}), recipe_changes=dict(v.changes),
                                 **_query_objects(exp, initial, v))

        def run() -> dict:
            with SimOracle(acfg.setup, observations=str(observations), **rt.sim) as oracle:
                return run_active(acfg, initial, initial_sets, active, oracle, quiet=True, device=rt.device)

        stages.run(f"s{k}/{v.name}/active", run, say)
        if v.own_control:
            stages.run(f"s{k}/{v.name}/control", lambda: run_control(acfg, initial, initial_sets, d / "control", quiet=True,
                                                                     device=rt.device), say)

    def fresh() -> dict:  # the initial data and the queries, fitted as the passive models are
        from activegrasp.experiment.screen_summary import query_entropy

        rec = fit([*initial_sets, str(active / "active.h5")], d / "fresh.pt", initial)
        return {**rec, **query_entropy(active / "active.h5")}  # recorded: the table needs no dataset

    stages.run(f"s{k}/{v.name}/fresh", fresh, say)
    models = {"fresh": d / "fresh.pt", **({"initial": initial} if v.own_initial else {})}
    M = exp.sz.queries_per_round
    for n in (r * M for r in online_rounds(exp)):  # the same fit of what the run had asked after n queries
        def fresh_n(n=n) -> dict:
            from activegrasp.experiment.runner import first_queries

            first = d / f"queries_n{n}.h5"
            first_queries(active / "active.h5", n, first)
            return fit([*initial_sets, str(first)], d / f"fresh_n{n}.pt", initial)

        stages.run(f"s{k}/{v.name}/fresh_n{n}", fresh_n, say)
        models[f"fresh_n{n}"] = d / f"fresh_n{n}.pt"
    if v.name != DEFAULT:
        models.update({f"online_n{r * M}": active / "checkpoints" / f"round_{r:04d}.pt" for r in online_rounds(exp)})
        models["online"] = active / "final.pt"
        if v.own_control:
            models["control"] = d / "control" / "final.pt"
    for set_name, (objects, objects_dir) in exp.test_sets.items():
        for model, path in models.items():
            f = eval_file(out, k, v.name, set_name, model)
            stages.run(f"s{k}/{v.name}/eval/{set_name}/{model}",
                       lambda f=f, path=path, objects=objects, objects_dir=objects_dir, set_name=set_name:
                       _evaluated(exp.evaluate(objects, objects_dir, exp.config.poses_of(set_name), str(path), f,
                                               observations=observations), f), say)
