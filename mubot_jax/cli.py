"""Command-line interface: a thin layer over the Python API.

Each sub-command lives in ``mubot_jax/commands/<name>.py`` and exposes
``register(subparsers)`` which adds its parser and sets ``func``.  ``func(args)`` returns an exit
code.  Bad arguments print one line and exit with code 2 (never a traceback): commands raise
:class:`UsageError` (or ``ValueError`` from the API), and :func:`main` turns it into that line.
"""

from __future__ import annotations

import argparse
import importlib
import os
import pkgutil
import sys


def _use_all_host_cores() -> None:
    """Expose every CPU core as a JAX host device so batches shard across them.

    XLA:CPU runs one rollout batch on one core; splitting it over host devices used both cores
    here (benchmarks/rollouts.py: ~300 -> ~340 rollouts/s at NoA 4, batch 1800).  This is the CLI's
    process, not the library: importing :mod:`mubot_jax` never changes XLA flags.  A user's own
    ``--xla_force_host_platform_device_count`` in ``XLA_FLAGS`` wins.
    """
    flags = os.environ.get("XLA_FLAGS", "")
    if "xla_force_host_platform_device_count" not in flags:
        n = os.cpu_count() or 1
        os.environ["XLA_FLAGS"] = f"{flags} --xla_force_host_platform_device_count={n}".strip()


_use_all_host_cores()  # before anything initialises a JAX backend

from . import commands  # noqa: E402


class UsageError(Exception):
    """A bad argument or input: reported as one line, exit code 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2 (argparse's default prints usage too)
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="mubot-jax", description="μBot swimming simulator and gait optimiser (JAX).")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for info in sorted(pkgutil.iter_modules(commands.__path__), key=lambda m: m.name):
        module = importlib.import_module(f"{commands.__name__}.{info.name}")
        if hasattr(module, "register"):
            module.register(sub)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (UsageError, ValueError, FileNotFoundError) as exc:
        print(f"mubot-jax {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"mubot-jax {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
