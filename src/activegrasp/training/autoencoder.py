"""Pre-training of the voxel encoder as a shape-completion autoencoder (partial -> full grid)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch
from torch import nn

from activegrasp.models.networks import ShapeCompletionAE
from activegrasp.training.schedule import lr_at, run_epoch


def train_autoencoder(partial, full, epochs: int, batch_size: int = 64, lr: float = 1e-3,
                      l2: float = 1e-4, seed: int = 0, device: str | torch.device = "cpu",
                      progress: Callable = lambda it, desc: it, rows: np.ndarray | None = None) -> tuple[ShapeCompletionAE, list[dict]]:
    """Fit the autoencoder on (S, 32, 32, 32) partial and full grids (arrays, or :class:`~activegrasp.training.grids.SceneGrids`
    read a batch at a time), the scenes ``rows`` of them (default: all): binary cross-entropy plus L2 on the decoder's
    last kernel, Adam with the step schedule. Returns the model and its loss curve."""
    ae = ShapeCompletionAE().to(device)
    opt = torch.optim.Adam(ae.parameters(), lr=lr)
    gen = torch.Generator().manual_seed(seed)
    rows = np.arange(len(partial)) if rows is None else np.asarray(rows, dtype=np.int64)

    def loss_of(idx: torch.Tensor) -> torch.Tensor:  # each batch converted on its own: 4 bytes a voxel for a batch, not for the data
        sel = rows[idx.numpy()]
        x, y = (torch.from_numpy(np.asarray(g[sel])).float().to(device) for g in (partial, full))
        return nn.functional.binary_cross_entropy_with_logits(ae(x), y) + l2 * (ae.decoder.out.weight**2).sum()

    curve = []
    for epoch in progress(range(epochs), "autoencoder"):
        ae.train()
        loss = run_epoch(opt, lr_at(epoch, epochs, lr), len(rows), batch_size, gen, loss_of, min_batch=2)
        curve.append({"epoch": epoch, "ae_loss": loss})
    return ae, curve
