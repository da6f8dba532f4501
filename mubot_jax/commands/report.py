"""``mubot-jax report DIR``: redraw a sweep's figures and summary.md without simulating."""

from __future__ import annotations


def register(subparsers):
    p = subparsers.add_parser("report", help="redraw figures + summary.md of a sweep results folder",
                              description="Redraw Figs. 4-7 and summary.md from DIR/cases/*.json (no simulation).")
    p.add_argument("dir", help="results folder written by `mubot-jax sweep`")
    p.set_defaults(func=run)


def run(args) -> int:
    from ..study.report import write_report

    res = write_report(args.dir)
    print(f"{res['cases']} cases: {res['summary']} and {len(res['figures'])} figures in {args.dir}/figures")
    return 0
