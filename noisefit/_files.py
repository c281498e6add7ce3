"""Atomic output files: a temporary file in the same folder, then ``os.replace``.

Every file noisefit writes goes through here, so that

* an interrupted run never leaves a half-written file: the new content appears under its
  name all at once (``os.replace`` is atomic within one file system, which is why the
  temporary file lives in the destination's own folder), or not at all;
* a destination that is a symbolic link is never written through: ``os.replace`` replaces
  the link itself by a plain file and the link's target is left untouched (writing through
  a link would silently overwrite whatever it points to, e.g. an earlier report elsewhere);
* the caller learns what was there before (nothing, a file, a link), to say so.

The new file gets the permissions an ordinary ``open(path, "w")`` would give (``0o666``
less the umask), not ``mkstemp``'s private ``0o600``.

    atomic_write_text(path, text, *, encoding="utf-8") -> Replaced
    atomic_write_bytes(path, data) -> Replaced
    atomic_open(path, mode="wb") -> context manager yielding a file object (for writers that
        stream, such as numpy.savez or pandas.to_csv)
"""

from __future__ import annotations

import contextlib
import enum
import os
import tempfile
from pathlib import Path

__all__ = ["Replaced", "atomic_write_text", "atomic_write_bytes", "atomic_open", "existing"]


class Replaced(enum.Enum):
    """What was at the destination before a write."""

    NOTHING = "nothing"
    FILE = "file"        # an earlier file, now overwritten
    SYMLINK = "symlink"  # a symbolic link, now replaced by a plain file (its target untouched)


def existing(path) -> Replaced:
    """What a write to `path` would replace. Raises ``IsADirectoryError`` for a folder."""
    p = Path(path)
    if p.is_symlink():
        return Replaced.SYMLINK
    if p.is_dir():
        raise IsADirectoryError(f"{p} is a folder, not a file: cannot write it")
    return Replaced.FILE if p.exists() else Replaced.NOTHING


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_open(path, mode: str = "wb", *, encoding: str | None = None):
    """Open a temporary file beside `path` for writing; on a clean exit it replaces `path`
    (fsynced first), on an exception it is removed and `path` is left as it was.

    `mode` is ``"wb"`` or ``"w"`` (text, `encoding` default utf-8). The context's value is the
    open file object; call :func:`existing` first to learn what the write will replace.
    """
    if mode not in ("wb", "w"):
        raise ValueError(f"mode={mode!r}: use 'wb' or 'w'")
    dest = Path(path)
    folder = dest.parent
    if not folder.is_dir():
        raise FileNotFoundError(f"cannot write {dest}: the folder {folder} does not exist")
    existing(dest)  # refuses a folder before anything is written
    fd, tmp = tempfile.mkstemp(prefix=f".{dest.name}.", suffix=".tmp", dir=folder)
    try:
        os.chmod(tmp, 0o666 & ~_umask())
        kw = {"encoding": encoding or "utf-8", "newline": ""} if mode == "w" else {}
        with os.fdopen(fd, mode, **kw) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, dest)  # replaces a symlink itself, never its target
    finally:  # after an interruption the temporary file is removed; after the rename it is gone
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)


def atomic_write_bytes(path, data: bytes) -> Replaced:
    """Write `data` to `path` atomically; returns what was there before."""
    before = existing(path)
    with atomic_open(path, "wb") as fh:
        fh.write(data)
    return before


def atomic_write_text(path, text: str, *, encoding: str = "utf-8") -> Replaced:
    """Write `text` to `path` atomically (newlines written as given); returns what was there
    before."""
    return atomic_write_bytes(path, text.encode(encoding))
