"""The trace cache: a package kernel's traced and lowered program kept on disk, so that the next
process that calls it with the same signature compiles it (or loads it from JAX's compilation
cache) without tracing it again.

Why: JAX's persistent compilation cache saves the XLA compile but not the Python tracing that
produces the program and its cache key.  Tracing this model is slow (the RK4 step is thousands of
scalar operations per link, then ``jax.vmap`` batches the loop body again): in a second, warm-cache
tiny sweep (NoA 1 and 2, 0.4-s swims) tracing took about 9 of its 14 s, and in a warm default
sweep the kernels' loads, which are mostly tracing, took tens of seconds (docs/performance.md,
Finding 7; ``python benchmarks/trace_cache.py``).

What is kept, per signature: the program as :mod:`jax.export` serialises it (StableHLO) and the
tree structure of its output.  A signature is everything the trace depends on: the function (its
module and name), its static arguments, the structure, shapes, dtypes and shardings of the others,
the package's source (every ``.py`` file of ``mubot_jax``), the JAX, jaxlib and numpy versions, JAX's
configuration and the devices.  A later call of that signature deserialises the program and runs
``jax.jit(exported.call)`` with the package's compiler options: the same program, so the same bits
(``tests/test_trace_cache.py``).

Which functions: the package's :func:`mubot_jax.xla.jit` kernels that are module-level functions
without closures, whose static arguments and tree metadata print without object addresses;
everything else is traced as before, and so is a call being staged into a caller's program.  The
cache is off until :func:`enable` names a folder; :func:`mubot_jax.xla.enable_compilation_cache`
turns it on in its ``traces`` subfolder, so the CLI and notebooks that opt in to one cache get
both (``MUBOT_JAX_TRACE_CACHE=off`` keeps it off).  CPU only, one process only: on other backends
and in a multi-process run every call is traced (the processes of one run must run one program,
and one of them could trace what another loads).  An entry that cannot be read (damaged, another
format, written by another version) is traced again and rewritten.  Entries of other sources (an earlier version, an edit since) are
removed once unused for :data:`STALE_DAYS` days, when a process first keeps an entry.
"""

from __future__ import annotations

import contextlib
import hashlib
import inspect
import os
import pickle
import re
import tempfile
import time
from pathlib import Path

import jax
import jaxlib
import numpy as np

#: bump when the layout of an entry changes
FORMAT = 1
#: the subfolder of the compilation cache that holds the entries
SUBFOLDER = "traces"
#: the environment variable that keeps the trace cache off (``off``) where the compile cache is on
SWITCH_ENV = "MUBOT_JAX_TRACE_CACHE"

_folder: list = [None]
_source: list = [None]
#: an object address in a repr (a function, a closure, a default ``object.__repr__``): such a value
#: cannot name a signature across processes
_ADDRESS = re.compile(r"0x[0-9a-fA-F]{4,}")
#: JAX configuration that does not change a trace (caches, logging)
_NOT_TRACE_CONFIG = re.compile(r"cache|log|explain")


class Staged(Exception):
    """The call is being staged into a caller's program (an argument is a tracer)."""


def enable(folder) -> Path | None:
    """Keep traces in ``folder`` (created when needed); None turns the cache off.  Returns it."""
    _folder[0] = None if folder is None else Path(folder)
    return _folder[0]


def folder() -> Path | None:
    """The folder of the cache, or None when it is off."""
    return _folder[0]


def source_digest() -> str:
    """sha256 of the package's source files (their paths and bytes), once per process."""
    if _source[0] is None:
        root = Path(__file__).resolve().parent
        h = hashlib.sha256()
        for path in sorted(root.rglob("*.py")):
            h.update(path.relative_to(root).as_posix().encode() + b"\0" + path.read_bytes() + b"\0")
        _source[0] = h.hexdigest()
    return _source[0]


def cacheable(fun, jit_kwargs: dict) -> inspect.Signature | None:
    """``fun``'s signature when its traces may be kept: a module-level function of the package
    without a closure, plain parameters, and no jit option but static argument names."""
    if getattr(fun, "__closure__", None) is not None or "<locals>" in getattr(fun, "__qualname__", "<locals>"):
        return None
    if not str(getattr(fun, "__module__", "")).startswith("mubot_jax.") or set(jit_kwargs) - {"static_argnames"}:
        return None
    try:
        sig = inspect.signature(fun)
    except (TypeError, ValueError):
        return None
    plain = (inspect.Parameter.POSITIONAL_OR_KEYWORD, inspect.Parameter.KEYWORD_ONLY)
    return sig if all(p.kind in plain for p in sig.parameters.values()) else None


def _sharding(x):
    """A leaf's placement as a hashable value: host (numpy, Python scalars) or its sharding."""
    if not isinstance(x, jax.Array):
        return None
    return x.sharding, bool(x.committed)


def _placement_text(place) -> str:
    if place is None:
        return "host"
    sharding, committed = place
    mesh = getattr(sharding, "mesh", None)
    ids = ([d.id for d in np.ravel(mesh.devices)] if mesh is not None and hasattr(mesh, "devices")
           else sorted(d.id for d in sharding.device_set))
    return f"{sharding!r} devices={ids} committed={committed}"


def split(signature: inspect.Signature, static_names, args, kwargs):
    """``(static, names, leaves, treedef, memory key, committed)`` of a call: the static arguments
    by name, the other arguments' names, their leaves and tree structure, a hashable key of the
    signature for this process, and whether any argument is committed to a device.  :class:`Staged` when an argument is a tracer; ``TypeError`` when
    the arguments do not bind or a static one is unhashable."""
    bound = signature.bind(*args, **kwargs)
    bound.apply_defaults()
    static = {k: v for k, v in bound.arguments.items() if k in static_names}
    names = tuple(k for k in bound.arguments if k not in static_names)
    leaves, treedef = jax.tree_util.tree_flatten(tuple(bound.arguments[k] for k in names))
    avals = []
    for x in leaves:
        if isinstance(x, jax.core.Tracer):
            raise Staged
        t = jax.typeof(x)
        avals.append((tuple(t.shape), str(t.dtype), bool(t.weak_type), _sharding(x)))
    # JAX's configuration too (a program changes it between calls: x64, a precision), as jax.jit's
    # own cache does; the file key names it in full
    key = (tuple(sorted(static.items())), names, treedef, tuple(avals), repr(tuple(jax.config.values.values())))
    hash(key)
    return static, names, leaves, treedef, key, any(place is not None and place[1] for *_, place in avals)


def file_key(fun, options: dict, memory_key) -> str | None:
    """The text naming a signature across processes (None when it cannot: an object address in a
    static value or the tree metadata)."""
    static, names, treedef, avals, _ = memory_key
    avals_text = [(shape, dtype, weak, _placement_text(place)) for shape, dtype, weak, place in avals]
    config = sorted((k, repr(v)) for k, v in jax.config.values.items() if not _NOT_TRACE_CONFIG.search(k))
    described = repr((static, names, str(treedef)))
    if _ADDRESS.search(described):
        return None
    return repr({
        "format": FORMAT, "function": f"{fun.__module__}.{fun.__qualname__}", "call": described,
        "avals": avals_text, "options": sorted(options.items()), "source": source_digest(),
        "jax": jax.__version__, "jaxlib": jaxlib.__version__, "numpy": np.__version__, "config": config,
        "devices": [(d.platform, d.device_kind, d.id) for d in jax.devices()], "processes": jax.process_count(),
    })


#: entries of other sources (an earlier version, an edit since) older than this are removed when
#: a process first keeps one: each edit of the package starts a new set, which would otherwise pile up
STALE_DAYS = 7
_pruned: list = []


def _path(key_text: str) -> Path:
    # the source's digest first, so that the entries of other sources are known by their names
    return _folder[0] / f"{source_digest()[:16]}-{hashlib.sha256(key_text.encode()).hexdigest()}.trace"


def prune(folder: Path) -> list[Path]:
    """Remove the entries of other sources than this one, and half-written temporary files, unused
    for :data:`STALE_DAYS` (an entry's time is its last write or load); returns what was removed."""
    cutoff = time.time() - STALE_DAYS * 86400
    mine, removed = source_digest()[:16], []
    for path in [*folder.glob("*.trace"), *folder.glob(".*.tmp")]:
        try:
            if not path.name.startswith(mine) and path.stat().st_mtime < cutoff:
                path.unlink()
                removed.append(path)
        except OSError:  # another process removed it, or it cannot be: left
            pass
    return removed


def load(key_text: str):
    """``(exported, out_treedef)`` kept for ``key_text``, or None (none kept, or unreadable)."""
    path = _path(key_text)
    try:
        entry = pickle.loads(path.read_bytes())
        if not (isinstance(entry, dict) and entry.get("format") == FORMAT and entry.get("key") == key_text):
            return None
        kept = jax.export.deserialize(entry["exported"]), entry["out_tree"]
        with contextlib.suppress(OSError):  # in use: not stale (prune)
            os.utime(path)
        return kept
    except FileNotFoundError:
        return None
    except Exception:  # noqa: BLE001 - damaged, truncated, another version's: traced again, rewritten
        return None


def save(key_text: str, exported, out_treedef) -> None:
    """Keep an entry (written whole, then renamed: a reader never sees half of one).  An
    unwritable folder is no reason to stop: the entry is not kept."""
    tmp = None
    try:
        blob = pickle.dumps({"format": FORMAT, "key": key_text, "exported": exported.serialize(),
                             "out_tree": out_treedef})
        path = _path(key_text)
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".", suffix=".tmp")
        with os.fdopen(fd, "wb") as f:
            f.write(blob)
        os.replace(tmp, path)
    except Exception:  # noqa: BLE001 - no serialiser (flatbuffers), a full disk: not kept
        if tmp is not None:
            Path(tmp).unlink(missing_ok=True)
        return
    if path.parent not in _pruned:  # once per folder and process
        _pruned.append(path.parent)
        prune(path.parent)


def export(fun, static: dict, names: tuple, leaves, treedef):
    """Trace and lower ``fun`` for these leaves: ``(exported, out_treedef)`` of the flat program
    (leaves in, leaves out).  Raises what :func:`jax.export.export` raises for a program it cannot
    serialise (a host callback, say)."""
    out_tree = []

    def flat(*values):
        arguments = dict(zip(names, jax.tree_util.tree_unflatten(treedef, values)))
        out, tree = jax.tree_util.tree_flatten(fun(**arguments, **static))
        out_tree.append(tree)
        return out

    exported = jax.export.export(jax.jit(flat))(*leaves)
    return exported, out_tree[-1]
