"""``mubot-jax merge OUT FOLDER…``: join sweep or explore folders that split one study by NoA."""

from __future__ import annotations

from .arguments import path_type


def register(subparsers):
    p = subparsers.add_parser(
        "merge", help="join sweep or explore folders run apart (one NoA group each) into the whole study's folder",
        description="Join results folders of one sweep (or one explore study) that were run apart, split by NoA "
                    "(e.g. `--noa 2` on one host, `--noa 4,6` on another, the same other options): checks that "
                    "their settings agree but for NoA and that every group finished, copies the checkpoints into "
                    "OUT and analyses the whole study there — results.csv, the records, summary.md, the figures "
                    "and (for a sweep) the claims scorecard, as the whole study run in one folder gives them.",
    )
    p.add_argument("out", type=path_type, help="the new folder of the merged study (must not exist or be empty)")
    p.add_argument("folders", nargs="+", type=path_type, help="the folders to join (two or more)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.set_defaults(func=run, check_args=check)


def check(args) -> None:
    if len(args.folders) < 2:
        raise ValueError("give at least two folders to merge")


def run(args) -> int:
    from ..study.merge import merge_studies

    res = merge_studies(args.out, args.folders, progress=not args.no_progress)
    if res["kind"] == "sweep":
        from .sweep import report_sweep

        return report_sweep(res, res["settings"], args.out, command="merge")
    from .explore import report_explore

    return report_explore(res, res["settings"], args.out, command="merge")
