"""The figures of a Table I sweep, from its case records — no simulation: paper Figs. 4–7, the
efficiency of the best gaits, the learning curves and the claims scorecard's verdicts.

Figures are drawn on :class:`matplotlib.figure.Figure` objects with their own Agg canvas
(:func:`mubot_jax.io.save_figure`): the user's pyplot state and backend are never touched.
:mod:`mubot_jax.campaign.report` writes them, with ``summary.md``, into a results folder."""

from __future__ import annotations

import warnings

import numpy as np

from ..physics.diagnostics import MECHANISMS
from ..study.cases import HM_ORDER, PAPER, STIFFNESS_ORDER, case_label, case_name
from .style import (HM_COLOURS, HM_MARKERS, HM_STYLES, MECHANISM_COLOURS, STIFFNESS_STYLES, TICK_CODE_NOTE, case_code,
                    efficiency_label, mechanism_label, new_figure, stiffness_label)


#: The efficiency keys of a repeat's analysis (study.analysis, docs/model.md §8) the report reads.
EFFICIENCY_KEYS = ("electrical_power_W", "joule_power_W", "actuator_power_W", "energy_per_metre_J_m",
                   "cost_of_transport", "thrust_power_W", "mechanical_efficiency", "propulsive_efficiency")


def value_or_nan(x):
    """A record's number as a float, NaN for None (a value the record has not got)."""
    return np.nan if x is None else float(x)


def _label(c):
    return case_code(c["case"]["hm"], c["case"]["stiffness"])


def _bar_by_noa(ax, cases, values, ylabel, yerr=None, dots=None):
    """Bars grouped by NoA (labelled above each group), coloured by HM, ticked with the case codes
    (:data:`~mubot_jax.presentation.style.TICK_CODE_NOTE`); ``yerr``: ±error bar per case, ``dots``: a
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


def tick_note(fig):
    """The explanation of the case-code ticks, under the figure."""
    fig.supxlabel(TICK_CODE_NOTE, fontsize=8)


def _repeat_speeds(c) -> np.ndarray:
    """The final speed (cm/s) of each repeat of case ``c``, NaN where it diverged."""
    return np.array([value_or_nan(r.get("final_speed_cm_s")) for r in c.get("repeats") or []], dtype=float)


def _speed_mean_sd(c):
    """Mean and sd (cm/s) over the repeats of case ``c``: the summary's, else from the finite repeats."""
    s = c["summary"]
    reps = _repeat_speeds(c)
    reps = reps[np.isfinite(reps)]
    mean = value_or_nan(s.get("speed_cm_s_mean"))
    sd = value_or_nan(s.get("speed_cm_s_std"))
    if not np.isfinite(mean) and reps.size:
        mean = float(reps.mean())
    if not np.isfinite(sd) and reps.size:
        sd = float(reps.std())
    return mean, sd


def _bl_per_cm(c) -> float:
    """BL/s per cm/s of case ``c`` (1 / (100 · body length))."""
    s = c["summary"]
    bl, cm = value_or_nan(s.get("speed_BL_s")), value_or_nan(s.get("speed_cm_s"))
    if np.isfinite(bl) and np.isfinite(cm) and cm != 0:
        return bl / cm
    length = value_or_nan(c["case"].get("body_length_m"))
    return 1.0 / (100 * length) if np.isfinite(length) and length > 0 else np.nan


def fig4_speed(cases):
    """Fig. 4: forward speed of every case, cm/s and BL/s; bars the mean over repeats with ±1 sd
    error bars, each repeat a dot (the highest is the best repeat of summary.md), the paper's two
    stated speeds as stars."""
    stats = [_speed_mean_sd(c) for c in cases]
    reps = [_repeat_speeds(c) for c in cases]
    fig, axs = new_figure(2, 1, (9, 6.5))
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
    tick_note(fig)
    return fig


def best_efficiency(c) -> dict:
    """The efficiency numbers (:data:`EFFICIENCY_KEYS`) of case ``c``'s best repeat, read from its
    analysis with ``.get``: NaN for a key a record has not got (a folder written before the
    efficiency metrics, or a repeat that diverged), so every folder renders."""
    reps = c.get("repeats") or []
    best = (c.get("summary") or {}).get("best_repeat", 0)
    a = (reps[best].get("analysis") or {}) if isinstance(best, int) and 0 <= best < len(reps) else {}
    return {k: value_or_nan(a.get(k)) for k in EFFICIENCY_KEYS}


def fig_efficiency(cases):
    """Energy per metre (J/m) and cost of transport of every case's best gait (docs/model.md §8,
    Eq. E4–E5), bars grouped by NoA and coloured by HM as Fig. 4's; a case without the numbers
    (an older folder, a diverged swim) has no bar."""
    eff = [best_efficiency(c) for c in cases]
    fig, axs = new_figure(2, 1, (9, 6.5))
    for ax, key in zip(axs[:, 0], ("energy_per_metre_J_m", "cost_of_transport")):
        _bar_by_noa(ax, cases, [e[key] for e in eff], efficiency_label(key))
        ax.set_ylim(bottom=0, top=1.3 * max(np.nanmax([e[key] for e in eff] + [0.0]), 1e-9))
        ax.legend(fontsize=7, loc="upper left", ncol=4)
    fig.suptitle("Efficiency of the best gait per case (the speed-optimised gaits of Fig. 4): electrical energy "
                 "per metre travelled\nand cost of transport P̄_el/(m g U) over the reward window", fontsize=10)
    tick_note(fig)
    return fig


def fig5_wavelength(cases):
    """Fig. 5: body wavelength and waves per segment of every case's best gait, the paper's dashed."""
    S = [c["summary"] for c in cases]
    fig, axs = new_figure(2, 1, (9, 6.5))
    axs = axs[:, 0]
    _bar_by_noa(axs[0], cases, [value_or_nan(s["wavelength_m"]) * 100 for s in S], "wavelength (cm)")
    axs[0].axhline(PAPER["wavelength_cm"], color="k", ls="--", lw=0.8, label=f"paper ≈ {PAPER['wavelength_cm']:g} cm")
    _bar_by_noa(axs[1], cases, [value_or_nan(s["waves_per_segment"]) for s in S], "waves per segment")
    axs[1].axhline(PAPER["waves_per_segment"], color="k", ls="--", lw=0.8,
                   label=f"paper ≈ {PAPER['waves_per_segment']:g}")
    for ax in axs:
        # above the bars, not over them: room at the top as Fig. 4 makes it (the NoA 6 bars are on
        # the right, where the legend sat before)
        finite = [b.get_height() for b in ax.patches if np.isfinite(b.get_height())]
        top = max([*finite, PAPER["wavelength_cm"] if ax is axs[0] else PAPER["waves_per_segment"], 1e-9])
        ax.set_ylim(bottom=min(0.0, min(finite, default=0.0)), top=1.45 * top)
        ax.legend(fontsize=7, ncol=6, loc="upper left")
    fig.suptitle("Fig. 5: wavelength of the optimised gaits (best repeat; dashed: paper)")
    tick_note(fig)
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
    fig, axs = new_figure(2, len(noas), (4.5 * len(noas), 7))
    for j, n in enumerate(noas):
        sel = [c for c in cases if c["case"]["noa"] == n]
        xs = np.arange(len(sel))
        w, tops = _grouped_bars(axs[0, j], xs, sel, MECHANISMS,
                                lambda c, m: value_or_nan((c["summary"]["thrust_total_N"] or {}).get(m)) * 1e3)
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
                      lambda c, m: value_or_nan((c["summary"]["tail_torque_rms_Nm"] or {}).get(m)) * 1e6)
        axs[1, j].set_title(f"NoA {n}: tail torque (RMS)\npaper: added mass ≈ spring except "
                            f"{PAPER['tail_torque_exception_stiffness']}; drag negligible", fontsize=8)
        axs[1, j].set_ylabel("torque about fin joint (µN·m)")
        for ax in axs[:, j]:
            ax.set_xticks(xs)
            ax.set_xticklabels([_label(c) for c in sel], rotation=90, fontsize=7)
            ax.legend(fontsize=6)
    fig.suptitle("Fig. 6: thrust and tail torque by mechanism (best repeat)")
    tick_note(fig)
    return fig


def fig7_drag_distribution(cases):
    """Fig. 7: drag thrust on each link (H head, B body, P peduncle, T tail fin), one panel per
    stiffness and NoA (NoA 2, 4, 6 left to right, as Figs. 4–6), one line per HM in its colour,
    marker and line style (the HM colours of Figs. 4–5)."""
    noas = sorted({c["case"]["noa"] for c in cases})
    sts = [s for s in STIFFNESS_ORDER if any(c["case"]["stiffness"] == s for c in cases)]
    fig, axs = new_figure(len(sts), len(noas), (4 * len(noas), 3 * len(sts)))
    for i, st in enumerate(sts):
        for j, n in enumerate(noas):  # NoA order as in every other figure (the paper's Fig. 7 runs 6, 4, 2)
            ax = axs[i, j]
            for c in cases:
                if c["case"]["noa"] != n or c["case"]["stiffness"] != st:
                    continue
                d = c["summary"]["drag_thrust_per_link_N"] or []
                hm = c["case"]["hm"]
                ax.plot(range(len(d)), [value_or_nan(v) * 1e3 for v in d], color=HM_COLOURS[hm],
                        ls=HM_STYLES[hm], marker=HM_MARKERS[hm], ms=5, lw=1.4, label=hm)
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
    rows = [[value_or_nan(v) * 100 for v in ((r.get("learning_curve") or {}).get(key) or [])] for r in c.get("repeats") or []]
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
    fig, axs = new_figure(1, len(noas), (4.5 * len(noas), 4.0))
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
