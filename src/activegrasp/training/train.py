"""Supervised training of the grasp model (``activegrasp train``), one linear loop.

1. Load the datasets; hold out whole objects (no object in both splits).
2. Encoder: reuse one (``encoder``) or pre-train the shape-completion autoencoder (partial -> full
   grid, binary cross-entropy + L2 on the last decoder kernel) on the training objects' scenes; then
   freeze it and compute every scene's 100-D code once.
3. Success classifier on (q, code, size), sigmoid cross-entropy, Adam, learning rate divided by 10 at
   1/3 and 2/3 of the epochs (the authors' 1e-3 / 1e-4 / 1e-5 at epochs 0 / 30 / 60 of 90).
4. MDN prior on the same codes, negative log-likelihood, same schedule.
5. Metrics on training and held-out objects; checkpoint, curves (CSV + PNG) and metrics beside it.

Class imbalance (about a third successes): by default the loss is *not* re-weighted, so the output
stays a calibrated probability, which the planner's log p(success) and the uncertainty arm's
p = 0.5 rely on; ranking (ROC-AUC) is unaffected by the prior class ratio. ``class_weight="balanced"``
weights successes by n_fail / n_success instead; the metrics file shows what each choice gives.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from activegrasp.errors import DatasetError, InputError, ModelError, ParameterError
from activegrasp.models.grasp_model import (
    GraspModel,
    load_model,
    model_encoder_digest,
    read_checkpoint,
    resolve_device,
    save_model,
)
from activegrasp.outputs import atomic_path, check_output, write_text_atomic
from activegrasp.rng import child_seed
from activegrasp.training.autoencoder import train_autoencoder
from activegrasp.training.data import GraspData, load_grasp_data
from activegrasp.training.heads import HeadData, HeadUpdateConfig, head_metrics, update_heads

CLASS_WEIGHTS = ("none", "balanced")
KEY_RANDOM_PRIOR = 0x4A9D
MAX_MEMBERS = 64
PRIOR_DATA = ("all", "success")


@dataclass(frozen=True)
class TrainConfig:
    epochs: int = 90
    batch_size: int = 128
    prior_batch_size: int = 64
    lr: float = 1e-3
    prior_lr: float = 1e-3
    ae_epochs: int = 30
    ae_batch_size: int = 64
    ae_lr: float = 1e-3
    ae_l2: float = 1e-4
    heldout_fraction: float = 0.2
    heldout_objects: tuple[str, ...] = ()
    class_weight: str = "none"
    prior_data: str = "success"
    include_infeasible: bool = True
    ensemble: int = 5
    """classifier members on the shared frozen encoder and prior; 1: the paper's one network."""
    bootstrap: bool = True
    """each member of an ensemble fits its own bootstrap resample of the training grasps (else all of
    them, members differing by their initialisation and batch order; measured against each other in the README)."""
    random_prior_scale: float = 0.0
    """beta > 0: every member a randomized prior function (its logit plus beta times a fixed random network's,
    Osband et al., NeurIPS 2018; :class:`activegrasp.models.networks.EnsembleClassifier`); 0: none."""
    seed: int = 0
    device: str = "cpu"
    planner: dict | None = None
    """the MapConfig settings the model is meant to be planned with (recorded in the checkpoint; ``activegrasp
    plan`` and ``evaluate`` default to them); None: :func:`activegrasp.planning.config.default_planner`."""

    def __post_init__(self) -> None:
        if self.planner is not None:
            from activegrasp.planning.config import PLANNER_FIELDS, MapConfig

            bad = sorted(set(self.planner) - set(PLANNER_FIELDS))
            if bad:
                raise ParameterError("planner", f"names {', '.join(bad)}; known: {', '.join(PLANNER_FIELDS)}")
            MapConfig(**self.planner)  # a setting out of range is refused here
        for k in ("epochs", "batch_size", "prior_batch_size", "ae_batch_size"):
            if getattr(self, k) < 1:
                raise ParameterError(k, f"must be a positive integer, got {getattr(self, k)}")
        if not isinstance(self.ensemble, int) or not 1 <= self.ensemble <= MAX_MEMBERS:
            raise ParameterError("ensemble", f"must be an integer in 1..{MAX_MEMBERS}, got {self.ensemble!r}")
        if not (math.isfinite(self.random_prior_scale) and self.random_prior_scale >= 0):
            raise ParameterError("random_prior_scale", f"must be a finite number >= 0, got {self.random_prior_scale}")
        if self.ae_epochs < 0:
            raise ParameterError("ae_epochs", f"must be an integer >= 0, got {self.ae_epochs}")
        for k in ("lr", "prior_lr", "ae_lr"):
            if not (math.isfinite(getattr(self, k)) and getattr(self, k) > 0):
                raise ParameterError(k, f"must be a positive finite number, got {getattr(self, k)}")
        if not 0.0 <= self.heldout_fraction < 1.0:
            raise ParameterError("heldout_fraction", f"must be in [0, 1), got {self.heldout_fraction}")
        if self.class_weight not in CLASS_WEIGHTS:
            raise ParameterError("class_weight", f"must be one of {', '.join(CLASS_WEIGHTS)}, got {self.class_weight!r}")
        if self.prior_data not in PRIOR_DATA:
            raise ParameterError("prior_data", f"must be one of {', '.join(PRIOR_DATA)}, got {self.prior_data!r}")


ENCODE_BLOCK = 2048
"""scenes encoded in one batch: all of them up to this many, else this many at a time (memory bounded at any data size)"""


def encode_scenes(model: GraspModel, voxels, sizes: np.ndarray, device) -> torch.Tensor:
    """(S, F) object inputs of every scene by the frozen encoder, from an array or :class:`SceneGrids`."""
    n = len(voxels)
    block = n if n <= ENCODE_BLOCK else ENCODE_BLOCK
    out = [model.object_features(torch.from_numpy(np.asarray(voxels[a:a + block])).float(),
                                 torch.from_numpy(sizes[a:a + block]).to(device)) for a in range(0, n, max(block, 1))]
    return torch.cat(out) if len(out) != 1 else out[0]


RESOLVED_KEYS = ("heldout_objects_resolved", "train_objects", "encoder_from")
"""What a checkpoint's ``config`` records beside the :class:`TrainConfig` it was fitted with (the split, the encoder)."""


def config_of(checkpoint_config: dict, **changes) -> TrainConfig:
    """The :class:`TrainConfig` a model was fitted with, from its checkpoint's ``config`` (with ``changes``): a
    model fitted again with it on the same data is the same model; on more data, a fit made as that one was. A
    setting the checkpoint predates takes its default (each was added with the default that does what was done before)."""
    fields = {f.name for f in dataclasses.fields(TrainConfig)}
    c = {k: v for k, v in checkpoint_config.items() if k in fields and k not in RESOLVED_KEYS}
    c["heldout_objects"] = tuple(c.get("heldout_objects") or ())
    return TrainConfig(**{**c, **changes})


def split_objects(objects: list[str], config: TrainConfig) -> tuple[list[str], list[str]]:
    """(training objects, held-out objects), disjoint; seeded."""
    if config.heldout_objects:
        unknown = sorted(set(config.heldout_objects) - set(objects))
        if unknown:
            raise InputError(f"held-out objects not in the data: {', '.join(unknown)}")
        held = sorted(config.heldout_objects)
    else:
        n = int(round(config.heldout_fraction * len(objects)))
        if config.heldout_fraction > 0 and len(objects) > 1:
            n = max(1, n)
        perm = np.random.default_rng(config.seed).permutation(len(objects))
        held = sorted(objects[i] for i in perm[:n])
    train = [o for o in objects if o not in held]
    if not train:
        raise InputError("no training objects left after the held-out split")
    return train, held


def head_data(data: GraspData, idx: np.ndarray, obj_all: torch.Tensor, prior_data: str = "success",
              device: str | torch.device = "cpu") -> HeadData:
    """The grasps ``idx`` of ``data`` with their scenes' cached object inputs ``obj_all`` (S, F); the
    prior is fitted to all of them or to the successes only (``prior_data``)."""
    i = torch.from_numpy(np.asarray(idx, dtype=np.int64)).to(device)
    y = torch.from_numpy(data.labels).to(device)[i]
    prior = torch.ones_like(y, dtype=torch.bool) if prior_data == "all" else y == 1
    return HeadData(q=torch.from_numpy(data.configs).to(device)[i],
                    obj=obj_all[torch.from_numpy(data.grasp_scene).to(device)[i]], y=y, prior=prior)


SIDE_FILES = (".curves.csv", ".curves.png", ".metrics.json")


def _is_model(p: Path) -> bool:
    try:
        read_checkpoint(p, need_encoder=False)
        return True
    except ModelError:
        return False


def check_model_output(out: Path) -> None:
    """Refuse ``out`` when it holds anything but an activegrasp model, or when it is new but its side
    files (another model's curves or metrics) exist: nothing a user made is replaced."""
    out = check_output(out, "--out", "a model (.pt)", _is_model)
    if not out.exists():
        stem = out.with_suffix("")
        taken = [stem.with_name(stem.name + s) for s in SIDE_FILES if stem.with_name(stem.name + s).exists()]
        if taken:
            raise InputError(f"--out {out}: {taken[0]} exists and belongs to no model there; give a new path (nothing was written)")


def train_model(data_paths: list[str], out: str | Path, config: TrainConfig, encoder: str | None = None,
                quiet: bool = False, encoder_store: str | Path | None = None) -> dict:
    """Train and save a grasp model; returns the JSON summary (metrics with plain keys). ``encoder_store``:
    the ``encoders/`` folder in which the frozen encoder is stored once, named by its digest (None: in the checkpoint)."""
    from tqdm import tqdm

    t_start = time.perf_counter()
    out = Path(out)
    if out.suffix != ".pt":
        raise ParameterError("out", f"{out} must end in .pt")
    check_model_output(out)
    device = resolve_device(config.device)
    torch.manual_seed(config.seed)

    def progress(it, desc):
        return tqdm(it, desc=desc, unit="epoch", file=sys.stderr, disable=quiet or not sys.stderr.isatty())

    # ---- data and the split by object
    data = load_grasp_data(data_paths, lazy_grids=True)  # the grids read a batch at a time: data of any size
    train_objs, held_objs = split_objects(data.objects(), config)
    use = np.ones(len(data.labels), dtype=bool) if config.include_infeasible else data.feasible
    g_obj = data.grasp_object
    tr = np.flatnonzero(use & np.isin(g_obj, train_objs))
    ho = np.flatnonzero(use & np.isin(g_obj, held_objs))
    if len(tr) == 0 or data.labels[tr].min() == data.labels[tr].max():
        raise DatasetError("the training objects' grasps need both successes and failures")
    train_scenes = np.flatnonzero(np.isin(data.scene_object, train_objs))

    # ---- encoder: reuse or pre-train as a shape-completion autoencoder, then freeze
    model = GraspModel(config.ensemble, config.random_prior_scale, child_seed(config.seed, KEY_RANDOM_PRIOR) % (2**63)).to(device)
    ae_curve: list[dict] = []
    t_ae = time.perf_counter()
    if encoder:
        enc_model, _ = load_model(encoder, device)
        model.encoder.load_state_dict(enc_model.encoder.state_dict())
    else:
        ae, ae_curve = train_autoencoder(data.voxels, data.full_voxels, config.ae_epochs, config.ae_batch_size, config.ae_lr,
                                         config.ae_l2, config.seed + 1, device, progress, rows=train_scenes)
        model.encoder.load_state_dict(ae.encoder.state_dict())
    for p in model.encoder.parameters():
        p.requires_grad_(False)
    ae_time = time.perf_counter() - t_ae
    # ---- standardisation, fixed here once and kept by every later update
    model.set_normalisation(torch.from_numpy(data.configs[tr]).to(device), torch.from_numpy(data.sizes[train_scenes]).to(device))
    t0 = time.perf_counter()
    obj_all = encode_scenes(model, data.voxels, data.sizes, device)
    encode_time = (time.perf_counter() - t0) / len(data.voxels)

    # ---- classifier and prior: the warm-start update, from fresh heads, with the full schedule
    train_set = head_data(data, tr, obj_all, config.prior_data, device)
    heldout_set = head_data(data, ho, obj_all, config.prior_data, device)
    n_pos = float(train_set.y.sum())
    update = HeadUpdateConfig(epochs=config.epochs, lr=config.lr, prior_lr=config.prior_lr, batch_size=config.batch_size,
                              prior_batch_size=config.prior_batch_size, schedule="step", seed=config.seed + 2,
                              bootstrap=config.bootstrap,
                              pos_weight=(len(tr) - n_pos) / n_pos if config.class_weight == "balanced" else 1.0)
    t_heads = time.perf_counter()
    curve = update_heads(model, train_set, update, heldout_set, progress)
    heads_time = time.perf_counter() - t_heads

    # ---- metrics, checkpoint, curves
    metrics = {**head_metrics(model, train_set, "train"), **head_metrics(model, heldout_set, "heldout")}
    cfg = dataclasses.asdict(config)
    if config.planner is None:
        from activegrasp.planning.config import default_planner

        cfg["planner"] = default_planner(config.ensemble)
    cfg["heldout_objects_resolved"] = held_objs
    cfg["train_objects"] = train_objs
    cfg["encoder_from"] = str(Path(encoder).resolve()) if encoder else None
    t_save = time.perf_counter()
    save_model(out, model, cfg, data.sources, metrics, encoder_store=encoder_store)
    save_time = time.perf_counter() - t_save
    stem = out.with_suffix("")
    _write_curves(stem.with_name(stem.name + ".curves.csv"), curve, ae_curve)
    plot = _plot_curves(stem.with_name(stem.name + ".curves.png"), curve, ae_curve)
    summary = {
        "model": str(out),
        **metrics,
        "n_train_grasps": int(len(tr)),
        "n_heldout_grasps": int(len(ho)),
        "train_objects": train_objs,
        "heldout_objects": held_objs,
        "class_weight": config.class_weight,
        "kind": model.kind,
        "n_members": model.n_members,
        "encoder_time_per_scene_s": encode_time,
        "heads_time_s": heads_time,
        "autoencoder_time_s": ae_time if not encoder else 0.0,
        "saving_time_s": save_time,
        "encoder": model_encoder_digest(model),
        "wall_time_s": time.perf_counter() - t_start,
        "device": str(device),
        "datasets": data.sources,
        "curves_csv": str(stem.with_name(stem.name + ".curves.csv")),
        "curves_png": plot,
    }
    write_text_atomic(stem.with_name(stem.name + ".metrics.json"), json.dumps(summary, indent=1, default=float))
    return summary


def _write_curves(path: Path, curve: list[dict], ae_curve: list[dict]) -> None:
    rows = [{**r} for r in curve]
    for r in ae_curve:
        if r["epoch"] < len(rows):
            rows[r["epoch"]]["ae_loss"] = r["ae_loss"]
        else:
            rows.append(dict(r))
    keys = sorted({k for r in rows for k in r}, key=lambda k: (k != "epoch", k))
    with atomic_path(path) as tmp, open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)


def _plot_curves(path: Path, curve: list[dict], ae_curve: list[dict]) -> str:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    ep = [r["epoch"] for r in curve]
    for k, ax in (("clf_train_loss", axes[0]), ("clf_heldout_loss", axes[0]), ("prior_train_nll", axes[1]), ("prior_heldout_nll", axes[1])):
        if k in curve[0]:
            ax.plot(ep, [r.get(k, np.nan) for r in curve], label=k)
    if "heldout_roc_auc" in curve[0]:
        axes[2].plot(ep, [r["heldout_roc_auc"] for r in curve], label="held-out ROC-AUC")
    if ae_curve:
        ax2 = axes[2].twinx()
        ax2.plot([r["epoch"] for r in ae_curve], [r["ae_loss"] for r in ae_curve], color="tab:red", label="autoencoder loss")
        ax2.legend(loc="upper right", fontsize=8)
    for ax, t in zip(axes, ("success classifier (BCE)", "MDN prior (NLL)", "held-out ROC-AUC"), strict=False):
        ax.set_title(t, fontsize=9)
        ax.set_xlabel("epoch")
        ax.legend(fontsize=8, loc="lower left" if ax is axes[2] else "upper right")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=100, format="png")
    plt.close(fig)
    return str(path)
