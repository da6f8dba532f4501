"""Physics checks of the core that no hard-coded output can fake (float64, see conftest.py).

Conservation laws, an independent Lagrangian derivation of the equations of motion, symmetries,
the energy budget, convergence order, gradients against finite differences and batch = loop.
Small chains (NoA 1–3) and short swims keep the compile count low; the physics is the same code
for any NoA.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mubot_jax as mj
from mubot_jax.physics import dynamics, hydro
from mubot_jax.physics.diagnostics import diagnose_state
from mubot_jax.physics.model import PRESSURE_PLANES, joint_stiffnesses, link_constants
from mubot_jax.physics.rollout import link_frames

NOA = 2
# One options object per purpose so each (model statics, options) pair compiles once.
STIFF = mj.SimOptions(dt=1e-4, duration=6.0, window=1.0, save_every=100)  # vacuum: stiff fin mode
FAST = mj.SimOptions(dt=1e-3, duration=2.0, window=1.0, save_every=1)


def vacuum(noa=NOA, **kw):
    return mj.make_model(noa, "H", None, ca=0.0, cp=0.0, cf=0.0, cd=0.0, back_emf_constant=0.0, **kw)


def deformed(model, angles=(0.3, -0.25, 0.4, -0.2)):
    return mj.rest_state(model, joint_angles=np.resize(np.asarray(angles), model.n_joints))


def zero_gait(noa=NOA):
    return mj.make_gait(np.zeros(noa), np.zeros(noa), 2.0)


def drive(noa=NOA, amp=4.0, f=2.0):
    return mj.travelling_wave_gait(noa, amplitude=amp, frequency=f)


def rel_drift(x):
    x = np.asarray(x)
    return float(np.max(np.abs(x - x[0])) / np.max(np.abs(x)))


# ---- an independent derivation: Lagrangian mechanics in world coordinates ------------------------


def lagrangian_accelerations(model, gait, t, q, qd):
    """q̈ from the Euler–Lagrange equations, M(q) q̈ = Q − (∂²T/∂q̇∂q) q̇ + ∂T/∂q − ∂V/∂q.

    T is written from world-frame kinematics (jvp of the link polyline), with Lighthill's fluid
    kinetic energy ½∫m̄ w² ds per link; the fluid wrenches (pressure, friction, drag) and joint
    torques enter as generalised forces by virtual power.  Shares no code with the ABA except
    the link polyline and the per-link force laws.
    """
    links = link_constants(model)
    stiff = joint_stiffnesses(model)
    n = q.shape[0]

    def frames(q):
        (px, py, ex, ey), _ = link_frames(links, tuple(q[i] for i in range(n)))
        return jnp.stack(px), jnp.stack(py), jnp.stack(ex), jnp.stack(ey)

    def link_vel(q, qd):
        (px, py, ex, ey), (dpx, dpy, dex, dey) = jax.jvp(frames, (q,), (qd,))
        omega = ex * dey - ey * dex  # θ̇ = e × ė
        u = dpx * ex + dpy * ey
        v = -dpx * ey + dpy * ex
        return omega, u, v

    def kinetic(q, qd):
        omega, u, v = link_vel(q, qd)
        total = 0.0
        for i in range(len(links.length)):
            m, c, ic, mbar, L = links.mass[i], links.com[i], links.inertia_com[i], links.mbar[i], links.length[i]
            total += 0.5 * m * (u[i] ** 2 + (v[i] + c * omega[i]) ** 2) + 0.5 * ic * omega[i] ** 2
            total += 0.5 * mbar * (L * v[i] ** 2 + L**2 * v[i] * omega[i] + L**3 * omega[i] ** 2 / 3.0)
        return total

    def potential(q):
        return sum(0.5 * k * q[3 + j] ** 2 for j, k in enumerate(stiff))

    # Q_fluid = J(q)ᵀ F with J the map q̇ -> link velocities: differentiate the virtual power.
    omega, u, v = link_vel(q, qd)
    wrenches = []
    for i in range(len(links.length)):
        fp = hydro.pressure_force(links.pressure[i], links.length[i], omega[i], v[i],
                                  links.pressure_anterior[i], links.pressure_posterior[i])
        ff = hydro.friction_force(links.friction[i], u[i])
        td, fd = hydro.drag(links.drag[i], links.length[i], links.quad_s[i], links.quad_w[i], omega[i], v[i])
        wrenches.append((td, fp + ff, fd))

    def virtual_power(qdv):
        om, uu, vv = link_vel(q, qdv)
        return sum(w[0] * om[i] + w[1] * uu[i] + w[2] * vv[i] for i, w in enumerate(wrenches))

    q_fluid = jax.grad(virtual_power)(jnp.zeros_like(qd))
    params = dynamics.step_params(model, gait)
    _, _, actuator = dynamics.joint_torques(params, t, tuple(q[3:]), tuple(qd[3:]))
    q_joint = jnp.concatenate([jnp.zeros(3), jnp.stack(actuator), jnp.zeros(1)])  # fin: passive
    mass = jax.hessian(kinetic, argnums=1)(q, qd)
    dT_dq = jax.grad(kinetic, argnums=0)(q, qd)
    mixed = jax.jacfwd(jax.grad(kinetic, argnums=1), argnums=0)(q, qd)
    rhs = q_joint + q_fluid - mixed @ qd + dT_dq - jax.grad(potential)(q)
    return jnp.linalg.solve(mass, rhs)


@pytest.mark.parametrize("hm, planes", [("HM-1", "trailing_edge"), ("HM-3", "trailing_edge"), ("HM-3", "every_plane")])
def test_articulated_body_matches_lagrangian(hm, planes):
    """The O(n) ABA (with added mass in the inertia) solves the same equations as Lagrange's."""
    rng = np.random.default_rng(1)
    model = mj.make_model(3, "M", hm, pressure_planes=planes)
    gait = mj.make_gait(rng.uniform(1, 5, 3), rng.uniform(0, 1, 3), 1.7)
    for _ in range(3):
        q = jnp.asarray(np.concatenate([rng.normal(0, 0.05, 2), rng.uniform(-3, 3, 1), rng.normal(0, 0.5, 4)]))
        qd = jnp.asarray(np.concatenate([rng.normal(0, 0.1, 2), rng.normal(0, 2, 5)]))
        t = float(rng.uniform(0, 1))
        params = dynamics.step_params(model, gait)
        aba = jnp.stack(dynamics.accelerations(params, t, tuple(q), tuple(qd)))
        ref = lagrangian_accelerations(model, gait, t, q, qd)
        np.testing.assert_allclose(aba, ref, rtol=1e-9, atol=1e-9 * float(jnp.max(jnp.abs(ref))))


# ---- conservation laws ---------------------------------------------------------------------------


def test_vacuum_energy_conserved():
    """Ca = Cp = Cf = Cd = 0, no back-EMF, no voltage, springs on: energy is constant."""
    model = vacuum()
    traj = mj.simulate(model, zero_gait(), options=STIFF, state=deformed(model))
    d = mj.diagnose(model, zero_gait(), traj)
    energy = d.mechanical_energy
    assert float(jnp.max(d.kinetic_body)) > 0.1 * float(energy[0])  # it really moves
    drift = rel_drift(energy)
    print(f"vacuum energy drift over 6 s at dt={STIFF.dt}: {drift:.2e}")
    assert drift < 1e-5


def test_vacuum_momentum_conserved_under_voltage():
    """Internal actuator torques cannot change the chain's linear or angular momentum."""
    model = vacuum()
    opts = mj.SimOptions(dt=1e-4, duration=2.0, window=1.0, save_every=100)
    traj = mj.simulate(model, drive(), options=opts)
    d = mj.diagnose(model, drive(), traj)
    scale_p = float(jnp.max(jnp.sqrt(d.kinetic_body * 2 * sum(link_constants(model).mass))))
    assert scale_p > 1e-5
    # round-off level: ~1e-9 of the momentum the links carry individually
    assert float(jnp.max(jnp.abs(d.momentum_body))) < 1e-8 * scale_p
    assert float(jnp.max(jnp.abs(traj.com - traj.com[0]))) < 1e-9  # COM stays put (started at rest)
    ang_scale = scale_p * model.body_length
    assert float(jnp.max(jnp.abs(d.angular_momentum_body - d.angular_momentum_body[0]))) < 1e-8 * ang_scale


def test_reactive_only_conserves_energy_and_impulse():
    """Cp = Cf = Cd = 0, back-EMF off: body + fluid KE + springs constant (no voltage), and the
    body + added-mass impulse constant (with voltage) — Kirchhoff's laws for the chain."""
    model = mj.make_model(NOA, "H", None, ca=1.0, cp=0.0, cf=0.0, cd=0.0, back_emf_constant=0.0)
    fine = mj.SimOptions(dt=1.25e-4, duration=2.0, window=1.0, save_every=8)
    traj = mj.simulate(model, zero_gait(), options=fine, state=deformed(model))
    d = mj.diagnose(model, zero_gait(), traj)
    assert float(jnp.max(d.kinetic_fluid)) > float(jnp.max(d.kinetic_body))  # fluid matters
    drift = rel_drift(d.mechanical_energy)
    print(f"reactive-only energy drift over 2 s at dt={fine.dt}: {drift:.2e}")
    assert drift < 1e-6
    traj = mj.simulate(model, drive(), options=FAST)
    d = mj.diagnose(model, drive(), traj)
    impulse = d.momentum_body + d.impulse_fluid
    scale = float(jnp.max(jnp.abs(d.impulse_fluid)))
    assert scale > 1e-6
    assert float(jnp.max(jnp.abs(impulse))) < 1e-5 * scale  # RK4 truncation at dt=1 ms: ~2.5e-6
    # the body alone is NOT conserved (so the check above is not vacuous)
    assert float(jnp.max(jnp.abs(d.momentum_body))) > 1e-2 * scale


@pytest.mark.parametrize("planes", PRESSURE_PLANES)
def test_energy_budget_closes(planes):
    """All mechanisms on: ΔE_mech = ∫ (actuator + pressure + friction + drag power) dt, and the
    electrical power splits into Joule loss and mechanical power (Eq. 1) — for every placement of
    the pressure term, so the diagnostics report the pressure wrench the dynamics applied."""
    model = mj.make_model(NOA, "H", "HM-3", pressure_planes=planes)
    traj = mj.simulate(model, drive(), options=FAST)
    d = mj.diagnose(model, drive(), traj)
    t = np.asarray(traj.t)
    power = np.asarray(d.actuator_power + d.fluid_power["pressure"] + d.fluid_power["friction"] + d.fluid_power["drag"])
    work = np.concatenate([[0.0], np.cumsum(0.5 * (power[1:] + power[:-1]) * np.diff(t))])
    e = np.asarray(d.mechanical_energy)
    gross = np.cumsum(np.abs(power))[-1] * FAST.dt
    # the pressure does work in every option (so leaving it out of the budget would not close it)
    assert np.max(np.abs(np.asarray(d.fluid_power["pressure"]))) * (t[-1] - t[0]) > 1e-3 * gross
    err = np.max(np.abs(e - e[0] - work)) / gross
    print(f"energy budget residual / gross work: {err:.2e}")
    assert err < 1e-4
    # the added-mass power is exactly what the fluid KE takes, P_add = −dT_f/dt, pointwise
    # (dT_f/dt by jvp along the equations of motion at states of the swim)
    params = dynamics.step_params(model, drive())
    for i in (50, 700, 1900):
        q, qd, ti = traj.q[i], traj.qd[i], traj.t[i]
        qdd = jnp.stack(dynamics.accelerations(params, ti, tuple(q), tuple(qd)))
        _, dtf = jax.jvp(lambda a, b: diagnose_state(model, drive(), params, ti, a, b).kinetic_fluid, (q, qd), (qd, qdd))
        np.testing.assert_allclose(d.fluid_power["added_mass"][i], -dtf, rtol=1e-10)
    np.testing.assert_allclose(d.electrical_power, d.joule_power + d.actuator_power, rtol=1e-10, atol=1e-15)


# ---- where the boundary pressure acts (Eq. 5; docs/model.md §3.2.1) ------------------------------

#: (anterior, posterior) plane of each link that carries Eq. 5's pressure, written out per option
#: (head first, fin last) — independent of mubot_jax.physics.model.pressure_plane_weights.
PLANES_ON = {
    "every_plane": lambda n: [(1, 1)] * n,
    "no_nose": lambda n: [(0, 1)] + [(1, 1)] * (n - 1),
    "trailing_edge": lambda n: [(0, 0)] * (n - 1) + [(0, 1)],
}


def plane_kinematics(model, q, qd):
    """World kinematics of the chain's polyline, independent of the dynamics' velocity recursion:
    vertices P_k (head tip, joints, fin tip) and their velocities by jvp, each link's unit axis e_i
    (tail-ward) and normal n_i = ẑ × e_i.  Returns (P, Ṗ, e, n) as (K, 2), (K, 2), (n, 2), (n, 2)."""
    links = link_constants(model)

    def poly(q):
        (px, py, _, _), tip = link_frames(links, tuple(q[i] for i in range(q.shape[0])))
        return jnp.stack([jnp.stack(px + (tip[0],)), jnp.stack(py + (tip[1],))], -1)

    p, pd = jax.jvp(poly, (q,), (qd,))
    p, pd = np.asarray(p), np.asarray(pd)
    e = np.diff(p, axis=0)
    e /= np.linalg.norm(e, axis=1, keepdims=True)
    return p, pd, e, np.stack([-e[:, 1], e[:, 0]], -1)


def expected_pressure(model, planes, q, qd):
    """Eq. 5's C_p term on each link from the world velocities of its two planes, on the planes
    ``planes`` selects: ½C_p m̄ (a·(Ṗ_i·n_i)² − b·(Ṗ_{i+1}·n_i)²) e_i as world vectors (n, 2)."""
    _, pd, e, n = plane_kinematics(model, q, qd)
    mbar = float(model.ca) * math.pi / 4 * float(model.segment_depth) ** 2 * float(model.fluid_density)  # Eq. 6
    coef = 0.5 * float(model.cp) * mbar
    out = []
    for i, (a, b) in enumerate(PLANES_ON[planes](model.n_links)):
        w0, wl = pd[i] @ n[i], pd[i + 1] @ n[i]
        out.append(coef * (a * w0**2 - b * wl**2) * e[i])
    return np.array(out)


def random_states(rng, model, k, straight=False):
    for _ in range(k):
        phi = np.zeros(model.n_joints) if straight else rng.normal(0, 0.5, model.n_joints)
        q = jnp.asarray(np.concatenate([rng.normal(0, 0.05, 2), rng.uniform(-3, 3, 1), phi]))
        qd = jnp.asarray(np.concatenate([rng.normal(0, 0.1, 2), rng.normal(0, 3, model.n_joints + 1)]))
        yield q, qd


@pytest.mark.parametrize("planes", PRESSURE_PLANES)
def test_pressure_acts_on_the_selected_planes(planes):
    """Each option puts Eq. 5's pressure on exactly its planes, with Eq. 5's sign: the pressure
    wrench the dynamics apply (as the diagnostics report it) equals the term rebuilt from the
    world velocities of the planes, link by link, at random states (C_p = 1 and ½).  A sign error,
    a term on the wrong plane (w(0) for w(L)) or on the wrong link fails it."""
    rng = np.random.default_rng(7)
    for hm in ("HM-4", "HM-3"):
        model = mj.make_model(3, "M", hm, pressure_planes=planes)
        params = dynamics.step_params(model, drive(3))
        for q, qd in random_states(rng, model, 3):
            d = diagnose_state(model, drive(3), params, 0.1, q, qd)
            ref = expected_pressure(model, planes, q, qd)
            scale = np.max(np.abs(expected_pressure(model, "every_plane", q, qd)))
            assert scale > 1e-6
            np.testing.assert_allclose(np.asarray(d.force_world["pressure"]), ref, rtol=0, atol=1e-12 * scale)
            w = np.asarray(d.wrench["pressure"])
            assert np.all(w[:, 0] == 0) and np.all(w[:, 2] == 0)  # along the axis, through it: no torque
            if planes == "trailing_edge":  # only the fin, a head-ward thrust along its axis
                assert np.all(w[:-1] == 0) and w[-1, 1] < 0


def test_interior_planes_cancel_on_a_straight_chain_only():
    """The derivation of docs/model.md §3.2.1: on a straight chain the interior planes of
    neighbouring links cancel exactly (every_plane = nose + trailing edge; no_nose = trailing_edge
    in total), and on a bent one they leave, at each joint j, the residual
    R_j = ½C_p m̄ [w_j(0)² e_j − w_{j−1}(L)² e_{j−1}] ≈ ½C_p m̄ φ_j (−2u'w' e + w'² n)."""
    rng = np.random.default_rng(11)
    model = mj.make_model(3, "H", "HM-4")
    coef = link_constants(model).pressure[0]  # ½C_p m̄
    for q, qd in random_states(rng, model, 3, straight=True):
        _, pd, e, n = plane_kinematics(model, q, qd)
        tot = {p: expected_pressure(model, p, q, qd).sum(0) for p in PRESSURE_PLANES}
        scale = np.max(np.abs(tot["every_plane"]))
        nose, tail = coef * (pd[0] @ n[0]) ** 2 * e[0], -coef * (pd[-1] @ n[-1]) ** 2 * e[-1]
        np.testing.assert_allclose(tot["every_plane"], nose + tail, atol=1e-12 * scale)
        np.testing.assert_allclose(tot["no_nose"], tot["trailing_edge"], atol=1e-12 * scale)
    for q, qd in random_states(rng, model, 3):
        p, pd, e, n = plane_kinematics(model, q, qd)
        diff = expected_pressure(model, "no_nose", q, qd).sum(0) - expected_pressure(model, "trailing_edge", q, qd).sum(0)
        resid = sum(coef * ((pd[j] @ n[j]) ** 2 * e[j] - (pd[j] @ n[j - 1]) ** 2 * e[j - 1]) for j in range(1, model.n_links))
        np.testing.assert_allclose(diff, resid, atol=1e-12 * np.max(np.abs(resid)))
        assert np.linalg.norm(resid) > 1e-3 * np.linalg.norm(expected_pressure(model, "trailing_edge", q, qd).sum(0))
    # first order in the joint angle, with (u', w') the joint velocity in the parent's frame
    for phi in (1e-2, 1e-3):
        q = jnp.asarray([0.0, 0.0, 0.4, 0.0, phi, 0.0, 0.0])
        qd = jnp.asarray([0.05, -0.02, 1.0, 2.0, -1.5, 0.7, 1.1])
        p, pd, e, n = plane_kinematics(model, q, qd)
        u1, w1 = pd[2] @ e[1], pd[2] @ n[1]
        r = coef * ((pd[2] @ n[2]) ** 2 * e[2] - (pd[2] @ n[1]) ** 2 * e[1])
        lin = coef * phi * (-2 * u1 * w1 * e[1] + w1**2 * n[1])
        assert np.linalg.norm(r - lin) < 3 * phi * np.linalg.norm(lin)  # O(φ²) remainder


# ---- symmetries and limits -----------------------------------------------------------------------


def test_rotation_and_translation_invariance():
    model = mj.make_model(NOA, "H", "HM-4")
    base = mj.simulate(model, drive(), options=FAST)
    a = 0.7
    rot = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    shift = np.array([0.1, -0.2])
    moved = mj.simulate(model, drive(), options=FAST, state=mj.rest_state(model, heading=a, position=tuple(shift)))
    np.testing.assert_allclose(moved.com, base.com @ rot.T + shift, atol=1e-10)
    np.testing.assert_allclose(moved.q[:, 2], base.q[:, 2] + a, atol=1e-10)
    np.testing.assert_allclose(moved.q[:, 3:], base.q[:, 3:], atol=1e-10)
    r0 = mj.reward(model, drive(), options=FAST)
    r1 = mj.reward(model, drive(), options=FAST, state=mj.rest_state(model, heading=a, position=tuple(shift)))
    np.testing.assert_allclose(r1, r0, rtol=1e-9)


def test_negated_voltage_mirrors_swim():
    model = mj.make_model(NOA, "M", "HM-3")
    g = drive()
    neg = mj.Gait(amplitude=-np.asarray(g.amplitude), phase=g.phase, frequency=g.frequency)
    a = mj.simulate(model, g, options=FAST)
    b = mj.simulate(model, neg, options=FAST)
    mirror = np.array([1, -1, -1] + [-1] * model.n_joints)
    np.testing.assert_allclose(b.q, a.q * mirror, atol=1e-10)
    np.testing.assert_allclose(mj.reward(model, neg, options=FAST), mj.reward(model, g, options=FAST), rtol=1e-9)
    assert float(np.max(np.abs(a.q[:, 1]))) > 1e-5  # the swim is not trivially on the axis


def test_zero_voltage_from_rest_is_still():
    model = mj.make_model(NOA, "L", "HM-4")
    traj = mj.simulate(model, zero_gait(), options=FAST)
    assert np.all(np.asarray(traj.q) == 0.0) and np.all(np.asarray(traj.qd) == 0.0)


def test_swims_forward_with_thrust():
    """A travelling wave from head to tail propels the robot head-first (sign of the model)."""
    model = mj.make_model(NOA, "H", "HM-4")
    assert float(mj.reward(model, drive(amp=5.0, f=2.5), options=FAST)) > 0.01  # > 1 cm/s


# ---- numerics ------------------------------------------------------------------------------------


def test_rk4_convergence_order():
    """Error vs a fine reference falls like dt⁴ (RK4) and dt² (midpoint)."""
    model = mj.make_model(1, "H", "HM-3")
    g = mj.make_gait([5.0], [0.0], 2.5)
    state = deformed(model)

    def final(dt, method):
        opts = mj.SimOptions(dt=dt, duration=0.4, window=0.2, method=method, save_every=int(round(0.4 / dt)))
        return np.asarray(mj.simulate(model, g, options=opts, state=state).q[-1])

    ref = final(1.25e-4, "rk4")
    for method, expected, dts in (("rk4", 4.0, [4e-3, 2e-3, 1e-3]), ("rk2", 2.0, [1e-3, 5e-4, 2.5e-4])):
        err = [np.max(np.abs(final(dt, method) - ref)) for dt in dts]
        slope = np.polyfit(np.log(dts), np.log(err), 1)[0]
        print(f"{method}: errors {err}, order {slope:.2f}")
        assert abs(slope - expected) < 0.4


def test_the_stage_loop_rk4_step_is_the_unrolled_step_with_the_vector_field_traced_once():
    """The gradient programs' RK4 layout (stages 2–4 as a scan over one vector field) takes the
    unrolled step's operations: bit for bit over a swim when every lane has its own time, to
    rounding when the time is shared (XLA folds a shared time into the unrolled program
    differently); and its jaxpr holds one copy of the vector field, not four."""
    from conftest import users_compiler_options
    from mubot_jax.physics.integrate import get_step
    from mubot_jax.physics.swim import initial_state, vector_field

    model = mj.make_model(NOA, "H", "HM-3")
    rng = np.random.default_rng(3)
    b = 16
    gaits = mj.make_gait(rng.uniform(0, 3, (b, NOA)), rng.uniform(0, 1, (b, NOA)), rng.uniform(0.5, 2.5, b))
    dt, n = 4e-3, 200

    def swim(stage_loop, per_lane_time):
        step = get_step("rk4", stage_loop=stage_loop)

        def one(g, t0):
            f = vector_field(dynamics.step_params(model, g))
            t0 = t0 if per_lane_time else 0.0
            return jax.lax.fori_loop(0, n, lambda i, y: step(f, t0 + i * dt, y, dt), initial_state(model, None))

        # bit-identity is a property of the users' build (LLVM's optimisations contract both
        # layouts' multiply-adds alike; unoptimised, they differ by rounding): compiled as theirs
        jitted = jax.jit(jax.vmap(one), compiler_options=users_compiler_options() or None)
        return np.asarray(jax.tree_util.tree_leaves(jitted(gaits, np.zeros(b))))

    unrolled, looped = swim(False, True), swim(True, True)
    assert np.all(np.isfinite(unrolled)) and np.max(np.abs(unrolled)) > 1e-3  # it swam
    assert np.array_equal(unrolled, looped)
    np.testing.assert_allclose(swim(True, False), swim(False, False), rtol=1e-11, atol=1e-13)

    f = vector_field(dynamics.step_params(model, mj.make_gait([1.0] * NOA, [0.2] * NOA, 2.0)))
    y = initial_state(model, deformed(model))

    def cosines(stage_loop):
        jaxpr = jax.make_jaxpr(lambda y: get_step("rk4", stage_loop=stage_loop)(f, 0.1, y, dt))(y)
        return str(jaxpr).count(" cos ")

    assert cosines(False) == 4 * cosines(True) > 0


def test_drag_quadrature_order():
    """Gauss–Legendre drag (4 points, the default ``n_quad``) vs the exact integral (``n_quad = 0``):
    the quadrature converges only algebraically (|w|w is C¹ at the zero crossing), so the exact form
    is the reference; 4 points are the default because their effect on optimised rewards is below
    5e-4 (docs/convergence.md) at 1.8x less cost.  A 64-point rule checks the exact form
    independently."""
    rng = np.random.default_rng(0)
    L = 0.0274
    omega = rng.uniform(-20, 20, 200)
    v = rng.uniform(-0.3, 0.3, 200)
    exact = hydro.drag_wrench_exact(1.0, L, omega, v)
    errs = []
    for n in (1, 2, 4, 8, 16):
        nodes, weights = np.polynomial.legendre.leggauss(n)
        s = tuple(0.5 * L * (1 + x) for x in nodes)
        w = tuple(0.5 * L * x for x in weights)
        approx = hydro.drag_wrench(1.0, s, w, omega, v)
        scale = np.max(np.abs(exact[1]))
        errs.append(max(np.max(np.abs(approx[1] - exact[1])) / scale, np.max(np.abs(approx[0] - exact[0])) / (scale * L)))
    print("drag quadrature relative errors n=1,2,4,8,16:", errs)
    nodes, weights = np.polynomial.legendre.leggauss(64)
    fine = hydro.drag_wrench(1.0, tuple(0.5 * L * (1 + x) for x in nodes), tuple(0.5 * L * x for x in weights), omega, v)
    np.testing.assert_allclose(exact[1], fine[1], atol=1e-6 * np.max(np.abs(exact[1])))
    np.testing.assert_allclose(exact[0], fine[0], atol=1e-6 * np.max(np.abs(exact[0])))
    # no-crossing links are exact for any n >= 2 (|w|w is a polynomial there)
    same = v * (v + omega * L) > 0
    assert np.max(np.abs(np.asarray(approx[1])[same] - np.asarray(exact[1])[same])) < 1e-12 * scale
    # gradients of the exact form are finite at ω = 0 and at a crossing through the end point
    g = jax.grad(lambda om, vv: hydro.drag_wrench_exact(1.0, L, om, vv)[1], argnums=(0, 1))
    for om, vv in ((0.0, 0.1), (0.0, 0.0), (10.0, -10.0 * L), (5.0, 0.0)):
        assert all(np.isfinite(float(x)) for x in g(om, vv))
    assert all(b < a for a, b in zip(errs, errs[1:]))
    assert errs[2] < 2e-3  # the default n_quad=4
    slope = np.polyfit(np.log([4, 8, 16]), np.log(errs[2:]), 1)[0]
    assert slope < -2.5  # at least third order in 1/n


def test_batch_equals_loop():
    model = mj.make_model(NOA, "H", "HM-2")
    rng = np.random.default_rng(3)
    amps = rng.uniform(0, 5, (3, NOA))
    phases = rng.uniform(0, 1, (3, NOA))
    freqs = rng.uniform(0.5, 2.5, 3)
    batch = mj.batch_rewards(model, mj.Gait(jnp.asarray(amps), jnp.asarray(phases), jnp.asarray(freqs)), FAST)
    loop = [float(mj.reward(model, mj.make_gait(a, p, f), options=FAST)) for a, p, f in zip(amps, phases, freqs)]
    np.testing.assert_allclose(batch, loop, rtol=1e-10, atol=1e-14)
    # one model per rollout gives the same as separate models
    models = [mj.make_model(NOA, "H", hm) for hm in ("HM-1", "HM-3", "HM-4")]
    batch = mj.batch_rewards(mj.stack_models(models), mj.Gait(jnp.asarray(amps), jnp.asarray(phases), jnp.asarray(freqs)), FAST)
    loop = [float(mj.reward(m, mj.make_gait(a, p, f), options=FAST)) for m, a, p, f in zip(models, amps, phases, freqs)]
    np.testing.assert_allclose(batch, loop, rtol=1e-10, atol=1e-14)


def test_stored_samples_are_the_steps_of_one_swim_whatever_the_storage_chunks():
    """simulate stores its samples in chunks sized to XLA:CPU's sequential-execution threshold
    (adjoint.store_chunking); 131 steps do not fill whole chunks (the last one runs past the end
    and is dropped). Every k-th sample of a dense swim must be the sample of a swim saved every k
    steps (to rounding of the step times), the times must be i·dt, and the stored centre of mass
    and heading must give the reward kernel's value, which runs all 131 steps in its own loop."""
    model = mj.make_model(NOA, "H", "HM-3")
    gait = mj.make_gait([2.5] * NOA, [0.0] + [0.3] * (NOA - 1), 1.8)
    dense_opts = mj.SimOptions(dt=4e-3, duration=0.524, window=0.2, save_every=1)  # 131 steps
    dense = mj.simulate(model, gait, options=dense_opts)
    assert np.asarray(dense.q).shape == (132, NOA + 4) and np.all(np.isfinite(np.asarray(dense.q)))
    np.testing.assert_array_equal(np.asarray(dense.t), np.arange(132) * 4e-3)
    for k in (3, 10):
        sparse = mj.simulate(model, gait, options=dataclasses.replace(dense_opts, save_every=k))
        n = 131 // k + 1
        for a, b in ((dense.q, sparse.q), (dense.qd, sparse.qd), (dense.com, sparse.com)):
            assert np.asarray(b).shape[0] == n
            # not bitwise: a sparse swim times its steps as i·k·dt + j·dt, a dense one as (i·k + j)·dt
            np.testing.assert_allclose(np.asarray(a)[::k][:n], np.asarray(b), rtol=1e-10, atol=1e-13)
    # the swim's own end: the paper's reward over the last 0.2 s from the stored centre of mass
    i0 = round((0.524 - 0.2) / 4e-3)
    psi = np.asarray(dense.q)[i0 + 1:, 2]
    heading = np.array([np.sum(np.cos(psi)), np.sum(np.sin(psi))])
    expected = np.dot(np.asarray(dense.com)[-1] - np.asarray(dense.com)[i0], heading / np.linalg.norm(heading)) / 0.2
    np.testing.assert_allclose(float(mj.reward(model, gait, options=dense_opts)), expected, rtol=1e-9)
