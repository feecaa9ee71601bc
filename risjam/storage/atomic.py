"""Atomic file writes: a reader sees the old file or the complete new one, never a half-written one."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from risjam.errors import RisjamError

_UMASK = os.umask(0)
os.umask(_UMASK)


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    atomic_write_bytes(path, text.encode())


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` so that readers see the old file or the whole new one, never a half-written one."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.chmod(tmp, 0o666 & ~_UMASK)  # mkstemp makes 0600 files; give the permissions a plain open() would
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def ensure_writable_dir(path: str | os.PathLike) -> Path:
    """Create directory ``path`` (and parents) and prove it writable with a temp file; return it as a Path.

    Called before any work starts, so an unusable output location (a path under a regular file, a read-only directory
    or file system) is one RisjamError naming the path and the reason, not a traceback after the work.
    """
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise RisjamError(f"cannot write to {path}: Not a directory")
    try:
        path.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path, prefix=".risjam-write-test.", suffix=".tmp")
        os.close(fd)
        os.unlink(tmp)
    except OSError as exc:
        raise RisjamError(f"cannot write to {path}: {exc.strerror or exc}") from None
    return path


def staging_dir(target: str | os.PathLike) -> Path:
    """A fresh hidden directory beside ``target`` to build its new content in (then :func:`install_dir`)."""
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    staged = Path(tempfile.mkdtemp(dir=target.parent, prefix=f".{target.name}.", suffix=".new"))
    os.chmod(staged, 0o777 & ~_UMASK)  # mkdtemp makes 0700 directories; give the permissions mkdir would
    return staged


def install_dir(staged: str | os.PathLike, target: str | os.PathLike) -> Path:
    """Put the complete directory ``staged`` (from :func:`staging_dir`) at ``target``; an existing ``target`` is
    renamed aside first and deleted only after ``staged`` took its place, so until then the old one is intact
    (interrupted in between, it survives as ``.<name>.*.old`` beside ``target``, whole)."""
    import shutil

    staged, target = Path(staged), Path(target)
    old = None
    if target.exists():
        old = Path(tempfile.mkdtemp(dir=target.parent, prefix=f".{target.name}.", suffix=".old"))
        os.replace(target, old / target.name)
    os.replace(staged, target)
    if old is not None:
        shutil.rmtree(old)
    return target
