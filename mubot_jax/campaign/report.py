"""The report of a sweep's results folder — no simulation: the figures of
:mod:`mubot_jax.presentation.sweep_figures`, the claims scorecard's figure, ``summary.md`` and
``scorecard.json``.

Figures are drawn on :class:`matplotlib.figure.Figure` objects with their own Agg canvas
(:func:`mubot_jax.io.save_figure`): the user's pyplot state and backend are never touched."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..physics.diagnostics import MECHANISMS
from ..io import atomic_write_bytes, atomic_write_json, ensure_folder, save_figure
from ..provenance import software_markdown
from ..defaults import STROUHAL_BAND, WATER_KINEMATIC_VISCOSITY
from ..study.cases import HM_ORDER, PAPER, STIFFNESS_ORDER
from .scorecard import markdown_table, scorecard, sweep_text, verdict_text
from ..presentation.style import format_number, format_whole, new_figure
from ..presentation.sweep_figures import FIGURES, best_efficiency, value_or_nan
from ..study.sweep import read_case

#: The heading of summary.md's claims scorecard (everything above it predates the scorecard).
SCORECARD_HEADING = "## Claims scorecard"
#: The heading of the efficiency section, after the scorecard (so the sections above the
#: scorecard read as they did before either existed).
EFFICIENCY_HEADING = "## Efficiency of the best gaits"
#: The heading of the Strouhal and Reynolds numbers.
SWIMMING_NUMBERS_HEADING = "## Strouhal and Reynolds numbers of the best gaits"
#: The heading of the certified optima (followed only by the software record in summary.md).
OPTIMA_HEADING = "## Certified optima"


def _percent(x) -> str:
    """A spread or gain in per cent, to 0.01 % (a spread of 1e-5 % is 0.00 %, not 1e-05)."""
    return "–" if x is None or not np.isfinite(x) else f"{x:.2f}"


def _short_bounds(names) -> str:
    """Active bounds in a table cell: ``e1–e3 cap, f top`` for the record's
    ``amplitude_1=cap … frequency=band_top``."""
    if not names:
        return "none (interior)"
    cap = [n.split("=")[0].split("_")[1] for n in names if n.endswith("=cap")]
    zero = [n.split("=")[0].split("_")[1] for n in names if n.startswith("amplitude") and n.endswith("=0")]
    parts = []
    if cap:
        parts.append(f"e{','.join(cap)} at cap")
    if zero:
        parts.append(f"e{','.join(zero)} = 0")
    if "frequency=band_top" in names:
        parts.append("f at band top")
    if "frequency=band_bottom" in names:
        parts.append("f at band bottom")
    return "; ".join(parts)


def bound_sentences(cases) -> list[str]:
    """Where the optimum is set by an assumed bound rather than by the physics: the cases whose
    best repeat's optimum has every amplitude at the voltage cap or the frequency at the band's top
    (the paper states neither bound: docs/calibration.md), with the envelope multipliers
    ∂U*/∂e_max and ∂U*/∂f_max that say how much a wider bound would give."""
    S = [c["summary"] for c in cases]
    rows = [(c, s) for c, s in zip(cases, S) if s.get("active_bounds") is not None]
    if not rows:
        return []
    top = [(c, s) for c, s in rows if "frequency=band_top" in s["active_bounds"]]
    all_cap = [(c, s) for c, s in rows
               if sum(n.endswith("=cap") for n in s["active_bounds"]) == c["case"]["noa"]]
    any_cap = [(c, s) for c, s in rows if any(n.endswith("=cap") for n in s["active_bounds"])]
    out = []
    if any_cap:
        dc = np.array([value_or_nan(s.get("d_speed_d_cap_cm_s_per_V")) for _, s in any_cap])
        out.append(f"The voltage cap holds the optimum in {len(any_cap)} of {len(rows)} cases (every amplitude at the "
                   f"cap in {len(all_cap)}): there the speed is set by the assumed cap, not by the physics; ∂U*/∂e_max = "
                   f"{format_number(np.nanmin(dc))}–{format_number(np.nanmax(dc))} cm/s per V (median "
                   f"{format_number(np.nanmedian(dc))}).")
    if top:
        df = np.array([value_or_nan(s.get("d_speed_d_band_top_cm_s_per_Hz")) for _, s in top])
        names = ", ".join(f"{c['case']['noa']}/{c['case']['hm']}/{c['case']['stiffness']}" for c, _ in top)
        out.append(f"The band's top (the prototype's 2.5 Hz, an assumption) holds the optimum's frequency in {len(top)} "
                   f"of {len(rows)} cases ({names}): ∂U*/∂f_max = {format_number(np.nanmin(df))}–"
                   f"{format_number(np.nanmax(df))} cm/s per Hz (median {format_number(np.nanmedian(df))}), so a "
                   "wider band would make them faster.")
    else:
        out.append("No case's optimum sits at the frequency band's top: the frequencies are set by the physics.")
    return out


def optima_markdown(cases) -> list[str]:
    """The certified-optima section of summary.md: per case EPHE's speed and the refined one, the
    repeats' spread before and after refinement, the certificate (KKT residual, active bounds) and
    the envelope multipliers; then which optima are set by assumed bounds (:func:`bound_sentences`)."""
    lines = [OPTIMA_HEADING, ""]
    S = [c["summary"] for c in cases]
    if not any(s.get("certified") is not None for s in S):
        return lines + ["Not refined: these speeds are EPHE's final mean gaits (the sweep ran with --no-refine, or the "
                        "folder predates the refinement). Rerun without --no-refine, into another folder, to certify "
                        "the optima (docs/ephe.md, Certified optima).", ""]
    ephe_best = np.array([value_or_nan(s.get("ephe_speed_cm_s")) for s in S])
    best = np.array([value_or_nan(s.get("speed_cm_s")) for s in S])
    gain = (best - ephe_best) / ephe_best * 100
    before = np.array([value_or_nan(s.get("ephe_spread_percent")) for s in S])
    after = np.array([value_or_nan(s.get("spread_percent")) for s in S])
    certified = sum(bool(s.get("certified")) for s in S)
    tol = next((rp["refinement"]["tol"] for c in cases for rp in c["repeats"] if rp.get("refinement")), None)
    gi = int(np.nanargmax(gain)) if np.any(np.isfinite(gain)) else 0
    lines += [f"Each repeat's final EPHE mean gait is refined by projected quasi-Newton ascent with the simulator's "
              f"gradient in the gait box (amplitudes in [0, cap], frequency in the band) until the KKT residual — the "
              f"norm of the projected gradient, m/s per full range of each coordinate — is ≤ {format_number(tol)} "
              f"(docs/ephe.md, Certified optima). The best repeat's optimum is certified in {certified} of {len(S)} "
              f"cases. Refinement raises the best speed by a median {_percent(float(np.nanmedian(gain)))} % (up to "
              f"{_percent(float(np.nanmax(gain)))} %, {cases[gi]['case']['noa']}/{cases[gi]['case']['hm']}/"
              f"{cases[gi]['case']['stiffness']}) and cuts the repeat-to-repeat spread (sd/mean of the repeats' speeds) "
              f"from a median {_percent(float(np.nanmedian(before)))} % (max {_percent(float(np.nanmax(before)))} %) "
              f"to {_percent(float(np.nanmedian(after)))} % (max {_percent(float(np.nanmax(after)))} %); "
              "a spread left after refinement is repeats that end on different local optima.", ""]
    for sentence in bound_sentences(cases):
        lines += [sentence, ""]
    lines += ["| NoA | K̂b | HM | EPHE cm/s | refined cm/s | gain % | spread % EPHE → refined | residual | active bounds | "
              "∂U*/∂e_max cm/s/V | ∂U*/∂f_max cm/s/Hz |", "| " + " | ".join(["---"] * 11) + " |"]
    for c, s, g, b, a in zip(cases, S, gain, before, after):
        lines.append(f"| {c['case']['noa']} | {c['case']['stiffness']} | {c['case']['hm']} | "
                     f"{format_number(s.get('ephe_speed_cm_s'))} | {format_number(s.get('speed_cm_s'))} | {_percent(g)} | "
                     f"{_percent(b)} → {_percent(a)} | {format_number(s.get('residual'), 2)}"
                     f"{'' if s.get('certified') else ' (not certified)'} | {_short_bounds(s.get('active_bounds'))} | "
                     f"{format_number(s.get('d_speed_d_cap_cm_s_per_V'))} | {format_number(s.get('d_speed_d_band_top_cm_s_per_Hz'))} |")
    return lines + [""]


def load_cases(out) -> list:
    """Every case record of the results folder ``out`` (each checked), in Table I's order."""
    out = Path(out)
    files = sorted((out / "cases").glob("*.json"))
    if not files and (out / "points").is_dir():
        raise FileNotFoundError(f"{out} is an explore folder, not a sweep's: rerun the `mubot-jax explore` command "
                                "that made it to redraw its figures and summary.md (a finished folder is served "
                                "without simulating)")
    if not files:
        raise FileNotFoundError(f"no case results in {out / 'cases'} (run `mubot-jax sweep --out {out}` first)")
    cases = [read_case(f) for f in files]  # each checked: a damaged record is named, not a KeyError
    def order(c):  # Table I's order: NoA, then stiffness, then HM
        return c["case"]["noa"], STIFFNESS_ORDER.index(c["case"]["stiffness"]), HM_ORDER.index(c["case"]["hm"])

    return sorted(cases, key=order)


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
              # every power in mW, as results.csv's electrical_power_mW (one unit per quantity)
              "| NoA | K̂b | HM | P̄_el mW | P̄_J mW | P̄_act mW | J/m | cost of transport | thrust power mW | η | η_prop |",
              "| " + " | ".join(["---"] * 11) + " |"]
    for c, e in zip(cases, eff):
        lines.append(f"| {c['case']['noa']} | {c['case']['stiffness']} | {c['case']['hm']} | "
                     f"{format_number(e['electrical_power_W'] * 1e3)} | {format_number(e['joule_power_W'] * 1e3)} | "
                     f"{format_number(e['actuator_power_W'] * 1e3)} | "
                     f"{format_number(e['energy_per_metre_J_m'])} | {format_number(e['cost_of_transport'])} | "
                     f"{format_number(e['thrust_power_W'] * 1e3)} | {format_number(e['mechanical_efficiency'])} | "
                     f"{format_number(e['propulsive_efficiency'])} |")
    return lines + [""]


def swimming_numbers_markdown(cases) -> list[str]:
    """The Strouhal and Reynolds section of summary.md: St and Re of each case's best gait beside the
    band real swimmers cruise in (mubot_jax.study.analysis)."""
    lines = [SWIMMING_NUMBERS_HEADING, ""]
    S = [c["summary"] for c in cases]
    st = np.array([value_or_nan(s.get("strouhal")) for s in S])
    if not np.any(np.isfinite(st)):
        return lines + ["Not recorded: these case records predate the Strouhal and Reynolds numbers (rerun the "
                        "sweep command on this folder to re-analyse it; no EPHE update is rerun).", ""]
    lo, hi = STROUHAL_BAND
    ok = st[np.isfinite(st)]
    inside = int(np.sum((ok >= lo) & (ok <= hi)))
    re = np.array([value_or_nan(s.get("reynolds")) for s in S])
    lines += [f"St = f·A/U with A the caudal fin tip's peak-to-peak lateral excursion about the swimming path, and "
              f"Re = U·L/ν with L the body length and ν = {WATER_KINEMATIC_VISCOSITY:g} m²/s (water at 20 °C); U is the "
              f"paper's reward of the best repeat's gait. Cruising fish, cetaceans and efficient robotic swimmers "
              f"swim at St ≈ {lo:g}–{hi:g} (Taylor, Nudds & Thomas 2003, Nature 425:707). Here St is "
              f"{format_number(float(np.min(ok)))}–{format_number(float(np.max(ok)))} (median "
              f"{format_number(float(np.median(ok)))}); {inside} of {ok.size} cases are in that band. Re is "
              f"{format_whole(np.nanmin(re))}–{format_whole(np.nanmax(re))}.", "",
              "| NoA | K̂b | HM | f Hz | A cm | U cm/s | St | Re |", "| " + " | ".join(["---"] * 8) + " |"]
    for c, s in zip(cases, S):
        lines.append(f"| {c['case']['noa']} | {c['case']['stiffness']} | {c['case']['hm']} | "
                     f"{format_number(s['frequency_Hz'])} | {format_number(value_or_nan(s.get('fin_tip_excursion_m')) * 100)} | "
                     f"{format_number(s['speed_cm_s'])} | {format_number(value_or_nan(s.get('strouhal')))} | "
                     f"{format_whole(s.get('reynolds'))} |")
    return lines + [""]


def write_figures(out, cases, card=None) -> list:
    """Draw Figs. 4–7, the learning curves and the claims scorecard of ``cases`` into
    ``out/figures``; returns the names.  ``card``: the :func:`~mubot_jax.campaign.scorecard.scorecard`
    of ``cases`` when the caller has it."""
    out = Path(out)
    figdir = ensure_folder(out / "figures")
    written = []
    for name, draw in FIGURES.items():
        save_figure(draw(cases), figdir / name)
        written.append(name)
    fig = scorecard_figure(scorecard(cases) if card is None else card)
    save_figure(fig, figdir / "scorecard.png")
    written.append("scorecard.png")
    return written


#: Row colours of the scorecard figure, by verdict.
VERDICT_COLOURS = {"reproduced": "#9fd89f", "partly": "#f6d98b", "not": "#f2a0a0", "noise": "#b9d3f0", "n/a": "#d9d9d9"}


def scorecard_figure(card):
    """The claims scorecard (docs/scorecard.md) as a figure: one row per claim, coloured by its
    verdict, with the paper's statement above the measured one."""
    import textwrap

    from matplotlib.patches import Rectangle

    claims = list(card["claims"].items())
    fig, axs = new_figure(1, 1, (13, 0.85 * len(claims) + 0.8))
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
    speeds = np.array([value_or_nan(s["speed_cm_s"]) for s in S])
    lines = ["# Sweep summary", ""]
    if settings:
        lines += [f"Settings: NoA {settings.get('noa')}, stiffness {settings.get('stiffness')}, "
                  f"HM {settings.get('hm')}, {settings.get('repeats')} repeats × {settings.get('updates')} updates × "
                  f"{settings.get('rollouts')} rollouts (best {settings.get('elite')}), {settings.get('duration')} s swims, "
                  f"reward on the last {settings.get('window')} s; R = {settings.get('resistance')} Ω, "
                  f"e ≤ {settings.get('amplitude_max')} V, "
                  f"f ∈ [{settings.get('frequency_min')}, {settings.get('frequency_max')}] Hz; seed {settings.get('seed')}.", ""]
    refined = any(s.get("certified") is not None for s in S)
    lines += [("Speeds are those of the best repeat's optimum per case: its final EPHE mean gait refined to a certified "
               f"local optimum with the simulator's gradient (section {OPTIMA_HEADING[3:]!r}, with EPHE's own speeds)."
               if refined else "Speeds are those of the final EPHE mean gait of the best repeat per case."), "",
              "## Headline numbers", "", "| quantity | this sweep | paper |", "| --- | --- | --- |"]
    if np.any(np.isfinite(speeds)):
        fi, si = int(np.nanargmax(speeds)), int(np.nanargmin(speeds))
        for tag, i in (("fastest", fi), ("slowest", si)):
            c, p = cases[i], PAPER[tag]
            lines.append(f"| {tag} case | NoA {c['case']['noa']} {c['case']['hm']} {c['case']['stiffness']}: "
                         f"{format_number(S[i]['speed_cm_s'])} cm/s, {format_number(S[i]['speed_BL_s'])} BL/s | "
                         f"NoA {p['noa']} {p['hm']} {p['stiffness']}: {p['speed_cm_s']} cm/s, {p['speed_BL_s']} BL/s |")
        for tag in ("fastest", "slowest"):
            p = PAPER[tag]
            match = [i for i, c in enumerate(cases) if (c["case"]["noa"], c["case"]["hm"], c["case"]["stiffness"]) ==
                     (p["noa"], p["hm"], p["stiffness"])]
            if match:
                i = match[0]
                lines.append(f"| paper's {tag} case (NoA {p['noa']} {p['hm']} {p['stiffness']}) | "
                             f"{format_number(S[i]['speed_cm_s'])} cm/s, {format_number(S[i]['speed_BL_s'])} BL/s | "
                             f"{p['speed_cm_s']} cm/s, {p['speed_BL_s']} BL/s |")
    # the scorecard's C1 statistics: over the tail-ward waves only (a head-ward one, λ < 0, is no
    # body wavelength, and signed wavelengths average to nonsense)
    card = scorecard(cases) if card is None else card
    c1 = card["claims"]["C1"]["measured"]
    left_out = c1.get("n_head_ward", 0)
    note = f" ({left_out} head-ward wave{'s' * (left_out != 1)} left out)" if left_out else ""

    def mean_sd(mean, sd, unit=""):
        return "–" if mean is None else f"{format_number(mean)} ± {format_number(sd, 2)}{unit}"
    lines.append(f"| wavelength, mean ± sd over cases{note} | "
                 f"{mean_sd(c1['wavelength_cm_mean'], c1['wavelength_cm_sd'], ' cm')} | ≈ 12 cm |")
    lines.append(f"| waves per segment | {mean_sd(c1['waves_per_segment_mean'], c1['waves_per_segment_sd'])} | ≈ 0.25 |")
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
        lines.append(f"| {c['case']['noa']} | {c['case']['stiffness']} | {c['case']['hm']} | {format_number(s['speed_cm_s'])} | "
                     f"{format_number(s['speed_cm_s_mean'])} ± {format_number(s['speed_cm_s_std'], 2)} | {format_number(s['speed_BL_s'])} | "
                     f"{format_number(s['frequency_Hz'])} | {format_number(value_or_nan(s['wavelength_m']) * 100)} | {format_number(s['waves_per_segment'])} | "
                     f"{format_number(s['A_bar_over_l'])} | {format_number(s['U_over_lf'])} | "
                     + " | ".join(format_number(value_or_nan(th.get(m)) * 1e3) for m in MECHANISMS) + " |")
    lines += ["", "Figures: `figures/fig4_speed.png`, `fig5_wavelength.png`, `fig6_thrust_torque.png`, "
              "`fig7_drag_distribution.png`, `learning_curves.png`.", ""]
    lines += [SCORECARD_HEADING, "",
              "The paper's conclusions C1–C8, measured on this sweep and graded by the rules of "
              "docs/scorecard.md (also in `scorecard.json` and `figures/scorecard.png`).", ""]
    lines += markdown_table(card) + [""]
    lines += efficiency_markdown(cases)
    lines += swimming_numbers_markdown(cases)
    lines += optima_markdown(cases)
    lines += software_markdown(out)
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
