"""The figure of a speed–cost Pareto front (:func:`mubot_jax.study.pareto.pareto_front`'s result)."""

from __future__ import annotations

import math

import numpy as np

from ..study.pareto import ParetoResult
from .style import DOMINATED_COLOUR, FRONT_COLOUR, efficiency_label


def pareto_figure(result: ParetoResult, title: str | None = None):
    """Speed against the front's cost (cost of transport by default), every weight a point labelled
    with its w, the front highlighted and joined in order of cost.  A
    :class:`matplotlib.figure.Figure` with its own canvas (no pyplot)."""
    from matplotlib.figure import Figure

    cost = np.asarray(getattr(result, result.cost), dtype=float)
    speed = 100 * np.asarray(result.speed_m_s, dtype=float)
    front = np.asarray(result.front, dtype=bool)
    fig = Figure(figsize=(6.5, 4.5), layout="constrained")
    ax = fig.subplots()
    ax.plot(cost[~front], speed[~front], "o", color=DOMINATED_COLOUR, ls="none", label="dominated")
    order = np.flatnonzero(front)[np.argsort(cost[front])]
    ax.plot(cost[order], speed[order], "o-", color=FRONT_COLOUR, mec="k", label="Pareto front (non-dominated)")
    for x, y, w in zip(cost, speed, result.weights):
        if math.isfinite(x) and math.isfinite(y):
            ax.annotate(f"w={w:g}", (x, y), textcoords="offset points", xytext=(4, 4), fontsize=7)
    ax.set_xlabel(efficiency_label(result.cost))
    ax.set_ylabel(efficiency_label("speed_cm_s"))
    ax.legend(fontsize=8, loc="best")
    ax.set_title(title or "speed against cost: one EPHE search per power weight w ((m/s)/W), J = U − w·P̄_el",
                 fontsize=9)
    return fig
