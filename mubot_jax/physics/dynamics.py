"""Reduced-coordinate dynamics of the μBot chain: an O(n) articulated-body algorithm (ABA).

Coordinates (docs/model.md §1–2): q = (x, y, ψ, φ_1 … φ_{NoA+1}),  q̇ = (ẋ, ẏ, ψ̇, φ̇_1 …).
(x, y) is the head's anterior tip in the world, ψ the swimming direction (the head's tail-ward
axis e_0 = −(cos ψ, sin ψ)), φ_j the angle of joint j (link j relative to link j−1, CCW +).

Everything is written for ONE swimmer as straight-line scalar code over an unrolled Python loop on
links: no stacked small arrays, no einsums, no scatters in the hot step.  Batching is ``jax.vmap``
outside (the rollout module); under vmap each scalar becomes a batch-length vector, which is what
keeps XLA:CPU's kernel count per step low.

Planar spatial algebra, in each link's frame at its anterior point p:
  motion  V = (ω, u, v)       force  F = (τ, f_e, f_n)
  link inertia (rigid + Lighthill added mass, Eq. 5–6)  I = [[I_ω, 0, I_ωy], [0, m_x, 0], [I_ωy, 0, m_y]]
  equation of motion of a free link                   F = I A + V ×* (I V)   (Kirchhoff)
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp

from ..xla import materialize
from . import hydro
from .gait import Gait, voltage_coefficients
from .model import LinkConstants, Model, joint_stiffnesses, link_constants


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class StepParams:
    """Everything the hot step needs, precomputed once per rollout (tuples of scalars).

    links: per-link constants (NoA+2 of each).
    stiffness: K_b^j, j = 1..NoA+1 (Eq. 11–12), N·m/rad.
    emf_damping: k_T k_EMF / R, N·m·s/rad (Eq. 1 back-EMF term, same for every actuator).
    torque_sin, torque_cos: (k_T/R)·a_j and (k_T/R)·b_j, N·m, so the actuator torque at zero joint
      rate is torque_sin_j sin(2πft) + torque_cos_j cos(2πft) (Eq. 1 with Eq. 14).
    omega_drive: 2πf, rad/s.
    """

    links: LinkConstants
    stiffness: tuple
    emf_damping: Any
    torque_sin: tuple
    torque_cos: tuple
    omega_drive: Any


def step_params(model: Model, gait: Gait) -> StepParams:
    """Precompute :class:`StepParams` from a model and a gait (traceable)."""
    if gait.noa != model.noa:
        raise ValueError(f"gait has {gait.noa} actuators but the model has NoA={model.noa}")
    a, b = voltage_coefficients(gait)
    gain = model.torque_constant / model.resistance  # Eq. 1: T = k_T (E − k_EMF φ̇)/R
    return StepParams(
        links=link_constants(model),
        stiffness=joint_stiffnesses(model),
        emf_damping=gain * model.back_emf_constant,
        torque_sin=tuple(gain * x for x in a),
        torque_cos=tuple(gain * x for x in b),
        omega_drive=2.0 * jnp.pi * jnp.asarray(gait.frequency),
    )


def drive_phase_trig(params: StepParams, t):
    """(sin 2πft, cos 2πft) of the drive (Eq. 14)."""
    return jnp.sin(params.omega_drive * t), jnp.cos(params.omega_drive * t)


def joint_torques(params: StepParams, t, phi, phid, drive=None):
    """Generalised joint forces τ_j = spring (Eq. 11–12) + actuator (Eq. 1, 14), j = 1..NoA+1.

    ``drive``: :func:`drive_phase_trig` of ``t`` if already computed.
    Returns (total, spring, actuator) tuples; the fin joint has no actuator.
    """
    st, ct = drive_phase_trig(params, t) if drive is None else drive
    spring = tuple(-k * p for k, p in zip(params.stiffness, phi))
    act = tuple(
        a * st + b * ct - params.emf_damping * rate
        for a, b, rate in zip(params.torque_sin, params.torque_cos, phid)
    )
    total = tuple(s + a for s, a in zip(spring, act)) + spring[len(act):]
    return total, spring, act


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class LinkKinematics:
    """Per-link velocities in link frames and per-joint transforms (tuples)."""

    omega: tuple  # ω_i, rad/s
    u: tuple  # velocity of p_i along e_i, m/s
    v: tuple  # velocity of p_i along n_i, m/s
    cos: tuple  # cos φ_j, j = 1..n−1
    sin: tuple  # sin φ_j


def joint_trig(phi):
    """(cos φ_j …), (sin φ_j …) of the joint angles."""
    return tuple(jnp.cos(p) for p in phi), tuple(jnp.sin(p) for p in phi)


def link_velocities(links: LinkConstants, qd_base_body, phi, phid, trig=None) -> LinkKinematics:
    """Outward pass: V_i from the head's body-frame velocity and joint rates.

    ``trig``: :func:`joint_trig` of ``phi`` if already computed."""
    w, u, v = qd_base_body
    om, us, vs, cs, ss = [w], [u], [v], [], []
    cos_phi, sin_phi = joint_trig(phi) if trig is None else trig
    for j in range(len(phi)):
        c, s = cos_phi[j], sin_phi[j]
        length = links.length[j]
        vy = v + w * length  # velocity of the joint point, parent frame
        u, v = c * u + s * vy, -s * u + c * vy  # rotate into the child frame
        w = w + phid[j]
        om.append(w), us.append(u), vs.append(v), cs.append(c), ss.append(s)
    return LinkKinematics(tuple(om), tuple(us), tuple(vs), tuple(cs), tuple(ss))


def fluid_wrenches(links: LinkConstants, kin: LinkKinematics):
    """Pressure (Eq. 5, C_p), friction and drag (Eq. 7) wrenches per link, each (τ, f_e, f_n).

    The pressure acts on the AMV planes ``Model.pressure_planes`` selects (static weights in
    ``links``); a link with neither plane gets an exact zero."""
    pressure, friction, drag = [], [], []
    for i in range(len(kin.omega)):
        w, u, v = kin.omega[i], kin.u[i], kin.v[i]
        f_p = hydro.pressure_force(links.pressure[i], links.length[i], w, v,  # Eq. 5, on the selected planes
                                   links.pressure_anterior[i], links.pressure_posterior[i])
        f_f = hydro.friction_force(links.friction[i], u)
        t_d, f_d = hydro.drag(links.drag[i], links.length[i], links.quad_s[i], links.quad_w[i], w, v)
        pressure.append((0.0, f_p, 0.0))
        friction.append((0.0, f_f, 0.0))
        drag.append((t_d, 0.0, f_d))
    return pressure, friction, drag


def base_body_velocity(psi, xd, yd, psid, trig=None):
    """Head spatial velocity (ω, u, v) in the head frame from world rates (docs/model.md §2).

    ``trig``: (cos ψ, sin ψ) if already computed."""
    c, s = (jnp.cos(psi), jnp.sin(psi)) if trig is None else trig
    # e_0 = (−cos ψ, −sin ψ),  n_0 = ẑ × e_0 = (sin ψ, −cos ψ)
    return (psid, -c * xd - s * yd, s * xd - c * yd), (c, s)


def articulated_body(links: LinkConstants, kin: LinkKinematics, tau, f_ext):
    """Featherstone's ABA for a floating planar chain with a revolute joint between links.

    Args:
      links: per-link constants.
      kin: link velocities and joint transforms from :func:`link_velocities`.
      tau: generalised forces of joints 1..n−1 (tuple of scalars).
      f_ext: external (non-inertial) wrench on each link, tuples (τ, f_e, f_n) in link frames.
    Returns:
      (α_0, a_e0, a_n0): the head's spatial acceleration in its frame, and (φ̈_1 … φ̈_{n−1}).
      Also the per-link spatial accelerations (tuple of (α, a_e, a_n)) for diagnostics.
    """
    n = len(kin.omega)
    L = links.length
    # Pass 1: bias forces p_i = V ×* (I V) − f_ext, velocity-product accelerations c_i.
    ia, pa, cc = [], [], [None]
    for i in range(n):
        w, u, v = kin.omega[i], kin.u[i], kin.v[i]
        iw, iwy, mx, my = links.inertia_w[i], links.inertia_wy[i], links.mass_x[i], links.mass_y[i]
        hx, hy = mx * u, iwy * w + my * v  # I V = (h_w, h_x, h_y); V ×* (I V) needs no h_w
        fe = f_ext[i]
        pa.append([-v * hx + u * hy - fe[0], -w * hy - fe[1], w * hx - fe[2]])
        ia.append([iw, 0.0, iwy, mx, 0.0, my])  # a00 a01 a02 a11 a12 a22 (symmetric)
        if i > 0:
            phid = kin.omega[i] - kin.omega[i - 1]
            cc.append((phid * v, -phid * u))  # c_i = V_i × S φ̇ = (0, φ̇ v, −φ̇ u)
    # Pass 2: articulated inertias, inward.
    joint = [None] * n
    for i in range(n - 1, 0, -1):
        a00, a01, a02, a11, a12, a22 = ia[i]
        p0, p1, p2 = pa[i]
        inv_d = 1.0 / a00
        uu = tau[i - 1] - p0
        k = uu * inv_d
        b11 = a11 - a01 * a01 * inv_d
        b12 = a12 - a01 * a02 * inv_d
        b22 = a22 - a02 * a02 * inv_d
        c1, c2 = cc[i]
        q0 = p0 + uu
        q1 = p1 + b11 * c1 + b12 * c2 + a01 * k
        q2 = p2 + b12 * c1 + b22 * c2 + a02 * k
        c, s, ln = kin.cos[i - 1], kin.sin[i - 1], L[i - 1]
        r1 = c * q1 - s * q2
        r2 = s * q1 + c * q2
        cs = c * s
        c2s2 = c * c - s * s
        bb11 = b11 * c * c - 2.0 * b12 * cs + b22 * s * s
        bb12 = (b11 - b22) * cs + b12 * c2s2
        bb22 = b11 * s * s + 2.0 * b12 * cs + b22 * c * c
        par = ia[i - 1]
        ia[i - 1] = [
            par[0] + ln * ln * bb22,
            par[1] + ln * bb12,
            par[2] + ln * bb22,
            par[3] + bb11,
            par[4] + bb12,
            par[5] + bb22,
        ]
        pp = pa[i - 1]
        pa[i - 1] = [pp[0] + q0 + ln * r2, pp[1] + r1, pp[2] + r2]
        joint[i] = (inv_d, uu, a00, a01, a02)
        # Store each articulated inertia and bias once (see mubot_jax.xla.materialize): without this XLA:CPU
        # re-derives the whole inward pass inside every kernel that reads it.
        ia[i - 1], pa[i - 1], joint[i] = materialize((ia[i - 1], pa[i - 1], joint[i]))
    # Floating base: solve I^A_0 a_0 = −p^A_0 (3×3 symmetric, by cofactors).
    a00, a01, a02, a11, a12, a22 = ia[0]
    r0, r1, r2 = (-x for x in pa[0])
    c00 = a11 * a22 - a12 * a12
    c01 = a02 * a12 - a01 * a22
    c02 = a01 * a12 - a02 * a11
    c11 = a00 * a22 - a02 * a02
    c12 = a01 * a02 - a00 * a12
    c22 = a00 * a11 - a01 * a01
    inv_det = 1.0 / (a00 * c00 + a01 * c01 + a02 * c02)
    acc = [(
        (c00 * r0 + c01 * r1 + c02 * r2) * inv_det,
        (c01 * r0 + c11 * r1 + c12 * r2) * inv_det,
        (c02 * r0 + c12 * r1 + c22 * r2) * inv_det,
    )]
    # Pass 3: accelerations, outward.
    phidd = []
    for i in range(1, n):
        al, ax, ay = acc[-1]
        c, s, ln = kin.cos[i - 1], kin.sin[i - 1], L[i - 1]
        ay = ay + ln * al
        ax, ay = c * ax + s * ay + cc[i][0], -s * ax + c * ay + cc[i][1]
        inv_d, uu, u0, u1, u2 = joint[i]
        qdd = (uu - u0 * al - u1 * ax - u2 * ay) * inv_d
        phidd.append(qdd)
        acc.append(materialize((al + qdd, ax, ay)))
    return acc, tuple(phidd)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class AccelerationDetails:
    """The intermediates of one :func:`accelerations_with_details` call, for diagnostics.

    kin: :class:`LinkKinematics`.  acc: per-link spatial accelerations (α, a_e, a_n) in link frames.
    pressure, friction, drag: per-link wrenches (τ_p, f_e, f_n) of Eq. 5 (C_p) and Eq. 7.
    tau, spring, actuator: joint torques (total, Eq. 11–12 spring, Eq. 1 actuator), N·m.
    """

    kin: LinkKinematics
    acc: Any
    pressure: Any
    friction: Any
    drag: Any
    tau: Any
    spring: Any
    actuator: Any


def accelerations_with_details(params: StepParams, t, q, qd) -> tuple[tuple, AccelerationDetails]:
    """``(q̈, details)`` for one swimmer at time t; ``q``, ``qd`` are tuples of n+2 scalars."""
    links = params.links
    psi = q[2]
    phi, phid = q[3:], qd[3:]
    # Materialisation points (see mubot_jax.xla.materialize).  First every sine and cosine of the
    # stage, each in a kernel of its own: stored with the velocities below, each trig function was
    # re-evaluated inside every velocity kernel downstream of it (3x the model's count per step).
    trig_psi, trig_phi, drive = materialize(((jnp.cos(psi), jnp.sin(psi)), joint_trig(phi),
                                             drive_phase_trig(params, t)))
    base_v, (cpsi, spsi) = base_body_velocity(psi, qd[0], qd[1], qd[2], trig_psi)
    # Then the link velocities, computed once per stage and stored: every later pass reads them.
    kin, base_v = materialize((link_velocities(links, base_v, phi, phid, trig_phi), base_v))
    pressure, friction, drag = fluid_wrenches(links, kin)
    f_ext = [tuple(p + f + d for p, f, d in zip(pr, fr, dr)) for pr, fr, dr in zip(pressure, friction, drag)]
    tau, spring, act = joint_torques(params, t, phi, phid, drive)
    # The external wrenches and joint torques, stored once per stage.  Most have one reader (the
    # inward step that adds them in) and would cost no duplication fused there, 13 % fewer kernels
    # per step; but the rewards then change in the last bits (docs/performance.md, Finding 3).
    f_ext, tau = materialize((f_ext, tau))
    acc, phidd = articulated_body(links, kin, tau, f_ext)
    al0, ae0, an0 = acc[0]
    w0, u0, v0 = base_v
    # classical acceleration of p_0 = spatial + ω × ṗ (in the head frame), then to the world
    acx, acy = ae0 - w0 * v0, an0 + w0 * u0
    xdd = -cpsi * acx + spsi * acy
    ydd = -spsi * acx - cpsi * acy
    qdd = (xdd, ydd, al0) + phidd
    details = AccelerationDetails(kin=kin, acc=acc, pressure=pressure, friction=friction, drag=drag, tau=tau,
                                  spring=spring, actuator=act)
    return qdd, details


def accelerations(params: StepParams, t, q, qd) -> tuple:
    """q̈ (tuple of n+2 scalars: ẍ, ÿ [m/s²], ψ̈, φ̈_j [rad/s²]) for one swimmer at time t.

    The hot path: the details of :func:`accelerations_with_details` are never built into the
    graph (they are dead code here and XLA drops them)."""
    return accelerations_with_details(params, t, q, qd)[0]
