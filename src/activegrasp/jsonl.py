"""JSON-lines logs (a run's updates and bandit decisions): one reader with two policies, the appender and the
atomic rewrite. A run reading its own log after a kill keeps the lines before the first that is not a JSON
object (cut by the kill: that round is redone); a reader of finished records refuses such a line in one line."""

from __future__ import annotations

import json
import os
from pathlib import Path

from activegrasp.errors import InputError


def read_jsonl(path: str | os.PathLike, torn_tail_ok: bool = False, hint: str = "rerun the command that wrote it") -> list[dict]:
    """The JSON objects of ``path``, one per line. ``torn_tail_ok`` (a writer resuming its own log): a missing file
    is empty, and the lines from the first damaged one on are dropped; else either is a one-line error."""
    p = Path(path)
    if not p.is_file():
        if torn_tail_ok:
            return []
        raise InputError(f"{p} is missing; {hint}")
    try:
        text = p.read_text()
    except (OSError, UnicodeDecodeError):
        if torn_tail_ok:
            return []
        raise InputError(f"{p} is damaged (not text); {hint}") from None
    out = []
    for line in text.splitlines():
        if not line.strip() and not torn_tail_ok:
            continue
        try:
            value = json.loads(line)
        except ValueError:
            value = None
        if not isinstance(value, dict):
            if torn_tail_ok:
                break
            raise InputError(f"{p} is damaged (a line is not a JSON object); {hint}")
        out.append(value)
    return out


def append_jsonl(path: str | os.PathLike, line: dict) -> None:
    """One line more, flushed."""
    with open(path, "a") as f:
        f.write(json.dumps(line) + "\n")
        f.flush()


def rewrite_jsonl(path: str | os.PathLike, lines: list[dict]) -> None:
    """The log replaced, atomically, by ``lines`` (a resumed run drops what it will redo)."""
    p = Path(path)
    tmp = p.with_name(p.name + ".tmp")
    with open(tmp, "w") as f:
        for line in lines:
            f.write(json.dumps(line) + "\n")
    os.replace(tmp, p)
