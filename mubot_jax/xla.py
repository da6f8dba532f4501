"""Compilation: the one ``jit`` used at the API edge, with the XLA options this model needs, and
:func:`materialize`, the hint that keeps XLA:CPU from recomputing the step.

The foundation of the package: every layer (physics, optimise, study) may import it; it imports
nothing from them.

Why (measured with ``benchmarks/rollouts.py`` and the compiled HLO, docs/performance.md):

* XLA's fusion pass may *duplicate* a producer into every consumer fusion.  The step of this model
  is one long elementwise graph (scalar code per link, vmapped over the batch) with 2(NoA+4) state
  outputs, and XLA:CPU fused nearly the whole RK4 step into *each* output's kernel: the compiled
  NoA 4 step held 1302 cosines where the model evaluates 56, and 30x the multiplies.
* ``jax.lax.optimization_barrier`` marks values to compute once and store; but XLA:CPU's
  ``cse_barrier_expander`` pass deletes barriers before fusion.  We disable that one pass
  (``xla_disable_hlo_passes``), so barriers placed at the natural materialisation points of the
  articulated-body algorithm (:mod:`mubot_jax.physics.dynamics`) and of each Runge–Kutta stage bound the
  fusions: 4–7x more rollouts per second and a third of the compile time at NoA 2–4.
* The newer XLA:CPU fusion emitters are switched off as well (``xla_cpu_use_fusion_emitters``):
  with them a NoA 4 step ran 2000x slower.

The options go per compilation (``compiler_options``), never through ``XLA_FLAGS``, so importing
this library does not change how the rest of a user's JAX program compiles.  They are applied only
when the default backend is the CPU; elsewhere the jitted function is plain ``jax.jit``.

JAX accepts ``compiler_options`` only on a top-level ``jax.jit``: once a package function is called
inside a user's ``jax.jit`` (or is staged by ``jax.grad``), the options of the outermost jit are the
ones that count, and a user's plain ``jax.jit`` would compile the rollout with XLA's defaults —
minutes of compile and several times slower runs.  So the kernels that JAX never differentiates
(the forward and gradient kernels under the public functions' ``custom_vjp``; ``nested="callback"``)
run, when staged, as the package's own executables: the user's program holds a host callback
(``jax.pure_callback``) that calls the kernel compiled at top level with the options, once per
shape, vmapped when the user vmaps.  The other :func:`jit` functions, which users may
differentiate by ordinary autodiff (``simulate``), run as a plain nested ``jax.jit``; code that
takes their gradient under a jit passes the options to its own jit::

    f = jax.jit(jax.grad(loss), compiler_options=mubot_jax.xla.compiler_options())
    f = mubot_jax.jit(jax.grad(loss))          # the same
"""

from __future__ import annotations

import contextlib
import functools
import inspect
import math
import os
import re
import sys
import time
from pathlib import Path

import jax
import numpy as np

from . import trace_cache

CPU_COMPILER_OPTIONS = {
    "xla_cpu_use_fusion_emitters": False,
    "xla_disable_hlo_passes": "cse_barrier_expander",
}


def compiler_options(backend: str | None = None) -> dict:
    """The XLA options this package compiles with on ``backend`` (default: the default backend):
    :data:`CPU_COMPILER_OPTIONS` on the CPU, ``{}`` elsewhere.  A new dict each call.

    Pass them to your own top-level ``jax.jit`` around code that calls the package on the CPU
    (nested jits cannot carry options; module docstring): without them a NoA 4 rollout compiles
    into a program several times slower (docs/performance.md).
    """
    return dict(CPU_COMPILER_OPTIONS) if (backend or jax.default_backend()) == "cpu" else {}


def materialize(tree):
    """Identity that asks XLA to compute ``tree`` (a pytree of arrays) once and store it.

    Place it where many later values read the same intermediate (a link's articulated inertia,
    a Runge–Kutta stage derivative); see the module docstring for why this matters on the CPU.
    Differentiable and vmappable (``jax.lax.optimization_barrier``).
    """
    return jax.lax.optimization_barrier(tree)


# ---- reading the compiled program -------------------------------------------------------------

#: top-level HLO ops that run no kernel of their own: they name, group or alias buffers
_NOT_KERNELS = frozenset({"parameter", "get-tuple-element", "tuple", "constant", "bitcast", "opt-barrier"})

_COMPUTATION = re.compile(r"^(?:ENTRY )?%(\S+) .*\{$")
_INSTRUCTION = re.compile(r"^(?:ROOT )?%\S+ = .*? ([a-z][a-z0-9-]*)\(")
_WHILE_BODY = re.compile(r" while\(.*?body=%([\w.-]+)")


def loop_kernels(hlo_text: str) -> list[int]:
    """Kernels per iteration of each ``while`` loop in an optimised HLO module's text
    (``jitted.lower(...).compile().as_text()``), in the order the loops appear.

    A kernel is a top-level instruction of the loop body that runs code of its own: a fusion, or an
    op XLA left unfused (an add, a copy, a cosine); parameters, tuples, their elements, constants,
    bitcasts and optimisation barriers only name buffers.  On XLA:CPU each kernel costs ~1 µs
    however little it computes, which is what bounds this model's step (docs/performance.md), so a
    test guards the count of the rollout's loops (one RK4 step per iteration).
    """
    bodies, current = {}, None
    for line in hlo_text.splitlines():
        match = _COMPUTATION.match(line)
        if match:
            current = bodies.setdefault(match.group(1), [])
        elif line.startswith("}"):
            current = None
        elif current is not None:
            op = _INSTRUCTION.match(line.strip())
            if op and op.group(1) not in _NOT_KERNELS:
                current.append(op.group(1))
    return [len(bodies[name]) for name in _WHILE_BODY.findall(hlo_text)]


# ---- compile notices -------------------------------------------------------------------------

#: callbacks of :func:`watch_compiles` (empty unless a program asked: the library prints nothing)
_COMPILE_WATCHERS: list = []


@contextlib.contextmanager
def watch_compiles(callback):
    """Call ``callback(event, name, seconds)`` around every compile of the package's jitted
    functions in the block: ``("start", name, 0.0)`` when one starts tracing (a compile follows),
    ``("done", name, seconds)`` when the call that compiled returns (trace + compile, or a load from
    the persistent cache).  How the CLI says "compiling…" and keeps its ETA free of compile time."""
    _COMPILE_WATCHERS.append(callback)
    try:
        yield
    finally:
        _COMPILE_WATCHERS.remove(callback)


def _notify(event: str, name: str, seconds: float = 0.0) -> None:
    for cb in list(_COMPILE_WATCHERS):
        cb(event, name, seconds)


# ---- the persistent compilation cache ----------------------------------------------------------

#: the environment variable that moves the cache (a folder) or turns it off (``off``)
CACHE_ENV = "MUBOT_JAX_CACHE_DIR"


def default_cache_dir() -> Path:
    """The per-user cache folder the platform expects: ``$XDG_CACHE_HOME`` or ``~/.cache`` on
    Linux, ``~/Library/Caches`` on macOS, ``%LOCALAPPDATA%`` on Windows; then ``mubot-jax/xla``."""
    if sys.platform == "darwin":
        base = Path.home() / "Library" / "Caches"
    elif os.name == "nt":
        base = Path(os.environ.get("LOCALAPPDATA") or Path.home() / "AppData" / "Local")
    else:
        base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return base / "mubot-jax" / "xla"


def _is_off(choice) -> bool:
    return str(choice).strip().lower() in ("off", "none", "0", "")


def enable_compilation_cache(path=None) -> Path | None:
    """Turn on JAX's persistent compilation cache in ``path`` (default: ``$MUBOT_JAX_CACHE_DIR``,
    else :func:`default_cache_dir`; ``"off"`` turns it off).  Returns the folder, or None when off.

    This sets JAX's global configuration, so the library never calls it on import: the CLI calls it
    for its own process, and a notebook or script opts in with one call.  A rollout kernel that
    took 12 s to compile then loads in well under a second in the next process.  It also turns on
    the package's trace cache in the folder's ``traces`` subfolder (:mod:`mubot_jax.trace_cache`):
    the next process does not trace the kernels either.  (A program that patches the package's
    functions at run time should not: its patched traces would be kept under the package's name.)
    """
    choice = path if path is not None else os.environ.get(CACHE_ENV)
    if choice is not None and _is_off(choice):
        trace_cache.enable(None)
        return None
    folder = Path(choice).expanduser() if choice is not None else default_cache_dir()
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:  # an unwritable cache is no reason to stop: compile as without one
        return None
    jax.config.update("jax_compilation_cache_dir", str(folder))
    # every kernel here takes seconds to compile; cache them all (JAX's default threshold is 1 s)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    # and keep the kernels' traces beside it, so a warm process neither traces nor compiles them
    switch = os.environ.get(trace_cache.SWITCH_ENV)
    trace_cache.enable(None if switch is not None and _is_off(switch) else folder / trace_cache.SUBFOLDER)
    return folder


#: :meth:`_BackendJit._cached_call`'s answer when the trace cache does not serve a call
_UNCACHED = object()


class _BackendJit:
    """``jax.jit`` compiled with :data:`CPU_COMPILER_OPTIONS` on the CPU, plain elsewhere.

    ``traces`` counts how often the function was traced (each trace is followed by a compile), so
    tests can check that a hot function compiles once per shape, as ``chex.assert_max_traces``
    does for functions that are jitted by the caller.

    Called while being staged (inside a user's ``jax.jit``, or under ``jax.grad`` of a function
    without a custom gradient), where JAX refuses ``compiler_options``, it runs as a plain nested
    ``jax.jit``: the options of the caller's top-level jit apply (module docstring).
    """

    def __init__(self, fun, kwargs, nested="inline"):
        self._kwargs, self._jitted, self._nested, self.traces = kwargs, {}, None, 0
        self._mode, self._vmapped, self._pending_done = nested, {}, False
        # the trace cache's view of the function: its signature (None: its traces are not kept) and
        # the prepared runner of each call signature of this process (False: not kept for it)
        self._cache_signature, self._runners = trace_cache.cacheable(fun, kwargs), {}
        names = kwargs.get("static_argnames", ())
        self._static_names = frozenset((names,) if isinstance(names, str) else names)
        if nested == "callback":
            if "static_argnums" in kwargs:
                raise ValueError("nested='callback' needs its static arguments named (static_argnames)")
            self._signature = inspect.signature(fun)
            if self._static_names - set(self._signature.parameters):
                raise ValueError(f"static_argnames {sorted(self._static_names)} are not all parameters of {fun}")

        @functools.wraps(fun)
        def counted(*args, **kw):
            self.traces += 1
            _notify("start", fun.__name__)
            return fun(*args, **kw)

        self._fun = counted
        functools.update_wrapper(self, fun)

    def _get(self):
        backend = jax.default_backend()
        if backend not in self._jitted:
            kwargs = {k: v for k, v in self._kwargs.items() if k != "compiler_options"}
            options = self._options(backend)
            self._jitted[backend] = jax.jit(self._fun, compiler_options=options or None, **kwargs)
        return self._jitted[backend]

    def _options(self, backend):
        """The options this function compiles with on ``backend``: the package's and its own."""
        options = compiler_options(backend)
        options.update(self._kwargs.get("compiler_options") or {})
        return options

    def _cached_call(self, args, kwargs):
        """The call through the trace cache, or :data:`_UNCACHED` when it cannot serve it (the call
        is staged into a caller's program, its signature cannot be named, the program cannot be
        serialised)."""
        try:
            static, names, leaves, treedef, key, committed = trace_cache.split(
                self._cache_signature, self._static_names, args, kwargs)
        except (trace_cache.Staged, TypeError):
            return _UNCACHED
        entry, fresh, t0 = self._runners.get(key), False, time.perf_counter()
        if entry is None:
            entry, fresh = self._prepare(static, names, leaves, treedef, key), True
            self._runners[key] = entry
        if entry is False:
            return _UNCACHED
        runner, out_tree = entry
        try:
            out = runner(*leaves)
        except ValueError as exc:  # constants only, but staged into a caller's jit: as before
            if "compiler_options" in str(exc):
                self._runners[key] = False
                return _UNCACHED
            raise
        if fresh and _COMPILE_WATCHERS:
            _notify("done", self.__name__, time.perf_counter() - t0)
        if not committed:
            # a deserialised program's results are committed to its device, where a traced one's
            # are not when no argument was: placed as those, they mix with arrays on other devices
            out = [jax.device_put(np.asarray(y)) if y.committed and len(y.sharding.device_set) == 1 else y
                   for y in out]
        return jax.tree_util.tree_unflatten(out_tree, out)

    def _prepare(self, static, names, leaves, treedef, key):
        """``(runner, out_treedef)`` of one call signature: the program kept in the trace cache, or
        traced, lowered and kept now; False when it cannot be kept."""
        options = self._options(jax.default_backend())
        key_text = trace_cache.file_key(self.__wrapped__, options, key)
        if key_text is None:
            return False
        kept = trace_cache.load(key_text)
        if kept is not None:
            self.traces += 1  # a program prepared, as a trace is (compile-once checks count them)
            _notify("start", self.__name__)
        else:
            before = self.traces
            try:
                kept = trace_cache.export(self._fun, static, names, leaves, treedef)
            except Exception:  # noqa: BLE001 - a program jax.export does not serialise: traced as before
                self.traces = before
                return False
            trace_cache.save(key_text, *kept)
        exported, out_tree = kept
        return jax.jit(exported.call, compiler_options=options or None), out_tree

    def _get_nested(self):
        if self._nested is None:
            kwargs = dict(self._kwargs)
            kwargs.pop("compiler_options", None)
            self._nested = jax.jit(self._fun, **kwargs)
        return self._nested

    def __call__(self, *args, **kwargs):
        # Whether a call will be staged into an outer program is JAX's internal trace state, with
        # no public query (a tracer among the arguments is not it: under a top-level vmap the
        # options still apply, and inside a user's jit the arguments may all be constants).  So
        # ask JAX: it refuses the options at once, before anything is staged, if this is nested.
        # (one process only: the processes of a multi-process run must run one program, and one
        # of them could trace what another loads)
        if (self._cache_signature is not None and trace_cache.folder() is not None
                and jax.default_backend() == "cpu" and jax.process_count() == 1):
            out = self._cached_call(args, kwargs)
            if out is not _UNCACHED:
                return out
        traces, t0 = self.traces, time.perf_counter()
        try:
            out = self._get()(*args, **kwargs)
        except ValueError as exc:
            if "compiler_options" not in str(exc):
                raise
            if self._mode == "callback":
                return self._staged_callback(args, kwargs)
            return self._get_nested()(*args, **kwargs)
        if self.traces != traces or self._pending_done:
            self._pending_done = False
            if _COMPILE_WATCHERS:
                _notify("done", self.__name__, time.perf_counter() - t0)
        return out

    def _staged_callback(self, args, kwargs):
        """This call, staged into the caller's program as a host callback to the top-level
        executable (``nested="callback"``): the caller's compile sees one opaque op, and the kernel
        compiles once per shape with the package's options, as if called at top level (called
        as it was called here, so that a top-level call of the same form shares the compilation)."""
        names = list(self._signature.parameters)
        static_args = {i: a for i, a in enumerate(args) if i < len(names) and names[i] in self._static_names}
        static_kwargs = {k: v for k, v in kwargs.items() if k in self._static_names}
        dynamic = (tuple(None if i in static_args else a for i, a in enumerate(args)),
                   {k: v for k, v in kwargs.items() if k not in self._static_names})
        leaves, tree = jax.tree_util.tree_flatten(dynamic)

        def rebuild(values):
            a, k = jax.tree_util.tree_unflatten(tree, list(values))
            return tuple(static_args.get(i, x) for i, x in enumerate(a)), {**k, **static_kwargs}

        fun = self.__wrapped__

        def call(values):
            a, k = rebuild(values)
            return fun(*a, **k)

        # the output shapes from the top-level function's own trace (AOT ``trace`` stages nothing
        # into the caller): traced once, it serves the host call below and any top-level call of
        # this shape, where tracing ``call`` here would trace the whole kernel once more
        abstract = [jax.ShapeDtypeStruct(np.shape(x), jax.numpy.result_type(x)) for x in leaves]
        a, k = rebuild(abstract)
        before = self.traces
        out_shape = self._get().trace(*a, **k).out_info
        if self.traces != before:  # traced here: the host call below compiles, and says when done
            self._pending_done = True
        ndims = [np.ndim(x) for x in leaves]
        key = (tree, tuple(sorted(static_args.items())), tuple(sorted(static_kwargs.items())))

        def host(*values):
            # JAX hands a callback its arguments committed to a CPU device; as host arrays they
            # are the uncommitted arguments of a top-level call, whose compilation this reuses
            # (committed ones are another sharding: the kernel would compile again)
            values = [np.asarray(v) for v in values]
            # a user's vmap (vmap_method="broadcast_all") adds the same leading axes to every
            # argument: run them as one batch of the vmapped kernel, then restore the axes
            lead = np.shape(values[0])[:np.ndim(values[0]) - ndims[0]] if values else ()
            # JAX runs a callback with its device as the default device, which is part of the
            # trace context: reset it, so that the call reuses the top-level compilation
            with jax.default_device(None):
                if not lead:
                    a, k = rebuild(values)
                    out = self.__call__(*a, **k)
                else:
                    flat = [np.reshape(v, (math.prod(lead),) + np.shape(v)[len(lead):]) for v in values]
                    if key not in self._vmapped:  # the kernel vmapped over every argument, with the options
                        self._vmapped[key] = jit(jax.vmap(call))
                    out = self._vmapped[key](flat)
                    out = jax.tree_util.tree_map(lambda y: np.reshape(y, lead + np.shape(y)[1:]), out)
            return jax.tree_util.tree_map(np.asarray, out)

        return jax.pure_callback(host, out_shape, *leaves, vmap_method="broadcast_all")

    def lower(self, *args, **kwargs):
        return self._get().lower(*args, **kwargs)


def jit(fun=None, *, nested: str = "inline", **kwargs):
    """``jax.jit`` with the options above (usable as a decorator, with or without arguments);
    ``mubot_jax.jit`` for users.  The result has ``traces``, ``lower`` and ``__wrapped__``.

    ``nested``: what a call does while being staged into another program (module docstring):
    ``"inline"`` (default) a plain nested ``jax.jit``, which JAX can differentiate; ``"callback"``
    the top-level executable, compiled with the options, through a host callback — for kernels
    JAX never differentiates (a ``custom_vjp``'s primal and forward pass; autodiff of a callback
    is an error), whose static arguments are declared by ``static_argnames``."""
    if fun is None:
        return functools.partial(jit, nested=nested, **kwargs)
    if nested not in ("inline", "callback"):
        raise ValueError(f"nested must be 'inline' or 'callback', got {nested!r}")
    return _BackendJit(fun, kwargs, nested)
