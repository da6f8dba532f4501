"""Per-case analyses of an optimised gait (paper Figs. 4–7), from a re-simulated swim.

:func:`analyze` runs :func:`~mubot_jax.physics.rollout.simulate` + :func:`~mubot_jax.physics.diagnostics.diagnose` for one model and
gait and returns plain-Python numbers (JSON-ready).  Definitions (docs/ephe.md §Analyses):

* window: the stored samples with t ≥ T − window (the reward window).
* swimming direction u: the circular mean of the head heading ψ over the window (as the reward).
* speed: COM displacement over the window projected on u, divided by the window length (m/s);
  the sweep reports the exact reward from :func:`~mubot_jax.physics.rollout.batch_rewards` beside it.
* wavelength (joint lags; Fig. 5's, docs/ephe.md §3): each joint angle φ_j(t) is fitted over the
  window by least squares with a + b·cos(2πft) + c·sin(2πft); its phase θ_j (cycles) is the lag of
  the fundamental.  The lag per joint Δ = mean of the consecutive differences of θ wrapped into
  (−½, ½] (actuated joints 1..NoA; the passive fin joint is added only when NoA = 1).  Waves per
  segment = Δ; wavelength = segment_length / Δ (positive for a tail-ward travelling wave).
* midline wavelength (a travelling-wave fit of the midline): the lateral displacement y_k(t) of
  each vertex of the chain's polyline (head tip, joints, fin tip; arc length s_k from the head
  tip), normal to u and relative to the centre of mass, is fitted by its fundamental at the gait
  frequency; the phases θ_k (cycles), unwrapped along s, are fitted by a line θ = θ_0 + s/λ
  (least squares weighted by the amplitudes, so a vertex that barely moves, whose phase is
  ill-defined, counts little); wavelength = λ = 1 / slope (positive for a tail-ward wave).
* Ā: √2 × the standard deviation (the amplitude of a sinusoid) of each link midpoint's lateral
  displacement (normal to u, relative to the centre of mass) over the window, averaged over links;
  reported as Ā/l.  U/(lf) = U / (segment_length · f) with U the paper's reward when it is given
  (``reward=``, as the sweep does), else the speed above.
* thrust by mechanism: world force on each link projected on u, averaged over the window (N);
  ``thrust_total`` sums over all links (body + fin); ``thrust_per_link`` keeps the links
  (0 head, 1..NoA−1 body, NoA peduncle, NoA+1 fin).
* tail torque by mechanism: torque about the fin joint (the fin link's anterior joint) from
  each fluid mechanism, plus the fin-joint spring torque; RMS over the window (means are ≈ 0).
* efficiency (docs/model.md §8, Eq. E1–E7), window means of the diagnostics, U = the speed above
  (the COM displacement of this very trajectory, so that energy and distance come from one swim):
  ``electrical_power_W`` P̄_el = ⟨Σ E_j i_j⟩, ``joule_power_W`` ⟨Σ i_j² R⟩, ``actuator_power_W``
  ⟨Σ T_j φ̇_j⟩ (P̄_el = P̄_J + P̄_act exactly, Eq. 1); ``energy_per_metre_J_m`` P̄_el/U and
  ``cost_of_transport`` P̄_el/(m g U) with m the rigid links' mass and g standard gravity — both
  NaN where U ≤ 0 or U is not finite (a swimmer that does not advance has no energy per metre);
  ``thrust_power_W`` = R̄·U with R̄ = −⟨Σ_links f_friction·u⟩ the mean skin-friction resistance,
  which the thrust of the other mechanisms balances in periodic swimming; ``mechanical_efficiency``
  thrust power / P̄_el (NaN when P̄_el ≤ 0); ``propulsive_efficiency`` thrust power / P̄_act (its
  hydrodynamic factor: η = (P̄_act/P̄_el)·η_prop; NaN when P̄_act ≤ 0).
* Strouhal and Reynolds numbers, the dimensionless pair by which real swimmers are compared:
  ``fin_tip_excursion_m`` A, the peak-to-peak lateral excursion of the caudal fin's tip about the
  swimming path over the window (its displacement normal to u, less the straight line fitted to
  the centre of mass's lateral coordinate, so the body's recoil counts and a slight misalignment
  of u does not); ``strouhal`` St = f·A/U and ``reynolds`` Re = U·L/ν with L the body length and ν
  :data:`~mubot_jax.defaults.WATER_KINEMATIC_VISCOSITY`, U the paper's reward when it is given,
  else the speed above (both NaN where U ≤ 0 or U is not finite).  Cruising fish, cetaceans and
  efficient robotic swimmers sit at St ≈ 0.2–0.4 (:data:`~mubot_jax.defaults.STROUHAL_BAND`).
"""

from __future__ import annotations

import math

import numpy as np

from ..defaults import STANDARD_GRAVITY, WATER_KINEMATIC_VISCOSITY
from ..physics.diagnostics import MECHANISMS, diagnose, link_geometry
from ..physics.gait import Gait
from ..physics.model import Model, link_constants
from ..physics.rollout import SimOptions, simulate


def window_mask(t, options: SimOptions) -> np.ndarray:
    """Samples in the half-open reward window [T − window, T).

    Means over the window are then left Riemann sums of the time average.  A closed window would
    count both ends: for a periodic signal sampled over whole periods that is one phase counted
    twice, a bias as large as the added-mass mean thrust itself.
    """
    t = np.asarray(t)
    eps = 1e-9 * max(1.0, options.duration)
    return (t >= options.duration - options.window - eps) & (t < options.duration - eps)


def fundamental_phase(t, x, frequency):
    """Least-squares fit x ≈ a + A cos(2π(f t − θ)); returns (A, θ in cycles ∈ [0, 1))."""
    t, x = np.asarray(t, float), np.asarray(x, float)
    w = 2 * math.pi * frequency * t
    basis = np.stack([np.ones_like(t), np.cos(w), np.sin(w)], axis=1)
    coef, *_ = np.linalg.lstsq(basis, x, rcond=None)
    b, c = coef[1], coef[2]
    amp = float(np.hypot(b, c))
    theta = float((math.atan2(c, b) / (2 * math.pi)) % 1.0)  # b cos + c sin = A cos(w − 2πθ)
    return amp, theta


def wave_lag(thetas) -> float:
    """Mean phase lag per joint (cycles) from fundamental phases, each difference wrapped to (−½, ½]."""
    thetas = np.asarray(thetas, float)
    if thetas.size < 2:
        return float("nan")
    d = np.diff(thetas)
    d = d - np.round(d)  # wrap into [−½, ½]
    return float(np.mean(d))


def midline_wave(t, points, com, direction, arc_length, frequency):
    """Travelling-wave fit of the midline: ``(wavelength, amplitudes, phases)``.

    ``points`` (T, K, 2): world positions of K points along the body at times ``t`` (T,), at arc
    lengths ``arc_length`` (K,) from the head; ``com`` (T, 2) the centre of mass; ``direction`` (2,)
    the unit swimming direction u.  Each point's lateral displacement (p − com)·n, n = ẑ × u, is
    fitted by a + A cos(2π(f t − θ)) (:func:`fundamental_phase`); θ_k unwrapped along s is fitted by
    θ = θ_0 + s/λ, weighted by A_k.  A wave y = A(s) cos(2π(f t − s/λ)) travelling tail-ward gives
    λ > 0.  Unwrapping takes the phase step between neighbouring points to be under half a cycle, so
    |λ| must exceed twice the largest point spacing (5.5 cm for segments, 6 cm at the fin).
    Returns λ (m; NaN when the fitted slope is 0 or undefined), A_k (m) and the unwrapped θ_k (cycles).
    """
    points, com = np.asarray(points, float), np.asarray(com, float)
    u = np.asarray(direction, float)
    n = np.array([-u[1], u[0]])
    arc = np.asarray(arc_length, float)
    lateral = (points - com[:, None, :]) @ n  # (T, K)
    fits = [fundamental_phase(t, lateral[:, k], frequency) for k in range(lateral.shape[1])]
    amps = np.array([a for a, _ in fits])
    phases = np.unwrap(2 * math.pi * np.array([th for _, th in fits])) / (2 * math.pi)
    wavelength = float("nan")
    if arc.size >= 2 and np.all(np.isfinite(phases)) and np.any(amps > 0):
        slope = np.polyfit(arc, phases, 1, w=amps)[0]  # cycles per metre of arc length
        if np.isfinite(slope) and slope != 0:
            wavelength = float(1.0 / slope)
    return wavelength, amps, phases


def analyze(model: Model, gait: Gait, options: SimOptions, reward: float | None = None) -> dict:
    """Re-simulate ``gait`` on ``model`` and return the per-case numbers (see module doc).

    ``reward``: the paper's reward of this gait (m/s) when the caller has it; U/(lf) uses it."""
    traj = simulate(model, gait, options=options)
    diag = diagnose(model, gait, traj)
    t = np.asarray(traj.t)
    q = np.asarray(traj.q)
    win = window_mask(t, options)
    noa = model.noa
    seg = float(model.segment_length)
    freq = float(np.asarray(gait.frequency))
    if not np.all(np.isfinite(q)):
        return {"diverged": True}

    psi = q[win, 2]
    hc, hs = np.mean(np.cos(psi)), np.mean(np.sin(psi))
    nrm = math.hypot(hc, hs) or 1.0
    u = np.array([hc, hs]) / nrm
    n = np.array([-u[1], u[0]])
    com = np.asarray(traj.com)
    tw = t[win]
    # speed from the displacement over the closed window [T − window, T], as the reward
    ends = np.flatnonzero(t >= options.duration - options.window - 1e-9 * max(1.0, options.duration))
    span = t[ends[-1]] - t[ends[0]] if ends.size > 1 else float("nan")
    speed = float(np.dot(com[ends[-1]] - com[ends[0]], u) / span) if ends.size > 1 else float("nan")

    # wavelength from joint-angle phase lags
    joints = list(range(noa)) if noa >= 2 else list(range(noa + 1))
    fits = [fundamental_phase(tw, q[win, 3 + j], freq) for j in range(noa + 1)]
    lag = wave_lag([fits[j][1] for j in joints])
    wavelength = seg / lag if lag and np.isfinite(lag) and lag != 0 else float("nan")

    # lateral amplitude of the link midpoints relative to the COM
    pts = np.asarray(link_geometry(model, traj))[win]  # (Tw, NoA+3, 2)
    arc = np.concatenate([[0.0], np.cumsum([float(x) for x in link_constants(model).length])])
    wavelength_midline, mid_amp, mid_phase = midline_wave(tw, pts, com[win], u, arc, freq)
    mids = 0.5 * (pts[:, 1:] + pts[:, :-1])
    lateral = (mids - com[win][:, None, :]) @ n
    amp_links = math.sqrt(2.0) * np.std(lateral, axis=0)
    a_bar = float(np.mean(amp_links))

    thrust_per_link, thrust_total = {}, {}
    for mech in MECHANISMS:
        fw = np.asarray(diag.force_world[mech])[win]  # (Tw, n_links, 2)
        per = np.mean(fw @ u, axis=0)
        thrust_per_link[mech] = per.tolist()
        thrust_total[mech] = float(per.sum())

    fin = noa + 1

    def rms(x):
        return float(np.sqrt(np.mean(np.square(x))))

    tail_torque = {mech: rms(np.asarray(diag.wrench[mech])[win, fin, 0]) for mech in MECHANISMS}
    tail_torque["spring"] = rms(np.asarray(diag.joint_spring)[win, noa])
    mass = float(sum(float(x) for x in link_constants(model).mass))
    efficiency = efficiency_metrics(diag, win, speed, thrust_total["friction"], mass)
    # the fin tip's lateral excursion about the swimming path (the last polyline vertex is the tip)
    if tw.size >= 2:
        path = np.polyval(np.polyfit(tw, com[win] @ n, 1), tw)
        excursion = float(np.ptp(pts[:, -1] @ n - path))
    else:  # a window of one stored sample has no excursion
        excursion = float("nan")
    dimensionless = swimming_numbers(speed if reward is None else reward, freq, excursion, float(model.body_length))

    return {
        "diverged": False,
        "speed_sim_m_s": speed,
        "heading_window_rad": float(math.atan2(u[1], u[0])),
        "joint_amplitude_rad": [f[0] for f in fits],
        "joint_phase_cycles": [f[1] for f in fits],
        "wave_joints": [j + 1 for j in joints],
        "waves_per_segment": lag,
        "wavelength_m": wavelength,
        "wavelength_midline_m": wavelength_midline,
        "midline_arc_length_m": arc.tolist(),
        "midline_amplitude_m": mid_amp.tolist(),
        "midline_phase_cycles": mid_phase.tolist(),
        "link_lateral_amplitude_m": amp_links.tolist(),
        "A_bar_over_l": a_bar / seg,
        "U_over_lf": (speed if reward is None else reward) / (seg * freq),
        "thrust_total_N": thrust_total,
        "thrust_per_link_N": thrust_per_link,
        "drag_thrust_per_link_N": thrust_per_link["drag"],
        "tail_torque_rms_Nm": tail_torque,
        **efficiency,
        "fin_tip_excursion_m": excursion,
        **dimensionless,
    }


def swimming_numbers(speed: float, frequency: float, excursion: float, body_length: float,
                     viscosity: float = WATER_KINEMATIC_VISCOSITY) -> dict:
    """``{"strouhal": f·A/U, "reynolds": U·L/ν}`` (module doc) from U (m/s), f (Hz), the fin tip's
    peak-to-peak excursion A (m), the body length L (m) and ν (m²/s); NaN where U ≤ 0 or U is not
    finite (a swimmer that does not advance has neither)."""
    if not (math.isfinite(speed) and speed > 0):
        return {"strouhal": float("nan"), "reynolds": float("nan")}
    return {"strouhal": float(frequency * excursion / speed), "reynolds": float(speed * body_length / viscosity)}


def efficiency_metrics(diag, win, speed: float, friction_thrust: float, mass: float,
                       gravity: float = STANDARD_GRAVITY) -> dict:
    """The efficiency numbers of :func:`analyze` (module doc; docs/model.md §8, Eq. E1–E7).

    ``diag``: the swim's :class:`~mubot_jax.physics.diagnostics.Diagnostics` (T samples); ``win``:
    (T,) bool mask of the reward window; ``speed``: U, m/s; ``friction_thrust``: the window mean of
    the friction force projected on the swimming direction, summed over links, N (negative: it
    resists); ``mass``: the swimmer's mass m, kg; ``gravity``: g, m/s².  Returns plain floats (NaN
    where undefined, see the module doc)."""
    p_el = float(np.mean(np.asarray(diag.electrical_power)[win]))  # Eq. E2
    p_joule = float(np.mean(np.asarray(diag.joule_power)[win]))
    p_act = float(np.mean(np.asarray(diag.actuator_power)[win]))
    advancing = math.isfinite(speed) and speed > 0
    thrust_power = -friction_thrust * speed  # Eq. E6: the resistance R̄ times U
    return {
        "electrical_power_W": p_el,
        "joule_power_W": p_joule,
        "actuator_power_W": p_act,
        "energy_per_metre_J_m": p_el / speed if advancing else float("nan"),  # Eq. E4
        "cost_of_transport": p_el / (mass * gravity * speed) if advancing else float("nan"),  # Eq. E5
        "thrust_power_W": float(thrust_power),
        "mechanical_efficiency": float(thrust_power / p_el) if p_el > 0 else float("nan"),  # Eq. E7
        # the hydrodynamic factor of Eq. E7 alone (thrust power per mechanical power delivered)
        "propulsive_efficiency": float(thrust_power / p_act) if p_act > 0 else float("nan"),
    }
