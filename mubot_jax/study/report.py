"""Figures (paper Figs. 4–7, the claims scorecard), ``summary.md`` and ``scorecard.json`` from a
sweep's results folder — no simulation.

Figures are drawn on :class:`matplotlib.figure.Figure` objects with their own Agg canvas
(:func:`mubot_jax.study.io.save_figure`): the user's pyplot state and backend are never touched."""

from __future__ import annotations

import json
import math
import warnings
from pathlib import Path

import numpy as np

from ..physics.diagnostics import MECHANISMS
from .io import atomic_write_bytes, atomic_write_json, ensure_folder, save_figure
from .protocol import HM_ORDER, PAPER, STIFFNESS_ORDER, case_label, case_name
from .scorecard import markdown_table, scorecard, sweep_text, verdict_text
from .style import (HM_COLOURS, HM_MARKERS, MECHANISM_COLOURS, STIFFNESS_STYLES, TICK_CODE_NOTE,
                    case_code, efficiency_label, mechanism_label, stiffness_label)
from .sweep import read_case

#: The heading of summary.md's claims scorecard (everything above it predates the scorecard).
SCORECARD_HEADING = "## Claims scorecard"
#: The heading of the efficiency section, after the scorecard (so the sections above the
#: scorecard read as they did before either existed).
EFFICIENCY_HEADING = "## Efficiency of the best gaits"
#: The efficiency keys of a repeat's analysis (study.analysis, docs/model.md §8) the report reads.
EFFICIENCY_KEYS = ("electrical_power_W", "joule_power_W", "actuator_power_W", "energy_per_metre_J_m",
                   "cost_of_transport", "thrust_power_W", "mechanical_efficiency", "propulsive_efficiency")


def load_cases(out) -> list:
    out = Path(out)
    files = sorted((out / "cases").glob("*.json"))
    if not files:
        raise FileNotFoundError(f"no case results in {out / 'cases'} (run `mubot-jax sweep --out {out}` first)")
    cases = [read_case(f) for f in files]  # each checked: a damaged record is named, not a KeyError
    key = lambda c: (c["case"]["noa"], STIFFNESS_ORDER.index(c["case"]["stiffness"]), HM_ORDER.index(c["case"]["hm"]))
    return sorted(cases, key=key)


def _v(x):
    return np.nan if x is None else float(x)


def _label(c):
    return case_code(c["case"]["hm"], c["case"]["stiffness"])


def _bar_by_noa(ax, cases, values, ylabel, yerr=None, dots=None):
    """Bars grouped by NoA (labelled above each group), coloured by HM, ticked with the case codes
    (:data:`~mubot_jax.study.style.TICK_CODE_NOTE`); ``yerr``: ±error bar per case, ``dots``: a
    list of values per case drawn as points.  Returns the x position of each case by name."""
    noas = sorted({c["case"]["noa"] for c in cases})
    x, ticks, labels, where, seen = 0, [], [], {}, set()
    for n in noas:
        sel = [i for i, c in enumerate(cases) if c["case"]["noa"] == n]
        xs = np.arange(x, x + len(sel))
        for xi, i in zip(xs, sel):
            hm = cases[i]["case"]["hm"]
            ax.bar([xi], [values[i]], color=HM_COLOURS[hm], label=None if hm in seen else hm)
            seen.add(hm)
        if yerr is not None:
            ax.errorbar(xs, [values[i] for i in sel], yerr=[yerr[i] for i in sel], fmt="none", ecolor="k",
                        elinewidth=0.8, capsize=2, label="±1 sd over repeats" if n == noas[0] else None)
        if dots is not None:
            px = [xi for xi, i in zip(xs, sel) for _ in dots[i]]
            py = [d for i in sel for d in dots[i]]
            ax.plot(px, py, ".", color="k", ms=3, alpha=0.6, ls="none", label="each repeat" if n == noas[0] else None)
        ax.text(xs.mean(), 1.0, f"NoA {n}", transform=ax.get_xaxis_transform(), ha="center", va="bottom", fontsize=8)
        ticks += list(xs)
        labels += [_label(cases[i]) for i in sel]
        where.update({cases[i]["case"]["name"]: xi for i, xi in zip(sel, xs)})
        x += len(sel) + 1
    ax.set_xticks(ticks)
    ax.set_xticklabels(labels, rotation=90, fontsize=7)
    ax.set_ylabel(ylabel)
    return where


def _mark_paper_speeds(ax, where, unit):
    """The paper's two stated speeds (fastest and slowest case, Sec. III) as stars over their bars."""
    for tag, colour in (("fastest", "k"), ("slowest", "0.4")):
        p = PAPER[tag]
        name = case_name(p["noa"], p["stiffness"], p["hm"])
        if name in where:
            ax.plot([where[name]], [p[f"speed_{unit}"]], marker="*", ms=11, color=colour, ls="none",
                    label=f"paper: {tag} ({case_label(name)}, {p[f'speed_{unit}']:g} {unit.replace('_', '/')})")


def _figure(nrows, ncols, figsize):
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, layout="constrained")
    return fig, fig.subplots(nrows, ncols, squeeze=False)


def _tick_note(fig):
    """The explanation of the case-code ticks, under the figure."""
    fig.supxlabel(TICK_CODE_NOTE, fontsize=8)


#: Row colours of the scorecard figure, by verdict.
VERDICT_COLOURS = {"reproduced": "#9fd89f", "partly": "#f6d98b", "not": "#f2a0a0", "n/a": "#d9d9d9"}


def scorecard_figure(card):
    """The claims scorecard (docs/scorecard.md) as a figure: one row per claim, coloured by its
    verdict, with the paper's statement above the measured one."""
    import textwrap

    from matplotlib.patches import Rectangle

    claims = list(card["claims"].items())
    fig, axs = _figure(1, 1, (13, 0.85 * len(claims) + 0.8))
    ax = axs[0, 0]
    ax.set_xlim(0, 1)
    ax.set_ylim(0, len(claims))
    ax.axis("off")
    for i, (cid, c) in enumerate(claims):
        y = len(claims) - 1 - i  # C1 on top
        ax.add_patch(Rectangle((0, y + 0.04), 1, 0.92, color=VERDICT_COLOURS.get(c["verdict"], "#ffffff"), lw=0))
        ax.text(0.005, y + 0.5, cid, fontsize=11, weight="bold", va="center")
        ax.text(0.045, y + 0.72, textwrap.shorten(f"paper ({c['section']}): {c['paper']}", 150), fontsize=8,
                va="center")
        ax.text(0.045, y + 0.32, textwrap.fill("this sweep: " + sweep_text(c), 190), fontsize=7.5, va="center")
        ax.text(0.995, y + 0.5, verdict_text(c), fontsize=9, weight="bold", va="center", ha="right")
    fig.suptitle(f"Claims scorecard: {card['line']} (rules: docs/scorecard.md)")
    return fig


def _repeat_speeds(c) -> np.ndarray:
    """The final speed (cm/s) of each repeat of case ``c``, NaN where it diverged."""
    return np.array([_v(r.get("final_speed_cm_s")) for r in c.get("repeats") or []], dtype=float)


def _speed_mean_sd(c):
    """Mean and sd (cm/s) over the repeats of case ``c``: the summary's, else from the finite repeats."""
    s = c["summary"]
    reps = _repeat_speeds(c)
    reps = reps[np.isfinite(reps)]
    mean = _v(s.get("speed_cm_s_mean"))
    sd = _v(s.get("speed_cm_s_std"))
    if not np.isfinite(mean) and reps.size:
        mean = float(reps.mean())
    if not np.isfinite(sd) and reps.size:
        sd = float(reps.std())
    return mean, sd


def _bl_per_cm(c) -> float:
    """BL/s per cm/s of case ``c`` (1 / (100 · body length))."""
    s = c["summary"]
    bl, cm = _v(s.get("speed_BL_s")), _v(s.get("speed_cm_s"))
    if np.isfinite(bl) and np.isfinite(cm) and cm != 0:
        return bl / cm
    length = _v(c["case"].get("body_length_m"))
    return 1.0 / (100 * length) if np.isfinite(length) and length > 0 else np.nan


def fig4_speed(cases):
    """Fig. 4: forward speed of every case, cm/s and BL/s; bars the mean over repeats with ±1 sd
    error bars, each repeat a dot (the highest is the best repeat of summary.md), the paper's two
    stated speeds as stars."""
    stats = [_speed_mean_sd(c) for c in cases]
    reps = [_repeat_speeds(c) for c in cases]
    fig, axs = _figure(2, 1, (9, 6.5))
    for ax, unit in zip(axs[:, 0], ("cm_s", "BL_s")):
        k = [1.0 if unit == "cm_s" else _bl_per_cm(c) for c in cases]
        where = _bar_by_noa(ax, cases, [m * f for (m, _), f in zip(stats, k)], f"speed ({unit.replace('_', '/')})",
                            yerr=[sd * f for (_, sd), f in zip(stats, k)],
                            dots=[r[np.isfinite(r)] * f for r, f in zip(reps, k)])
        _mark_paper_speeds(ax, where, unit)
        ax.set_ylim(bottom=0, top=1.35 * max(ax.get_ylim()[1], 1e-9))  # room for the legend above the bars
        ax.legend(fontsize=7, loc="upper left", ncol=4)
    n = max((len(r) for r in reps), default=0)
    fig.suptitle(f"Fig. 4: optimised forward speed\nbars: mean over {n} repeats, whiskers ±1 sd, dots: "
                 "each repeat (the highest is the best repeat of summary.md)", fontsize=10)
    _tick_note(fig)
    return fig


def best_efficiency(c) -> dict:
    """The efficiency numbers (:data:`EFFICIENCY_KEYS`) of case ``c``'s best repeat, read from its
    analysis with ``.get``: NaN for a key a record has not got (a folder written before the
    efficiency metrics, or a repeat that diverged), so every folder renders."""
    reps = c.get("repeats") or []
    best = (c.get("summary") or {}).get("best_repeat", 0)
    a = (reps[best].get("analysis") or {}) if isinstance(best, int) and 0 <= best < len(reps) else {}
    return {k: _v(a.get(k)) for k in EFFICIENCY_KEYS}


def fig_efficiency(cases):
    """Energy per metre (J/m) and cost of transport of every case's best gait (docs/model.md §8,
    Eq. E4–E5), bars grouped by NoA and coloured by HM as Fig. 4's; a case without the numbers
    (an older folder, a diverged swim) has no bar."""
    eff = [best_efficiency(c) for c in cases]
    fig, axs = _figure(2, 1, (9, 6.5))
    for ax, key in zip(axs[:, 0], ("energy_per_metre_J_m", "cost_of_transport")):
        _bar_by_noa(ax, cases, [e[key] for e in eff], efficiency_label(key))
        ax.set_ylim(bottom=0, top=1.3 * max(np.nanmax([e[key] for e in eff] + [0.0]), 1e-9))
        ax.legend(fontsize=7, loc="upper left", ncol=4)
    fig.suptitle("Efficiency of the best gait per case (the speed-optimised gaits of Fig. 4): electrical energy "
                 "per metre travelled\nand cost of transport P̄_el/(m g U) over the reward window", fontsize=10)
    _tick_note(fig)
    return fig


def efficiency_markdown(cases) -> list[str]:
    """The efficiency section of summary.md: one row per case, from :func:`best_efficiency`."""
    eff = [best_efficiency(c) for c in cases]
    lines = [EFFICIENCY_HEADING, ""]
    if not any(np.isfinite(v) for e in eff for v in e.values()):
        return lines + ["Not recorded: these case records predate the efficiency metrics (docs/model.md §8).", ""]
    lines += ["Window means of the best repeat's gait (docs/model.md §8): electrical power P̄_el = Joule loss P̄_J + "
              "mechanical power P̄_act (Eq. E3), energy per metre P̄_el/U, cost of transport P̄_el/(m g U), "
              "efficiency η = thrust power / P̄_el and its hydrodynamic factor η_prop = thrust power / P̄_act "
              "(Eq. E6–E7). Figure: `figures/fig_efficiency.png`.", "",
              "| NoA | K̂b | HM | P̄_el W | P̄_J W | P̄_act mW | J/m | cost of transport | thrust power µW | η | η_prop |",
              "| " + " | ".join(["---"] * 11) + " |"]
    for c, e in zip(cases, eff):
        lines.append(f"| {c['case']['noa']} | {c['case']['stiffness']} | {c['case']['hm']} | "
                     f"{_fmt(e['electrical_power_W'])} | {_fmt(e['joule_power_W'])} | {_fmt(e['actuator_power_W'] * 1e3)} | "
                     f"{_fmt(e['energy_per_metre_J_m'])} | {_fmt(e['cost_of_transport'])} | "
                     f"{_fmt(e['thrust_power_W'] * 1e6)} | {_fmt(e['mechanical_efficiency'])} | "
                     f"{_fmt(e['propulsive_efficiency'])} |")
    return lines + [""]


def fig5_wavelength(cases):
    """Fig. 5: body wavelength and waves per segment of every case's best gait, the paper's dashed."""
    S = [c["summary"] for c in cases]
    fig, axs = _figure(2, 1, (9, 6.5))
    axs = axs[:, 0]
    _bar_by_noa(axs[0], cases, [_v(s["wavelength_m"]) * 100 for s in S], "wavelength (cm)")
    axs[0].axhline(PAPER["wavelength_cm"], color="k", ls="--", lw=0.8, label=f"paper ≈ {PAPER['wavelength_cm']:g} cm")
    _bar_by_noa(axs[1], cases, [_v(s["waves_per_segment"]) for s in S], "waves per segment")
    axs[1].axhline(PAPER["waves_per_segment"], color="k", ls="--", lw=0.8,
                   label=f"paper ≈ {PAPER['waves_per_segment']:g}")
    for ax in axs:
        ax.legend(fontsize=7, ncol=5, loc="lower right")
    fig.suptitle("Fig. 5: wavelength of the optimised gaits (best repeat; dashed: paper)")
    _tick_note(fig)
    return fig


def _grouped_bars(ax, xs, sel, mechs, value):
    """One bar per mechanism beside each other at every x, coloured and labelled by mechanism."""
    w = 0.8 / len(mechs)
    tops = np.zeros(len(sel))
    for k, mech in enumerate(mechs):
        vals = np.array([value(c, mech) for c in sel], dtype=float)
        ax.bar(xs + (k - (len(mechs) - 1) / 2) * w, vals, w, color=MECHANISM_COLOURS[mech], label=mechanism_label(mech))
        tops = np.fmax(tops, np.nan_to_num(vals, nan=0.0))
    return w, tops


def fig6_thrust_torque(cases):
    """Fig. 6: mean thrust of each mechanism (top row) and RMS tail torque of added mass, drag and
    the spring (bottom row), one column per NoA; the paper's primary balancing mechanism starred."""
    noas = sorted({c["case"]["noa"] for c in cases})
    fig, axs = _figure(2, len(noas), (4.5 * len(noas), 7))
    for j, n in enumerate(noas):
        sel = [c for c in cases if c["case"]["noa"] == n]
        xs = np.arange(len(sel))
        w, tops = _grouped_bars(axs[0, j], xs, sel, MECHANISMS,
                                lambda c, m: _v((c["summary"]["thrust_total_N"] or {}).get(m)) * 1e3)
        # the paper's primary balancing mechanism of each case's HM (Sec. III-B), starred over its bar
        off = (len(MECHANISMS) - 1) / 2
        px = [i + (MECHANISMS.index(PAPER["balancing_primary"][c["case"]["hm"]]) - off) * w
              for i, c in enumerate(sel) if c["case"]["hm"] in PAPER["balancing_primary"]]
        py = [1.08 * tops[i] for i, c in enumerate(sel) if c["case"]["hm"] in PAPER["balancing_primary"]]
        axs[0, j].plot(px, py, "k*", ms=5, ls="none", label="paper's primary balancing")
        axs[0, j].axhline(0, color="k", lw=0.5)
        axs[0, j].set_title(f"NoA {n}: thrust by mechanism")
        axs[0, j].set_ylabel("mean thrust (mN)")
        _grouped_bars(axs[1, j], xs, sel, ("added_mass", "drag", "spring"),
                      lambda c, m: _v((c["summary"]["tail_torque_rms_Nm"] or {}).get(m)) * 1e6)
        axs[1, j].set_title(f"NoA {n}: tail torque (RMS)\npaper: added mass ≈ spring except "
                            f"{PAPER['tail_torque_exception_stiffness']}; drag negligible", fontsize=8)
        axs[1, j].set_ylabel("torque about fin joint (µN·m)")
        for ax in axs[:, j]:
            ax.set_xticks(xs)
            ax.set_xticklabels([_label(c) for c in sel], rotation=90, fontsize=7)
            ax.legend(fontsize=6)
    fig.suptitle("Fig. 6: thrust and tail torque by mechanism (best repeat)")
    _tick_note(fig)
    return fig


def fig7_drag_distribution(cases):
    """Fig. 7: drag thrust on each link (H head, B body, P peduncle, T tail fin), one panel per
    stiffness and NoA, one line per HM (in the drag colour of Fig. 6, HM by marker and shade)."""
    noas = sorted({c["case"]["noa"] for c in cases})
    sts = [s for s in STIFFNESS_ORDER if any(c["case"]["stiffness"] == s for c in cases)]
    fig, axs = _figure(len(sts), len(noas), (4 * len(noas), 3 * len(sts)))
    drag = MECHANISM_COLOURS["drag"]
    for i, st in enumerate(sts):
        for j, n in enumerate(sorted(noas, reverse=True)):  # paper: NoA 6, 4, 2 left to right
            ax = axs[i, j]
            for c in cases:
                if c["case"]["noa"] != n or c["case"]["stiffness"] != st:
                    continue
                d = c["summary"]["drag_thrust_per_link_N"] or []
                hm = c["case"]["hm"]
                ax.plot(range(len(d)), [_v(v) * 1e3 for v in d], color=drag, marker=HM_MARKERS[hm], ms=5,
                        mfc=HM_COLOURS[hm], mec=drag, lw=1.2, label=hm)
            # the paper (Sec. III-B, Fig. 7): the fin's drag thrust is negligible except NoA 2 / HM-1
            exc = PAPER["fin_drag_exception"]
            note = f"paper: fin T ≈ 0 except {exc['hm']}" if n == exc["noa"] else "paper: fin T ≈ 0"
            ax.plot([n + 1], [0.0], marker="o", ms=9, mfc="none", mec="k", ls="none", label=note)
            ax.set_xticks(range(n + 2))
            ax.set_xticklabels(["H"] + ["B"] * (n - 1) + ["P", "T"])
            ax.axhline(0, color="k", lw=0.5)
            ax.set_title(f"NoA {n}, {stiffness_label(st)}", fontsize=9)
            ax.set_ylabel("drag thrust (mN)")
            ax.legend(fontsize=6)
    fig.suptitle("Fig. 7: thrust from resistive drag along the body (links: H head, B body, P peduncle, "
                 "T tail fin; best repeat)", fontsize=10)
    return fig


def _curves(c, key="max_reward") -> np.ndarray:
    """(repeats, updates) learning curves of case ``c`` in cm/s, NaN-padded to the longest."""
    rows = [[_v(v) * 100 for v in ((r.get("learning_curve") or {}).get(key) or [])] for r in c.get("repeats") or []]
    rows = [r for r in rows if r]
    if not rows:
        return np.zeros((0, 0))
    n = max(len(r) for r in rows)
    return np.array([r + [np.nan] * (n - len(r)) for r in rows], dtype=float)


def learning_curves_figure(cases):
    """The EPHE learning curves: one panel per NoA, one line per case (the best rollout's speed at
    each update, mean over repeats; shaded: the range over repeats), coloured by HM and styled by
    stiffness."""
    from matplotlib.lines import Line2D

    noas = sorted({c["case"]["noa"] for c in cases})
    fig, axs = _figure(1, len(noas), (4.5 * len(noas), 4.0))
    n_rep = 0
    for j, n in enumerate(noas):
        ax = axs[0, j]
        for c in cases:
            if c["case"]["noa"] != n:
                continue
            y = _curves(c)
            if not y.size:
                continue
            n_rep = max(n_rep, len(y))
            x = np.arange(1, y.shape[1] + 1)
            colour, ls = HM_COLOURS[c["case"]["hm"]], STIFFNESS_STYLES[c["case"]["stiffness"]]
            with np.errstate(all="ignore"), warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN columns (diverged updates)
                mean, lo, hi = np.nanmean(y, 0), np.nanmin(y, 0), np.nanmax(y, 0)
            ax.plot(x, mean, color=colour, ls=ls, lw=1.3)
            if len(y) > 1:
                ax.fill_between(x, lo, hi, color=colour, alpha=0.12, lw=0)
        ax.set_title(f"NoA {n}")
        ax.set_xlabel("EPHE update")
        ax.set_ylabel("best rollout speed (cm/s)")
        ax.grid(alpha=0.3)
    handles = [Line2D([], [], color=HM_COLOURS[h], lw=2, label=h) for h in HM_ORDER] + \
              [Line2D([], [], color="0.3", ls=STIFFNESS_STYLES[s], lw=1.3, label=stiffness_label(s))
               for s in STIFFNESS_ORDER]
    fig.legend(handles=handles, loc="outside lower center", ncol=len(handles), fontsize=8)
    fig.suptitle(f"Learning curves: speed of the best rollout per EPHE update, mean over {n_rep} repeats "
                 "(shaded: range over repeats)", fontsize=10)
    return fig


#: The figures of a report: file name → function of the case records.
FIGURES = {
    "fig4_speed.png": fig4_speed,
    "fig5_wavelength.png": fig5_wavelength,
    "fig6_thrust_torque.png": fig6_thrust_torque,
    "fig7_drag_distribution.png": fig7_drag_distribution,
    "learning_curves.png": learning_curves_figure,
    "fig_efficiency.png": fig_efficiency,
}


def write_figures(out, cases, card=None) -> list:
    """Draw Figs. 4–7, the learning curves and the claims scorecard of ``cases`` into
    ``out/figures``; returns the names.  ``card``: the :func:`~mubot_jax.study.scorecard.scorecard`
    of ``cases`` when the caller has it."""
    out = Path(out)
    figdir = ensure_folder(out / "figures")
    written = []
    for name, draw in FIGURES.items():
        save_figure(draw(cases), figdir / name)
        written.append(name)
    fig = scorecard_figure(scorecard(cases) if card is None else card)
    save_figure(fig, figdir / "scorecard.png"); written.append("scorecard.png")
    return written


def _fmt(x, nd=3):
    return "–" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.{nd}g}"


def summary_markdown(out, cases, card=None) -> str:
    """``summary.md`` of a results folder: settings, headline numbers beside the paper's, the
    balancing mechanisms, all cases, the claims scorecard (``card``, computed from ``cases`` when
    not given) and last the efficiency of the best gaits.  Scorecard and efficiency come after the
    rest so that the sections above them read as they did before they existed."""
    out = Path(out)
    try:
        settings = json.loads((out / "settings.json").read_text())["settings"]
    except (OSError, KeyError, json.JSONDecodeError):
        settings = {}
    S = [c["summary"] for c in cases]
    speeds = np.array([_v(s["speed_cm_s"]) for s in S])
    lines = ["# Sweep summary", ""]
    if settings:
        lines += [f"Settings: NoA {settings.get('noa')}, stiffness {settings.get('stiffness')}, "
                  f"HM {settings.get('hm')}, {settings.get('repeats')} repeats × {settings.get('updates')} updates × "
                  f"{settings.get('rollouts')} rollouts (best {settings.get('elite')}), {settings.get('duration')} s swims, "
                  f"reward on the last {settings.get('window')} s; R = {settings.get('resistance')} Ω, "
                  f"e ≤ {settings.get('amplitude_max')} V, "
                  f"f ∈ [{settings.get('frequency_min')}, {settings.get('frequency_max')}] Hz; seed {settings.get('seed')}.", ""]
    lines += ["Speeds are those of the final EPHE mean gait of the best repeat per case.", "",
              "## Headline numbers", "", "| quantity | this sweep | paper |", "| --- | --- | --- |"]
    if np.any(np.isfinite(speeds)):
        fi, si = int(np.nanargmax(speeds)), int(np.nanargmin(speeds))
        for tag, i in (("fastest", fi), ("slowest", si)):
            c, p = cases[i], PAPER[tag]
            lines.append(f"| {tag} case | NoA {c['case']['noa']} {c['case']['hm']} {c['case']['stiffness']}: "
                         f"{_fmt(S[i]['speed_cm_s'])} cm/s, {_fmt(S[i]['speed_BL_s'])} BL/s | "
                         f"NoA {p['noa']} {p['hm']} {p['stiffness']}: {p['speed_cm_s']} cm/s, {p['speed_BL_s']} BL/s |")
        for tag in ("fastest", "slowest"):
            p = PAPER[tag]
            match = [i for i, c in enumerate(cases) if (c["case"]["noa"], c["case"]["hm"], c["case"]["stiffness"]) ==
                     (p["noa"], p["hm"], p["stiffness"])]
            if match:
                i = match[0]
                lines.append(f"| paper's {tag} case (NoA {p['noa']} {p['hm']} {p['stiffness']}) | "
                             f"{_fmt(S[i]['speed_cm_s'])} cm/s, {_fmt(S[i]['speed_BL_s'])} BL/s | "
                             f"{p['speed_cm_s']} cm/s, {p['speed_BL_s']} BL/s |")
    wl = np.array([_v(s["wavelength_m"]) for s in S]) * 100
    wps = np.array([_v(s["waves_per_segment"]) for s in S])
    lines.append(f"| wavelength, mean ± sd over cases | {_fmt(np.nanmean(wl))} ± {_fmt(np.nanstd(wl), 2)} cm | ≈ 12 cm |")
    lines.append(f"| waves per segment | {_fmt(np.nanmean(wps))} ± {_fmt(np.nanstd(wps), 2)} | ≈ 0.25 |")
    lines += ["", "## Which mechanism balances friction (largest positive mean thrust besides friction)", "",
              "| HM | this sweep (cases where it is the largest) | paper |", "| --- | --- | --- |"]
    for hm in HM_ORDER:
        sel = [s for c, s in zip(cases, S) if c["case"]["hm"] == hm]
        if not sel:
            continue
        counts = {}
        for s in sel:
            counts[s["balancing_mechanism"]] = counts.get(s["balancing_mechanism"], 0) + 1
        txt = ", ".join(f"{k} ({v}/{len(sel)})" for k, v in sorted(counts.items(), key=lambda kv: -kv[1]))
        lines.append(f"| {hm} | {txt} | {PAPER['balancing'][hm]} |")
    lines += ["", "## All cases", "",
              "| NoA | K̂b | HM | cm/s (best) | cm/s mean ± sd | BL/s | f Hz | λ cm | waves/seg | Ā/l | U/(lf) | "
              + " | ".join(f"thrust {m} mN" for m in MECHANISMS) + " |",
              "| " + " | ".join(["---"] * (11 + len(MECHANISMS))) + " |"]
    for c, s in zip(cases, S):
        th = s["thrust_total_N"] or {}
        lines.append(f"| {c['case']['noa']} | {c['case']['stiffness']} | {c['case']['hm']} | {_fmt(s['speed_cm_s'])} | "
                     f"{_fmt(s['speed_cm_s_mean'])} ± {_fmt(s['speed_cm_s_std'], 2)} | {_fmt(s['speed_BL_s'])} | "
                     f"{_fmt(s['frequency_Hz'])} | {_fmt(_v(s['wavelength_m']) * 100)} | {_fmt(s['waves_per_segment'])} | "
                     f"{_fmt(s['A_bar_over_l'])} | {_fmt(s['U_over_lf'])} | "
                     + " | ".join(_fmt(_v(th.get(m)) * 1e3) for m in MECHANISMS) + " |")
    lines += ["", "Figures: `figures/fig4_speed.png`, `fig5_wavelength.png`, `fig6_thrust_torque.png`, "
              "`fig7_drag_distribution.png`, `learning_curves.png`.", ""]
    card = scorecard(cases) if card is None else card
    lines += [SCORECARD_HEADING, "",
              "The paper's conclusions C1–C8, measured on this sweep and graded by the rules of "
              "docs/scorecard.md (also in `scorecard.json` and `figures/scorecard.png`).", ""]
    lines += markdown_table(card) + [""]
    lines += efficiency_markdown(cases)
    return "\n".join(lines)


def write_report(out) -> dict:
    """Redraw figures, ``summary.md`` and ``scorecard.json`` of results folder ``out`` from its case
    JSONs; returns the number of cases, the figure names, the paths written and the scorecard."""
    out = Path(out)
    if not out.is_dir():
        raise FileNotFoundError(f"results folder {out} does not exist")
    cases = load_cases(out)
    card = scorecard(cases)
    figs = write_figures(out, cases, card)
    md = summary_markdown(out, cases, card)
    atomic_write_bytes(out / "summary.md", md.encode())
    atomic_write_json(out / "scorecard.json", card)
    return {"cases": len(cases), "figures": figs, "summary": str(out / "summary.md"),
            "scorecard_json": str(out / "scorecard.json"), "scorecard": card}
