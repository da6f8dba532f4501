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
    ax.set_xlabel(efficiency_label(result.cost))
    ax.set_ylabel(efficiency_label("speed_cm_s"))
    ax.legend(fontsize=8, loc="best")
    ax.set_title(title or "speed against cost: one EPHE search per power weight w ((m/s)/W), J = U − w·P̄_el",
                 fontsize=9)
    _label_points(fig, ax, [(x, y, f"w={w:g}") for x, y, w in zip(cost, speed, result.weights)
                            if math.isfinite(x) and math.isfinite(y)])
    return fig


#: where a point's label may go, in points from the point: right-above first, then the others
_LABEL_OFFSETS = ((4, 4), (4, -11), (-6, 4), (-6, -11), (4, 14), (4, -21))


def _label_points(fig, ax, points) -> None:
    """Label each point with the first offset whose text box overlaps no label placed before (drawn
    to measure); points whose every offset collides share one label with the point they crowd."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    renderer = (fig.canvas if hasattr(fig.canvas, "get_renderer") else FigureCanvasAgg(fig)).get_renderer()
    fig.draw_without_rendering()
    placed, crowded = [], {}
    for x, y, text in points:
        for dx, dy in _LABEL_OFFSETS:
            ha = "left" if dx >= 0 else "right"
            ann = ax.annotate(text, (x, y), textcoords="offset points", xytext=(dx, dy), fontsize=7, ha=ha)
            box = ann.get_window_extent(renderer)
            hit = next((i for i, (b, _) in enumerate(placed) if b.overlaps(box)), None)
            if hit is None:
                placed.append((box, ann))
                break
            ann.remove()
        else:  # no free place: append this weight to the label its last try ran into
            crowded.setdefault(hit, []).append(text.removeprefix("w="))
    for i, extra in crowded.items():
        ann = placed[i][1]
        ann.set_text(ann.get_text() + ", " + ", ".join(extra))
