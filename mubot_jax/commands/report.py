"""``mubot-jax report DIR``: redraw a sweep's figures, summary.md and claims scorecard without simulating."""

from __future__ import annotations

from .arguments import path_type


def register(subparsers):
    p = subparsers.add_parser("report", help="redraw figures + summary.md of a sweep results folder",
                              description="Redraw Figs. 4-7, summary.md and the claims scorecard (scorecard.json, "
                              "figures/scorecard.png; rules in docs/scorecard.md) from DIR/cases/*.json (no simulation); "
                              "prints the scorecard.")
    p.add_argument("dir", type=path_type, help="results folder written by `mubot-jax sweep`")
    p.set_defaults(func=run)


def run(args) -> int:
    from ..campaign.report import write_report
    from ..campaign.scorecard import markdown_table

    res = write_report(args.dir)
    print(f"{res['cases']} cases: {res['summary']} and {len(res['figures'])} figures in {args.dir}/figures")
    print("\n".join(["", "Claims scorecard (docs/scorecard.md):", *markdown_table(res["scorecard"])]))
    return 0
