"""What every benchmark shares: the machine it ran on, writing its JSON, and a small model for the
planning and active-learning benchmarks when none is given."""

from __future__ import annotations

import json
import os
import platform
import time
from pathlib import Path

CACHE = Path(__file__).resolve().parent / ".cache"


def machine() -> dict:
    """The machine a figure was measured on (:func:`activegrasp.provenance.machine`: CPU, cores, kernels, threads,
    GPU, versions), the platform and the date."""
    import torch  # noqa: F401 - loaded first: its kernels and threads are part of the record

    from activegrasp.provenance import machine as arithmetic

    info = {**arithmetic(), "platform": platform.platform(), "measured_at": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
    try:
        import ray

        info["ray"] = ray.__version__
    except ImportError:
        pass
    return info


def write(out: str | Path, result: dict) -> None:
    import tempfile

    from activegrasp.portable import portable
    from activegrasp.provenance import provenance

    p = Path(out)
    # paths recorded relative to the results' folder, a scratch file's as tmp/...: the record travels
    result = {"machine": machine(), "provenance": provenance(),
              **portable(result, p.resolve().parent, {tempfile.gettempdir(): "tmp"})}
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_name(p.name + ".tmp")
    tmp.write_text(json.dumps(result, indent=2))
    os.replace(tmp, p)
    print(json.dumps(result, indent=2))


def bench_model(path: str | None, ensemble: int = 1) -> str:
    """``path``, or a small model trained here once (cached in benchmarks/.cache): heuristic data on
    the training objects (1 scene x 6 grasps each), 20 epochs, 3 autoencoder epochs; ``ensemble``
    classifier members (an ensemble reuses the one network's encoder). Planning speed depends on the
    networks' sizes, not on how well they were trained."""
    if path:
        return path
    from activegrasp.collect import CollectConfig, collect
    from activegrasp.training import TrainConfig, train_model

    CACHE.mkdir(exist_ok=True)
    data, model = CACHE / "bench_data.h5", CACHE / "bench_model.pt"
    if not model.is_file():
        from activegrasp.sim.catalogue import ObjectRegistry

        objects = tuple(ObjectRegistry.default().names("train"))
        if not data.is_file():
            collect(CollectConfig(objects=objects, scenes_per_object=1, grasps_per_scene=6, seed=0), data, workers=2, quiet=True)
        train_model([str(data)], model, TrainConfig(epochs=20, ae_epochs=3, seed=0, ensemble=1), quiet=True)
    if ensemble == 1:
        return str(model)
    members = CACHE / f"bench_model_k{ensemble}.pt"
    if not members.is_file():
        train_model([str(data)], members, TrainConfig(epochs=20, ae_epochs=0, seed=0, ensemble=ensemble), encoder=str(model), quiet=True)
    return str(members)


def run_or_summarise(argv: list[str], run, summarise, usage: str) -> None:
    """The two-step benchmarks' command line: ``run DIR OUT [ROUNDS]`` or ``summarise OUT --out FILE``."""
    import sys

    if len(argv) in (4, 5) and argv[1] == "run":
        run(*argv[2:])
    elif len(argv) == 5 and argv[1] == "summarise" and argv[3] == "--out":
        summarise(argv[2], argv[4])
    else:
        sys.exit(usage)
