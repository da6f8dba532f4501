"""Convergence study that picks the integrator time step (docs/convergence.md).

    python benchmarks/convergence.py [--gaits-from results/sweep] [--noa 2,4,6] [--dts 10,8,5,4,2,1]
                                     [--hm HM-1,HM-4] [--modes] [--quadrature]

For every HM at the stiffest fin (stiffness H) and NoA 2, 4 and 6, the paper's reward (6 s swim,
last 2 s) is computed in float64 with RK4 at each dt of ``--dts`` for a vigorous gait (5 V, 2.5 Hz,
0.25 waves/segment) and, with ``--gaits-from``, for the EPHE-optimised gaits of that case in a
sweep folder (else two random gaits inside the bounds).  Printed: the change of the reward against
the smallest dt, relative to max(|reward|, 1 cm/s) so near-zero speeds of poor gaits do not blow
the ratio up; NaN where RK4 went unstable.  ``--modes``: the eigenvalues of largest modulus of the
linearised dynamics ∂f/∂y along the vigorous swim (their range over the swim) and the largest dt
at which RK4's stability polynomial keeps all of them bounded — the linear stability limit.
``--quadrature``: the drag integral's effect at dt = 4 ms (4-point Gauss–Legendre, the library's
default ``n_quad=4``, and 8 points, each against the exact closed-form integral ``n_quad=0``).  The
dt columns use the exact integral (``n_quad=0``), so they measure the integrator alone.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

import jax

jax.config.update("jax_enable_x64", True)  # a script, not library code

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, os.path.dirname(__file__))
from _machine import banner  # noqa: E402

import mubot_jax as mj  # noqa: E402

DTS = (10e-3, 8e-3, 5e-3, 4e-3, 2e-3, 1e-3)  # each a whole number of steps in 2 s and 6 s
FLOOR = 0.01  # m/s


def case_gaits(noa, hm, folder, rng):
    g = [mj.travelling_wave_gait(noa, amplitude=5.0, frequency=2.5)]
    path = folder and os.path.join(folder, "cases", f"noa{noa}_H_{hm}.json")
    if path and os.path.exists(path):
        with open(path) as f:
            case = json.load(f)
        for rep in case["repeats"]:
            g.append(mj.gait_from_dict(rep["best_gait"]))
    else:
        for _ in range(2):
            g.append(mj.make_gait(rng.uniform(0, 5, noa), rng.uniform(0, 1, noa), rng.uniform(0.5, 2.5)))
    return mj.Gait(*(jnp.asarray(np.stack([np.asarray(getattr(x, k)) for x in g])) for k in ("amplitude", "phase", "frequency")))


def change(a, b):
    return float(np.max(np.abs(a - b) / np.maximum(np.abs(b), FLOOR)))


def fastest_modes(model, gait, dt_ref=1e-3, every=10):
    """Eigenvalues of largest modulus of the linearised vector field ∂f/∂y along one swim of
    ``gait`` (float64, RK4 at ``dt_ref``, every ``every``-th stored sample), one per sample."""
    from mubot_jax.physics import dynamics
    from mubot_jax.physics.adjoint import _ravel_state, _unravel_state  # the adjoint's flat state layout
    from mubot_jax.physics.swim import vector_field

    traj = mj.simulate(model, gait, mj.SimOptions(dt=dt_ref, save_every=every))
    f = vector_field(dynamics.step_params(model, gait))
    n = traj.q.shape[-1]

    def flat(t, x):
        return _ravel_state(f(t, _unravel_state(x, n)))

    jac = jax.jit(jax.vmap(jax.jacfwd(flat, argnums=1)))
    js = np.asarray(jac(traj.t, jnp.concatenate([traj.q, traj.qd], axis=-1)))
    ev = np.linalg.eigvals(js)
    return ev[np.arange(len(ev)), np.argmax(np.abs(ev), axis=-1)]


def rk4_stable_limit(eigenvalues):
    """Largest dt with |R(dt·λ)| ≤ 1 for every λ given (R: RK4's stability polynomial), s."""
    def stable(h):
        z = h * np.asarray(eigenvalues)
        return bool(np.all(np.abs(1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24) <= 1 + 1e-12))

    lo, hi = 0.0, 1.0 / np.max(np.abs(eigenvalues))
    while stable(hi):
        lo, hi = hi, 2 * hi
    for _ in range(40):  # bisection; RK4's region is connected along each ray from 0
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if stable(mid) else (lo, mid)
    return lo


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--gaits-from", default=None, help="sweep results folder with optimised gaits")
    p.add_argument("--noa", default="2,4,6")
    p.add_argument("--hm", default="HM-1,HM-2,HM-3,HM-4")
    p.add_argument("--dts", default=",".join(f"{dt * 1e3:g}" for dt in DTS),
                   help="time steps in ms; every change is against the smallest (default %(default)s)")
    p.add_argument("--quadrature", action="store_true", help="also the drag quadrature's effect at dt 4 ms")
    p.add_argument("--modes", action="store_true",
                   help="also the fastest mode of the linearised dynamics along the first gait's swim and RK4's "
                        "linear stability limit for it")
    args = p.parse_args()
    dts = sorted({float(x) * 1e-3 for x in args.dts.split(",")}, reverse=True)
    ref = dts[-1]
    print(banner())
    rng = np.random.default_rng(0)
    worst = {}
    print(f"change of the reward against dt {ref * 1e3:g} ms (max over gaits, relative to max(|R|, 1 cm/s)); "
          "NaN = unstable")
    for noa in [int(x) for x in args.noa.split(",")]:
        for hm in args.hm.split(","):
            g = case_gaits(noa, hm, args.gaits_from, rng)
            model = mj.make_model(noa, "H", hm, n_quad=0)  # exact drag integral: the integrator alone
            r = {dt: np.asarray(mj.batch_rewards(model, g, mj.SimOptions(dt=dt), shard=False)) for dt in dts}
            row = {f"{dt * 1e3:g}ms": change(r[dt], r[ref]) for dt in dts[:-1]}
            for k, v in row.items():
                worst[k] = max(worst.get(k, 0.0), v)
            line = f"NoA {noa} {hm}: " + "  ".join(f"{k} {v:.1e}" for k, v in row.items())
            if args.quadrature:
                exact = r[4e-3] if 4e-3 in r else np.asarray(mj.batch_rewards(model, g, mj.SimOptions(dt=4e-3), shard=False))
                quad = {n: change(np.asarray(mj.batch_rewards(mj.make_model(noa, "H", hm, n_quad=n), g,
                                                              mj.SimOptions(dt=4e-3), shard=False)), exact) for n in (4, 8)}
                line += f" | Gauss-4 vs exact {quad[4]:.1e}, Gauss-8 {quad[8]:.1e}"
            if args.modes:
                lam = fastest_modes(model, jax.tree_util.tree_map(lambda x: x[0], g))
                k = int(np.argmax(np.abs(lam)))
                line += (f" | fastest mode |λ| {np.min(np.abs(lam)):.0f}–{np.abs(lam[k]):.0f} /s (at the top "
                         f"{lam[k].real:.1f}{lam[k].imag:+.1f}i), RK4 stable to {rk4_stable_limit(lam) * 1e3:.2f} ms")
            print(line + f" | rewards at {ref * 1e3:g} ms (cm/s): {np.round(r[ref] * 100, 2).tolist()}", flush=True)
    print("worst over all cases:", {k: f"{v:.1e}" for k, v in worst.items()})


if __name__ == "__main__":
    main()
