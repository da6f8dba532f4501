"""One look for every figure of the study: a colour and a readable label per thrust mechanism, a
colour per hydrodynamic model (HM) and a line style per stiffness, and the note that explains the
``3M``-style tick codes.  The report (Figs. 4–7, learning curves), the animation and the notebooks
all take their colours and labels from here, so that drag is the same green everywhere.

    from mubot_jax.presentation.style import MECHANISM_COLOURS, mechanism_label
    ax.bar(x, thrust["added_mass"], color=MECHANISM_COLOURS["added_mass"], label=mechanism_label("added_mass"))

Mechanism colours are categorical (tableau); HM colours are ordinal (HM-1 → HM-4 adds added mass,
then pressure) and drawn from a different hue range (plasma), so that an HM is never mistaken for
a mechanism.

Two helpers every figure and table of the study shares: :func:`new_figure` (a constrained-layout
figure with a 2-D array of axes, no pyplot) and :func:`format_number` (a number of a markdown
table, to a few significant digits, or a dash where there is none).
"""

from __future__ import annotations

import math

import numpy as np

from ..physics.diagnostics import MECHANISMS

#: Colour of each fluid mechanism (:data:`mubot_jax.physics.diagnostics.MECHANISMS`) and of the
#: joint spring, which Fig. 6 draws beside them (tail torque).
MECHANISM_COLOURS = {
    "added_mass": "#1f77b4",  # tab:blue
    "pressure": "#d62728",    # tab:red
    "friction": "#7f7f7f",    # tab:gray
    "drag": "#2ca02c",        # tab:green
    "spring": "#9467bd",      # tab:purple
}
#: Legend label of each mechanism (words, never identifiers).
MECHANISM_LABELS = {
    "added_mass": "added mass",
    "pressure": "pressure",
    "friction": "friction",
    "drag": "drag",
    "spring": "joint spring",
}
assert set(MECHANISMS) <= set(MECHANISM_COLOURS) and set(MECHANISMS) <= set(MECHANISM_LABELS)

#: Colour of each hydrodynamic model of Table I (ordinal: plasma, dark to light).
HM_COLOURS = {"HM-1": "#0d0887", "HM-2": "#9c179e", "HM-3": "#ed7953", "HM-4": "#e8b000"}
#: Marker and line style of each hydrodynamic model (Fig. 7's lines: colour, marker and style all
#: say the HM, so the lines stay apart in grey print and for colour-blind readers).
HM_MARKERS = {"HM-1": "^", "HM-2": "s", "HM-3": "D", "HM-4": "o"}
HM_STYLES = {"HM-1": ":", "HM-2": "-.", "HM-3": "--", "HM-4": "-"}
#: Line style of each stiffness preset (H high, M medium, L low).
STIFFNESS_STYLES = {"H": "-", "M": "--", "L": ":"}
STIFFNESS_WORDS = {"H": "high", "M": "medium", "L": "low"}

#: The explanation of the tick codes of Figs. 4–6 (``case_code``), printed on the figures.
TICK_CODE_NOTE = ("tick code: HM number + stiffness, e.g. 3M = HM-3 at stiffness M "
                  "(H high, M medium, L low)")


def mechanism_label(name: str) -> str:
    """The legend label of mechanism ``name`` (``added_mass`` → ``added mass``)."""
    return MECHANISM_LABELS.get(name, name.replace("_", " "))


def case_code(hm: str, stiffness: str) -> str:
    """The tick code of one case: ``HM-3``, ``M`` → ``3M`` (explained by :data:`TICK_CODE_NOTE`)."""
    return f"{hm[-1]}{stiffness}"


def stiffness_label(stiffness: str) -> str:
    """``M`` → ``stiffness M (medium)``."""
    word = STIFFNESS_WORDS.get(stiffness)
    return f"stiffness {stiffness}" + (f" ({word})" if word else "")


#: Axis labels of the efficiency quantities (analysis keys, docs/model.md §8), in words and units.
EFFICIENCY_LABELS = {
    "speed_cm_s": "speed U (cm/s)",
    "electrical_power_W": "mean electrical power P̄_el (W)",
    "energy_per_metre_J_m": "energy per metre P̄_el/U (J/m)",
    "cost_of_transport": "cost of transport P̄_el/(m g U)",
    "mechanical_efficiency": "efficiency thrust power / P̄_el",
}
#: The Pareto front's points and the dominated ones (hues apart from the mechanisms' and HMs').
FRONT_COLOUR = "#17becf"  # tab:cyan
DOMINATED_COLOUR = "#bdbdbd"


def efficiency_label(key: str) -> str:
    """The axis label of efficiency quantity ``key`` (``cost_of_transport`` → words and units)."""
    return EFFICIENCY_LABELS.get(key, key.replace("_", " "))


def new_figure(nrows: int, ncols: int, figsize):
    """``(fig, axes)``: a constrained-layout :class:`matplotlib.figure.Figure` of ``figsize`` inches
    (no pyplot: the user's pyplot state is never touched) and its ``nrows`` × ``ncols`` axes as a
    2-D array (``squeeze=False``)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, layout="constrained")
    return fig, fig.subplots(nrows, ncols, squeeze=False)


def format_number(x, nd: int = 3, *, missing: str = "–", nonfinite: str = "float") -> str:
    """``x`` to ``nd`` significant digits (``f"{x:.{nd}g}"``), or ``missing`` where there is no number.

    ``None`` is always missing; ``nonfinite`` says which NaN and ±inf are too:

    * ``"float"`` (default) — those of a Python float (numpy's float64 is one);
    * ``"any"`` — any value :func:`numpy.isfinite` calls not finite (float32 too);
    * ``"show"`` — none: they are written as ``nan``, ``inf``, ``-inf``.
    """
    if x is None:
        return missing
    if nonfinite == "float":
        absent = isinstance(x, float) and not math.isfinite(x)
    elif nonfinite == "any":
        absent = not np.isfinite(x)
    elif nonfinite == "show":
        absent = False
    else:
        raise ValueError(f"nonfinite must be 'float', 'any' or 'show', got {nonfinite!r}")
    return missing if absent else f"{x:.{nd}g}"


def format_whole(x, *, missing: str = "–") -> str:
    """``x`` rounded to a whole number (a Reynolds number: 9935, not 9.94e+03), or ``missing`` for
    None and for anything numpy calls not finite."""
    return missing if x is None or not np.isfinite(x) else f"{float(x):.0f}"
