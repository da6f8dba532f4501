"""Figures of an explore study: each optimised quantity over the grid, the paper's sample values marked.

What is drawn follows the grid.  NoA and HM are categorical (a colour per NoA, a line style per
HM); the other axes with more than one value are continuous (stiffness on its K̂b value):

* one continuous axis — ``explore_lines.png``: speed (cm/s, BL/s), wavelength (waves/segment), the
  share of the friction resistance balanced by pressure, drag and added mass (the thrust split)
  and, where the analysis has them, energy per metre and mechanical efficiency against it; mean over the repeats with ±1 sd bars, the best repeat as a line;
* two continuous axes — ``explore_heatmap.png``: the best speed over the plane, one panel per
  NoA × HM, the grid optimum starred;
* more — the lines along the first, one line per combination of the others;
* none — ``explore_lines.png`` as bars per point.

The paper's own sample values of the axis (Table I's L, M, H; Γ = 5; AR = 2; C_d = 2.25 …) are
dotted vertical lines, so a dense study reads against the three samples the paper had.
"""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np

from ..study.grid import PARAMETERS, STIFFNESS_LABELS_NMM
from ..io import ensure_folder, save_figure
from ..defaults import STROUHAL_BAND
from .style import HM_COLOURS, MECHANISM_COLOURS, format_number, format_whole, mechanism_label, new_figure

NOA_COLOURS = ("#1b9e77", "#d95f02", "#7570b3", "#e7298a", "#66a61e", "#e6ab02")
HM_STYLES = {"HM-1": ":", "HM-2": "-.", "HM-3": "--", "HM-4": "-"}
AXIS_LABELS = {"stiffness": "K̂b, N·mm/rad", "fin_ratio": "Γ(N+1)", "ar": "AR", "ca": "C_a", "cp": "C_p",
               "cf": "C_f", "cd": "C_d", "resistance": "R, Ω", "cap": "voltage cap e_max, V"}


def _x(record, name) -> float:
    p = record["point"]
    return float(p["k_hat_nmm"] if name == "stiffness" else p[name])


def continuous_axes(grid) -> list:
    """The grid's axes with more than one value that are not NoA or HM, in order."""
    return [n for n, v in grid if len(v) > 1 and n not in ("noa", "hm")]


def _repeat_values(record, key):
    out = []
    for rp in record["repeats"]:
        v = rp["final_speed_cm_s"] if key == "speed_cm_s" else rp["final_speed_BL_s"] if key == "speed_BL_s" \
            else rp["analysis"].get(key)
        out.append(np.nan if v is None else float(v))
    return np.array(out)


def _mark_paper(ax, name, xs):
    lo, hi = min(xs), max(xs)
    paper = PARAMETERS[name][2]
    labels = {v: k for k, v in STIFFNESS_LABELS_NMM.items()} if name == "stiffness" else {}
    for v in paper:
        if lo <= v <= hi:
            ax.axvline(v, color="0.6", ls=":", lw=1, zorder=0)
            ax.annotate(labels.get(v, "paper"), (v, 0.99), xycoords=("data", "axes fraction"), ha="left",
                        va="top", fontsize=7, color="0.4", xytext=(2, 0), textcoords="offset points")


def _panels(records):
    """The line figure's panels, (title, summary key); the efficiency ones only when present."""
    panels = [("best speed, cm/s", "speed_cm_s"), ("best speed, BL/s", "speed_BL_s"),
              ("waves per segment (best repeat)", "waves_per_segment")]
    if any(r["summary"].get("energy_per_metre_J_m") is not None for r in records):
        panels.append(("electrical energy per metre, J/m", "energy_per_metre_J_m"))
    if any(r["summary"].get("mechanical_efficiency") is not None for r in records):
        panels.append(("mechanical efficiency (thrust power ÷ electrical)", "mechanical_efficiency"))
    return panels


def _groups(records, grid, along):
    """Records grouped into lines: key (noa, hm, other values) → records sorted along ``along``."""
    others = [n for n, v in grid if len(v) > 1 and n not in ("noa", "hm", along)]
    lines = {}
    for r in records:
        p = r["point"]
        key = (p["noa"], p["hm"], tuple((n, p["k_hat_nmm"] if n == "stiffness" else p[n]) for n in others))
        lines.setdefault(key, []).append(r)
    return {k: sorted(v, key=lambda r: _x(r, along)) for k, v in lines.items()}


#: the mechanisms of the thrust-split panels
SPLIT = ("pressure", "drag", "added_mass")


def _share(record, mech) -> float:
    """Mean thrust of ``mech`` over the friction's mean resistance (best repeat); NaN if unknown."""
    t = record["summary"].get("thrust_total_N") or {}
    if mech not in t or not t.get("friction"):
        return float("nan")
    return t[mech] / -t["friction"]


#: the markers that tell the values of a second grid axis apart (the first has the x axis)
OTHER_MARKERS = ("o", "s", "^", "D", "v", "P", "X", "*", "<", ">")


def _line_styles(lines) -> dict:
    """``{line key: (colour, line style, marker)}``: every line of the figure differs from every other
    in colour or line style (and marker): colour by NoA — and by the other axes' values when the
    grid has any (each (NoA, other values) its own colour: the values of a second axis were all one
    colour before) —, line style by HM, marker by the other axes' values."""
    noas = sorted({k[0] for k in lines})
    others = sorted({k[2] for k in lines}, key=str)
    combos = sorted({(k[0], k[2]) for k in lines}, key=str)
    styles = {}
    for key in lines:
        noa, hm, other = key
        if len(others) > 1:  # the qualitative tab10 cycle over every (NoA, other values)
            colour = f"C{combos.index((noa, other)) % 10}"
        else:
            colour = NOA_COLOURS[noas.index(noa) % len(NOA_COLOURS)]
        styles[key] = (colour, HM_STYLES.get(hm, "-"), OTHER_MARKERS[others.index(other) % len(OTHER_MARKERS)])
    return styles


def lines_figure(records, grid):
    """Each quantity against the (first) continuous axis, a line per NoA × HM (× other values)."""
    along = continuous_axes(grid)[0]
    panels = _panels(records)
    n = len(panels) + len(SPLIT)  # + the thrust split
    ncols = 3
    nrows = -(-n // ncols)
    fig, axes = new_figure(nrows, ncols, (4.2 * ncols, 3.2 * nrows))
    lines = _groups(records, grid, along)
    look = _line_styles(lines)
    for (title, key), ax in zip(panels, axes.flat):
        for (noa, hm, other), recs in lines.items():
            xs = [_x(r, along) for r in recs]
            colour, ls, marker = look[(noa, hm, other)]
            label = f"NoA {noa}, {hm}" + "".join(f", {k} {v:g}" for k, v in other)
            if key in ("speed_cm_s", "speed_BL_s"):
                reps = np.array([_repeat_values(r, key) for r in recs])
                with np.errstate(all="ignore"):
                    mean, sd = np.nanmean(reps, axis=1), np.nanstd(reps, axis=1)
                best = np.array([np.nan if r["summary"][key] is None else r["summary"][key] for r in recs], float)
                ax.errorbar(xs, mean, yerr=sd, color=colour, ls="none", capsize=2, lw=0.8)
                ax.plot(xs, best, color=colour, ls=ls, marker=marker, ms=4, label=label)
            else:
                ys = np.array([np.nan if r["summary"].get(key) is None else r["summary"][key] for r in recs], float)
                ax.plot(xs, ys, color=colour, ls=ls, marker=marker, ms=4, label=label)
        ax.set_title(title, fontsize=9)
        ax.set_xlabel(AXIS_LABELS.get(along, along))
        _mark_paper(ax, along, [_x(r, along) for r in records])
    # one legend for every panel, under the figure, so no panel's data hides behind it
    handles, labels = axes.flat[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncols=min(len(labels), 6), fontsize=8,
               title="line: best repeat; bars: mean ± sd over the repeats; dotted: the paper's values",
               title_fontsize=8)
    # the thrust split: the share of the friction resistance each mechanism balances (in periodic
    # swimming the mean thrusts cancel the friction, so the shares add up to ≈ 1)
    for mech, ax in zip(SPLIT, list(axes.flat)[len(panels):]):
        for (noa, hm, other), recs in lines.items():
            xs = [_x(r, along) for r in recs]
            ys = [_share(r, mech) for r in recs]
            colour, ls, marker = look[(noa, hm, other)]
            ax.plot(xs, ys, color=colour, ls=ls, marker=marker, ms=4)
        ax.axhline(0, color="k", lw=0.5)
        ax.set_title(f"share of friction balanced by {mechanism_label(mech)}", fontsize=9,
                     color=MECHANISM_COLOURS[mech])
        ax.set_xlabel(AXIS_LABELS.get(along, along))
        _mark_paper(ax, along, [_x(r, along) for r in records])
    for ax in list(axes.flat)[n:]:
        ax.set_visible(False)
    return fig


def heatmap_figure(records, grid):
    """The best speed over the first two continuous axes, a panel per NoA × HM."""
    a, b = continuous_axes(grid)[:2]
    combos = sorted({(r["point"]["noa"], r["point"]["hm"]) for r in records})
    ncols = min(3, len(combos))
    nrows = -(-len(combos) // ncols)
    fig, axes = new_figure(nrows, ncols, (4.4 * ncols, 3.6 * nrows))
    for (noa, hm), ax in zip(combos, axes.flat):
        recs = [r for r in records if (r["point"]["noa"], r["point"]["hm"]) == (noa, hm)]
        xs = sorted({_x(r, a) for r in recs})
        ys = sorted({_x(r, b) for r in recs})
        z = np.full((len(ys), len(xs)), np.nan)
        for r in recs:
            v = r["summary"]["speed_cm_s"]
            if v is not None:  # several records per cell (a third axis): the best of them
                i, j = ys.index(_x(r, b)), xs.index(_x(r, a))
                z[i, j] = np.nanmax([z[i, j], v])
        im = ax.pcolormesh(_edges(xs), _edges(ys), z, shading="flat", cmap="viridis")
        fig.colorbar(im, ax=ax, label="best speed, cm/s")
        if np.isfinite(z).any():
            i, j = np.unravel_index(np.nanargmax(z), z.shape)
            ax.plot([xs[j]], [ys[i]], marker="*", ms=12, color="w", mec="k", ls="none", label="grid optimum")
            ax.legend(fontsize=7, loc="upper right")
        for v in PARAMETERS[a][2]:
            if xs[0] <= v <= xs[-1]:
                ax.axvline(v, color="w", ls=":", lw=1)
        for v in PARAMETERS[b][2]:
            if ys[0] <= v <= ys[-1]:
                ax.axhline(v, color="w", ls=":", lw=1)
        ax.set_title(f"NoA {noa}, {hm} (dotted: the paper's values)", fontsize=9)
        ax.set_xlabel(AXIS_LABELS.get(a, a))
        ax.set_ylabel(AXIS_LABELS.get(b, b))
    for ax in list(axes.flat)[len(combos):]:
        ax.set_visible(False)
    return fig


def _edges(v):
    """Cell edges around sorted centres (half-way between neighbours)."""
    v = np.asarray(v, float)
    if v.size == 1:
        return np.array([v[0] * 0.9, v[0] * 1.1]) if v[0] else np.array([-0.5, 0.5])
    mid = 0.5 * (v[1:] + v[:-1])
    return np.concatenate([[v[0] - (mid[0] - v[0])], mid, [v[-1] + (v[-1] - mid[-1])]])


def bars_figure(records):
    """Best speed per point (grids without a continuous axis)."""
    fig, axes = new_figure(1, 1, (max(4.0, 0.5 * len(records) + 2), 3.4))
    ax = axes[0, 0]
    speeds = [np.nan if r["summary"]["speed_cm_s"] is None else r["summary"]["speed_cm_s"] for r in records]
    colours = [HM_COLOURS.get(r["point"]["hm"], "C0") for r in records]
    ax.bar(range(len(records)), speeds, color=colours)
    ax.set_xticks(range(len(records)), [r["point"]["name"] for r in records], rotation=60, ha="right", fontsize=7)
    ax.set_ylabel("best speed, cm/s")
    return fig


def write_figures(out, records, grid) -> list:
    """Draw the study's figures into ``out/figures``; returns their names."""
    figdir = ensure_folder(Path(out) / "figures")
    cont = continuous_axes(grid)
    written = []
    if not cont:
        save_figure(bars_figure(records), figdir / "explore_lines.png")
        return ["explore_lines.png"]
    save_figure(lines_figure(records, grid), figdir / "explore_lines.png")
    written.append("explore_lines.png")
    if len(cont) >= 2:
        save_figure(heatmap_figure(records, grid), figdir / "explore_heatmap.png")
        written.append("explore_heatmap.png")
    return written


def summary_markdown(records, grid, settings) -> str:
    """``summary.md`` of a study: the grid, the optimum, and the best speed of every point."""
    from ..study.explore import best_point

    protocol = settings.protocol
    def value(v):  # 4 significant digits: a grid from linspace reads 0.05333, not 0.05333333333333333
        return f"{v:.4g}" if isinstance(v, float) else str(v)

    lines = ["# Explore study", "", "Grid: " + "; ".join(f"{n} = {', '.join(value(v) for v in vals)}" for n, vals in grid),
             f"Protocol: {protocol.repeats} repeats × {protocol.updates} EPHE updates × {protocol.rollouts} rollouts, "
             f"{protocol.duration:g} s swims, reward over the last {protocol.window:g} s"
             + ("; each repeat's final gait refined to a certified local optimum with the simulator's gradient "
                "(docs/ephe.md, Certified optima)." if protocol.refine else "; EPHE's final mean gaits (not refined)."),
             ""]
    try:
        b = best_point(records)
        lines += [f"Fastest point: **{b['point']['name']}**, {b['summary']['speed_cm_s']:.2f} cm/s "
                  f"({b['summary']['speed_BL_s']:.3f} BL/s).", ""]
    except ValueError:
        lines += ["No point has a valid result.", ""]
    eff = any(r["summary"].get("energy_per_metre_J_m") is not None for r in records)
    dimensionless = any(r["summary"].get("strouhal") is not None for r in records)
    certified = any(r["summary"].get("certified") is not None for r in records)
    head = ("| point | best cm/s | mean ± sd cm/s | BL/s | f, Hz | waves/segment |" + (" J/m | CoT | η_mech |" if eff else "")
            + (" St | Re |" if dimensionless else "")
            + (" EPHE cm/s | certified | active bounds |" if certified else ""))
    lines += [head, "|" + "---|" * (head.count("|") - 1)]

    # an em dash for None and for whatever numpy calls not finite (float32 NaN too)
    f = functools.partial(format_number, missing="—", nonfinite="any")

    for r in records:
        s = r["summary"]
        row = (f"| {r['point']['name']} | {f(s['speed_cm_s'])} | {f(s['speed_cm_s_mean'])} ± {f(s['speed_cm_s_std'], 2)} "
               f"| {f(s['speed_BL_s'])} | {f(s['frequency_Hz'])} | {f(s['waves_per_segment'])} |")
        if eff:
            row += (f" {f(s.get('energy_per_metre_J_m'))} | {f(s.get('cost_of_transport'))} "
                    f"| {f(s.get('mechanical_efficiency'))} |")
        if dimensionless:
            row += f" {f(s.get('strouhal'))} | {format_whole(s.get('reynolds'), missing='—')} |"
        if certified:
            bounds = s.get("active_bounds")
            row += (f" {f(s.get('ephe_speed_cm_s'))} | {'yes' if s.get('certified') else 'no'} "
                    f"| {' '.join(bounds) if bounds else ('none' if bounds is not None else '—')} |")
        lines.append(row)
    if dimensionless:
        lo, hi = STROUHAL_BAND
        lines += ["", f"St = f·A/U (A: the caudal fin tip's peak-to-peak lateral excursion about the swimming path), "
                  f"Re = U·L/ν (L: body length; water, ν = 1e-6 m²/s); real swimmers cruise at St ≈ {lo:g}–{hi:g} "
                  "(Taylor, Nudds & Thomas 2003)."]
    return "\n".join(lines) + "\n"


__all__ = ["continuous_axes", "lines_figure", "heatmap_figure", "bars_figure", "write_figures", "summary_markdown"]
