"""Atomic file output: write a temp file in the target folder, fsync, then rename over the target."""

from __future__ import annotations

import contextlib
import errno
import fcntl
import io
import os
import tempfile
from pathlib import Path

import numpy as np

from simradar.errors import UserError


def check_output_dir(path: str | Path | None) -> None:
    """UserError when ``path`` cannot be an output folder: it, or the nearest existing folder above it, is a file
    (or /dev/null). For the commands that write their folder late: checked before any work, so a long run does not
    end in 'File exists' or 'Not a directory'."""

    if path is None:
        return
    p = Path(path)
    for q in (p, *p.parents):
        if q.exists() or q.is_symlink():
            if not q.is_dir():
                raise UserError("exists and is not a directory", q)
            return


def atomic_write_bytes(path: Path, data: bytes) -> None:
    path = Path(path)
    if path.is_dir():
        # refused before a temp file exists: os.replace would name the temp file, not the path the user gave
        raise IsADirectoryError(errno.EISDIR, "is a directory, expected a file path", str(path))
    path.parent.mkdir(parents=True, exist_ok=True)
    # Keep the real suffix at the end so tools that dispatch on it (cv2.imwrite) still work.
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp" + path.suffix, dir=path.parent)
    except OSError as exc:  # name the file the user asked for, not the temp name (e.g. a read-only folder)
        raise OSError(exc.errno, exc.strerror, str(path)) from None
    try:
        # mkstemp creates 0600; give the file the mode a plain open() would (0666 & ~umask).
        os.fchmod(fd, 0o666 & ~_umask())
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException as exc:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        if isinstance(exc, OSError) and exc.filename in (tmp, None):  # a full disk names the file being written
            raise OSError(exc.errno, exc.strerror, str(path)) from None
        raise


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write_text(path: Path, text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))


def atomic_save_npy(path: Path, array: np.ndarray) -> None:
    """np.save to bytes (deterministic), then atomic write."""
    buf = io.BytesIO()
    np.save(buf, array, allow_pickle=False)
    atomic_write_bytes(path, buf.getvalue())


def remove_stale_temps(folder: Path, older_than_s: float = 600.0) -> int:
    """Delete the temporaries of atomic writes that a killed process left in ``folder`` (names ``.NAME.*.tmp*``);
    only those older than ``older_than_s``, so the in-flight writes of a concurrent run (a shard) stay. Returns the
    count removed."""
    import time

    folder = Path(folder)
    if not folder.is_dir():
        return 0
    now, n = time.time(), 0
    for p in folder.glob(".*.tmp*"):
        try:
            if p.is_file() and now - p.stat().st_mtime > older_than_s:
                p.unlink()
                n += 1
        except FileNotFoundError:
            pass
    return n


@contextlib.contextmanager
def folder_lock(folder: str | Path, what: str):
    """Hold an exclusive lock on ``folder`` (``folder/.lock``, made when missing) while the block runs; UserError
    (one line naming ``what``) when another process holds it, so two runs never write into one folder at once. The
    lock goes with the process (a killed run leaves no stale lock)."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    with open(folder / ".lock", "a+") as f:
        try:
            fcntl.flock(f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            f.seek(0)
            holder = f.read().strip() or "another process"
            raise UserError(f"{folder} is being written by {holder} ({what} into it now): wait for it, or choose "
                            f"another folder") from None
        f.seek(0)
        f.truncate()
        f.write(f"process {os.getpid()}\n")
        f.flush()
        try:
            yield
        finally:
            fcntl.flock(f.fileno(), fcntl.LOCK_UN)
