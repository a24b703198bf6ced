"""The folder of one active-learning run: what is in it, and the rule that it is never mixed up.

A run folder holds ``run.json`` (what this run is: its resolved configuration, a hash of the
initial model's weights and the SHA-256 of the heuristic datasets), ``active.h5`` (the queries, the ``collect`` format),
``bandit.jsonl`` (every bandit decision), ``updates.jsonl`` (every update), ``tries.jsonl`` (the queries
re-planned or fallen back), ``checkpoints/round_NNNN.pt``, ``arms.json``,
``rounds.json`` and ``final.pt``. A folder that holds files but no ``run.json`` of this kind was
not written by ``activegrasp active`` and is refused; one made with other settings is refused too.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from activegrasp.errors import InputError
from activegrasp.outputs import OwnedFolder, write_text_atomic

RUN_FORMAT = "activegrasp.active_run"
RUN_FORMAT_VERSION = 1


class RunFolderError(InputError):
    """A run folder that this run cannot use."""


class RunFolder:
    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)

    def file(self, name: str) -> Path:
        return self.path / name

    def checkpoint(self, round_done: int) -> Path:
        return self.path / "checkpoints" / f"round_{round_done:04d}.pt"

    def completed_checkpoints(self) -> int:
        """How many consecutive round checkpoints (1, 2, ...) are present."""
        k = 0
        while self.checkpoint(k + 1).is_file():
            k += 1
        return k

    def open(self, identity: dict) -> bool:
        """Create the folder for ``identity``, or check that it holds this same run. Returns True
        when the run is new."""
        owned = OwnedFolder(self.path, "run.json", RUN_FORMAT, RUN_FORMAT_VERSION, "activegrasp active", key="run",
                            error=RunFolderError)
        new = owned.check(identity)
        owned.open()
        if new:
            (self.path / "checkpoints").mkdir(parents=True, exist_ok=True)
        return new

    def write_json(self, name: str, obj) -> None:
        write_text_atomic(self.path / name, json.dumps(obj, indent=1, sort_keys=True))
