"""Network architectures of ref sections 3-4, in PyTorch.

* :class:`VoxelEncoder`: 32^3 occupancy -> 100-D code. Conv 3^3 (no bias) + BN + ELU with 8/16/32/64
  filters and strides 1/2/1/2 (valid/same/valid/same padding: 30^3, 15^3, 13^3, 7^3), then FC 343 and
  FC 100, each with BN + ELU.
* :class:`VoxelDecoder`: 100 -> FC 343 -> 7^3x1 -> conv 64 -> transposed conv (stride 2, valid) to
  15^3x32 -> conv 16 -> transposed conv 4^3 (stride 2) to 32^3x8 -> conv 1 -> sigmoid (logits here).
* :class:`SuccessClassifier`: object branch concat(code, size) -> 128 -> 64; config branch 14 -> 14 -> 8;
  fusion 72 -> 64 -> 32 -> 1 (no bias). Every FC has no bias, then LayerNorm, then ReLU; Xavier init.
* :class:`EnsembleClassifier`: K members of that architecture with their weights stacked, so that
  all K run as one batched call (a planner's objective costs about one network's call, not K);
  optionally each member with a randomized prior function (a fixed random network of its own, added).
* :class:`MDNPrior`: concat(code, size) -> 128 -> 32 (bias, LayerNorm, ReLU); 2 diagonal Gaussian
  components over the 14-D configuration: means, log standard deviations, mixture logits.
"""

from __future__ import annotations

import math

import torch
from torch import nn

CODE_DIM = 100
CONFIG_DIM = 14
SIZE_DIM = 3
EMBED_DIM = 64
"""The width of the classifier's object branch (what :meth:`EnsembleClassifier.embed` gives per network)."""


def _conv(cin: int, cout: int, stride: int, same: bool) -> nn.Sequential:
    # "same" for a stride-2 3^3 conv as in TensorFlow: output ceil(n / 2) (30 -> 15, 13 -> 7)
    return nn.Sequential(nn.Conv3d(cin, cout, 3, stride=stride, padding=1 if same else 0, bias=False), nn.BatchNorm3d(cout), nn.ELU())


class VoxelEncoder(nn.Module):
    """(B, 32, 32, 32) occupancy in [0, 1] -> (B, 100) code."""

    def __init__(self) -> None:
        super().__init__()
        self.convs = nn.Sequential(_conv(1, 8, 1, False), _conv(8, 16, 2, True), _conv(16, 32, 1, False), _conv(32, 64, 2, True))
        self.fc = nn.Sequential(
            nn.Linear(64 * 7**3, 343), nn.BatchNorm1d(343), nn.ELU(),
            nn.Linear(343, CODE_DIM), nn.BatchNorm1d(CODE_DIM), nn.ELU(),
        )

    def forward(self, voxels: torch.Tensor) -> torch.Tensor:
        x = voxels.to(self.fc[0].weight.dtype).unsqueeze(1)
        return self.fc(self.convs(x).flatten(1))


class VoxelDecoder(nn.Module):
    """(B, 100) code -> (B, 32, 32, 32) occupancy logits."""

    def __init__(self) -> None:
        super().__init__()
        self.fc = nn.Sequential(nn.Linear(CODE_DIM, 343), nn.ELU())
        self.net = nn.Sequential(
            nn.Conv3d(1, 64, 3, padding=1), nn.ELU(),
            nn.ConvTranspose3d(64, 32, 3, stride=2), nn.ELU(),  # 7 -> 15
            nn.Conv3d(32, 16, 3, padding=1), nn.ELU(),
            nn.ConvTranspose3d(16, 8, 4, stride=2), nn.ELU(),  # 15 -> 32
        )
        self.out = nn.Conv3d(8, 1, 3, padding=1)

    def forward(self, code: torch.Tensor) -> torch.Tensor:
        x = self.fc(code).view(-1, 1, 7, 7, 7)
        # channels-last before the 8 -> 1 output convolution: its backward in the default layout is a slow
        # CPU kernel (batch of 64 on 2 cores: 1.6 s -> 0.4 s quiet, 13 s -> 0.6 s with the cores shared), same maths
        h = self.net(x).contiguous(memory_format=torch.channels_last_3d)
        return self.out(h).squeeze(1)


class ShapeCompletionAE(nn.Module):
    """Partial-view grid -> full-object grid logits; pre-trains the encoder."""

    def __init__(self) -> None:
        super().__init__()
        self.encoder = VoxelEncoder()
        self.decoder = VoxelDecoder()

    def forward(self, partial: torch.Tensor) -> torch.Tensor:
        return self.decoder(self.encoder(partial))


def _fc(cin: int, cout: int, bias: bool = False) -> nn.Sequential:
    lin = nn.Linear(cin, cout, bias=bias)
    nn.init.xavier_uniform_(lin.weight)
    if bias:
        nn.init.zeros_(lin.bias)
    return nn.Sequential(lin, nn.LayerNorm(cout), nn.ReLU())


class SuccessClassifier(nn.Module):
    """logit of p(success | q, z): (B, 14) normalised configuration, (B, 103) object input -> (B,)."""

    def __init__(self) -> None:
        super().__init__()
        self.obj = nn.Sequential(_fc(CODE_DIM + SIZE_DIM, 128), _fc(128, 64))
        self.cfg = nn.Sequential(_fc(CONFIG_DIM, 14), _fc(14, 8))
        self.fuse = nn.Sequential(_fc(72, 64), _fc(64, 32))
        self.out = nn.Linear(32, 1, bias=False)
        nn.init.xavier_uniform_(self.out.weight)

    def forward(self, q: torch.Tensor, obj: torch.Tensor) -> torch.Tensor:
        h = torch.cat([self.obj(obj), self.cfg(q)], dim=-1)
        return self.out(self.fuse(h)).squeeze(-1)


_BRANCHES = (("obj1", "obj.0", CODE_DIM + SIZE_DIM, 128), ("obj2", "obj.1", 128, 64), ("cfg1", "cfg.0", CONFIG_DIM, 14),
             ("cfg2", "cfg.1", 14, 8), ("fuse1", "fuse.0", 72, 64), ("fuse2", "fuse.1", 64, 32))
"""(stacked layer, the same layer's name in :class:`SuccessClassifier`, inputs, outputs)."""


class _StackedFC(nn.Module):
    """K bias-free linear layers, each followed by its own LayerNorm and a ReLU: (K, B, in) -> (K, B, out)."""

    def __init__(self, k: int, cin: int, cout: int) -> None:
        super().__init__()
        self.weight = nn.Parameter(torch.empty(k, cin, cout))
        self.ln_weight = nn.Parameter(torch.ones(k, 1, cout))
        self.ln_bias = nn.Parameter(torch.zeros(k, 1, cout))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = nn.functional.layer_norm(torch.matmul(x, self.weight), self.weight.shape[-1:], eps=1e-5)
        return torch.relu(h * self.ln_weight + self.ln_bias)


class EnsembleClassifier(nn.Module):
    """K success classifiers of :class:`SuccessClassifier`'s architecture, weights stacked on a leading
    member axis; member ``k`` is initialised as ``SuccessClassifier()`` would be by the k-th draw of
    torch's random stream, so an ensemble of one starts as the single network did.

    ``random_prior_scale`` beta > 0: randomized prior functions (Osband, Aslanides and Cassirer, NeurIPS 2018).
    Member k's logit is its trained network's plus beta times that of a fixed network of the same architecture,
    drawn at random from ``random_prior_seed`` (``random_prior``: buffers, never trained, saved with the
    weights), so where the data do not pin the members down they disagree by their priors, not only by
    their bootstrap resamples. beta 0 (the default): no prior networks, and nothing of them in the state.

    Written here rather than with ``torch.func.vmap`` over ``functional_call`` because a planner makes
    thousands of calls on batches of 16: plain batched matmuls cost about one network's call."""

    def __init__(self, n_members: int = 1, random_prior_scale: float = 0.0, random_prior_seed: int = 0) -> None:
        super().__init__()
        if n_members < 1:
            raise ValueError(f"an ensemble has at least one member, got {n_members}")
        if not (math.isfinite(random_prior_scale) and random_prior_scale >= 0):
            raise ValueError(f"the random prior's scale is a finite number >= 0, got {random_prior_scale}")
        self.k = n_members
        for name, _, cin, cout in _BRANCHES:
            setattr(self, name, _StackedFC(n_members, cin, cout))
        self.out = nn.Parameter(torch.empty(n_members, 32, 1))
        # member k draws its weights as the k-th SuccessClassifier() would: an ensemble of one starts
        # exactly as the single network did under the same seed
        self.load_state_dict(ensemble_state_from_single([SuccessClassifier().state_dict() for _ in range(n_members)]))
        self.register_module("random_prior", None)
        if random_prior_scale > 0:
            with torch.random.fork_rng(devices=[]):  # drawn apart: the members and everything after them draw as without
                torch.manual_seed(random_prior_seed)
                self.random_prior = _frozen(EnsembleClassifier(n_members))
            self.register_buffer("random_prior_scale", torch.tensor(float(random_prior_scale)))

    def embed(self, obj: torch.Tensor) -> torch.Tensor:
        """(B, F) or (K, B, F) object input -> (K, B, 64) object branch of every member ((K, B, 128) with random
        priors: the prior networks' branch after the trained one's)."""
        x = obj.expand(self.k, *obj.shape) if obj.dim() == 2 else obj
        emb = self.obj2(self.obj1(x))
        return emb if self.random_prior is None else torch.cat([emb, self.random_prior.embed(obj)], dim=-1)

    def from_embedding(self, emb: torch.Tensor, q: torch.Tensor) -> torch.Tensor:
        """(K, B or 1, 64 or 128) object branch and (B, 14) or (K, B, 14) normalised q -> (K, B) logits."""
        if self.random_prior is not None:
            own, rp = emb[..., :EMBED_DIM], emb[..., EMBED_DIM:]
            return self._logits(own, q) + self.random_prior_scale * self.random_prior.from_embedding(rp, q)
        return self._logits(emb, q)

    def _logits(self, emb: torch.Tensor, q: torch.Tensor) -> torch.Tensor:
        x = q.expand(self.k, *q.shape) if q.dim() == 2 else q
        c = self.cfg2(self.cfg1(x))
        h = torch.cat([emb.expand(-1, c.shape[1], -1), c], dim=-1)
        return torch.matmul(self.fuse2(self.fuse1(h)), self.out).squeeze(-1)

    def forward(self, q: torch.Tensor, obj: torch.Tensor) -> torch.Tensor:
        """(B, 14) or (K, B, 14) normalised q, (B, F) or (K, B, F) object input -> (K, B) member logits."""
        return self.from_embedding(self.embed(obj), q)


def _frozen(module: nn.Module) -> nn.Module:
    """``module`` with every parameter made a buffer of the same name: saved and moved with it, never trained,
    never in ``parameters()`` (so no optimiser, shrink or gradient reaches it)."""
    for m in module.modules():
        for name, p in list(m.named_parameters(recurse=False)):
            delattr(m, name)
            m.register_buffer(name, p.detach())
    return module


def random_prior_scale(state: dict[str, torch.Tensor], prefix: str = "classifier.") -> float:
    """The random prior's scale a classifier's state holds (0: none)."""
    s = state.get(f"{prefix}random_prior_scale")
    return 0.0 if s is None else float(s)


def ensemble_state_from_single(states: list[dict[str, torch.Tensor]]) -> dict[str, torch.Tensor]:
    """The :class:`EnsembleClassifier` state of K :class:`SuccessClassifier` states (member k = states[k])."""
    out: dict[str, torch.Tensor] = {}
    for name, old, _, _ in _BRANCHES:
        out[f"{name}.weight"] = torch.stack([s[f"{old}.0.weight"].T for s in states])
        out[f"{name}.ln_weight"] = torch.stack([s[f"{old}.1.weight"][None] for s in states])
        out[f"{name}.ln_bias"] = torch.stack([s[f"{old}.1.bias"][None] for s in states])
    out["out"] = torch.stack([s["out.weight"].T for s in states])
    return out


class MDNPrior(nn.Module):
    """Mixture density network p(q | z): 2 diagonal Gaussians over the normalised configuration."""

    def __init__(self, n_components: int = 2) -> None:
        super().__init__()
        self.k = n_components
        self.body = nn.Sequential(_fc(CODE_DIM + SIZE_DIM, 128, bias=True), _fc(128, 32, bias=True))
        self.mean = nn.Linear(32, n_components * CONFIG_DIM)
        self.log_std = nn.Linear(32, n_components * CONFIG_DIM)
        self.logits = nn.Linear(32, n_components)

    def params(self, obj: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(B, K, 14) means, (B, K, 14) log standard deviations, (B, K) log mixture weights."""
        h = self.body(obj)
        mean = self.mean(h).view(-1, self.k, CONFIG_DIM)
        log_std = self.log_std(h).view(-1, self.k, CONFIG_DIM).clamp(-7.0, 3.0)
        log_w = torch.log_softmax(self.logits(h), dim=-1)
        return mean, log_std, log_w

    def log_prob(self, q: torch.Tensor, obj: torch.Tensor) -> torch.Tensor:
        """(B,) log density of (B, 14) normalised configurations."""
        mean, log_std, log_w = self.params(obj)
        z = (q.unsqueeze(1) - mean) * torch.exp(-log_std)
        comp = -0.5 * (z**2).sum(-1) - log_std.sum(-1) - 0.5 * CONFIG_DIM * math.log(2 * math.pi)
        return torch.logsumexp(log_w + comp, dim=-1)

    def sample(self, obj: torch.Tensor, n: int, generator: torch.Generator | None = None) -> torch.Tensor:
        """(B, n, 14) normalised samples. The random draws are made on the CPU in float32 (``generator``
        is a CPU generator), so a seed gives the same samples on every device."""
        mean, log_std, log_w = self.params(obj)
        b = mean.shape[0]
        comp = torch.multinomial(log_w.exp().float().cpu(), n, replacement=True, generator=generator)  # (B, n)
        idx = comp.to(mean.device).unsqueeze(-1).expand(b, n, CONFIG_DIM)
        mu = torch.gather(mean, 1, idx)
        sd = torch.gather(log_std, 1, idx).exp()
        eps = torch.randn(mu.shape, generator=generator, dtype=torch.float32).to(mu.device, mu.dtype)
        return mu + sd * eps
