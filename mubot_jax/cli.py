"""Command-line interface: the top floor, a thin layer over the Python API.

Each sub-command lives in ``mubot_jax/commands/<name>.py``.  Arguments are parsed before JAX is
imported (a mistyped flag is reported at once); bad arguments print one line and exit with code 2
(never a traceback): commands raise :class:`~mubot_jax.commands.UsageError`, the API raises
``ValueError``, and :func:`main` turns either into that line.
"""

from __future__ import annotations

import argparse
import importlib
import os
import pkgutil
import sys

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


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2 (argparse's default prints usage too)
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="mubot-jax", description="μBot swimming simulator and gait optimiser (JAX).")
    parser.add_argument("--version", action="version", version=f"mubot-jax {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for info in sorted(pkgutil.iter_modules(commands.__path__), key=lambda m: m.name):
        module = importlib.import_module(f"{commands.__name__}.{info.name}")
        if hasattr(module, "register"):
            module.register(sub)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    use_all_host_cores()  # before a command initialises a JAX backend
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
