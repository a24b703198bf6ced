"""Output files: refuse a path that holds something activegrasp did not write, and write atomically
(a temporary file beside the target, renamed over it; removed when the write fails), so that no
output is ever half-written and no user file is ever replaced."""

from __future__ import annotations

import contextlib
import glob
import os
import tempfile
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path

from activegrasp.errors import InputError


def check_output(path: str | os.PathLike, flag: str, what: str, ours: Callable[[Path], bool]) -> Path:
    """``path`` as a place to write ``what``: refused (one line, nothing touched) when it is a folder,
    lies under a regular file, or exists and ``ours(path)`` says it is not a file this command wrote."""
    p = Path(path)
    if p.is_dir():
        raise InputError(f"{flag} {p} is a folder; give the path of {what}")
    for parent in p.parents:
        if parent.exists():
            if not parent.is_dir():
                raise InputError(f"{flag} {p}: {parent} is a file, not a folder")
            if not os.access(parent, os.W_OK | os.X_OK):
                raise InputError(f"{flag} {p}: cannot write in {parent} (permission denied)")
            break
    if len(p.name.encode()) > 255:
        raise InputError(f"{flag} {p.name[:40]}...: a file name is at most 255 bytes")
    if p.exists() and not ours(p):
        raise InputError(f"{flag} {p} already holds something that is not {what} written by activegrasp; "
                         "give a new path (nothing was written)")
    return p


PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def is_png(path: Path) -> bool:
    """A PNG picture (a picture an earlier run wrote may be replaced; anything else may not)."""
    try:
        with open(path, "rb") as f:
            return f.read(8) == PNG_SIGNATURE
    except OSError:
        return False


def check_output_dir(path: str | os.PathLike, flag: str, names: Iterable[str], ours: Callable[[Path], bool]) -> Path:
    """``path`` as a folder to write the files ``names`` in: refused when it is a file, lies under a
    file or cannot be written, or when one of those files exists and ``ours`` says it is not ours."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise InputError(f"{flag} {p} is a file; give a folder")
    for name in names:
        check_output(p / name, flag, f"a file of {p}", ours)
    return p


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """A temporary path beside ``path``: write it inside the block; at the end it replaces ``path``,
    or it is removed when the block fails (an interrupted write leaves nothing behind)."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    for stale in p.parent.glob(f".{glob.escape(p.name)}.*.tmp"):  # left by a writer that was killed
        with contextlib.suppress(OSError):
            stale.unlink()
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=p.parent)
    os.close(fd)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)  # mkstemp's 0600 would stay on the output
    try:
        yield Path(tmp)
        os.replace(tmp, p)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def write_text_atomic(path: str | os.PathLike, text: str) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(text)


class OwnedFolder:
    """A folder that one command owns: marked by a JSON file ``marker`` that holds the folder's format,
    format version and identity (what was run, with which settings). A new or empty folder is made
    when :meth:`open` is called (after every other input was checked); one that holds files but no
    marker of this format, a marker of another version, or another identity is refused in one line
    (``error`` is the exception raised), unless ``grow(stored, wanted)`` returns the identity that
    covers both (a setting that may only grow, such as the experiment's seeds)."""

    def __init__(self, path: str | os.PathLike, marker: str, fmt: str, version: int, command: str,
                 key: str = "identity", error: type[InputError] = InputError, flag: str = "--out") -> None:
        self.path = Path(path)
        self.marker = self.path / marker
        self.fmt, self.version, self.command, self.key, self.error, self.flag = fmt, version, command, key, error, flag
        self.identity: dict | None = None
        self._to_write: dict | None = None

    def check(self, identity: dict, grow: Callable[[dict, dict], dict | None] | None = None,
              extra: dict | None = None) -> bool:
        """Check the folder for ``identity`` (JSON-normalised); returns True when it is new. Nothing is written."""
        import json

        p, want = self.path, json.loads(json.dumps(identity, sort_keys=True, default=str))
        if p.exists() and not p.is_dir():
            raise self.error(f"{self.flag} {p} is a file, not a folder; give a new or an existing {self.command} folder")
        if p.is_dir() and any(p.iterdir()):
            if not self.marker.is_file():
                raise self.error(f"{p} holds files that {self.command} did not write; give an empty or new folder")
            try:
                stored = json.loads(self.marker.read_text())
            except (OSError, ValueError, UnicodeDecodeError):
                raise self.error(f"{self.marker} is not a readable {self.command} description") from None
            if not isinstance(stored, dict) or stored.get("format") != self.fmt or not isinstance(stored.get(self.key), dict):
                raise self.error(f"{self.marker} is not a {self.command} description ({self.fmt!r})")
            if stored.get("format_version") != self.version:
                raise self.error(f"{p} holds a {self.command} folder of format version {stored.get('format_version')!r}; "
                                 f"this version reads {self.version}: use another {self.flag}")
            have = stored[self.key]
            if have != want and grow is not None and (grown := grow(have, want)) is not None:
                self.identity, self._to_write = grown, ({**(extra or {}), self.key: grown} if grown != have else None)
                return False
            if have != want:
                diff = sorted(k for k in set(have) | set(want) if have.get(k) != want.get(k))
                raise self.error(f"{p} holds a {self.command} run made with other settings (differs in: {', '.join(diff)}); "
                                 f"use another {self.flag}")
            self.identity = have
            return False
        for parent in p.parents:  # a folder that can be made: not under a file
            if parent.exists():
                if not parent.is_dir():
                    raise self.error(f"{self.flag} {p}: {parent} is a file, not a folder")
                break
        self.identity, self._to_write = want, {**(extra or {}), self.key: want}
        return True

    def open(self) -> None:
        """Make the folder and write its marker, if :meth:`check` found it new (or grown)."""
        import json

        if self._to_write is not None:
            self.path.mkdir(parents=True, exist_ok=True)
            write_text_atomic(self.marker, json.dumps({"format": self.fmt, "format_version": self.version, **self._to_write},
                                                      indent=1, sort_keys=True))
            self._to_write = None
