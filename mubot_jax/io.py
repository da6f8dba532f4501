"""The package's file I/O: atomic writes (bytes, JSON, CSV, figures, movies) and JSON-ready values.

Every results file is written to a temporary file in the same folder, flushed and fsynced, then
renamed over the target, so a crash or a kill leaves either the old file or the new one.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math
import os
import re
import socket
import tempfile
import time
from pathlib import Path

import numpy as np


def _umask() -> int:
    """The process's umask (read by setting it and putting it back: POSIX has no getter)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def atomic_write_bytes(path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (temp file in the same folder, fsync, os.replace)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)

    def fill(fd, tmp):
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())

    _atomic_replace(path, fill, "", str(path))


def atomic_write_with(path, write) -> None:
    """Write ``path`` atomically through ``write(tmp)``, a callback that writes the whole file under
    the temp name ``tmp`` it is given (for writers that want a file name, not bytes: matplotlib's
    movie writers).  ``tmp`` is in ``path``'s folder, named as :func:`atomic_write_bytes` names its
    temp files but ending in ``path``'s suffix (``.<name>.<8 random chars>.tmp.gif``: writers such
    as Pillow and ffmpeg take the format from it), so :func:`clear_stale_temp_files` knows it.  It
    exists (empty) when ``write`` is called; once ``write`` returns it is fsynced and renamed over
    ``path``, and when ``write`` raises it is deleted."""
    name = str(path)
    path = Path(path)

    def fill(fd, tmp):
        os.close(fd)
        write(tmp)
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)

    _atomic_replace(path, fill, path.suffix, name)


def _atomic_replace(path: Path, fill, suffix: str, name: str) -> None:
    """The one atomic write: a temp file beside ``path`` (``.<name>.<8 random chars>.tmp<suffix>``),
    filled and closed by ``fill(fd, tmp)``, renamed over ``path``; deleted when anything fails (an
    OSError that names no file is raised naming ``name``, the target)."""
    fd, tmp = tempfile.mkstemp(prefix="." + path.name + ".", suffix=".tmp" + suffix, dir=path.parent)
    try:
        # mkstemp makes the file 0600; a results file gets the mode any tool would give it (0666 less
        # the user's umask), so that sharing a results folder works as the user set it up
        os.fchmod(fd, 0o666 & ~_umask())
        fill(fd, tmp)
        os.replace(tmp, path)
    except BaseException as exc:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        if isinstance(exc, OSError) and not exc.filename:  # e.g. ENOSPC from write(): name the target
            raise OSError(exc.errno, exc.strerror or str(exc), name) from exc
        raise
    try:  # make the rename durable
        dfd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)
    except OSError:
        pass


#: the temp files :func:`atomic_write_bytes` makes: ``.<name>.<mkstemp's 8 random chars>.tmp``, and
#: :func:`atomic_write_with`'s, which end in the target's suffix as well (``….tmp.gif``)
_TEMP_NAME = re.compile(r"^\..+\.[A-Za-z0-9_]{8}\.tmp(\.[^.]+)?$")
#: a temp file older than this is a crash's leftover: a live atomic write lasts milliseconds
STALE_TEMP_S = 60.0


def is_temp_file(path) -> bool:
    """True for a temp file of :func:`atomic_write_bytes` or :func:`atomic_write_with` (live or
    left by a crash)."""
    return bool(_TEMP_NAME.match(Path(path).name))


def clear_stale_temp_files(folder, *, older_than_s: float = STALE_TEMP_S) -> list:
    """Delete the temp files a crashed atomic write left under ``folder`` (recursively; only ours,
    only those older than ``older_than_s`` so a concurrent write is never touched).  Returns them."""
    folder = Path(folder)
    now = time.time()
    removed = []
    for p in folder.rglob(".*.tmp*") if folder.is_dir() else ():
        try:
            if p.is_file() and is_temp_file(p) and now - p.stat().st_mtime > older_than_s:
                p.unlink()
                removed.append(p)
        except OSError:  # vanished meanwhile, or not ours to delete: leave it
            pass
    return removed


def ensure_folder(path) -> Path:
    """Create the results folder ``path`` (and its parents), or raise one ``ValueError`` line saying
    why it cannot be one: a file in its place, a file among its parents, no permission."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise ValueError(f"{path} is a file, not a folder; give another --out")
    for parent in path.parents:
        if parent.exists():
            if not parent.is_dir():
                raise ValueError(f"{path}: {parent} is a file, not a folder; give another --out")
            break
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ValueError(f"cannot create the folder {path}: {exc.strerror or exc}") from None
    try:
        probe_writable(path)
    except OSError as exc:
        raise ValueError(f"cannot write in the folder {path}: {exc.strerror or exc}; give another --out") from None
    return path


def probe_writable(folder) -> None:
    """Create and delete a temp file in ``folder`` (OSError if that fails): the one writability test
    that cannot be fooled (``os.access`` says yes to root under ``/proc`` and on read-only mounts)."""
    fd, probe = tempfile.mkstemp(prefix=".mubot-jax-probe.", dir=folder)
    os.close(fd)
    os.unlink(probe)


class DamagedFile(ValueError):
    """A file the package wrote earlier and reads back is unreadable or inconsistent (truncated,
    edited, of another kind).  The message names the file, what is wrong, and what to do."""


def read_json(path, what: str = "file") -> object:
    """The JSON value in ``path``; :class:`DamagedFile` naming the file when it is not a readable
    JSON file (a folder in its place, empty, truncated, not UTF-8, not JSON)."""
    path = Path(path)
    if path.is_dir():
        raise DamagedFile(f"{path} is a folder, not a {what}")
    try:
        text = path.read_bytes().decode("utf-8")
    except FileNotFoundError:
        raise
    except (OSError, UnicodeDecodeError) as exc:
        raise DamagedFile(f"{path}: cannot read this {what} ({exc})") from None
    if not text.strip():
        raise DamagedFile(f"{path} is empty; it should hold a {what}")
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise DamagedFile(f"{path} is not valid JSON ({exc}); it should hold a {what}") from None


#: the lock file of a results folder (hidden; holds the pid and host of the run that owns it)
LOCK_NAME = ".mubot-jax.lock"


class FolderBusy(ValueError):
    """Another run holds the results folder."""


@contextlib.contextmanager
def folder_lock(folder):
    """Hold an exclusive lock on the results folder ``folder`` for the block, or raise
    :class:`FolderBusy` naming the run that holds it.

    The lock is ``flock`` on :data:`LOCK_NAME`: the kernel releases it when its holder exits, is
    killed or crashes, so a lock file left behind by a dead run is never stale — the next run simply
    takes it (the pid in the file only tells a user who holds a live lock).  The file is removed on
    release, so a finished run leaves the folder as it found it; a lock taken on a file that was
    removed meanwhile is retaken on the new one (the inode check).  Where ``fcntl`` does not exist
    (Windows) the block runs unlocked.
    """
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX
        yield
        return
    path = Path(folder) / LOCK_NAME
    for _ in range(100):
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666 & ~_umask())
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            holder = os.pread(fd, 200, 0).decode(errors="replace").split()
            os.close(fd)
            who = f"pid {holder[0]} on {holder[1]}" if len(holder) >= 2 else "another process"
            raise FolderBusy(f"{folder} is in use by another mubot-jax run ({who}); wait for it to finish "
                             "or give another --out") from None
        try:
            same = os.fstat(fd).st_ino == os.stat(path).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)  # the file was removed by the previous holder's release: lock the new one
    else:  # pragma: no cover - would need 100 releases racing this one
        raise FolderBusy(f"{folder}: could not take the folder lock; try again")
    try:
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()} {socket.gethostname()}\n".encode(), 0)
        yield
    finally:
        try:
            os.unlink(path)  # while still locked: nobody else can be holding this inode
        except OSError:
            pass
        os.close(fd)  # releases the lock


def is_own_bookkeeping(path) -> bool:
    """True for the files the package keeps in a results folder besides results: temp files of
    atomic writes and the folder lock."""
    return is_temp_file(path) or Path(path).name == LOCK_NAME


def json_ready(x):
    """JSON-ready: NaN/inf → None, numpy → Python (recursively)."""
    if isinstance(x, dict):
        return {k: json_ready(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [json_ready(v) for v in x]
    if isinstance(x, np.ndarray):
        return json_ready(x.tolist())
    if isinstance(x, (np.floating, float)):
        x = float(x)
        return x if math.isfinite(x) else None
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x


def atomic_write_json(path, obj) -> None:
    """``obj`` as indented JSON (:func:`json_ready` first), atomically."""
    atomic_write_bytes(path, (json.dumps(json_ready(obj), indent=1, sort_keys=False) + "\n").encode())


def write_csv(path, rows) -> None:
    """A list of dicts as CSV (columns in first-seen order; floats to 6 significant digits, None
    and non-finite values empty), atomically."""
    keys = []
    for r in rows:
        keys += [k for k in r if k not in keys]
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=keys, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: ("" if v is None or (isinstance(v, float) and not math.isfinite(v)) else
                        (f"{v:.6g}" if isinstance(v, float) else v)) for k, v in r.items()})
    atomic_write_bytes(path, buf.getvalue().encode())


def save_figure(fig, path, dpi: int = 120) -> None:
    """Save a :class:`matplotlib.figure.Figure` as PNG atomically (its own Agg canvas; the user's
    pyplot state and backend are never touched)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    if not isinstance(fig.canvas, FigureCanvasAgg):
        FigureCanvasAgg(fig)  # attaches itself as fig.canvas
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    atomic_write_bytes(path, buf.getvalue())
