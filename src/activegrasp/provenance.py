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
