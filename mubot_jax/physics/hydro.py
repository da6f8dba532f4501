"""Hydrodynamic forces on one link, in the link frame at its anterior point (docs/model.md §3).

Link frame: e (unit, along the link toward the tail), n = ẑ × e (lateral), origin p at the
anterior joint.  A link's spatial velocity is V = (ω, u, v): angular rate, and the velocity of p
along e and n.  The lateral velocity of the body slice at distance s ∈ [0, L] is w(s) = v + s ω.
Wrenches are (τ_p, f_e, f_n): torque about p (about ẑ) and force components along e, n.

* Added mass (C_a, Eq. 5–6): not here.  The fluid momentum ∫ m̄ w n ds of the added-mass volume is
  carried as an added inertia in :func:`mubot_jax.physics.model.link_constants` and its velocity-product
  (Kirchhoff) terms appear in the bias force of :mod:`mubot_jax.physics.dynamics`, so the acceleration
  terms of Eq. 5 are implicit in the solve — never lagged.  :func:`added_mass_wrench` rebuilds the
  wrench for diagnostics.
* Boundary pressure (C_p, Eq. 5): along e only, through the axis, hence no torque about p; on the
  AMV planes that ``Model.pressure_planes`` selects (docs/model.md §3.2.1).
* Friction (C_f, Eq. 7): along e.
* Drag (C_d, Eq. 7): along n, integrated over s by 4-point Gauss–Legendre quadrature (the default,
  ``Model.n_quad = 4``) or exactly (``n_quad = 0``); on optimised gaits the two rewards differ by at
  most 5e-4 relative (docs/convergence.md) and the exact form is 1.8x slower on XLA:CPU.

All functions are written for scalars (one link of one swimmer) and broadcast.
"""

from __future__ import annotations

import jax.numpy as jnp


def pressure_force(coef, length, omega, v, anterior=1.0, posterior=1.0):
    """Boundary pressure force along e, Eq. 5 first row's C_p term, on the planes that carry it.

    f_e = C_p · ½ m̄ (a·w(0)² − b·w(L)²),  ``coef`` = ½ C_p m̄ (kg/m),   (Eq. 5)

    with a = ``anterior`` and b = ``posterior`` the weights of the link's two AMV planes (static
    numbers, 0 or 1: ``Model.pressure_planes``, docs/model.md §3.2.1; a zero weight drops the term
    from the graph).  a = b = 1 is Eq. 5 as written.

    With e pointing to the tail, the posterior plane's term −½C_p m̄ w(L)² is a forward (head-ward)
    thrust and the anterior plane's +½C_p m̄ w(0)² a drag.  On the caudal fin's trailing edge the
    posterior term is Lighthill's end term, the thrust the paper finds dominant in HM-3/HM-4
    (Sec. III-B).
    """
    if anterior == 0 and posterior == 0:
        return 0.0  # neither plane of this link carries pressure
    w_l = v + length * omega
    return coef * (_weighted(anterior, v * v) - _weighted(posterior, w_l * w_l))


def _weighted(weight, x):
    """weight · x for a static weight; 0 and 1 are exact without a multiply."""
    if weight == 0:
        return 0.0
    return x if weight == 1 else weight * x


def friction_force(coef, u):
    """Longitudinal skin friction, Eq. 7 first row: f_e = −½ ρ_f C_f P L |u| u  (``coef`` = ½ρC_fPL)."""
    return -coef * jnp.abs(u) * u


def drag_wrench(coef, quad_s, quad_w, omega, v):
    """Lateral drag, Eq. 7 second and sixth rows, by Gauss–Legendre quadrature on s ∈ [0, L].

    f_n = −½ ρ_f C_d h ∫ |w| w ds,   τ_p = −½ ρ_f C_d h ∫ |w| w s ds,   w(s) = v + s ω.
    ``coef`` = ½ ρ_f C_d h; ``quad_s``, ``quad_w`` are tuples of nodes and weights (m).
    Returns (τ_p, f_n).
    """
    force = 0.0
    torque = 0.0
    for s, weight in zip(quad_s, quad_w):
        w = v + s * omega
        g = weight * jnp.abs(w) * w
        force = force + g
        torque = torque + s * g
    return -coef * torque, -coef * force


def drag_wrench_exact(coef, length, omega, v):
    """Drag of Eq. 7 integrated exactly (``Model.n_quad = 0``; the default is quadrature).  Returns (τ_p, f_n).

    w(s) = v + sω is linear, so |w|w is a signed square on each side of its zero:
      * w keeps its sign on the link (v·w(L) ≥ 0): |w|w = sgn(v) w², a polynomial —
        ∫|w|w ds = sgn(v)(v²L + vωL² + ω²L³/3),  ∫|w|w s ds = sgn(v)(v²L²/2 + 2vωL³/3 + ω²L⁴/4);
      * w crosses zero (then |ωL| ≥ |v|, so dividing by ω is safe):
        ∫|w|w ds = (|w_L|³ − |w_0|³)/(3ω),  ∫|w|w s ds = [(w_L³|w_L| − w_0³|w_0|)/4 − v(|w_L|³ − |w_0|³)/3]/ω².
    Both branches are finite everywhere (the unused one sees ω = 1), so gradients are too.
    """
    w0, wl = v, v + length * omega
    crossing = w0 * wl < 0
    sign = jnp.sign(v + 0.5 * length * omega)  # sign of w on the link when it does not cross
    f_poly = sign * (v * v * length + v * omega * length**2 + omega * omega * length**3 / 3.0)
    t_poly = sign * (v * v * length**2 / 2.0 + 2.0 * v * omega * length**3 / 3.0 + omega * omega * length**4 / 4.0)
    om = jnp.where(crossing, omega, 1.0)
    c0, cl = jnp.abs(w0) ** 3, jnp.abs(wl) ** 3
    f_cross = (cl - c0) / (3.0 * om)
    t_cross = ((wl * cl - w0 * c0) / 4.0 - v * (cl - c0) / 3.0) / (om * om)
    return -coef * jnp.where(crossing, t_cross, t_poly), -coef * jnp.where(crossing, f_cross, f_poly)


def drag(coef, length, quad_s, quad_w, omega, v):
    """Drag wrench (τ_p, f_n) of one link: exact if ``quad_s`` is empty, else Gauss–Legendre."""
    if len(quad_s) == 0:
        return drag_wrench_exact(coef, length, omega, v)
    return drag_wrench(coef, quad_s, quad_w, omega, v)


def added_mass_wrench(added_w, added_wy, added_y, omega, u, v, alpha, a_n):
    """Reactive added-mass wrench on a link (diagnostics): −(M_a A + V ×* M_a V).

    M_a = m̄ [[L³/3, 0, L²/2], [0, 0, 0], [L²/2, 0, L]] in (ω, e, n) at p; A = (α, a_e, a_n) is the
    link's spatial acceleration in its frame (a_e does not enter: M_a has no longitudinal entry).  Evaluated, this is the C_p = 0 part of Eq. 5 derived
    from the rate of change of the added-mass volume's momentum and angular momentum about p:
      f_e = +m̄(L v ω + ½ L² ω²),  f_n = −m̄(L v̇ + ½ L² ω̇),
      τ_p = −m̄(½ L² v̇ + ⅓ L³ ω̇) − u m̄ (L v + ½ L² ω).
    Returns (τ_p, f_e, f_n).
    """
    h_n = added_wy * omega + added_y * v
    # V ×* h for h = (h_w, 0, h_n):  (u h_n, −ω h_n, 0)
    tau = -(added_w * alpha + added_wy * a_n + u * h_n)
    f_e = omega * h_n
    f_n = -(added_wy * alpha + added_y * a_n)
    return tau, f_e, f_n
