"""Controlled experiments behind the paper's claims that the default model does not reproduce.

Each experiment changes one thing and holds everything else — the model, the fitted voltage cap,
the EPHE protocol and its random numbers (a case's PRNG stream depends only on the seed, NoA,
the case and the repeat, so a changed sweep meets the same draws as the default one) — and
reads the claim it is about with the scorecard's own rule (:mod:`mubot_jax.campaign.scorecard`):

- **Sweep experiments** (:data:`SWEEP_EXPERIMENTS`): the 36-case sweep at the default model's fitted
  cap with one model field changed (the fin spring of Eq. 12 for C8/C6, the drag coefficient of
  Eq. 7 for C6/C5/C4), scored as a whole and compared claim by claim with the default sweep.
- **The slowest case's cap** (:func:`slowest_case_cap`): the paper's slowest case (NoA 2 / HM-2 / H)
  has no boundary pressure (C_p = 0), so where Eq. 5 acts cannot move it; its speed is a function
  of the voltage cap alone.  The experiment finds the cap at which it would swim at the paper's
  4.32 cm/s and compares it with the cap the fastest case needs: one cap cannot give both speeds
  when the two differ, whatever is fitted.
- **Added-mass thrust against the window** (:func:`added_mass_window`): with C_p = 0 the reactive
  (added-mass) force on the chain is minus the rate of change of the fluid's Kirchhoff impulse, so
  its mean over a window of length T is −ΔI/T: bounded, and → 0 as 1/T for a periodic swim.  The
  experiment re-simulates the default sweep's best HM-2 gaits for long swims and measures the mean
  added-mass thrust over windows of 2…16 s beside −ΔI/T.  A "secondary" added-mass thrust (C4)
  cannot come from a conservative reactive term.

:func:`run_experiments` runs them all into one folder (each sweep an ordinary resumable sweep
folder) and returns a JSON-ready dict; :func:`markdown` is the section of docs/reproduction.md.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np

from ..physics.diagnostics import diagnose
from ..physics.gait import gait_from_dict
from ..physics.rollout import SimOptions, simulate
from .calibration import fit_cap_bracketing
from ..study.cases import PAPER, case_label, case_name
from .report import load_cases, write_report
from ..presentation.style import format_number
from ..study.sweep import SweepSettings, run_sweep, settings_case_model
from .variants import EXPERIMENT_KEYS, SWEEP_EXPERIMENTS

#: key (its folder) -> (label, SweepSettings changes, the claims it is about)
# SWEEP_EXPERIMENTS, EXPERIMENT_KEYS: mubot_jax.campaign.variants (data, importable without JAX)
#: the windows of the added-mass experiment, s, each starting after the transient of the paper's swim
AM_WINDOWS_S = (2.0, 4.0, 8.0, 16.0)
AM_TRANSIENT_S = 4.0  # the paper's reward window starts 4 s into the swim


def _time_mean(y, t) -> float:
    """Trapezoidal mean of samples ``y`` over times ``t``."""
    return float(np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(t)) / (t[-1] - t[0]))


def run_sweep_experiment(base: SweepSettings, changes: dict, out, *, progress: bool = True) -> dict:
    """The 36-case sweep of ``base`` (the default model at its fitted cap) with ``changes``, reported
    and scored."""
    s = dataclasses.replace(base, **changes)
    run_sweep(s, out, progress=progress)
    card = write_report(out)["scorecard"]  # the report scores the cases it draws
    cases = load_cases(out)
    return {"folder": str(out), "changes": changes, "scorecard": card,
            "speeds_cm_s": {c["case"]["name"]: c["summary"]["speed_cm_s"] for c in cases}}


def slowest_case_cap(base: SweepSettings, out, *, fitted_cap: float, progress: bool = True) -> dict:
    """The cap at which the paper's slowest case swims at the paper's speed (bracketing fit, as the
    fastest case's), beside the cap fitted on the fastest case."""
    p = PAPER["slowest"]
    case = (p["noa"], p["stiffness"], p["hm"])
    fit = fit_cap_bracketing(base, out, start=fitted_cap, target_cm_s=p["speed_cm_s"], case=case,
                             progress=progress)
    return {"case": case_name(*case), "paper_cm_s": p["speed_cm_s"], "fitted_cap_V": fitted_cap, **fit}


def added_mass_window(base: SweepSettings, sweep_folder, *, hm: str = "HM-2", windows=AM_WINDOWS_S,
                      transient: float = AM_TRANSIENT_S) -> dict:
    """Mean added-mass thrust of the default sweep's best ``hm`` gaits over windows of growing length,
    as a fraction of the friction it would balance, and −ΔI/T (the fluid impulse's change over the
    window, along the swimming direction) beside it.

    Windows start at ``transient`` (the paper's reward window starts 4 s in); one swim of
    ``transient + max(windows)`` per case, every step stored."""
    rows = []
    long = max(windows)
    for c in load_cases(sweep_folder):
        if c["case"]["hm"] != hm or not c["summary"].get("speed_cm_s"):
            continue
        noa, stiffness = c["case"]["noa"], c["case"]["stiffness"]
        rep = c["repeats"][c["summary"]["best_repeat"]]
        gait = gait_from_dict(rep["best_gait"])
        model = settings_case_model(base, noa, stiffness, hm)
        opts = SimOptions(dt=base.protocol.dt, duration=transient + long, window=long, save_every=1)
        traj = simulate(model, gait, options=opts)
        diag = diagnose(model, gait, traj)
        t = np.asarray(traj.t)
        psi = np.asarray(traj.q)[:, 2]
        am = np.asarray(diag.force_world["added_mass"]).sum(axis=1)  # (T, 2) on the whole chain
        fr = np.asarray(diag.force_world["friction"]).sum(axis=1)
        imp = np.asarray(diag.impulse_fluid)  # (T, 2)
        row = {"case": c["case"]["name"], "frequency_Hz": rep["best_gait"]["frequency_Hz"], "windows": []}
        for w in windows:
            sel = (t >= transient - 1e-9) & (t <= transient + w + 1e-9)
            cs, sn = np.mean(np.cos(psi[sel])), np.mean(np.sin(psi[sel]))
            u = np.array([cs, sn]) / (math.hypot(cs, sn) or 1.0)
            ts = t[sel]
            span = ts[-1] - ts[0]
            mean_am = _time_mean(am[sel] @ u, ts)
            mean_fr = _time_mean(fr[sel] @ u, ts)
            d_imp = float((imp[sel][-1] - imp[sel][0]) @ u)
            row["windows"].append({"window_s": w, "cycles": w * rep["best_gait"]["frequency_Hz"],
                                   "added_mass_thrust_N": mean_am, "minus_dI_over_T_N": -d_imp / span,
                                   "friction_N": mean_fr,
                                   "am_over_friction": abs(mean_am / mean_fr) if mean_fr else None})
        rows.append(row)
    return {"hm": hm, "transient_s": transient, "windows_s": list(windows), "cases": rows}


def run_experiments(default_settings: SweepSettings, default_folder, out, *, progress: bool = True,
                    only=None) -> dict:
    """Every experiment (or those named in ``only``: keys of :data:`SWEEP_EXPERIMENTS`,
    ``"slowest_cap"``, ``"added_mass_window"``) under the default model's settings (its fitted cap
    included) into ``out``; ``default_folder`` is the default model's finished 36-case sweep."""
    out = Path(out)
    res = {}
    for key, (label, changes, claims) in SWEEP_EXPERIMENTS.items():
        if only is None or key in only:
            res[key] = {"label": label, "claims": list(claims),
                        **run_sweep_experiment(default_settings, changes, out / key, progress=progress)}
    if only is None or "slowest_cap" in only:
        res["slowest_cap"] = slowest_case_cap(default_settings, out / "slowest_cap",
                                              fitted_cap=default_settings.protocol.amplitude_max, progress=progress)
    if only is None or "added_mass_window" in only:
        res["added_mass_window"] = added_mass_window(default_settings, default_folder)
    return res




def markdown(res: dict, default_card: dict | None) -> list:
    """Lines of the experiments' section (docs/reproduction.md)."""
    lines = []
    for key, (label, _, claims) in SWEEP_EXPERIMENTS.items():
        r = res.get(key)
        if not r:
            continue
        lines += [f"### {label}", "",
                  "The 36-case sweep at the default model's fitted cap with only this changed (same seed, "
                  f"so the same random draws; folder `experiments/{key}`).", "",
                  "| claim | default model | this change |", "| --- | --- | --- |"]
        for cid in claims:
            before = default_card["claims"][cid] if default_card else None
            after = r["scorecard"]["claims"][cid]
            lines.append(f"| {cid} | " + (f"**{before['verdict']}**: {before['this_sweep']}" if before else "–")
                         + f" | **{after['verdict']}**: {after['this_sweep']} |")
        lines.append(f"| all | {default_card['line'] if default_card else '–'} | {r['scorecard']['line']} |")
        lines.append("")
    sc = res.get("slowest_cap")
    if sc:
        trials = ", ".join(f"{t['amplitude_max_V']:g} V → {format_number(t['speed_cm_s'])}" for t in sc["trials"])
        lines += ["### The cap the paper's slowest case needs", "",
                  f"{case_label(sc['case'])} (C_p = 0: no boundary pressure, so the pressure placement cannot move "
                  f"it) at the paper's {sc['paper_cm_s']:g} cm/s needs e_max = **{format_number(sc['amplitude_max_V'])} V** "
                  f"(trials: {trials}); the fastest case fixes it at {format_number(sc['fitted_cap_V'])} V.", ""]
    aw = res.get("added_mass_window")
    if aw and aw["cases"]:
        ws = aw["windows_s"]
        lines += [f"### Mean added-mass thrust against the window ({aw['hm']}, best gaits of the default sweep)", "",
                  f"Windows start {aw['transient_s']:g} s into the swim. |mean added-mass thrust| / |mean friction| "
                  "per window, and in brackets the mean added-mass thrust against −ΔI/T (fluid impulse along the "
                  "swimming direction), mN:", "",
                  "| case | " + " | ".join(f"{w:g} s" for w in ws) + " |", "| --- |" + " --- |" * len(ws)]
        for row in aw["cases"]:
            cells = [f"{100 * (w['am_over_friction'] or 0):.2f}% ({1e3 * w['added_mass_thrust_N']:+.3f} vs "
                     f"{1e3 * w['minus_dI_over_T_N']:+.3f})" for w in row["windows"]]
            lines.append(f"| {case_label(row['case'])} | " + " | ".join(cells) + " |")
        lines.append("")
    return lines


__all__ = ["AM_WINDOWS_S", "EXPERIMENT_KEYS", "SWEEP_EXPERIMENTS", "added_mass_window", "markdown",
           "run_experiments", "run_sweep_experiment", "slowest_case_cap"]
