"""Atomic file writes, shared by every writer in faceexpr.

A writer never leaves a half-written file: data goes to a temporary file in the target's folder,
is flushed to disk, gets the permissions a plain ``open()`` would give it, and is moved into
place with :func:`os.replace`. Several files are written all or nothing when the writer fails
with an exception; when the process is killed outright each target is still either its old or
its new content, complete (a stray ``.<name>.*.tmp`` / ``.bak`` file may be left beside it).
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path

__all__ = ["write_atomic", "write_many_atomic", "write_via_tempfile"]


def _default_mode() -> int:
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


def _temp_beside(path: Path, suffix: str) -> str:
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix, dir=path.parent)
    os.close(fd)
    os.chmod(tmp, _default_mode())  # mkstemp makes 0600
    return tmp


def write_atomic(path: str | os.PathLike[str], data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically; returns the path."""
    p = Path(path)
    write_many_atomic([(p, data)])
    return p


def write_many_atomic(items: Sequence[tuple[Path, bytes]]) -> None:
    """Write each ``(path, bytes)``, all or nothing.

    On any failure the temp files are removed and targets already replaced are rolled back
    (restored from a backup, or removed if they did not exist before).
    """
    items = [(Path(p), d) for p, d in items]
    for path, _ in items:
        if path.is_dir():
            raise IsADirectoryError(21, "Is a directory", str(path))
    temps: list[tuple[Path, str]] = []
    backups: list[str] = []  # every backup made, so none is left behind
    done: list[tuple[Path, str | None, bool]] = []  # replaced: (target, backup or None, existed)
    try:
        for path, data in items:
            tmp = _temp_beside(path, ".tmp")
            temps.append((path, tmp))
            with open(tmp, "wb") as f:
                f.write(data)
                f.flush()
                os.fsync(f.fileno())
        for path, tmp in temps:
            backup = None
            existed = path.exists()
            if len(temps) > 1 and existed:
                # several files: keep a copy of the old one so that a later failure can restore
                # it. A hard link (or a copy where links are not supported), never a move: the
                # target must exist at every instant, so a process killed here leaves each file
                # either old or new, never missing (tests/test_hostile_writes.py)
                backup = _temp_beside(path, ".bak")
                backups.append(backup)
                os.unlink(backup)
                try:
                    os.link(path, backup)
                except OSError:
                    shutil.copy2(path, backup)
            os.replace(tmp, path)
            done.append((path, backup, existed))
    except BaseException:
        restored = set()
        for path, backup, existed in reversed(done):
            try:
                if backup is not None:
                    os.replace(backup, path)
                    restored.add(backup)
                elif not existed and path.exists():
                    os.unlink(path)
            except OSError:
                pass
        # a backup whose restore failed is the only copy of the old file: keep it
        keep = {b for _, b, _ in done if b is not None and b not in restored}
        for leftover in [b for b in backups if b not in restored | keep] + [t for _, t in temps]:
            try:
                os.unlink(leftover)
            except FileNotFoundError:
                pass
        raise
    for backup in backups:
        try:
            os.unlink(backup)
        except FileNotFoundError:
            pass


def write_via_tempfile(
    path: str | os.PathLike[str], write: Callable[[str], object], suffix: str = ".tmp"
) -> Path:
    """Call ``write(tmp_name)`` (for libraries that want a file name, e.g. video encoders) on a
    temporary file beside ``path``, then move it into place."""
    p = Path(os.fspath(path))
    if p.is_dir():
        raise IsADirectoryError(21, "Is a directory", str(p))
    tmp = _temp_beside(p, suffix)
    try:
        write(tmp)
        os.chmod(tmp, _default_mode())
        os.replace(tmp, p)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    return p
