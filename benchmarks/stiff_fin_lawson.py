"""The spring-only stiff-fin treatment that was tried and not kept (docs/convergence.md, "A larger step?").

    python benchmarks/stiff_fin_lawson.py [--noa 2] [--dts 1,4,8,10,12,16]

Lawson–RK4 (an integrating factor): the fin joint's linear spring oscillation
φ̈_fin = −ω₀² φ_fin is integrated exactly by exp(hL), L = [[0, 1], [−ω₀², 0]] on (φ_fin, φ̇_fin), and the
rest of the vector field, f − L y, by classical RK4 in that rotating frame.  ω₀² = K_fin (M⁻¹)_fin,fin
at rest — the fin's spring frequency with the chain free, from one jvp of the articulated-body
accelerations.  With ω₀ → 0 the step is RK4.  For each HM (stiffness H) and gaits (a vigorous
5 V / 2.5 Hz wave and three random gaits of 2–5 V), float64: the reward's change against RK4 at
the smallest dt, for RK4 and for Lawson–RK4 at every dt (NaN = unstable).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys

import jax

jax.config.update("jax_enable_x64", True)  # a script, not library code

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, os.path.dirname(__file__))
from _machine import banner  # noqa: E402

import mubot_jax as mj  # noqa: E402
from mubot_jax.physics import dynamics  # noqa: E402
from mubot_jax.physics.integrate import rk4_step  # noqa: E402
from mubot_jax.physics.swim import centre_of_mass, forward_speed, initial_state, vector_field  # noqa: E402
from mubot_jax.xla import compiler_options, materialize  # noqa: E402


def fin_omega0(params, n_q):
    """√(K_fin (M⁻¹)_fin,fin) at rest: ∂φ̈_fin/∂φ_fin at q = q̇ = 0 with the coils off."""
    free = dataclasses.replace(params, torque_sin=tuple(0 * x for x in params.torque_sin),
                               torque_cos=tuple(0 * x for x in params.torque_cos))
    zero = tuple(jnp.zeros(()) for _ in range(n_q))

    def fin_acceleration(phi):
        return dynamics.accelerations(free, 0.0, zero[:-1] + (phi,), zero)[-1]

    return jnp.sqrt(-jax.jacfwd(fin_acceleration)(jnp.zeros(())))


def lawson_rk4_step(f, t, y, dt, w0):
    def rotate(h, y):  # exp(hL) on the fin pair, identity elsewhere
        q, qd = y
        c, s = jnp.cos(w0 * h), jnp.sin(w0 * h)
        return q[:-1] + (c * q[-1] + s / w0 * qd[-1],), qd[:-1] + (-w0 * s * q[-1] + c * qd[-1],)

    def rest(t, y):  # f − L y
        dq, dqd = f(t, y)
        dqd = tuple(materialize(list(dqd)))
        return dq[:-1] + (jnp.zeros_like(dq[-1]),), dqd[:-1] + (dqd[-1] + w0**2 * y[0][-1],)

    def axpy(a, x, y):
        return jax.tree_util.tree_map(lambda xi, yi: yi + a * xi, x, y)

    k1 = rest(t, y)
    k2 = rest(t + dt / 2, rotate(dt / 2, axpy(dt / 2, k1, y)))
    k3 = rest(t + dt / 2, axpy(dt / 2, k2, rotate(dt / 2, y)))
    ey = rotate(dt, y)
    k4 = rest(t + dt, axpy(dt, rotate(dt / 2, k3), ey))
    e1 = rotate(dt, k1)
    e23 = rotate(dt / 2, jax.tree_util.tree_map(lambda a, b: a + b, k2, k3))
    return jax.tree_util.tree_map(lambda yi, a, b, d: yi + dt / 6 * (a + 2 * b + d), ey, e1, e23, k4)


def reward(model, gait, dt, method, duration=6.0, window=2.0):
    """The paper's reward as ``rollout._reward`` computes it, with the step chosen here (the library's
    ``step(f, t, y, dt)`` has no room for ω0; the prototype stays out of the library)."""
    params = dynamics.step_params(model, gait)
    f = vector_field(params)
    w0 = fin_omega0(params, model.n_joints + 3)
    n, nw = int(round(duration / dt)), int(round(window / dt))
    if method == "rk4":
        def step(t, y):
            return rk4_step(f, t, y, dt)
    else:
        def step(t, y):
            return lawson_rk4_step(f, t, y, dt, w0)
    y = jax.lax.fori_loop(0, n - nw, lambda i, y: step(i * dt, y), initial_state(model, None))
    com0 = centre_of_mass(params.links, y[0])

    def body(i, c):
        y, hc, hs = c
        y = step((n - nw + i) * dt, y)
        return y, hc + jnp.cos(y[0][2]), hs + jnp.sin(y[0][2])

    y, hc, hs = jax.lax.fori_loop(0, nw, body, (y, 0.0, 0.0))
    return forward_speed(com0, centre_of_mass(params.links, y[0]), hc, hs, window), w0


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--noa", type=int, default=2)
    p.add_argument("--dts", default="1,4,8,10,12,16", help="ms; changes are against RK4 at the smallest")
    args = p.parse_args()
    print(banner())
    dts = sorted(float(x) * 1e-3 for x in args.dts.split(","))
    rng = np.random.default_rng(1)
    gaits = [mj.travelling_wave_gait(args.noa, amplitude=5.0, frequency=2.5)] + [
        mj.make_gait(rng.uniform(2, 5, args.noa), rng.uniform(0, 1, args.noa), rng.uniform(1.5, 2.5)) for _ in range(3)]
    batch = mj.Gait(*(jnp.stack([jnp.asarray(getattr(g, k)) for g in gaits]) for k in ("amplitude", "phase", "frequency")))
    for hm in ("HM-1", "HM-2", "HM-3", "HM-4"):
        model = mj.make_model(args.noa, "H", hm, n_quad=0)
        ref = None
        for method in ("rk4", "lawson-rk4"):
            out = {}
            for dt in dts:
                run = jax.jit(jax.vmap(lambda g: reward(model, g, dt, method)), compiler_options=compiler_options())
                r, w0 = run(batch)
                out[dt] = np.asarray(r)
            ref = out[dts[0]] if ref is None else ref
            print(f"NoA {args.noa} {hm} {method:10s} ω0 {float(w0[0]):.0f} 1/s  " + "  ".join(
                f"{dt * 1e3:g} ms {np.max(np.abs(out[dt] - ref) / np.maximum(np.abs(ref), 0.01)):.1e}" for dt in dts),
                flush=True)
        print(f"   rewards, RK4 at {dts[0] * 1e3:g} ms (cm/s): {np.round(ref * 100, 3).tolist()}")


if __name__ == "__main__":
    main()
