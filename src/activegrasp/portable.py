"""Records that travel: a record names a file relative to the run folder it belongs to, and an objects folder by
its name and a digest of its content (``ycb@sha256:1a2b...``), never by an absolute path of the machine it was
made on (meaningless on any other). A leaf: the standard library only."""

from __future__ import annotations

import hashlib
import os
from functools import lru_cache
from pathlib import Path, PurePosixPath

REF_SEP = "@sha256:"


@lru_cache(maxsize=64)
def _folder_digest(folder: str, stamp: tuple) -> str:
    h = hashlib.sha256()
    root = Path(folder)
    for p in sorted(q for q in root.rglob("*") if q.is_file() and not any(x.startswith(".") for x in q.relative_to(root).parts)):
        h.update(p.relative_to(root).as_posix().encode() + b"\0")
        with open(p, "rb") as f:
            for block in iter(lambda f=f: f.read(1 << 20), b""):
                h.update(block)
        h.update(b"\0")
    return h.hexdigest()[:16]


def folder_ref(path: str | os.PathLike) -> str:
    """An objects folder by name and content: ``NAME@sha256:<16 hex digits>`` over its files' relative paths and
    bytes (hidden files left out), so the same meshes give the same reference wherever they lie."""
    p = Path(path).resolve()
    stamp = tuple(sorted((str(q), q.stat().st_size, q.stat().st_mtime_ns) for q in p.rglob("*") if q.is_file()))
    return f"{p.name}{REF_SEP}{_folder_digest(str(p), stamp)}"


def folder_refs(*folders: str | os.PathLike | None) -> dict[str, str]:
    """Each existing folder, as given and as an absolute path, -> its reference (what :func:`portable` takes)."""
    out = {}
    for f in folders:
        if isinstance(f, str | os.PathLike) and not is_ref(f) and Path(f).is_dir():
            ref = folder_ref(f)
            out[str(f)] = out[str(Path(f).resolve())] = out[os.path.abspath(f)] = ref
    return out


def is_ref(value) -> bool:
    return isinstance(value, str) and REF_SEP in value and not os.path.isabs(value)


def identity_ref(value):
    """An objects-folder setting as an experiment's identity holds it: a folder's reference (an existing folder's
    path, absolute or not, becomes one); None and references are kept."""
    if value is None or is_ref(value) or not Path(value).is_dir():
        return value
    return folder_ref(value)


FOLDER_SETTINGS = ("objects_dir", "train_objects_dir")
"""The settings of an experiment that name objects folders."""


def with_refs(settings: dict) -> dict:
    """An experiment's settings with its objects folders by reference (a folder made before identities held
    references names them by the absolute path they had)."""
    return {**settings, **{k: identity_ref(settings[k]) for k in FOLDER_SETTINGS if k in settings}}


def _is_abs_path(s: str) -> bool:
    return s.startswith("/") and len(s) > 1 and "\n" not in s and " " not in s.strip()


def portable_path(path: str, root: str | os.PathLike, folders: dict[str, str] | None = None) -> str:
    """``path`` relative to ``root`` (POSIX separators); a path inside one of ``folders`` (absolute folder ->
    its reference) as that reference and the rest of the path."""
    p = PurePosixPath(os.path.normpath(path))
    for folder, ref in sorted((folders or {}).items(), key=lambda kv: -len(kv[0])):
        f = PurePosixPath(os.path.normpath(folder))
        if p == f or f in p.parents:
            rest = p.relative_to(f).as_posix()
            return ref if rest == "." else f"{ref}/{rest}"
    return PurePosixPath(os.path.relpath(p, os.path.normpath(str(root)))).as_posix()


def portable(obj, root: str | os.PathLike, folders: dict[str, str] | None = None):
    """A JSON value with every absolute path in it made portable (:func:`portable_path`), and every string that
    is a key of ``folders`` replaced by its reference; the rest unchanged."""
    if isinstance(obj, str):
        if folders and obj in folders:  # an objects folder as it was given (relative to the working folder, say)
            return folders[obj]
        return portable_path(obj, root, folders) if _is_abs_path(obj) else obj
    if isinstance(obj, dict):
        return {k: portable(v, root, folders) for k, v in obj.items()}
    if isinstance(obj, list):
        return [portable(v, root, folders) for v in obj]
    return obj


def absolute_paths(obj, where: str = "") -> list[str]:
    """Where a JSON value still holds an absolute path (``key.key[i]: value``), for the checks."""
    if isinstance(obj, str):
        return [f"{where}: {obj}"] if _is_abs_path(obj) else []
    if isinstance(obj, dict):
        return [x for k, v in obj.items() for x in absolute_paths(v, f"{where}.{k}" if where else str(k))]
    if isinstance(obj, list):
        return [x for i, v in enumerate(obj) for x in absolute_paths(v, f"{where}[{i}]")]
    return []


def portable_tree(root: str | os.PathLike, folders: dict[str, str] | None = None, written_after: int = 0,
                  skip: tuple[str, ...] = ()) -> int:
    """Rewrite the JSON records under ``root`` written since ``written_after`` (ns) with their paths made portable,
    skipping the top-level folders ``skip``; a file that is not JSON is left as it is. Returns how many changed."""
    import json
    import tempfile

    root, changed = Path(root), 0
    for f in sorted(root.rglob("*.json")):
        rel = f.relative_to(root)
        if rel.parts[0] in skip or f.stat().st_mtime_ns < written_after:
            continue
        try:
            data = json.loads(f.read_text())
        except (OSError, ValueError, UnicodeDecodeError):
            continue
        new = portable(data, root, folders)
        if new != data:
            fd, tmp = tempfile.mkstemp(dir=f.parent, prefix=f".{f.name}.", suffix=".tmp")
            with os.fdopen(fd, "w") as out:
                out.write(json.dumps(new, indent=1, default=str))
            os.replace(tmp, f)  # a new file: a hard link to another folder's record is left untouched
            changed += 1
    return changed
