"""Reading an experiment folder's JSON records, with one policy for the runner's readers, the report's and the
merge's: a file that is missing, not JSON or not of the expected top-level type is a one-line error naming it."""

from __future__ import annotations

import json
from pathlib import Path

from activegrasp.errors import InputError


def read_json(path: Path, kind: type = dict, hint: str = "rerun activegrasp experiment on the folder to redo it"):
    """The JSON value of ``path``, of top-level type ``kind``; ``hint`` ends the error message."""
    try:
        value = json.loads(Path(path).read_text())
    except (OSError, ValueError, UnicodeDecodeError):
        raise InputError(f"{path} is missing or damaged (not JSON); {hint}") from None
    if not isinstance(value, kind):
        raise InputError(f"{path} is damaged (a JSON {type(value).__name__}, expected a {kind.__name__}); {hint}")
    return value
