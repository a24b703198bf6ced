"""The grasp model: frozen voxel encoder + success classifier + MDN prior, and its checkpoints.

Public API (all batched, differentiable with respect to the configuration ``q``):

* ``model.object_features(voxels, sizes)`` -> (B, 103) object input (100-D code + normalised size);
  compute once per scene and cache it, the encoder is frozen.
* ``model.p_success(q, obj)``, ``model.log_p_success(q, obj)`` -> (B,)
* ``model.log_prior(q, obj)`` -> (B,) log density of q in its own units (metres, radians)
* ``model.sample_prior(obj, n, generator)`` -> (B, n, 14)

``q`` is the 14-D object-frame configuration of :mod:`activegrasp.geometry.grasp`. Inside, q and the
size vector are standardised with statistics fixed at training time (stored in the checkpoint);
the log prior includes the Jacobian of that standardisation, so it is a density over raw q.

Checkpoints are a plain dict of tensors, strings and numbers written with ``torch.save`` and read with
``torch.load(..., weights_only=True)``: no arbitrary objects are ever unpickled.
"""

from __future__ import annotations

import json
import math
import os
import re
from pathlib import Path

import torch
from torch import nn

from activegrasp.errors import ModelError, ParameterError
from activegrasp.geometry.grasp import CONFIG_WIDTH
from activegrasp.models.networks import (
    CONFIG_DIM,
    SIZE_DIM,
    MDNPrior,
    SuccessClassifier,
    VoxelEncoder,
)
from activegrasp.outputs import atomic_path

MODEL_FORMAT = "activegrasp.model"
MODEL_FORMAT_VERSION = 2
"""2: angles of the grasp frame (see :mod:`activegrasp.geometry.grasp`), floored standardisation."""
STD_FLOOR_SHARE = 0.05


class GraspModel(nn.Module):
    def __init__(self) -> None:
        super().__init__()
        self.encoder = VoxelEncoder()
        self.classifier = SuccessClassifier()
        self.prior = MDNPrior()
        self.register_buffer("q_mean", torch.zeros(CONFIG_DIM))
        self.register_buffer("q_std", torch.ones(CONFIG_DIM))
        self.register_buffer("size_mean", torch.zeros(SIZE_DIM))
        self.register_buffer("size_std", torch.ones(SIZE_DIM))

    def set_normalisation(self, q: torch.Tensor, sizes: torch.Tensor) -> None:
        """Fix the standardisation from training data: (N, 14) configurations, (M, 3) sizes.

        Called once, when a model is first trained; every later update keeps it. Each standard
        deviation of q is floored at ``STD_FLOOR_SHARE`` of that dimension's fixed width
        (:data:`activegrasp.geometry.grasp.CONFIG_WIDTH`): a dimension that the data hold nearly
        constant would otherwise make the prior's density, and its gradient, explode there.
        """
        floor = torch.as_tensor(STD_FLOOR_SHARE * CONFIG_WIDTH, dtype=q.dtype, device=q.device)
        self.q_mean.copy_(q.mean(0))
        self.q_std.copy_(torch.maximum(q.std(0), floor))
        self.size_mean.copy_(sizes.mean(0))
        self.size_std.copy_(sizes.std(0).clamp_min(1e-3) if len(sizes) > 1 else torch.ones(SIZE_DIM))

    # ---------------------------------------------------------------------------------------------
    def codes(self, voxels: torch.Tensor, batch: int = 64) -> torch.Tensor:
        """(B, 32, 32, 32) -> (B, 100) codes of the frozen encoder (no gradient)."""
        was = self.encoder.training
        self.encoder.eval()
        with torch.no_grad():
            out = torch.cat([self.encoder(voxels[i : i + batch].to(self.q_mean.device)) for i in range(0, len(voxels), batch)])
        self.encoder.train(was)
        return out

    def object_input(self, codes: torch.Tensor, sizes: torch.Tensor) -> torch.Tensor:
        """(B, 100) codes + (B, 3) sizes [m] -> (B, 103) object input of both heads."""
        return torch.cat([codes, (sizes.to(codes) - self.size_mean) / self.size_std], dim=-1)

    def object_features(self, voxels: torch.Tensor, sizes: torch.Tensor) -> torch.Tensor:
        return self.object_input(self.codes(voxels), sizes)

    def _norm_q(self, q: torch.Tensor) -> torch.Tensor:
        return (q - self.q_mean) / self.q_std

    @staticmethod
    def _match(q: torch.Tensor, obj: torch.Tensor) -> torch.Tensor:
        return obj.expand(q.shape[0], -1) if obj.shape[0] == 1 and q.shape[0] != 1 else obj

    def logit_success(self, q: torch.Tensor, obj: torch.Tensor) -> torch.Tensor:
        return self.classifier(self._norm_q(q), self._match(q, obj))

    def p_success(self, q: torch.Tensor, obj: torch.Tensor) -> torch.Tensor:
        return torch.sigmoid(self.logit_success(q, obj))

    def log_p_success(self, q: torch.Tensor, obj: torch.Tensor) -> torch.Tensor:
        return nn.functional.logsigmoid(self.logit_success(q, obj))

    def log_prior(self, q: torch.Tensor, obj: torch.Tensor) -> torch.Tensor:
        return self.prior.log_prob(self._norm_q(q), self._match(q, obj)) - torch.log(self.q_std).sum()

    def at_object(self, obj: torch.Tensor) -> ObjectHeads:
        """Both heads at one (1, F) object input, with everything that depends on the object alone
        computed once (a planner evaluates thousands of configurations of one object)."""
        return ObjectHeads(self, obj)

    def sample_prior(self, obj: torch.Tensor, n: int, generator: torch.Generator | None = None) -> torch.Tensor:
        with torch.no_grad():
            return self.prior.sample(obj, n, generator) * self.q_std + self.q_mean


class ObjectHeads:
    """``log_p_success(q)`` and ``log_prior(q)`` of (B, 14) configurations at a fixed object: the
    classifier's object branch and the prior's mixture parameters are evaluated once, here."""

    def __init__(self, model: GraspModel, obj: torch.Tensor) -> None:
        if obj.shape[0] != 1:
            raise ValueError(f"ObjectHeads takes one object input (1, F), got {tuple(obj.shape)}")
        self.model = model
        with torch.no_grad():
            self.embedding = model.classifier.obj(obj)  # (1, 64)
            mean, log_std, log_w = model.prior.params(obj)  # (1, K, 14), (1, K, 14), (1, K)
        self.mean, self.inv_std = mean, torch.exp(-log_std)
        self.const = log_w - log_std.sum(-1) - 0.5 * CONFIG_DIM * math.log(2 * math.pi) - torch.log(model.q_std).sum()

    def logit_success(self, q: torch.Tensor) -> torch.Tensor:
        c = self.model.classifier
        h = torch.cat([self.embedding.expand(q.shape[0], -1), c.cfg(self.model._norm_q(q))], dim=-1)
        return c.out(c.fuse(h)).squeeze(-1)

    def log_p_success(self, q: torch.Tensor) -> torch.Tensor:
        return nn.functional.logsigmoid(self.logit_success(q))

    def log_prior(self, q: torch.Tensor) -> torch.Tensor:
        z = (self.model._norm_q(q).unsqueeze(1) - self.mean) * self.inv_std
        return torch.logsumexp(self.const - 0.5 * (z**2).sum(-1), dim=-1)


def save_model(path: str | os.PathLike, model: GraspModel, config: dict, datasets: list[dict], metrics: dict) -> None:
    """Write a checkpoint atomically (weights, resolved config, training data hashes, metrics, the code's provenance)."""
    from activegrasp.provenance import provenance

    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    blob = {
        "format": MODEL_FORMAT,
        "format_version": MODEL_FORMAT_VERSION,
        "config": json.dumps(config, sort_keys=True),
        "datasets": json.dumps(datasets),
        "metrics": json.dumps(metrics, sort_keys=True),
        "provenance": json.dumps(provenance(), sort_keys=True),
        "state_dict": {k: v.detach().cpu() for k, v in model.state_dict().items()},
    }
    with atomic_path(p) as tmp:  # removed if interrupted: never a half-written model
        torch.save(blob, tmp)


def read_checkpoint(path: str | os.PathLike) -> dict:
    p = Path(path)
    if not p.is_file():
        raise ModelError(f"model {p} does not exist")
    try:
        blob = torch.load(p, map_location="cpu", weights_only=True)
    except Exception as exc:  # not a torch file, or it holds objects we refuse to unpickle
        raise ModelError(f"{p} is not an activegrasp model ({type(exc).__name__})") from None
    if not isinstance(blob, dict) or blob.get("format") != MODEL_FORMAT:
        raise ModelError(f"{p} is not an activegrasp model (format {blob.get('format') if isinstance(blob, dict) else None!r})")
    if blob.get("format_version") != MODEL_FORMAT_VERSION:
        ver = blob.get("format_version")
        hint = "; retrain it (version 1 used another angle convention)" if ver == 1 else ""
        raise ModelError(f"{p} has model format version {ver!r}; this activegrasp reads version {MODEL_FORMAT_VERSION} "
                         f"(the integer){hint}")
    for key in ("config", "datasets", "metrics"):
        try:
            value = json.loads(blob[key])
        except (KeyError, TypeError, ValueError):
            raise ModelError(f"{p} is damaged: its {key!r} entry is missing or not JSON") from None
        if not isinstance(value, dict if key != "datasets" else list):
            raise ModelError(f"{p} is damaged: its {key!r} entry is not a {'mapping' if key != 'datasets' else 'list'}")
    sd = blob.get("state_dict")
    if not isinstance(sd, dict) or not all(isinstance(v, torch.Tensor) for v in sd.values()):
        raise ModelError(f"{p} is damaged: it holds no weights")
    bad = next((k for k, v in sd.items() if v.is_floating_point() and not torch.isfinite(v).all()), None)
    if bad is not None:
        raise ModelError(f"{p} holds non-finite weights ({bad}); it cannot plan or be trained further")
    return blob


def resolve_device(name: str | torch.device) -> torch.device:
    """``cpu``, ``cuda``, ``cuda:N`` or ``auto`` (CUDA when there is one) as a torch device; CUDA asked for
    on a machine without it is refused."""
    if isinstance(name, torch.device):
        name = str(name)
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name.startswith("cuda") and not torch.cuda.is_available():
        raise ParameterError("device", f"{name!r}: CUDA is not available here; use cpu or auto")
    if not re.fullmatch(r"cpu|cuda(:\d+)?", name):
        raise ParameterError("device", f"must be cpu, cuda, cuda:N or auto, got {name!r}")
    if name.startswith("cuda:") and int(name[5:]) >= torch.cuda.device_count():
        raise ParameterError("device", f"{name!r}: this machine has {torch.cuda.device_count()} CUDA device(s)")
    return torch.device(name)


def load_model(path: str | os.PathLike, device: str | torch.device = "cpu") -> tuple[GraspModel, dict]:
    """(model in eval mode on ``device``, info with ``config``, ``datasets``, ``metrics``)."""
    device = resolve_device(device)
    blob = read_checkpoint(path)
    model = GraspModel()
    try:
        model.load_state_dict(blob["state_dict"])
    except (RuntimeError, KeyError) as exc:
        raise ModelError(f"{path} does not hold the weights of this model: {str(exc).splitlines()[0]}") from None
    model.to(device).eval()
    info = {k: json.loads(blob[k]) for k in ("config", "datasets", "metrics")}
    return model, info
