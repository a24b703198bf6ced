"""The active learner's update schedule: the heads updated on each round's labels (with replay in the ensemble
recipes) and every K-th round on the initial model's heuristic training split and every label so far; the
object inputs of stored scenes, the held-out loss before and after, the probe of the model's predictions."""

from __future__ import annotations

import math

import numpy as np
import torch

from activegrasp.active.config import (
    KEY_PROBE,
    KEY_REPLAY,
    KEY_RESTART,
    KEY_UPDATE,
    N_PROBE,
    ActiveConfig,
)
from activegrasp.errors import ParameterError
from activegrasp.models.grasp_model import (
    GraspModel,
)
from activegrasp.planning.map_inference import one_thread
from activegrasp.rng import child_seed
from activegrasp.training.heads import HeadData, HeadUpdateConfig, update_heads


class _Features:
    """Object inputs of scenes, computed once with the frozen encoder, one scene at a time on one
    thread: exactly what the planner computed for the same scene, so a resumed run trains on the
    same numbers as an uninterrupted one."""

    def __init__(self, model: GraspModel) -> None:
        self.model = model

    def of(self, voxels: np.ndarray, sizes: np.ndarray) -> torch.Tensor:
        out = []
        with one_thread():
            for v, s in zip(voxels, sizes, strict=True):
                out.append(self.model.object_features(torch.from_numpy(v.astype(np.float32))[None],
                                                      torch.from_numpy(np.asarray(s, dtype=np.float32))[None]).cpu())
        return torch.cat(out) if out else torch.zeros(0, 103)


def _head_data(q: np.ndarray, obj: torch.Tensor, y: np.ndarray, prior_data: str, device: torch.device) -> HeadData:
    yt = torch.from_numpy(np.asarray(y, dtype=np.int64))
    prior = torch.ones_like(yt, dtype=torch.bool) if prior_data == "all" else yt == 1
    return HeadData(q=torch.from_numpy(np.asarray(q, dtype=np.float32)).to(device), obj=obj.to(device), y=yt.to(device),
                    prior=prior.to(device))


def _grasps(rows: dict, scene_obj: dict, idx: np.ndarray, like: torch.Tensor) -> tuple:
    """(q, y, object inputs) of the stored queries ``idx``."""
    obj = torch.cat([scene_obj[int(i)] for i in idx]) if len(idx) else like[:0]
    return rows["config"][idx], rows["label"][idx], obj


def _splits(heur, info: dict, feats: _Features) -> tuple[tuple, tuple]:
    """The heuristic grasps the initial model trained on (its training objects; feasible ones unless it
    trained on infeasible grasps too) and those of its held-out objects: the updates train on the first
    and never see the second, which the ``finetune`` full updates watch. Each (configurations, labels,
    object inputs). A checkpoint that does not name its training objects (not made by ``activegrasp
    train``) has all the grasps in the training split and none held out."""
    cfg = info.get("config", {})
    use = np.ones(len(heur.labels), dtype=bool) if cfg.get("include_infeasible", False) else heur.feasible.astype(bool)
    train = np.isin(heur.grasp_object, list(cfg["train_objects"])) if cfg.get("train_objects") else np.ones(len(use), dtype=bool)
    held = np.isin(heur.grasp_object, list(cfg.get("heldout_objects_resolved") or ())) & ~train
    obj_all = feats.of(heur.voxels, heur.sizes)
    out = []
    for keep in (use & train, use & held):
        idx = np.flatnonzero(keep)
        out.append((heur.configs[idx], heur.labels[idx], obj_all[torch.from_numpy(heur.grasp_scene[idx])]))
    return out[0], out[1]


def _update(model: GraspModel, q: np.ndarray, obj: torch.Tensor, y: np.ndarray, r: int, config: ActiveConfig,
            prior_data: str, device: torch.device) -> None:
    """Round ``r``'s update of the heads (Algorithm 1's schedule: E epochs at the constant rate)."""
    upd = HeadUpdateConfig(epochs=config.epochs, lr=config.lr, prior_lr=config.lr, batch_size=config.batch_size,
                           prior_batch_size=config.batch_size, schedule="constant",
                           seed=child_seed(config.seed, KEY_UPDATE, r) % (2**63))
    with one_thread():
        update_heads(model, _head_data(q, obj, y, prior_data, device), upd)


def _reorder(split: tuple) -> tuple:
    """(q, y, obj) -> (q, obj, y), the order of :func:`_head_data`."""
    return split[0], split[2], split[1]


def _cat(*parts: tuple) -> tuple:
    return (np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts]), torch.cat([p[2] for p in parts]))


def _predict(model: GraspModel, q: np.ndarray, obj: torch.Tensor, device) -> np.ndarray:
    if len(q) == 0:
        return np.zeros(0)
    with torch.no_grad(), one_thread():
        return model.p_success(torch.from_numpy(np.asarray(q, dtype=np.float32)).to(device), obj.to(device)).cpu().numpy()


def _probe(config: ActiveConfig, heur_q: np.ndarray, heur_obj: torch.Tensor) -> tuple[np.ndarray, torch.Tensor]:
    """A fixed set of the heuristic training split's grasps (seeded) on which every update's change is logged."""
    rng = np.random.default_rng(child_seed(config.seed, KEY_PROBE))
    idx = np.sort(rng.choice(len(heur_q), size=min(N_PROBE, len(heur_q)), replace=False))
    return heur_q[idx], heur_obj[torch.from_numpy(idx)]


def query_weight(n_heuristic: int, n_queries: int, rec) -> int:
    """How many times each query counts in a full update: enough for the recipe's ``query_share`` of the
    grasps, at most ``max_query_weight``, at least once."""
    if n_queries == 0 or rec.query_share <= 0:
        return 1
    need = rec.query_share * n_heuristic / ((1.0 - rec.query_share) * n_queries)
    return int(min(rec.max_query_weight, max(1, math.ceil(need))))


def _heldout_loss(model: GraspModel, heldout: tuple, device) -> float | None:
    """The classifier's log-loss on the held-out heuristic grasps (None: none held out)."""
    if not len(heldout[0]):
        return None
    p = np.clip(_predict(model, heldout[0], heldout[2], device), 1e-7, 1 - 1e-7)
    y = np.asarray(heldout[1], dtype=float)
    return float(-(y * np.log(p) + (1 - y) * np.log(1 - p)).mean())


def _update_round(model: GraspModel, r: int, full: bool, config: ActiveConfig, prior_data: str, device, probe: tuple,
                  new: tuple, old: tuple, heur: tuple, heldout: tuple | None = None, judge: tuple | None = None) -> dict:
    """Round ``r``'s update of the heads, by the recipe; ``new`` / ``old`` are this round's and the
    earlier rounds' labels, ``heur`` the initial model's heuristic training split and ``heldout`` its
    held-out split, ``judge`` the planner's labelled grasps on held-out objects (:mod:`activegrasp.active.judge`:
    a full update keeps the classifier of its best epoch on them; each (q, y, obj)). Returns the update's log
    line: what it trained on, how much it moved the predictions on the round's labels and on the fixed probe
    set (mean |delta p|), and the held-out (and judge) log-loss before and after."""
    rec = config.recipe_settings
    heldout = heldout if heldout is not None else (heur[0][:0], heur[1][:0], heur[2][:0])
    watched = bool(full and judge is not None and len(judge[0]))  # the judge's loss logged before and after
    judged = watched and rec.judge_selects  # ... and the update's epoch chosen on it
    before_new, before_probe = _predict(model, new[0], new[2], device), _predict(model, probe[0], probe[1], device)
    heldout_before = _heldout_loss(model, heldout, device)
    judge_before = _heldout_loss(model, judge, device) if watched else None
    weight, curve = 1, []
    if rec.full_schedule == "constant":  # the paper's: E epochs at the constant rate
        q, y, obj = _cat(heur, old, new) if full else new
        _update(model, q, obj, y, r, config, prior_data, device)
        n_replay = 0
    else:
        held = None
        if full:
            queries = _cat(old, new)
            weight = query_weight(len(heur[0]), len(queries[0]), rec)
            q, y, obj = _cat(heur, *([queries] * weight))
            n_replay = 0
            finetune = rec.full_schedule == "finetune"
            if finetune and not len(heldout[0]):
                raise ParameterError("model", "holds no held-out objects; the finetune full updates watch them (train the "
                                              "initial model with a held-out fraction > 0)")
            patience = rec.patience if finetune else (rec.full_epochs if judged else 0)  # judged: the best of every epoch
            upd = HeadUpdateConfig(epochs=rec.full_epochs, lr=rec.full_lr, prior_lr=rec.full_lr, batch_size=128,
                                   prior_batch_size=64, schedule="constant" if finetune else "step", bootstrap=True,
                                   common=len(heur[0]) if rec.common_draws else 0, patience=patience,
                                   seed=child_seed(config.seed, KEY_UPDATE, r) % (2**63))
            held = _head_data(*_reorder(heldout), prior_data, device) if finetune else None
            if judged:  # the classifier judged on the planner's grasps; the prior on none of them
                held = _head_data(*_reorder(judge), "success", device)
                held.prior = torch.zeros_like(held.prior)
            restart_heads(model, rec.full_start, child_seed(config.seed, KEY_RESTART, r) % (2**63))
        else:
            pool = _cat(heur, old)
            n_replay = min(len(pool[0]), rec.replay * len(new[0]))
            rng = np.random.default_rng(child_seed(config.seed, KEY_REPLAY, r))
            pick = np.sort(rng.choice(len(pool[0]), size=n_replay, replace=False))
            q, y, obj = _cat(new, (pool[0][pick], pool[1][pick], pool[2][torch.from_numpy(pick)]))
            upd = HeadUpdateConfig(epochs=rec.round_epochs, lr=rec.round_lr, prior_lr=rec.round_lr, batch_size=16,
                                   prior_batch_size=16, schedule="constant", seed=child_seed(config.seed, KEY_UPDATE, r) % (2**63))
        with one_thread():
            curve = update_heads(model, _head_data(q, obj, y, prior_data, device), upd, held)
    after_new, after_probe = _predict(model, new[0], new[2], device), _predict(model, probe[0], probe[1], device)
    y_new = np.asarray(new[1], dtype=float)
    kept = {h: next((row["epoch"] for row in curve if row.get(f"{h}_kept")), -1) for h in ("clf", "prior")}
    return {"round": r, "update": "full" if full else "round", "n_grasps": int(len(y)), "n_new": int(len(y_new)),
            "n_replay": int(n_replay), "query_weight": weight,
            "epochs_run": sum(1 for row in curve if "clf_train_loss" in row), "clf_kept_epoch": kept["clf"],
            "prior_kept_epoch": kept["prior"], "heldout_loss_before": heldout_before,
            "heldout_loss_after": _heldout_loss(model, heldout, device),
            **({"judge_loss_before": judge_before, "judge_loss_after": _heldout_loss(model, judge, device)} if watched else {}),
            "new_abs_dp_mean": float(np.abs(after_new - before_new).mean()) if len(y_new) else None,
            "new_abs_error_before": float(np.abs(y_new - before_new).mean()) if len(y_new) else None,
            "new_abs_error_after": float(np.abs(y_new - after_new).mean()) if len(y_new) else None,
            "probe_abs_dp_mean": float(np.abs(after_probe - before_probe).mean()) if len(before_probe) else None}


def restart_heads(model: GraspModel, start: str, seed: int) -> None:
    """Where a full update starts (the recipe's ``full_start``): the current heads (``warm``), them shrunk and
    perturbed (``shrink``, :data:`~activegrasp.active.recipes.SHRINK` and ``PERTURB``), or heads initialised anew
    as the initial model's were (``fresh``: PyTorch's default initialisation, drawn from ``seed``). The encoder and
    the standardisation stay."""
    if start == "warm":
        return
    from activegrasp.active.recipes import PERTURB, SHRINK
    from activegrasp.models.networks import EnsembleClassifier, MDNPrior

    gen = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        if start == "shrink":
            for p in [*model.classifier.parameters(), *model.prior.parameters()]:
                p.mul_(SHRINK).add_(PERTURB * torch.randn(p.shape, generator=gen, dtype=p.dtype).to(p.device))
        elif start == "fresh":
            with torch.random.fork_rng(devices=[]):
                torch.manual_seed(int(torch.randint(2**62, (1,), generator=gen)))
                new = {"classifier": EnsembleClassifier(model.n_members), "prior": MDNPrior()}
            for name, head in new.items():  # the classifier's random prior networks, if any, stay: they are never trained
                getattr(model, name).load_state_dict({**getattr(model, name).state_dict(), **head.state_dict()})
        else:
            raise ParameterError("full_start", f"must be warm, shrink or fresh, got {start!r}")


def summarise_updates(lines: list[dict]) -> dict:
    """Per kind of update: how many, and their mean change of the predictions (new labels, probe)."""
    out = {}
    for kind in ("round", "full"):
        xs = [x for x in lines if x["update"] == kind]
        if xs:
            def mean(key, xs=xs):
                v = [x[key] for x in xs if x.get(key) is not None]
                return float(np.mean(v)) if v else None
            out[kind] = {"n": len(xs), "new_abs_dp_mean": mean("new_abs_dp_mean"), "probe_abs_dp_mean": mean("probe_abs_dp_mean"),
                         "new_abs_error_before": mean("new_abs_error_before"), "new_abs_error_after": mean("new_abs_error_after")}
    return out
