"""Convergence study that picks the integrator time step (docs/convergence.md).

    python benchmarks/convergence.py [--gaits-from results/sweep]

For every HM at the stiffest fin (stiffness H) and NoA 2, 4 and 6, the paper's reward (6 s swim,
last 2 s) is computed in float64 with RK4 at dt = 8, 5, 4, 2, 1 ms for a vigorous gait at the EPHE
bounds (5 V, 2.5 Hz, 0.25 waves/segment) and, with ``--gaits-from``, for the EPHE-optimised gait
of that case in a sweep folder (else two random gaits inside the bounds).  Printed: the change of
the reward when dt halves, relative to max(|reward|, 1 cm/s) so near-zero speeds of poor gaits do
not blow the ratio up; NaN where RK4 went unstable; and the drag integral's effect at dt = 4 ms
(4-point Gauss–Legendre, the library's default ``n_quad=4``, and 8 points, each against the exact
closed-form integral ``n_quad=0``).  The dt columns use the exact integral (``n_quad=0``), so they
measure the integrator alone.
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

DTS = (8e-3, 5e-3, 4e-3, 2e-3, 1e-3)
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


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--gaits-from", default=None, help="sweep results folder with optimised gaits")
    p.add_argument("--noa", default="2,4,6")
    args = p.parse_args()
    print(banner())
    rng = np.random.default_rng(0)
    worst = {}
    print("change of the reward when dt halves (max over gaits, relative to max(|R|, 1 cm/s)); NaN = unstable")
    for noa in [int(x) for x in args.noa.split(",")]:
        for hm in ("HM-1", "HM-2", "HM-3", "HM-4"):
            g = case_gaits(noa, hm, args.gaits_from, rng)
            model = mj.make_model(noa, "H", hm, n_quad=0)  # exact drag integral: the integrator alone
            r = {dt: np.asarray(mj.batch_rewards(model, g, mj.SimOptions(dt=dt), shard=False)) for dt in DTS}
            row = {f"{dt * 1e3:g}->{dt * 5e2:g}ms": change(r[dt / 2], r[dt]) for dt in (4e-3, 2e-3)}
            r25 = np.asarray(mj.batch_rewards(model, g, mj.SimOptions(dt=2.5e-3), shard=False))
            row["5->2.5ms"] = change(r25, r[5e-3])
            for k, v in row.items():
                worst[k] = max(worst.get(k, 0.0), v)
            unstable = [f"{dt * 1e3:g}ms" for dt in DTS if not np.all(np.isfinite(r[dt]))]
            quad = {n: change(np.asarray(mj.batch_rewards(mj.make_model(noa, "H", hm, n_quad=n), g, mj.SimOptions(), shard=False)), r[4e-3]) for n in (4, 8)}
            print(
                f"NoA {noa} {hm}: " + "  ".join(f"{k} {v:.1e}" for k, v in row.items())
                + f"  | Gauss-{4} vs exact {quad[4]:.1e}, Gauss-8 {quad[8]:.1e} | unstable at: {','.join(unstable) or '-'}"
                + f" | rewards at 1 ms (cm/s): {np.round(r[1e-3] * 100, 2).tolist()}",
                flush=True,
            )
    print("worst over all cases:", {k: f"{v:.1e}" for k, v in worst.items()})


if __name__ == "__main__":
    main()
