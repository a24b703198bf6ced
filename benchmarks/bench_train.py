"""Training speed figures (measured, not asserted): encoder time per scene, head training time per
epoch per 1,000 grasps (cached codes), inference time per batch of 64 configurations, and one
autoencoder training step on a batch of 64 (the decoder's output convolution in channels-last, as the
package runs it, against the default layout, in the same run).

    python benchmarks/bench_train.py [--out benchmarks/results/bench_train.json] [--device cpu]
"""

from __future__ import annotations

import argparse
import time

import torch
from torch import nn

from _common import write
from activegrasp.models import GraspModel


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="benchmarks/results/bench_train.json")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--grasps", type=int, default=10000)
    args = ap.parse_args()
    dev = torch.device(args.device)
    torch.manual_seed(0)
    model = GraspModel().to(dev).eval()
    vox = (torch.rand(256, 32, 32, 32) > 0.93).float()
    sizes = torch.rand(256, 3) * 0.2 + 0.04
    model.object_features(vox[:8].to(dev), sizes[:8].to(dev))  # warm up
    t0 = time.perf_counter()
    obj = model.object_features(vox.to(dev), sizes.to(dev))
    enc = (time.perf_counter() - t0) / len(vox)

    n = args.grasps
    q = torch.randn(n, 14, device=dev)
    y = (torch.rand(n, device=dev) < 0.3).float()
    o = obj[torch.randint(0, len(obj), (n,))]
    opt = torch.optim.Adam(list(model.classifier.parameters()) + list(model.prior.parameters()), lr=1e-3)
    times = {"classifier": [], "prior": []}
    for _ in range(3):
        for head, bs in (("classifier", 128), ("prior", 64)):
            t0 = time.perf_counter()
            perm = torch.randperm(n, device=dev)
            for i in range(0, n, bs):
                idx = perm[i : i + bs]
                if head == "classifier":
                    loss = nn.functional.binary_cross_entropy_with_logits(model.logit_success(q[idx], o[idx]), y[idx])
                else:
                    loss = -model.log_prior(q[idx], o[idx]).mean()
                opt.zero_grad()
                loss.backward()
                opt.step()
            times[head].append(time.perf_counter() - t0)
    q64 = torch.randn(64, 14, device=dev, requires_grad=True)
    o1 = obj[:1]
    reps = 200
    t0 = time.perf_counter()
    for _ in range(reps):
        (model.log_p_success(q64, o1) + 0.5 * model.log_prior(q64, o1)).sum().backward()
    infer = (time.perf_counter() - t0) / reps
    ae_step, ae_step_default = _autoencoder_steps(dev)
    res = {
        "device": str(dev), "threads": torch.get_num_threads(),
        "autoencoder_step_batch_64_s": round(ae_step, 3),
        "autoencoder_step_batch_64_default_layout_s": round(ae_step_default, 3),
        "autoencoder_speedup_channels_last": round(ae_step_default / ae_step, 2),
        "encoder_time_per_scene_s": round(enc, 5),
        "classifier_epoch_per_1000_grasps_s": round(min(times["classifier"]) / n * 1000, 4),
        "prior_epoch_per_1000_grasps_s": round(min(times["prior"]) / n * 1000, 4),
        "heads_epoch_10000_grasps_s": round((min(times["classifier"]) + min(times["prior"])) / n * 10000, 3),
        "objective_and_gradient_batch_64_s": round(infer, 6),
    }
    write(args.out, res)


def _autoencoder_steps(dev: torch.device, reps: int = 3) -> tuple[float, float]:
    """Best-of-``reps`` time of one autoencoder step (forward, BCE, backward, Adam) on 64 grids: as the
    package runs it, and with the decoder's output convolution fed in the default memory layout."""
    from activegrasp.models.networks import ShapeCompletionAE

    x = (torch.rand(64, 32, 32, 32) < 0.05).float().to(dev)
    y = (torch.rand(64, 32, 32, 32) < 0.1).float().to(dev)
    ae = ShapeCompletionAE().to(dev)
    opt = torch.optim.Adam(ae.parameters(), lr=1e-3)

    def default_layout(inp):
        d = ae.decoder
        return d.out(d.net(d.fc(ae.encoder(inp)).view(-1, 1, 7, 7, 7)).contiguous()).squeeze(1)

    out = []
    for forward in (ae, default_layout):
        best = float("inf")
        for _ in range(reps):
            t0 = time.perf_counter()
            loss = nn.functional.binary_cross_entropy_with_logits(forward(x), y)
            opt.zero_grad()
            loss.backward()
            opt.step()
            best = min(best, time.perf_counter() - t0)
        out.append(best)
    return out[0], out[1]


if __name__ == "__main__":
    main()
