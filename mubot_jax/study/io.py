"""The package's file I/O: atomic writes (bytes, JSON, CSV, figures) and JSON-ready values.

Every results file is written to a temporary file in the same folder, flushed and fsynced, then
renamed over the target, so a crash or a kill leaves either the old file or the new one.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import re
import tempfile
import time
from pathlib import Path

import numpy as np


def atomic_write_bytes(path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (temp file in the same folder, fsync, os.replace)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix="." + path.name + ".", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    try:  # make the rename durable
        dfd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)
    except OSError:
        pass


#: the temp files :func:`atomic_write_bytes` makes: ``.<name>.<mkstemp's 8 random chars>.tmp``
_TEMP_NAME = re.compile(r"^\..+\.[A-Za-z0-9_]{8}\.tmp$")
#: a temp file older than this is a crash's leftover: a live atomic write lasts milliseconds
STALE_TEMP_S = 60.0


def is_temp_file(path) -> bool:
    """True for a temp file of :func:`atomic_write_bytes` (live or left by a crash)."""
    return bool(_TEMP_NAME.match(Path(path).name))


def clear_stale_temp_files(folder, *, older_than_s: float = STALE_TEMP_S) -> list:
    """Delete the temp files a crashed atomic write left under ``folder`` (recursively; only ours,
    only those older than ``older_than_s`` so a concurrent write is never touched).  Returns them."""
    folder = Path(folder)
    now = time.time()
    removed = []
    for p in folder.rglob(".*.tmp") if folder.is_dir() else ():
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
    if not os.access(path, os.W_OK):
        raise ValueError(f"the folder {path} is not writable; give another --out")
    return path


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
