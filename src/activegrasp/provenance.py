"""Which code made a result: the package version, the git commit of the source tree and whether it
held uncommitted changes. Recorded in every result file (evaluations, experiments, checkpoints,
datasets, benchmarks) so that a figure can be traced to the code, and drift can be seen."""

from __future__ import annotations

import functools
import subprocess
from pathlib import Path


@functools.lru_cache(maxsize=1)
def provenance() -> dict:
    """``{"package_version", "git_commit", "git_dirty", "src_tree"}``; ``src_tree`` is git's hash of the
    committed ``src/`` tree: the same code at two commits that changed only tests or documents (what the
    merge of an experiment's parts compares). Commit, dirty flag and tree are None when the package does
    not run from a git checkout (an installed wheel) or git is not there."""
    from activegrasp import __version__

    src = Path(__file__).resolve().parent
    commit, dirty, tree = None, None, None
    try:
        top = subprocess.run(["git", "-C", str(src), "rev-parse", "--show-toplevel"], capture_output=True, text=True, timeout=10)
        if top.returncode == 0 and (src.is_relative_to(Path(top.stdout.strip()))):
            commit = subprocess.run(["git", "-C", str(src), "rev-parse", "HEAD"], capture_output=True, text=True,
                                    timeout=10).stdout.strip() or None
            status = subprocess.run(["git", "-C", top.stdout.strip(), "status", "--porcelain", "--untracked-files=no", "--", "src"],
                                    capture_output=True, text=True, timeout=10)
            dirty = bool(status.stdout.strip()) if status.returncode == 0 else None
            rel = src.parent.relative_to(Path(top.stdout.strip())).as_posix()  # src/ of the checkout
            t = subprocess.run(["git", "-C", str(src), "rev-parse", f"HEAD:{rel}"], capture_output=True, text=True, timeout=10)
            tree = t.stdout.strip() or None if t.returncode == 0 else None
    except (OSError, subprocess.SubprocessError):
        pass
    return {"package_version": __version__, "git_commit": commit, "git_dirty": dirty, "src_tree": tree}


MACHINE_PACKAGES = ("mujoco", "torch", "numpy", "scipy")
"""The packages whose versions a result's last bits depend on (simulation, networks, linear algebra)."""


@functools.lru_cache(maxsize=1)
def _cpu() -> dict:
    """The CPU as /proc/cpuinfo names it (Linux; the platform module's words elsewhere)."""
    import platform

    info = {"model": platform.processor() or platform.machine(), "vendor": None, "family_model": None}
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return info
    fields: dict[str, str] = {}
    for line in text.splitlines():
        if not line.strip():
            break  # the first processor is enough
        k, _, v = line.partition(":")
        fields[k.strip()] = v.strip()
    return {"model": fields.get("model name", info["model"]), "vendor": fields.get("vendor_id"),
            "family_model": f"{fields.get('cpu family')}/{fields.get('model')}" if "cpu family" in fields else None}


def machine() -> dict:
    """What a result's arithmetic depends on besides the code: the CPU (model, vendor, family/model), its logical
    cores, the BLAS kernel numpy uses, torch's CPU kernels, threads and GPU (when torch is loaded: this never
    imports it), and the versions of :data:`MACHINE_PACKAGES`. Contact simulation amplifies last-bit differences,
    so two machines that differ here may give other labels from the same seed."""
    import importlib.metadata
    import os
    import platform
    import sys

    versions = {}
    for name in MACHINE_PACKAGES:
        try:
            versions[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            versions[name] = None
    out = {"cpu": _cpu(), "logical_cpus": os.cpu_count(), "arch": platform.machine(), "python": platform.python_version(),
           "versions": versions, "blas": None, "torch_cpu_capability": None, "torch_threads": None, "gpu": None}
    try:
        from threadpoolctl import threadpool_info

        blas = [f"{i.get('internal_api')} {i.get('architecture') or ''}".strip() for i in threadpool_info() if i.get("user_api") == "blas"]
        out["blas"] = ", ".join(sorted(set(blas))) or None
    except Exception:  # noqa: BLE001 - a record of the machine never stops a run
        pass
    if os.environ.get("ACTIVEGRASP_AUTOGRAD_PLANNING"):  # planning.numpy_objective.AUTOGRAD_ENV: the optimiser on autograd
        out["planning_gradient"] = "autograd"
    torch = sys.modules.get("torch")
    if torch is not None:
        out["torch_cpu_capability"] = torch.backends.cpu.get_cpu_capability()
        out["torch_threads"] = torch.get_num_threads()
        if torch.cuda.is_available():
            out["gpu"] = torch.cuda.get_device_name(0)
    return out


ARITHMETIC = ("cpu", "arch", "versions", "blas", "torch_cpu_capability", "torch_threads", "gpu")
"""The fields of a :func:`machine` record that decide the last bits of a result from one seed (not the core count:
results do not depend on the number of workers)."""


def machine_key(m: dict) -> str:
    """12 hex digits naming a machine record's arithmetic: two machines with one key give bit-equal results from one seed."""
    import hashlib
    import json

    return hashlib.blake2b(json.dumps({k: m.get(k) for k in ARITHMETIC}, sort_keys=True).encode(), digest_size=6).hexdigest()


def code_of(prov: dict) -> dict:
    """What a :func:`provenance` record says of the code: git's hash of the src/ tree (the commit where none was
    recorded) and whether it held uncommitted changes."""
    return {"src_tree": prov.get("src_tree") or prov.get("git_commit"), "dirty": prov.get("git_dirty")}
