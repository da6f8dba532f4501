"""Figures (paper Figs. 4–7, the claims scorecard), ``summary.md`` and ``scorecard.json`` from a
sweep's results folder — no simulation.

Figures are drawn on :class:`matplotlib.figure.Figure` objects with their own Agg canvas
(:func:`mubot_jax.study.io.save_figure`): the user's pyplot state and backend are never touched."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from ..physics.diagnostics import MECHANISMS
from .io import atomic_write_bytes, atomic_write_json, ensure_folder, save_figure
from .protocol import HM_ORDER, PAPER, STIFFNESS_ORDER, case_label, case_name
from .scorecard import markdown_table, scorecard, sweep_text, verdict_text
from .sweep import read_case

MARKERS = {"HM-1": "^", "HM-2": "s", "HM-3": "o", "HM-4": "o"}
#: The heading of summary.md's last section (everything above it predates the scorecard).
SCORECARD_HEADING = "## Claims scorecard"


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
    return f"{c['case']['hm'][-1]}{c['case']['stiffness']}"


def _bar_by_noa(ax, cases, values, ylabel):
    """Bars grouped by NoA; returns the x position of each case by name."""
    noas = sorted({c["case"]["noa"] for c in cases})
    x, ticks, labels, where = 0, [], [], {}
    for n in noas:
        sel = [(c, v) for c, v in zip(cases, values) if c["case"]["noa"] == n]
        xs = np.arange(x, x + len(sel))
        ax.bar(xs, [v for _, v in sel], label=f"NoA {n}")
        ticks += list(xs)
        labels += [_label(c) for c, _ in sel]
        where.update({c["case"]["name"]: xi for (c, _), xi in zip(sel, xs)})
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


def write_figures(out, cases, card=None) -> list:
    """Draw Figs. 4–7, the learning curves and the claims scorecard of ``cases`` into
    ``out/figures``; returns the names.  ``card``: the :func:`~mubot_jax.study.scorecard.scorecard`
    of ``cases`` when the caller has it."""
    out = Path(out)
    figdir = ensure_folder(out / "figures")
    written = []
    S = [c["summary"] for c in cases]

    fig, axs = _figure(2, 1, (9, 6))
    axs = axs[:, 0]
    for ax, unit in zip(axs, ("cm_s", "BL_s")):
        where = _bar_by_noa(ax, cases, [_v(s[f"speed_{unit}"]) for s in S], f"speed ({unit.replace('_', '/')})")
        _mark_paper_speeds(ax, where, unit)
        ax.set_ylim(top=1.3 * ax.get_ylim()[1])  # room for the legend above the bars
        ax.legend(fontsize=7, loc="upper left", ncol=3)
    fig.suptitle("Fig. 4: optimised forward speed (best repeat)")
    save_figure(fig, figdir / "fig4_speed.png"); written.append("fig4_speed.png")

    fig, axs = _figure(2, 1, (9, 6))
    axs = axs[:, 0]
    _bar_by_noa(axs[0], cases, [_v(s["wavelength_m"]) * 100 for s in S], "wavelength (cm)")
    axs[0].axhline(PAPER["wavelength_cm"], color="k", ls="--", lw=0.8, label=f"paper ≈ {PAPER['wavelength_cm']:g} cm")
    _bar_by_noa(axs[1], cases, [_v(s["waves_per_segment"]) for s in S], "waves per segment")
    axs[1].axhline(PAPER["waves_per_segment"], color="k", ls="--", lw=0.8,
                   label=f"paper ≈ {PAPER['waves_per_segment']:g}")
    for ax in axs:
        ax.legend(fontsize=7)
    fig.suptitle("Fig. 5: wavelength of the optimised gaits (dashed: paper)")
    save_figure(fig, figdir / "fig5_wavelength.png"); written.append("fig5_wavelength.png")

    noas = sorted({c["case"]["noa"] for c in cases})
    fig, axs = _figure(2, len(noas), (4.5 * len(noas), 6.5))
    for j, n in enumerate(noas):
        sel = [c for c in cases if c["case"]["noa"] == n]
        xs = np.arange(len(sel))
        w = 0.8 / len(MECHANISMS)
        tops = np.zeros(len(sel))
        for k, mech in enumerate(MECHANISMS):
            vals = [_v((c["summary"]["thrust_total_N"] or {}).get(mech)) * 1e3 for c in sel]
            axs[0, j].bar(xs + (k - 1.5) * w, vals, w, label=mech)
            tops = np.fmax(tops, np.nan_to_num(np.asarray(vals, float), nan=0.0))
        # the paper's primary balancing mechanism of each case's HM (Sec. III-B), starred over its bar
        px = [i + (MECHANISMS.index(PAPER["balancing_primary"][c["case"]["hm"]]) - 1.5) * w
              for i, c in enumerate(sel) if c["case"]["hm"] in PAPER["balancing_primary"]]
        py = [1.08 * tops[i] for i, c in enumerate(sel) if c["case"]["hm"] in PAPER["balancing_primary"]]
        axs[0, j].plot(px, py, "k*", ms=5, ls="none", label="paper's primary")
        axs[0, j].axhline(0, color="k", lw=0.5)
        axs[0, j].set_title(f"NoA {n}: thrust by mechanism")
        axs[0, j].set_ylabel("mean thrust (mN)")
        tmechs = ("added_mass", "drag", "spring")
        w = 0.8 / len(tmechs)
        for k, mech in enumerate(tmechs):
            vals = [_v((c["summary"]["tail_torque_rms_Nm"] or {}).get(mech)) * 1e6 for c in sel]
            axs[1, j].bar(xs + (k - 1) * w, vals, w, label=mech)
        axs[1, j].set_title(f"NoA {n}: tail torque (RMS)\npaper: added mass ≈ spring except "
                            f"{PAPER['tail_torque_exception_stiffness']}; drag negligible", fontsize=8)
        axs[1, j].set_ylabel("torque about fin joint (µN·m)")
        for ax in axs[:, j]:
            ax.set_xticks(xs)
            ax.set_xticklabels([_label(c) for c in sel], rotation=90, fontsize=7)
            ax.legend(fontsize=6)
    fig.suptitle("Fig. 6: thrust and tail torque by mechanism")
    save_figure(fig, figdir / "fig6_thrust_torque.png"); written.append("fig6_thrust_torque.png")

    sts = [s for s in STIFFNESS_ORDER if any(c["case"]["stiffness"] == s for c in cases)]
    fig, axs = _figure(len(sts), len(noas), (4 * len(noas), 3 * len(sts)))
    for i, st in enumerate(sts):
        for j, n in enumerate(sorted(noas, reverse=True)):  # paper: NoA 6, 4, 2 left to right
            ax = axs[i, j]
            for c in cases:
                if c["case"]["noa"] != n or c["case"]["stiffness"] != st:
                    continue
                d = c["summary"]["drag_thrust_per_link_N"] or []
                hm = c["case"]["hm"]
                ax.plot(range(len(d)), [_v(v) * 1e3 for v in d], marker=MARKERS[hm],
                        mfc="none" if hm == "HM-3" else None, label=hm)
            # the paper (Sec. III-B, Fig. 7): the fin's drag thrust is negligible except NoA 2 / HM-1
            exc = PAPER["fin_drag_exception"]
            note = f"paper: T ≈ 0 except {exc['hm']}" if n == exc["noa"] else "paper: T ≈ 0"
            ax.plot([n + 1], [0.0], marker="o", ms=9, mfc="none", mec="k", ls="none", label=note)
            labels = ["H"] + ["B"] * (n - 1) + ["P", "T"]
            ax.set_xticks(range(n + 2))
            ax.set_xticklabels(labels)
            ax.axhline(0, color="k", lw=0.5)
            ax.set_title(f"NoA {n}, stiffness {st}", fontsize=9)
            ax.set_ylabel("drag thrust (mN)")
            ax.legend(fontsize=6)
    fig.suptitle("Fig. 7: thrust from resistive drag along the body")
    save_figure(fig, figdir / "fig7_drag_distribution.png"); written.append("fig7_drag_distribution.png")

    fig, axs = _figure(1, len(noas), (4.5 * len(noas), 3.5))
    for j, n in enumerate(noas):
        for c in cases:
            if c["case"]["noa"] != n:
                continue
            for rp in c["repeats"]:
                y = [_v(v) * 100 for v in rp["learning_curve"]["max_reward"]]
                axs[0, j].plot(np.arange(1, len(y) + 1), y, lw=0.7)
        axs[0, j].set_title(f"NoA {n}: max reward per update")
        axs[0, j].set_xlabel("update")
        axs[0, j].set_ylabel("cm/s")
    save_figure(fig, figdir / "learning_curves.png"); written.append("learning_curves.png")

    fig = scorecard_figure(scorecard(cases) if card is None else card)
    save_figure(fig, figdir / "scorecard.png"); written.append("scorecard.png")
    return written


def _fmt(x, nd=3):
    return "–" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.{nd}g}"


def summary_markdown(out, cases, card=None) -> str:
    """``summary.md`` of a results folder: settings, headline numbers beside the paper's, the
    balancing mechanisms, all cases, and last the claims scorecard (``card``, computed from
    ``cases`` when not given).  The scorecard is the last section so that the sections above it
    read as they did before it existed."""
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
