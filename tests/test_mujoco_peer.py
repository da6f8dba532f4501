"""Cross-check against MuJoCo (optional dependency): the same chain in vacuum, float64.

``mubot_jax.physics.mujoco_peer`` builds an MJCF of the chain (docs/peers.md).  In vacuum (C_a = C_p = C_f
= C_d = 0, no back-EMF) both simulators integrate the same ODE with the same classical RK4, so the
trajectories must agree to round-off; we ask 1e-6 (rad, m) over 2 s at dt = 1 ms, free and driven.
The drive is evaluated inside every RK4 stage on both sides (``mjcb_control``); holding it over the
step instead is measurably different, which shows the tolerance discriminates.

Every MuJoCo test skips cleanly when ``mujoco`` is not installed.
"""

from __future__ import annotations

import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mubot_jax as mj
from mubot_jax.physics import mujoco_peer as mp
from mubot_jax.physics.model import joint_stiffnesses, link_constants
from mubot_jax.physics.rollout import State, link_frames

# Same options object as tests/test_physics.py's FAST, so the float64 rollout compiles once.
FAST = mj.SimOptions(dt=1e-3, duration=2.0, window=1.0, save_every=1)
TOL = 1e-6  # absolute, on q (m, rad): the criterion


@pytest.fixture
def mujoco():
    return pytest.importorskip("mujoco")


@pytest.fixture(autouse=True)
def _no_leftover_callback():
    """No test may leave a control callback installed (it would change every later mj_step)."""
    yield
    try:
        import mujoco
    except ImportError:
        return
    assert mujoco.get_mjcb_control() is None


def vacuum(noa):
    return mj.make_model(noa, "H", None, ca=0.0, cp=0.0, cf=0.0, cd=0.0, back_emf_constant=0.0)


def moving_state(model, seed=0):
    """Away from every symmetry: shifted, turned, bent, and moving in every coordinate."""
    rng = np.random.default_rng(seed)
    n = model.n_joints
    q = np.concatenate([[0.012, -0.021, 0.7], rng.uniform(-0.4, 0.4, n)])
    qd = np.concatenate([[0.01, -0.02, 0.5], rng.uniform(-2.0, 2.0, n)])
    return State(q=q, qd=qd)


def ours(model, gait, state):
    traj = mj.simulate(model, gait, FAST, state)
    assert traj.q.dtype == jnp.float64
    return np.asarray(traj.q), np.asarray(traj.qd)


def test_import_does_not_need_mujoco():
    """The package (and this module) import without mujoco; using it then names the extra."""
    code = (
        "import sys; sys.modules['mujoco'] = None\n"  # makes `import mujoco` raise ImportError
        "import mubot_jax, mubot_jax.physics.mujoco_peer as mp\n"
        "try:\n"
        "    mp.build_mujoco(mubot_jax.make_model(1))\n"
        "except ImportError as e:\n"
        "    print('ImportError:', e)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, check=False,
                         env={**os.environ, "JAX_PLATFORMS": "cpu"})
    assert out.returncode == 0, out.stderr
    assert "ImportError:" in out.stdout and "mubot-jax[peers]" in out.stdout


def test_mjcf_carries_our_constants(mujoco):
    model = mj.make_model(3, "M", "HM-4")  # with back-EMF: it becomes joint damping
    m = mp.build_mujoco(model)
    lc = link_constants(model)
    assert (m.nq, m.nv, m.nu) == (model.noa + 4,) * 2 + (model.noa,)
    np.testing.assert_allclose(m.body_mass[1:], lc.mass, rtol=1e-15)
    np.testing.assert_allclose(m.body_inertia[1:, 2], lc.inertia_com, rtol=1e-15)
    np.testing.assert_allclose(-m.body_ipos[1:, 0], lc.com, rtol=1e-15)
    np.testing.assert_allclose(-m.body_pos[2:, 0], lc.length[:-1], rtol=1e-15)
    np.testing.assert_allclose(m.jnt_stiffness[3:], joint_stiffnesses(model), rtol=1e-15)
    np.testing.assert_array_equal(m.jnt_stiffness[:3], 0.0)
    emf = model.torque_constant * model.back_emf_constant / model.resistance
    np.testing.assert_allclose(m.dof_damping, [0, 0, 0] + [emf] * model.noa + [0], rtol=1e-15)
    np.testing.assert_array_equal(m.dof_armature, 0.0)
    np.testing.assert_array_equal(m.opt.gravity, 0.0)
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4 and m.opt.timestep == 1e-3
    assert m.opt.density == 0.0 and m.opt.viscosity == 0.0
    np.testing.assert_array_equal(m.actuator_trnid[:, 0], np.arange(3, 3 + model.noa))  # joints phi1..phiNoA (x, y, psi: 0-2)


def test_mass_matrix_matches_our_kinetic_energy(mujoco):
    """mj_fullM = ∂²T/∂q̇² with T written from our link polyline (rigid links, vacuum)."""
    model = vacuum(3)
    links = link_constants(model)
    state = moving_state(model, seed=3)
    n = model.n_joints + 3

    def kinetic(q, qd):
        def frames(q):
            (px, py, ex, ey), _ = link_frames(links, tuple(q[i] for i in range(n)))
            return jnp.stack(px), jnp.stack(py), jnp.stack(ex), jnp.stack(ey)

        (_, _, ex, ey), (dpx, dpy, dex, dey) = jax.jvp(frames, (q,), (qd,))
        omega = ex * dey - ey * dex
        c = jnp.asarray(links.com)
        vcx, vcy = dpx + c * dex, dpy + c * dey  # velocity of each centre of mass
        return jnp.sum(0.5 * jnp.asarray(links.mass) * (vcx**2 + vcy**2) + 0.5 * jnp.asarray(links.inertia_com) * omega**2)

    ref = np.asarray(jax.hessian(kinetic, argnums=1)(jnp.asarray(state.q), jnp.asarray(state.qd)))
    m = mp.build_mujoco(model)
    d = mujoco.MjData(m)
    mp.set_state(m, d, state.q, state.qd)
    full = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, full)
    np.testing.assert_allclose(full, ref, rtol=1e-12, atol=1e-12 * np.abs(ref).max())


@pytest.mark.parametrize("noa", [2, 4])
def test_free_vibration_matches_mujoco(mujoco, noa):
    model = vacuum(noa)
    state = moving_state(model, seed=noa)
    q, qd = ours(model, mj.make_gait(np.zeros(noa), np.zeros(noa), 2.0), state)
    t, q_mj, qd_mj = mp.simulate_mujoco(model, None, state, FAST.n_steps, FAST.dt)
    np.testing.assert_allclose(t, FAST.dt * np.arange(FAST.n_steps + 1), rtol=1e-12)
    err = np.abs(q - q_mj).max()
    print(f"NoA {noa} free vibration, 2 s at 1 ms: max |q - q_mujoco| = {err:.2e}, "
          f"max |qd - qd_mujoco| = {np.abs(qd - qd_mj).max():.2e}")
    assert np.ptp(q[:, 3:], axis=0).min() > 0.1  # every joint really swings
    assert err < TOL


def test_driven_swim_matches_mujoco(mujoco):
    """The sinusoidal gait (Eq. 1, 14) on both sides, evaluated at each RK4 stage's time."""
    noa = 2
    model = vacuum(noa)
    state = moving_state(model, seed=7)
    gait = mj.make_gait([4.0, 3.0], [0.0, 0.3], 2.3)
    q, _ = ours(model, gait, state)
    _, q_mj, _ = mp.simulate_mujoco(model, gait, state, FAST.n_steps, FAST.dt)
    err = np.abs(q - q_mj).max()
    # The same drive held constant over each step (what an open-loop ctrl array does):
    m = mp.build_mujoco(model)
    d = mujoco.MjData(m)
    mp.set_state(m, d, state.q, state.qd)
    held = mp.step_controls(model, gait, FAST.n_steps, FAST.dt)
    q_zoh = [d.qpos.copy()]
    for k in range(FAST.n_steps):
        d.ctrl[:] = held[k]
        mujoco.mj_step(m, d)
        q_zoh.append(d.qpos.copy())
    err_zoh = np.abs(q - np.asarray(q_zoh)).max()
    print(f"NoA {noa} driven, 2 s at 1 ms: max |q - q_mujoco| = {err:.2e} (per-stage drive), "
          f"{err_zoh:.2e} (drive held over each step)")
    assert np.ptp(q[:, 0]) > 1e-3  # it swims
    assert err < TOL
    assert err_zoh > 100 * TOL  # the check can tell a drive sampled once per step


def test_rollout_initial_state_and_controls(mujoco):
    """initial_states + step_controls reproduce an mj_step loop in mujoco.rollout (2 threads)."""
    from mujoco import rollout

    model = mj.make_model(2, "H", "HM-4")
    m = mp.build_mujoco(model, fluid="ellipsoid")
    rng = np.random.default_rng(0)
    gaits = mj.make_gait(rng.uniform(0, 5, (3, 2)), rng.uniform(0, 1, (3, 2)), rng.uniform(0.5, 2.5, 3))
    states = [moving_state(model, seed=s) for s in range(3)]
    x0 = mp.initial_states(m, np.stack([s.q for s in states]), np.stack([s.qd for s in states]))
    ctrl = mp.step_controls(model, gaits, 50, m.opt.timestep)
    assert ctrl.shape == (3, 50, 2)
    with rollout.Rollout(nthread=2) as pool:
        out, _ = pool.rollout(m, [mujoco.MjData(m) for _ in range(2)], x0, ctrl)
    d = mujoco.MjData(m)
    for b in (0, 2):
        mp.set_state(m, d, states[b].q, states[b].qd)
        for k in range(50):
            d.ctrl[:] = ctrl[b, k]
            mujoco.mj_step(m, d)
        np.testing.assert_array_equal(out[b, -1, 1:1 + m.nq], d.qpos)  # state = (time, qpos, qvel, ...)
        assert out[b, -1, 0] == pytest.approx(50 * m.opt.timestep)


def test_ellipsoid_fluid_compiles_and_steps(mujoco):
    model = mj.make_model(4, "H", "HM-4")
    m = mp.build_mujoco(model, fluid="ellipsoid")
    assert m.opt.density == model.fluid_density and np.all(m.geom_fluid[:, 0] == 1.0)
    d = mujoco.MjData(m)
    state = moving_state(model, seed=1)
    mp.set_state(m, d, state.q, state.qd)
    gait = mj.travelling_wave_gait(4)
    with mp.per_stage_control(model, gait):
        for _ in range(200):
            mujoco.mj_step(m, d)
    assert np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel))
    assert np.abs(d.qfrc_fluid).max() > 0  # the fluid really acts


def test_mujoco_ellipsoid_has_no_added_mass_acceleration_term(mujoco):
    """docs/peers.md caveat (google-deepmind/mujoco#3452): the compiled model carries virtual
    masses, yet at zero velocity the fluid adds nothing, so the same torques give the same q̈ as in
    vacuum — an added-mass reaction −m_A v̇ would make the fluid case accelerate less."""
    model = mj.make_model(2, "H", "HM-4", back_emf_constant=0.0)
    acc = {}
    for fluid in mp.FLUIDS:
        m = mp.build_mujoco(model, fluid=fluid)
        d = mujoco.MjData(m)
        mp.set_state(m, d, moving_state(model).q, np.zeros(m.nv))
        d.ctrl[:] = [1e-3, -5e-4]
        mujoco.mj_forward(m, d)
        acc[fluid] = d.qacc.copy()
        if fluid == "ellipsoid":
            assert np.all(m.geom_fluid[:, 7:9] > 0)  # virtual masses of the ellipsoid model, y and z
            np.testing.assert_array_equal(d.qfrc_fluid, 0.0)
    np.testing.assert_allclose(acc["ellipsoid"], acc["vacuum"], rtol=1e-12)
