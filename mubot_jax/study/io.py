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
import tempfile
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
