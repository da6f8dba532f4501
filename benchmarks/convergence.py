"""Convergence study that picks the integrator time step (docs/convergence.md).

    python benchmarks/convergence.py

For every HM at the stiffest fin (stiffness H) and NoA 2 and 6, the paper's reward (6 s swim, last
2 s) of a vigorous gait at the EPHE bounds (5 V, 2.5 Hz, 0.25 waves/segment) and of 4 random gaits
inside the bounds is computed in float64 with RK4 at dt = 8, 5, 4, 2, 1 ms. Printed: the relative
change of the reward when dt halves from each value (the issue's criterion is < 0.2 % at the
chosen dt), NaN where RK4 went unstable, and the effect of the drag quadrature order (4 vs 8).
"""

from __future__ import annotations

import os
import sys

import jax

jax.config.update("jax_enable_x64", True)  # a script, not library code

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, os.path.dirname(__file__))
from _machine import banner  # noqa: E402

import mubot_jax as mj  # noqa: E402

DTS = (8e-3, 5e-3, 4e-3, 2e-3, 1e-3)


def gaits(noa, rng):
    g = [mj.travelling_wave_gait(noa, amplitude=5.0, frequency=2.5)]
    for _ in range(4):
        g.append(mj.make_gait(rng.uniform(0, 5, noa), rng.uniform(0, 1, noa), rng.uniform(0.5, 2.5)))
    return mj.Gait(*(jnp.asarray(np.stack([np.asarray(getattr(x, f)) for x in g])) for f in ("amplitude", "phase", "frequency")))


def main() -> None:
    print(banner())
    rng = np.random.default_rng(0)
    worst = {dt: 0.0 for dt in DTS[:-1]}
    print("relative reward change when dt halves (max over 5 gaits); NaN = unstable")
    print(f"{'NoA':>3} {'HM':>5} " + " ".join(f"{dt * 1e3:>4g}->{dt * 5e2:<4g}ms" for dt in DTS[2:4]) + "   rewards at 1 ms (cm/s)")
    for noa in (2, 6):
        g = gaits(noa, rng)
        for hm in ("HM-1", "HM-2", "HM-3", "HM-4"):
            model = mj.make_model(noa, "H", hm)
            r = {dt: np.asarray(mj.batch_rewards(model, g, mj.SimOptions(dt=dt), shard=False)) for dt in DTS}
            r["half"] = {dt: np.asarray(mj.batch_rewards(model, g, mj.SimOptions(dt=dt / 2), shard=False)) for dt in (4e-3, 5e-3)}
            change = {}
            for dt in (5e-3, 4e-3):
                change[dt] = float(np.max(np.abs(r["half"][dt] / r[dt] - 1)))
                worst[dt] = max(worst[dt], change[dt])
            unstable = [f"{dt * 1e3:g}ms" for dt in DTS if not np.all(np.isfinite(r[dt]))]
            q8 = np.asarray(mj.batch_rewards(mj.make_model(noa, "H", hm, n_quad=8), g, mj.SimOptions(), shard=False))
            quad = float(np.max(np.abs(q8 / r[4e-3] - 1)))
            print(
                f"{noa:>3} {hm:>5}  5->2.5ms {change[5e-3]:.1e}  4->2ms {change[4e-3]:.1e}  n_quad 4->8 {quad:.1e}"
                f"  unstable at: {','.join(unstable) or '-'}  {np.round(r[1e-3] * 100, 2)}"
            )
    print("worst over all cases:", {f"{k * 1e3:g}ms": f"{v:.1e}" for k, v in worst.items() if k in (4e-3, 5e-3)})


if __name__ == "__main__":
    main()
