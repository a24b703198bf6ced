"""The grasp model: frozen voxel encoder + K success classifiers (an ensemble) + MDN prior, and its checkpoints.

The interface every planner, trainer, active learner and evaluation uses (all batched,
differentiable with respect to the configuration ``q``); none of them reaches into the networks:

* ``model.object_features(voxels, sizes)`` -> (B, 103) object input (100-D code + normalised size);
  compute once per scene and cache it, the encoder is frozen.
* ``model.member_logits(q, obj)`` -> (K, B) each member's logit of p(success | q, z)
* ``model.p_success(q, obj)``, ``model.log_p_success(q, obj)`` -> (B,) of the ensemble's predictive
  mean p = mean_k p_k (for K = 1 exactly the one network's)
* ``model.uncertainty(q, obj)`` -> dict of (B,): ``p_success``, ``bald`` (mutual information between
  the label and the member, H(mean p_k) - mean H(p_k): epistemic), ``spread`` (std of the members'
  p_k), ``entropy`` (H(mean p_k): total)
* ``model.log_prior(q, obj)`` -> (B,) log density of q in its own units (metres, radians)
* ``model.sample_prior(obj, n, generator)`` -> (B, n, 14)
* ``model.at_object(obj)``: the same at one object, its object-only work done once (planners)

Kinds (``model.kind``): ``network`` (K = 1, the paper's one classifier) and ``ensemble`` (K > 1
members on the same frozen encoder and prior, each trained on its own bootstrap resample). The
prior is shared: it proposes grasps, it does not judge them.

``q`` is the 14-D object-frame configuration of :mod:`activegrasp.geometry.grasp`. Inside, q and the
size vector are standardised with statistics fixed at training time (stored in the checkpoint);
the log prior includes the Jacobian of that standardisation, so it is a density over raw q.

Checkpoints are a plain dict of tensors, strings and numbers written with ``torch.save`` and read with
``torch.load(..., weights_only=True)``: no arbitrary objects are ever unpickled. A checkpoint holds its
frozen encoder (7.6 M of the model's 7.8 M parameters, 30 MB) or, when saved with an ``encoder_store``,
names it by its digest: the encoder is then written once to ``encoders/encoder_<digest>.pt`` and found
there again, beside the checkpoint or in a folder above it (an active run's 128 round checkpoints
share one encoder: 1 MB each instead of 31 MB).
"""

from __future__ import annotations

import copy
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
    EnsembleClassifier,
    MDNPrior,
    VoxelEncoder,
    ensemble_state_from_single,
)
from activegrasp.models.networks import random_prior_scale as state_random_prior_scale
from activegrasp.outputs import atomic_path

MODEL_FORMAT = "activegrasp.model"
MODEL_FORMAT_VERSION = 4
"""2: angles of the grasp frame (see :mod:`activegrasp.geometry.grasp`), floored standardisation.
3: ``kind`` and ``n_members``, the classifier stacked as an ensemble; version 2 loads as an ensemble of one.
4: the frozen encoder may be named by its digest (``encoder``) and stored once in an ``encoders/`` folder."""
READABLE_VERSIONS = (2, 3, 4)
ENCODER_FORMAT = "activegrasp.encoder"
ENCODER_DIR = "encoders"
ENCODER_SEARCH_LEVELS = 3
"""How many folders above a checkpoint's own are searched for ``encoders/`` (run/checkpoints/x.pt finds
the experiment's root)."""
KINDS = ("network", "ensemble")
STD_FLOOR_SHARE = 0.05


def _log_mean_p(logits: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(K, B) member logits -> (B,) log mean_k p_k and log mean_k (1 - p_k), stably."""
    log_k = math.log(logits.shape[0])
    return (torch.logsumexp(nn.functional.logsigmoid(logits), 0) - log_k,
            torch.logsumexp(nn.functional.logsigmoid(-logits), 0) - log_k)


def _binary_entropy(log_p: torch.Tensor, log_q: torch.Tensor) -> torch.Tensor:
    """H of a Bernoulli from log p and log (1 - p) [nats]."""
    return -(torch.exp(log_p) * log_p + torch.exp(log_q) * log_q)


def ensemble_log_p_success(logits: torch.Tensor) -> torch.Tensor:
    """(K, B) member logits -> (B,) log of the predictive mean p; for K = 1 exactly logsigmoid."""
    return _log_mean_p(logits)[0]


def ensemble_uncertainty(logits: torch.Tensor) -> dict[str, torch.Tensor]:
    """(K, B) member logits -> ``p_success``, ``entropy`` H(mean p), ``bald`` H(mean p) - mean H(p_k)
    and ``spread`` (population std of the p_k), each (B,), differentiable; all zero spread and BALD
    for K = 1."""
    lp, lq = _log_mean_p(logits)
    total = _binary_entropy(lp, lq)
    lpk, lqk = nn.functional.logsigmoid(logits), nn.functional.logsigmoid(-logits)
    if logits.shape[0] == 1:
        zero = torch.zeros_like(total)
        return {"p_success": torch.exp(lp), "entropy": total, "bald": zero, "spread": zero}
    p = torch.exp(lpk)
    spread = torch.sqrt(((p - p.mean(0)) ** 2).mean(0) + 1e-12)  # eps: a finite gradient where members agree
    return {"p_success": torch.exp(lp), "entropy": total, "bald": total - _binary_entropy(lpk, lqk).mean(0), "spread": spread}


def lcb_log_p_success(logits: torch.Tensor, kappa: float) -> torch.Tensor:
    """log sigmoid(mean_k l_k - kappa * std_k l_k): a lower confidence bound on p in logit space (it
    keeps a gradient where p is small, unlike mean p - kappa std p); kappa = 0 is the predictive
    mean's log p."""
    if kappa == 0 or logits.shape[0] == 1:
        return ensemble_log_p_success(logits)
    mean = logits.mean(0)
    std = torch.sqrt(((logits - mean) ** 2).mean(0) + 1e-12)
    return nn.functional.logsigmoid(mean - kappa * std)


class GraspModel(nn.Module):
    def __init__(self, n_members: int = 1, random_prior_scale: float = 0.0, random_prior_seed: int = 0) -> None:
        super().__init__()
        self.encoder = VoxelEncoder()
        self.classifier = EnsembleClassifier(n_members, random_prior_scale, random_prior_seed)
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

    @property
    def n_members(self) -> int:
        return self.classifier.k

    @property
    def random_prior_scale(self) -> float:
        """beta of the members' randomized prior functions (0: none; :class:`EnsembleClassifier`)."""
        c = self.classifier
        return 0.0 if c.random_prior is None else float(c.random_prior_scale)

    @classmethod
    def for_state(cls, n_members: int, state: dict[str, torch.Tensor]) -> GraspModel:
        """An untrained model of the shape ``state`` (a model's state dict) was saved from, to load it into."""
        return cls(n_members, state_random_prior_scale(state))

    @property
    def kind(self) -> str:
        return "network" if self.n_members == 1 else "ensemble"

    def head_tensors(self) -> list[torch.Tensor]:
        """Every tensor planning depends on (heads and standardisation, not the frozen encoder)."""
        return [*self.classifier.parameters(), *self.classifier.buffers(), *self.prior.parameters(), self.q_mean, self.q_std,
                self.size_mean, self.size_std]

    def heads_copy(self) -> GraspModel:
        """A deep copy without the encoder (what planning needs), on the CPU in float64, frozen."""
        encoder, self.encoder = self.encoder, None
        try:
            m = copy.deepcopy(self)
        finally:
            self.encoder = encoder
        m = m.to("cpu").double().eval()
        for p in m.parameters():
            p.requires_grad_(False)
        return m

    def member(self, k: int) -> GraspModel:
        """Member ``k`` as a one-network model (same encoder, prior and standardisation)."""
        if not 0 <= k < self.n_members:
            raise ParameterError("member", f"must be in 0..{self.n_members - 1}, got {k}")
        one = GraspModel(1, self.random_prior_scale).to(self.q_mean.device)
        sd = {n: (v[k : k + 1] if n.startswith("classifier.") and v.dim() else v) for n, v in self.state_dict().items()}
        one.load_state_dict(sd)
        return one.train(self.training)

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

    def member_logits(self, q: torch.Tensor, obj: torch.Tensor) -> torch.Tensor:
        """(B, 14) q and (B or 1, F) object inputs, or (K, B, 14) and (K, B, F) (one batch per member)
        -> (K, B) logits."""
        return self.classifier(self._norm_q(q), self._match(q, obj) if q.dim() == 2 else obj)

    def logit_success(self, q: torch.Tensor, obj: torch.Tensor) -> torch.Tensor:
        """(B,) logit of the predictive mean p (for K = 1 the network's own logit)."""
        logits = self.member_logits(q, obj)
        if logits.shape[0] == 1:
            return logits[0]
        lp, lq = _log_mean_p(logits)
        return lp - lq

    def p_success(self, q: torch.Tensor, obj: torch.Tensor) -> torch.Tensor:
        return torch.sigmoid(self.logit_success(q, obj))

    def log_p_success(self, q: torch.Tensor, obj: torch.Tensor) -> torch.Tensor:
        return ensemble_log_p_success(self.member_logits(q, obj))

    def uncertainty(self, q: torch.Tensor, obj: torch.Tensor) -> dict[str, torch.Tensor]:
        """See :func:`ensemble_uncertainty`."""
        return ensemble_uncertainty(self.member_logits(q, obj))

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
    """The model's interface at a fixed object for (B, 14) configurations: ``member_logits``,
    ``log_p_success``, ``uncertainty``, ``log_prior``. Every member's object branch and the prior's
    mixture parameters are evaluated once, here."""

    def __init__(self, model: GraspModel, obj: torch.Tensor) -> None:
        if obj.shape[0] != 1:
            raise ValueError(f"ObjectHeads takes one object input (1, F), got {tuple(obj.shape)}")
        self.model = model
        with torch.no_grad():
            self.embedding = model.classifier.embed(obj)  # (K, 1, 64)
            mean, log_std, log_w = model.prior.params(obj)  # (1, C, 14), (1, C, 14), (1, C)
        self.mean, self.inv_std = mean, torch.exp(-log_std)
        self.const = log_w - log_std.sum(-1) - 0.5 * CONFIG_DIM * math.log(2 * math.pi) - torch.log(model.q_std).sum()

    def member_logits(self, q: torch.Tensor) -> torch.Tensor:
        return self.model.classifier.from_embedding(self.embedding, self.model._norm_q(q))

    def log_p_success(self, q: torch.Tensor) -> torch.Tensor:
        return ensemble_log_p_success(self.member_logits(q))

    def uncertainty(self, q: torch.Tensor) -> dict[str, torch.Tensor]:
        return ensemble_uncertainty(self.member_logits(q))

    def log_prior(self, q: torch.Tensor) -> torch.Tensor:
        z = (self.model._norm_q(q).unsqueeze(1) - self.mean) * self.inv_std
        return torch.logsumexp(self.const - 0.5 * (z**2).sum(-1), dim=-1)


def _encoder_state(state: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    return {k[len("encoder."):]: v.detach().cpu() for k, v in state.items() if k.startswith("encoder.")}


def encoder_digest(encoder_state: dict[str, torch.Tensor]) -> str:
    """blake2b digest (32 hex) of an encoder's weights: names, dtypes, shapes and bytes, in name order."""
    import hashlib

    h = hashlib.blake2b(digest_size=16)
    for k in sorted(encoder_state):
        v = encoder_state[k].detach().cpu().contiguous()
        h.update(f"{k}:{v.dtype}:{tuple(v.shape)};".encode())
        h.update(v.numpy().tobytes() if v.dtype != torch.bfloat16 else v.float().numpy().tobytes())
    return h.hexdigest()


def model_encoder_digest(model: GraspModel) -> str:
    """The digest that names ``model``'s frozen encoder."""
    return encoder_digest(_encoder_state(model.state_dict()))


def encoder_file(store: str | os.PathLike, digest: str) -> Path:
    return Path(store) / f"encoder_{digest}.pt"


def _write_encoder(store: Path, digest: str, enc: dict[str, torch.Tensor]) -> None:
    target = encoder_file(store, digest)
    if target.is_file():  # content-addressed: the same name is the same weights
        return
    store.mkdir(parents=True, exist_ok=True)
    with atomic_path(target) as tmp:
        torch.save({"format": ENCODER_FORMAT, "format_version": 1, "digest": digest, "state_dict": enc}, tmp)


def find_encoder(checkpoint: str | os.PathLike, digest: str) -> Path | None:
    """``encoders/encoder_<digest>.pt`` beside ``checkpoint`` or up to ``ENCODER_SEARCH_LEVELS`` folders above it."""
    folder = Path(checkpoint).resolve().parent
    for d in [folder, *list(folder.parents)[:ENCODER_SEARCH_LEVELS]]:
        f = encoder_file(d / ENCODER_DIR, digest)
        if f.is_file():
            return f
    return None


def _read_encoder(checkpoint: Path, digest: str) -> dict[str, torch.Tensor]:
    f = find_encoder(checkpoint, digest)
    if f is None:
        raise ModelError(f"{checkpoint} names its frozen encoder {digest[:12]}, which is in no {ENCODER_DIR}/ folder beside it "
                         f"or up to {ENCODER_SEARCH_LEVELS} folders above it; copy the whole run or experiment folder with it, "
                         "or save the model with its encoder (activegrasp train)")
    try:
        blob = torch.load(f, map_location="cpu", weights_only=True)
    except Exception as exc:
        raise ModelError(f"{f} is not an activegrasp encoder ({type(exc).__name__})") from None
    sd = blob.get("state_dict") if isinstance(blob, dict) and blob.get("format") == ENCODER_FORMAT else None
    if not isinstance(sd, dict) or not all(isinstance(v, torch.Tensor) for v in sd.values()) or encoder_digest(sd) != digest:
        raise ModelError(f"{f} is damaged: its weights do not have the digest {digest[:12]} that {checkpoint.name} names")
    return {f"encoder.{k}": v for k, v in sd.items()}


def save_model(path: str | os.PathLike, model: GraspModel, config: dict, datasets: list[dict], metrics: dict,
               encoder_store: str | os.PathLike | None = None) -> None:
    """Write a checkpoint atomically (weights, resolved config, training data hashes, metrics, the code's provenance).
    ``encoder_store``: a folder (``.../encoders``) in which the frozen encoder is written once, named by its
    digest; the checkpoint then names it instead of holding it (None: the checkpoint holds it, one file)."""
    from activegrasp.provenance import provenance

    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().cpu() for k, v in model.state_dict().items()}
    extra = {}
    if encoder_store is not None:
        enc = _encoder_state(state)
        digest = encoder_digest(enc)
        _write_encoder(Path(encoder_store), digest, enc)
        state = {k: v for k, v in state.items() if not k.startswith("encoder.")}
        extra["encoder"] = digest
        if find_encoder(p, digest) is None:
            raise ParameterError("encoder_store", f"{encoder_store} is not an {ENCODER_DIR}/ folder beside {p} or above it")
    blob = {
        "format": MODEL_FORMAT,
        "format_version": MODEL_FORMAT_VERSION,
        "kind": model.kind,
        "n_members": model.n_members,
        "config": json.dumps(config, sort_keys=True),
        "datasets": json.dumps(datasets),
        "metrics": json.dumps(metrics, sort_keys=True),
        "provenance": json.dumps(provenance(), sort_keys=True),
        "state_dict": state,
        **extra,
    }
    with atomic_path(p) as tmp:  # removed if interrupted: never a half-written model
        torch.save(blob, tmp)


def read_checkpoint(path: str | os.PathLike, need_encoder: bool = True) -> dict:
    """The checkpoint's entries, checked; with its named encoder read in (``need_encoder`` False: only
    whether the file itself is an activegrasp model)."""
    p = Path(path)
    if not p.is_file():
        raise ModelError(f"model {p} does not exist")
    try:
        blob = torch.load(p, map_location="cpu", weights_only=True)
    except Exception as exc:  # not a torch file, or it holds objects we refuse to unpickle
        raise ModelError(f"{p} is not an activegrasp model ({type(exc).__name__})") from None
    if not isinstance(blob, dict) or blob.get("format") != MODEL_FORMAT:
        raise ModelError(f"{p} is not an activegrasp model (format {blob.get('format') if isinstance(blob, dict) else None!r})")
    ver = blob.get("format_version")
    if ver not in READABLE_VERSIONS or isinstance(ver, bool):
        hint = "; retrain it (version 1 used another angle convention)" if ver == 1 else ""
        raise ModelError(f"{p} has model format version {ver!r}; this activegrasp reads versions "
                         f"{', '.join(map(str, READABLE_VERSIONS))} (the integer){hint}")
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
    if "encoder" in blob:  # named by its digest: stored once in an encoders/ folder
        digest = blob["encoder"]
        if ver < 4 or not isinstance(digest, str) or not re.fullmatch(r"[0-9a-f]{32}", digest):
            raise ModelError(f"{p} is damaged: its 'encoder' entry is not an encoder digest")
        if any(k.startswith("encoder.") for k in sd):
            raise ModelError(f"{p} is damaged: it both holds and names its encoder")
        if need_encoder:
            sd = blob["state_dict"] = {**_read_encoder(p, digest), **sd}
    bad = next((k for k, v in sd.items() if v.is_floating_point() and not torch.isfinite(v).all()), None)
    if bad is not None:
        raise ModelError(f"{p} holds non-finite weights ({bad}); it cannot plan or be trained further")
    if ver == 2:  # one SuccessClassifier: an ensemble of one
        clf = {k[len("classifier."):]: v for k, v in sd.items() if k.startswith("classifier.")}
        try:
            stacked = ensemble_state_from_single([clf])
        except KeyError:
            raise ModelError(f"{p} does not hold the weights of a version-2 model") from None
        blob["state_dict"] = {**{k: v for k, v in sd.items() if not k.startswith("classifier.")},
                              **{f"classifier.{k}": v for k, v in stacked.items()}}
        blob["kind"], blob["n_members"] = "network", 1
    k = blob.get("n_members")
    if not isinstance(k, int) or isinstance(k, bool) or k < 1 or blob.get("kind") not in KINDS or \
            (blob["kind"] == "network") != (k == 1):
        raise ModelError(f"{p} is damaged: kind {blob.get('kind')!r} with {k!r} members (accepted: network with 1, ensemble with 2 or more)")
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
    model = GraspModel.for_state(blob["n_members"], blob["state_dict"])
    try:
        model.load_state_dict(blob["state_dict"])
    except (RuntimeError, KeyError) as exc:
        raise ModelError(f"{path} does not hold the weights of this model: {str(exc).splitlines()[0]}") from None
    model.to(device).eval()
    info = {k: json.loads(blob[k]) for k in ("config", "datasets", "metrics")}
    info.update({"kind": blob["kind"], "n_members": blob["n_members"], "format_version": blob["format_version"],
                 "encoder": blob.get("encoder") or model_encoder_digest(model)})
    return model, info
