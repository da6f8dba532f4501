"""Command-line interface: the top floor, a thin layer over the Python API.

Each sub-command lives in ``mubot_jax/commands/<name>.py``.  Arguments are parsed before JAX is
imported (a mistyped flag is reported at once); bad arguments print one line and exit with code 2
(never a traceback): commands raise :class:`~mubot_jax.commands.UsageError`, the API raises
``ValueError``, and :func:`main` turns either into that line.  Checks across several flags of a
command run before JAX loads too: the command sets ``check_args`` (``parser.set_defaults``), which
:func:`main` calls right after parsing (``optimize`` checks its ``--codesign`` flags so).
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import pkgutil
import re
import signal
import sys
import threading
from pathlib import Path

from . import __version__, commands
from .commands import UsageError


def use_all_host_cores() -> None:
    """Expose every CPU core as a JAX host device so batches shard across them.

    XLA:CPU runs one rollout batch on one core; splitting it over host devices used both cores
    here (benchmarks/rollouts.py: ~300 -> ~340 rollouts/s at NoA 4, batch 1800).  Called by
    :func:`main` before any command imports JAX — the CLI's process only: importing
    :mod:`mubot_jax` never changes XLA flags.  A user's own ``--xla_force_host_platform_device_count``
    in ``XLA_FLAGS`` wins.
    """
    flags = os.environ.get("XLA_FLAGS", "")
    if "xla_force_host_platform_device_count" not in flags:
        n = os.cpu_count() or 1
        os.environ["XLA_FLAGS"] = f"{flags} --xla_force_host_platform_device_count={n}".strip()


def quiet_xla_logs() -> None:
    """Keep XLA's C++ log lines (e.g. its "Very slow compile? … file a bug" banner, which a 20-s
    compile of this model triggers) out of the CLI's output: they are for XLA's developers, and the
    CLI says itself what it compiles and for how long.  Set before JAX loads; a user's own
    ``TF_CPP_MIN_LOG_LEVEL`` wins."""
    os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "3")


class _CompileNotices:
    """The CLI's compile notices.  A compile (or a load from the persistent cache) that is still
    running after :attr:`DELAY_S` is announced — "compiling the batched rollouts…" — and its end
    reported with the time and whether the cache served it; quicker ones stay silent, so a warm
    cache prints nothing."""

    DELAY_S = 1.0
    NAMES = {"_reward": "the reward", "_simulate": "the trajectory", "batched_reward_kernel": "the batched rollouts",
             "batched_gradient_kernel": "the batched gradient", "batch_ask": "EPHE sampling",
             "batch_tell": "the EPHE update", "batch_init": "the EPHE start",
             "forward_gait_gradient_kernel": "the refinement's gradient"}
    #: what a cold compile of a kernel takes, where it is long enough to plan around (measured on
    #: 2-core VMs, NoA 2-6, 6-s swims: docs/gradients.md, docs/codesign.md)
    EXPECTED = {"batched_gradient_kernel": "typically 1–4 min on two CPU cores",
                "forward_gait_gradient_kernel": "typically 5–20 s on two CPU cores"}

    def __init__(self, stream):
        self.stream, self.hits, self._timer, self._announced, self._hits0 = stream, 0, None, False, 0

    def on_event(self, event, **kw):
        if event == "/jax/compilation_cache/cache_hits":
            self.hits += 1

    def _print(self, line):
        """One line above any progress bar on the stream (tqdm clears and redraws the bars), so a
        notice never breaks into a bar's line; plain print when no bar library is loaded."""
        if "tqdm" in sys.modules:
            from tqdm.auto import tqdm  # the class the study's bars are made with

            tqdm.write(line, file=self.stream)
            self.stream.flush()
        else:
            print(line, file=self.stream, flush=True)

    def _announce(self, name):
        self._announced = True
        expected = f"{self.EXPECTED[name]}; " if name in self.EXPECTED else ""
        self._print(f"compiling {self.NAMES.get(name, name)}… ({expected}once per shape; the next run loads it "
                    "from the compile cache)")

    def __call__(self, event, name, seconds):
        what = self.NAMES.get(name, name)
        if event == "start":
            if self._timer is not None:  # a kernel traced inside another's compile: one notice
                return
            self._hits0, self._announced = self.hits, False
            self._timer = threading.Timer(self.DELAY_S, self._announce, args=(name,))
            self._timer.daemon = True
            if self.DELAY_S > 0:
                self._timer.start()
            else:
                self._announce(name)
        elif event == "done" and self._timer is not None:
            self._timer.cancel()
            self._timer = None
            if self._announced:
                how = "loaded from the compile cache" if self.hits > self._hits0 else "compiled"
                self._print(f"{what}: {how} in {seconds:.1f} s")


def is_compile_notice(line: str) -> bool:
    """True for a line of the CLI's compile notices (for tools and tests that read stderr)."""
    line = line.strip()
    return (line.startswith("compiling ") and line.endswith("compile cache)")) or bool(
        re.search(r": (compiled|loaded from the compile cache) in [0-9.]+ s$", line))


class _Parser(argparse.ArgumentParser):
    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        # a word that starts with a minus and a digit is a value, not a flag (as Python 3.13's
        # argparse reads it): before 3.13 only a plain negative number (-1, -.5) was, and `--grid
        # -1,2` or `--phase -0.5,0` got a misleading "expected one argument" instead of the flag's
        # own check naming its range.  No flag of this CLI looks like a number.
        self._negative_number_matcher = re.compile(r"^-\.?\d")

    def error(self, message):  # one line, exit 2 (argparse's default prints usage too)
        self.exit(2, f"{self.prog}: error: {message}\n")


def _process_count_type(text):
    try:
        n = int(text)
    except ValueError:
        n = 0
    if not 1 <= n <= 4096:
        raise argparse.ArgumentTypeError(f"must be an integer in 1..4096, got {text!r}")
    return n


def _process_id_type(text):
    try:
        n = int(text)
    except ValueError:
        n = -1
    if n < 0:
        raise argparse.ArgumentTypeError(f"must be an integer >= 0, got {text!r}")
    return n


def _add_global_flags(parser, default) -> None:
    """The flags every command takes, before or after the command name (after it, argparse.SUPPRESS
    as the default keeps a value given before it)."""
    parser.add_argument("--compile-cache", metavar="DIR|off", default=default,
                        help="JAX's persistent compilation cache: compiled kernels are kept here and loaded by the "
                        "next run instead of recompiled (default: $MUBOT_JAX_CACHE_DIR, else the per-user cache "
                        "folder, e.g. ~/.cache/mubot-jax/xla; 'off' disables it)")
    parser.add_argument("--quiet-compile", action="store_true", default=False if default is None else default,
                        help="no 'compiling…' notices")
    g = parser.add_argument_group("one study over several processes (docs/scaling.md; under SLURM or Open MPI "
                                  "the launcher's environment is read instead)")
    g.add_argument("--coordinator", metavar="HOST:PORT", default=default,
                   help="the address process 0 listens on (every process gives the same)")
    g.add_argument("--num-processes", metavar="N", type=_process_count_type, default=default,
                   help="how many processes run the study")
    g.add_argument("--process-id", metavar="I", type=_process_id_type, default=default,
                   help="this process's index, 0..N-1 (process 0 writes the results folder)")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="mubot-jax", description="μBot swimming simulator and gait optimiser (JAX).")
    parser.add_argument("--version", action="version", version=f"mubot-jax {__version__}")
    _add_global_flags(parser, None)
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for info in sorted(pkgutil.iter_modules(commands.__path__), key=lambda m: m.name):
        module = importlib.import_module(f"{commands.__name__}.{info.name}")
        if hasattr(module, "register"):
            module.register(sub)
    for command in sub.choices.values():
        _add_global_flags(command, argparse.SUPPRESS)
    return parser


class Terminated(BaseException):
    """SIGTERM, turned into an exception so that it unwinds like Ctrl-C (files are written
    atomically, so unwinding at any point leaves a consistent folder)."""


def _on_sigterm(signum, frame):
    raise Terminated()


def _stop_line(command: str, what: str) -> str:
    """The one line printed when a run is interrupted or terminated."""
    return f"mubot-jax{' ' + command if command else ''}: {what} (rerun the same command to continue)"


def main(argv=None, on_parsed=None) -> int:
    """Run one command line (default ``sys.argv[1:]``); returns the exit status.  ``on_parsed``, if
    given, is called with the command's name as soon as argparse has read it (how
    :func:`console_main` names the command in its stop line)."""
    parser = build_parser()
    if not (sys.argv[1:] if argv is None else argv):  # a bare `mubot-jax`: the commands, not one error line
        parser.print_help(sys.stderr)
        return 2
    args = parser.parse_args(argv)
    if on_parsed is not None:
        on_parsed(args.command)
    # a command's checks across its flags (set_defaults(check_args=…)), still before JAX loads
    check = getattr(args, "check_args", None)
    if check is not None:
        try:
            check(args)
        except (UsageError, ValueError) as exc:
            print(f"mubot-jax {args.command}: error: {exc}", file=sys.stderr)
            return 2
    cache = args.compile_cache
    if cache is not None and str(cache).strip().lower() not in ("off", "none", "0", ""):
        # a folder typed on the command line that cannot hold the cache is refused, not silently dropped
        from .io import probe_writable

        try:
            Path(cache).expanduser().mkdir(parents=True, exist_ok=True)
            probe_writable(Path(cache).expanduser())
        except OSError as exc:
            print(f"mubot-jax {args.command}: error: --compile-cache {cache!r} cannot be used as the compile cache "
                  f"({exc.strerror or exc}); give a writable folder, or 'off'", file=sys.stderr)
            return 2
    flags = (args.coordinator, args.num_processes, args.process_id)
    from . import distributed  # imports no JAX

    try:
        distributed.check_process_flags(*flags)
    except ValueError as exc:
        print(f"mubot-jax {args.command}: error: {exc}", file=sys.stderr)
        return 2
    use_all_host_cores()  # before a command initialises a JAX backend
    quiet_xla_logs()
    import jax

    from . import xla

    try:  # joins the other processes (or, without flags and launcher, does nothing)
        distributed.initialize(*flags)
    except Exception as exc:  # noqa: BLE001 - the runtime's errors (timeouts, refused connections) vary
        print(f"mubot-jax {args.command}: error: cannot join the other processes: "
              f"{str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__}", file=sys.stderr)
        return 2

    xla.enable_compilation_cache(args.compile_cache)
    notices = _CompileNotices(sys.stderr)
    if not args.quiet_compile:
        jax.monitoring.register_event_listener(notices.on_event)  # counts persistent-cache hits
    previous = None
    if threading.current_thread() is threading.main_thread():  # signal handlers live on the main thread
        previous = signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        with contextlib.ExitStack() as stack:
            if not args.quiet_compile:
                stack.enter_context(xla.watch_compiles(notices))
            return int(args.func(args) or 0)
    except Terminated:
        print(_stop_line(args.command, "terminated"), file=sys.stderr)
        return 143
    except (UsageError, ValueError, FileNotFoundError, jax.errors.JaxRuntimeError) as exc:
        if distributed.process_count() > 1 and _is_peer_failure(exc):
            # a collective failed because another process of the study died: say so in one line
            # and leave at once (JAX's shutdown barrier would wait for the dead process, then abort)
            first = str(exc).strip().splitlines()[0]
            print(f"mubot-jax {args.command}: error: process {distributed.process_index()} of "
                  f"{distributed.process_count()}: another process of this study stopped ({first[:160]}); "
                  "rerun the same launch to continue from the last checkpoint", file=sys.stderr, flush=True)
            _leave_now(1)
        if isinstance(exc, jax.errors.JaxRuntimeError):
            raise
        print(f"mubot-jax {args.command}: error: {exc}", file=sys.stderr)
        if distributed.process_count() > 1:
            _leave_now(2)  # the others fail at their next collective; do not wait for them
        return 2
    except OSError as exc:
        # a write or read the system refused (full disk, permissions, I/O error): every results file
        # is written atomically, so the previous good state is still on disk and a rerun resumes
        where = f" {exc.filename}" if exc.filename else ""
        print(f"mubot-jax {args.command}: error: cannot access{where}: {exc.strerror or exc} "
              "(the last good state is kept; rerun the same command once fixed)", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(_stop_line(args.command, "interrupted"), file=sys.stderr)
        return 130
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
        if not args.quiet_compile:
            jax.monitoring.unregister_event_listener(notices.on_event)


def _is_peer_failure(exc) -> bool:
    """Whether ``exc`` is a collective that failed because another process went away."""
    text = str(exc)
    return isinstance(exc, Exception) and any(w in text for w in ("Gloo", "heartbeat", "UNAVAILABLE", "peer"))


def _leave_now(code: int) -> None:
    """Exit a multi-process run at once with ``code``: JAX's shutdown barrier at interpreter exit
    would wait for processes that are gone and then abort with a stack trace."""
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


def console_main() -> None:
    """The ``mubot-jax`` executable: :func:`main` in a worker thread, so that Ctrl-C and SIGTERM are
    answered at once even while the worker sits inside a long XLA call (Python runs signal handlers
    on the main thread only, and only between bytecodes).  On a signal the process prints one line
    and leaves with ``os._exit`` (130 for SIGINT, 143 for SIGTERM): every results file is written
    atomically, so the folder is consistent (an interrupted write leaves only a temp file, cleared on
    the next run), and skipping interpreter teardown avoids tearing down XLA's threads mid-call."""
    argv = sys.argv[1:]
    result: dict = {"command": ""}  # the command's name once argparse has read it

    def work():
        try:
            result["code"] = main(argv, on_parsed=lambda name: result.__setitem__("command", name))
        except SystemExit as exc:  # argparse's exits (usage errors, --help, --version)
            result["code"] = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 2)
        except BaseException as exc:  # noqa: BLE001 - re-raised on the main thread
            result["error"] = exc

    signal.signal(signal.SIGTERM, _on_sigterm)
    worker = threading.Thread(target=work, name="mubot-jax", daemon=True)
    try:
        worker.start()
        while worker.is_alive():
            worker.join(0.1)
    except (KeyboardInterrupt, Terminated) as exc:
        code, what = (143, "terminated") if isinstance(exc, Terminated) else (130, "interrupted")
        print(_stop_line(result["command"], what), file=sys.stderr)
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    if "error" in result:
        raise result["error"]
    sys.exit(result.get("code", 0))


if __name__ == "__main__":
    console_main()
