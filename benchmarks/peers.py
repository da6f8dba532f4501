"""Peers: our batched float32 rollouts against MuJoCo C (``mujoco.rollout``) and MJX, one run.

    python benchmarks/peers.py                         # NoA 2,4,6; ours batch 1800,5400; MuJoCo batch 1000
    python benchmarks/peers.py --quick                 # smoke test: tiny sizes, seconds of work
    python benchmarks/peers.py --json results/peers.json

Same chain, same RK4, same dt (``--dt-common``, default 1 ms) on every side (docs/peers.md):

* ours — ``mubot_jax.batch_rewards``, float32, sharded over all host cores (as benchmarks/rollouts.py),
  full swims of ``--duration`` s (6 s, the paper's).  Full fluid model (K̂_b "H", HM-4) and vacuum
  (C_a = C_p = C_f = C_d = 0, no back-EMF), at the common dt; the full model also at SimOptions'
  default dt (4 ms, chosen by docs/convergence.md).
* MuJoCo C — ``mujoco.rollout`` on ``--mj-threads`` threads (2), float64, the MJCF of
  ``mubot_jax.physics.mujoco_peer`` with MuJoCo's ellipsoid fluid and in vacuum.  The drive is an open-loop
  control array: the coil torque at the start of each step, held over the step.  To bound memory
  (rollout stores every state) it times ``--mj-steps`` steps (default 1000 = 1 s at 1 ms), not the
  whole swim; steps/s are reported, and "T-s rollouts/s" = steps/s ÷ (T/dt).
* MJX — ``mujoco.mjx`` if it is installed: vmapped ``mjx.step`` in a jitted ``lax.scan``, float32,
  vacuum only (MJX's JAX backend ignores ``fluidshape="ellipsoid"`` and applies its inertia-box
  model instead), in a subprocess with ``XLA_FLAGS=--xla_cpu_use_fusion_emitters=false`` so that this
  flag cannot change our timings.

Every timing is the median of ``--repeats`` runs after one untimed warm-up call (compile time for
JAX sides is reported apart).  Ratios are ours ÷ peer in steps/s at the same dt (equal to the ratio
of rollouts/s of the same length), plus ours at 4 ms ÷ MuJoCo at the common dt in T-s rollouts/s.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _machine import banner, random_gait_arrays, random_gaits

QUICK = dict(noa="2", batch="8", mj_batch=8, mj_steps=200, mjx_batch=8, mjx_steps=50, repeats=1, duration=0.4)


def _parse():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--noa", default="2,4,6")
    p.add_argument("--batch", default="1800,5400", help="our batch sizes")
    p.add_argument("--mj-batch", type=int, default=1000, help="MuJoCo C rollouts per call")
    p.add_argument("--mj-steps", type=int, default=1000, help="MuJoCo C steps timed per rollout")
    p.add_argument("--mj-threads", type=int, default=2)
    p.add_argument("--mjx-batch", type=int, default=1000)
    p.add_argument("--mjx-steps", type=int, default=200, help="MJX steps timed per rollout")
    p.add_argument("--no-mjx", action="store_true", help="skip MJX even if installed")
    p.add_argument("--mjx-any-version", action="store_true", help="time MJX even if its version is not mujoco's")
    p.add_argument("--dt-common", type=float, default=1.0e-3, help="the dt every side runs at, s")
    p.add_argument("--duration", type=float, default=6.0, help="our swim length T, s")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--devices", type=int, default=os.cpu_count(), help="host CPU devices for our batch (and MJX's)")
    p.add_argument("--quick", action="store_true", help="tiny sizes for a smoke test: " + repr(QUICK))
    p.add_argument("--json", default=None, help="write every number to this JSON file")
    p.add_argument("--mjx-worker", default=None, help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.quick:
        for k, v in QUICK.items():
            setattr(args, k, v)
    return args


def _set_device_count(n: int, extra: str = "") -> None:
    flags = os.environ.get("XLA_FLAGS", "")
    if n > 1 and "xla_force_host_platform_device_count" not in flags:
        flags += f" --xla_force_host_platform_device_count={n}"
    os.environ["XLA_FLAGS"] = (flags + " " + extra).strip()


def _median_time(fn, repeats):
    fn()  # warm-up: compile, thread pool start, first-touch of buffers
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), times


# ---- ours -----------------------------------------------------------------------------------------


def bench_ours(noa, batch, dt, vacuum, args, rng):
    import jax
    import numpy as np

    import mubot_jax as mj

    window = min(2.0, args.duration / 2)
    opts = mj.SimOptions(dt=dt, duration=args.duration, window=window)
    if vacuum:
        model = mj.make_model(noa, "H", None, ca=0.0, cp=0.0, cf=0.0, cd=0.0, back_emf_constant=0.0)
    else:
        model = mj.make_model(noa, "H", "HM-4")

    def gaits():
        return random_gaits(rng, batch, noa)

    t0 = time.perf_counter()
    first = jax.block_until_ready(mj.batch_rewards(model, gaits(), opts))
    first_s = time.perf_counter() - t0
    times, n_nan = [], 0
    for _ in range(args.repeats):
        g = gaits()
        t0 = time.perf_counter()
        r = jax.block_until_ready(mj.batch_rewards(model, g, opts))
        times.append(time.perf_counter() - t0)
        n_nan += int(np.sum(~np.isfinite(np.asarray(r))))
    med = statistics.median(times)
    return dict(side="ours", noa=noa, fluid="vacuum" if vacuum else "ours HM-4", batch=batch, dt=dt,
                n_steps=opts.n_steps, timed_steps=opts.n_steps, dtype=str(np.asarray(first).dtype),
                compile_s=first_s - med, median_s=med, times_s=times,
                steps_per_s=batch * opts.n_steps / med, rollouts_per_s=batch / med,
                diverged=n_nan, diverged_of=batch * args.repeats)


# ---- MuJoCo C -------------------------------------------------------------------------------------


def bench_mujoco(noa, fluid, args, rng):
    import mujoco
    import numpy as np
    from mujoco import rollout

    import mubot_jax as mj
    from mubot_jax.physics import mujoco_peer as mp

    model = mj.make_model(noa, "H", "HM-4") if fluid == "ellipsoid" else \
        mj.make_model(noa, "H", None, ca=0.0, cp=0.0, cf=0.0, cd=0.0, back_emf_constant=0.0)
    m = mp.build_mujoco(model, fluid=fluid, dt=args.dt_common, integrator="RK4")
    batch, nstep = args.mj_batch, args.mj_steps
    gait = mj.make_gait(*random_gait_arrays(rng, batch, noa))
    ctrl = mp.step_controls(model, gait, nstep, args.dt_common)
    rest = mj.rest_state(model)
    x0 = mp.initial_states(m, rest.q, rest.qd)
    x0 = np.ascontiguousarray(np.repeat(x0, batch, axis=0))
    nstate = x0.shape[1]
    out = np.empty((batch, nstep, nstate))
    sens = np.empty((batch, nstep, 0))
    datas = [mujoco.MjData(m) for _ in range(max(1, args.mj_threads))]
    with rollout.Rollout(nthread=args.mj_threads if args.mj_threads > 1 else 0) as pool:
        def run():
            pool.rollout(m, datas, x0, ctrl, state=out, sensordata=sens)

        med, times = _median_time(run, args.repeats)
    t_end = out[:, -1, 0]
    diverged = int(np.sum(~(np.abs(t_end - nstep * args.dt_common) < 0.5 * args.dt_common)
                          | ~np.all(np.isfinite(out[:, -1, :]), axis=1)))
    steps_per_s = batch * nstep / med
    return dict(side="mujoco", noa=noa, fluid=fluid, batch=batch, dt=args.dt_common, threads=args.mj_threads,
                timed_steps=nstep, dtype="float64", median_s=med, times_s=times, steps_per_s=steps_per_s,
                rollouts_per_s=steps_per_s / round(args.duration / args.dt_common),
                diverged=diverged, diverged_of=batch)


# ---- MJX (subprocess) -----------------------------------------------------------------------------


def mjx_worker(spec: dict) -> dict:
    """Runs in a subprocess (its own XLA_FLAGS).  Returns a JSON-able dict."""
    try:
        import mujoco
        from mujoco import mjx
    except ImportError as exc:
        return dict(available=False, reason=f"import mujoco.mjx failed: {exc}")
    import jax
    import jax.numpy as jnp
    import numpy as np

    import mubot_jax as mj
    from mubot_jax.physics import mujoco_peer as mp

    noa, batch, nstep, dt = spec["noa"], spec["batch"], spec["steps"], spec["dt"]
    model = mj.make_model(noa, "H", None, ca=0.0, cp=0.0, cf=0.0, cd=0.0, back_emf_constant=0.0)
    m = mp.build_mujoco(model, fluid="vacuum", dt=dt, integrator="RK4")
    rng = np.random.default_rng(spec["seed"])
    devices = jax.local_devices()
    pad = -batch % len(devices)
    total = batch + pad
    gait = mj.make_gait(*random_gait_arrays(rng, total, noa))
    ctrl = np.moveaxis(mp.step_controls(model, gait, nstep, dt), 1, 0)  # (T, B, NoA): scan over time
    mx = mjx.put_model(m)
    d0 = mjx.make_data(mx)

    def roll(ctrl):  # ctrl (T, B, NoA)
        data = jax.vmap(lambda _: d0)(jnp.arange(ctrl.shape[1]))

        def body(d, u):
            d = jax.vmap(lambda di, ui: mjx.step(mx, di.replace(ctrl=ui)))(d, u)
            return d, None

        d, _ = jax.lax.scan(body, data, ctrl)
        return d.qpos

    from jax.sharding import Mesh, NamedSharding, PartitionSpec

    sharding = NamedSharding(Mesh(np.array(devices), ("batch",)), PartitionSpec(None, "batch"))
    u = jax.device_put(jnp.asarray(ctrl, jnp.float32), sharding)
    f = jax.jit(roll)
    t0 = time.perf_counter()
    qpos = jax.block_until_ready(f(u))
    first = time.perf_counter() - t0
    times = []
    for _ in range(spec["repeats"]):
        t0 = time.perf_counter()
        qpos = jax.block_until_ready(f(u))
        times.append(time.perf_counter() - t0)
    med = statistics.median(times)
    qpos = np.asarray(qpos)[:batch]
    # Same physics as MuJoCo C?  Replay a few rollouts with mj_step (float64) and compare.
    ref_err = 0.0
    d = mujoco.MjData(m)
    for b in range(min(4, batch)):
        mujoco.mj_resetData(m, d)
        for k in range(nstep):
            d.ctrl[:] = ctrl[k, b]
            mujoco.mj_step(m, d)
        ref_err = max(ref_err, float(np.max(np.abs(qpos[b] - d.qpos))))
    steps_per_s = batch * nstep / med
    return dict(available=True, side="mjx", noa=noa, fluid="vacuum", batch=batch, dt=dt, timed_steps=nstep,
                dtype=str(qpos.dtype), devices=len(devices), compile_s=first - med, median_s=med, times_s=times,
                steps_per_s=steps_per_s, rollouts_per_s=steps_per_s / round(spec["duration"] / dt),
                diverged=int(np.sum(~np.all(np.isfinite(qpos), axis=1))), diverged_of=batch,
                max_abs_qpos_diff_vs_mujoco_c=ref_err, mujoco=mujoco.__version__, xla_flags=os.environ.get("XLA_FLAGS", ""))


def bench_mjx(noa, args, seed):
    spec = dict(noa=noa, batch=args.mjx_batch, steps=args.mjx_steps, dt=args.dt_common, repeats=args.repeats,
                seed=seed, duration=args.duration)
    env = dict(os.environ)
    flags = "--xla_cpu_use_fusion_emitters=false"
    if args.devices > 1:
        flags += f" --xla_force_host_platform_device_count={args.devices}"
    env["XLA_FLAGS"] = flags
    env.pop("JAX_ENABLE_X64", None)
    proc = subprocess.run([sys.executable, os.path.abspath(__file__), "--mjx-worker", json.dumps(spec)],
                          capture_output=True, text=True, env=env, check=False)
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("MJX ")]
    if proc.returncode != 0 or not lines:
        tail = (proc.stderr or proc.stdout).strip().splitlines()[-3:]
        return dict(available=False, reason=f"MJX worker failed (exit {proc.returncode}): {' | '.join(tail)}")
    return json.loads(lines[-1][4:])


def mjx_status(any_version: bool = False):
    """(available, reason) without importing mujoco.mjx here (its import pulls in JAX modules).

    MJX must be the release of the MuJoCo timed here: ``mujoco-mjx`` X.Y.Z with ``mujoco`` X.Y.Z
    (``--mjx-any-version`` times a mismatched one anyway, e.g. to smoke-test this script).
    """
    import importlib.util
    from importlib.metadata import PackageNotFoundError, version

    import mujoco

    try:
        found = importlib.util.find_spec("mujoco.mjx") is not None
    except (ImportError, ValueError):
        found = False
    if not found:
        return False, (f"mujoco-mjx is not installed; it must be the release matching mujoco {mujoco.__version__} "
                       f"(pip install mujoco-mjx=={mujoco.__version__}); see docs/peers.md")
    try:
        mjx_version = version("mujoco-mjx")
    except PackageNotFoundError:
        mjx_version = "unknown"
    if mjx_version != mujoco.__version__ and not any_version:
        return False, (f"mujoco-mjx {mjx_version} does not match mujoco {mujoco.__version__}; "
                       "--mjx-any-version times it anyway")
    return True, ""


# ---- main -----------------------------------------------------------------------------------------


def _versions():
    out = {"python": platform.python_version()}
    for name in ("jax", "jaxlib", "numpy", "mujoco"):
        try:
            out[name] = __import__(name).__version__
        except ImportError:
            out[name] = None
    try:
        from importlib.metadata import version

        out["mujoco-mjx"] = version("mujoco-mjx")
    except Exception:  # noqa: BLE001 - not installed
        out["mujoco-mjx"] = None
    return out


def main() -> int:
    args = _parse()
    if args.mjx_worker is not None:
        print("MJX " + json.dumps(mjx_worker(json.loads(args.mjx_worker))), flush=True)
        return 0
    _set_device_count(args.devices)

    import jax
    import numpy as np

    import mubot_jax as mj

    try:
        import mujoco  # noqa: F401
    except ImportError:
        print("MuJoCo is not installed: pip install 'mubot-jax[peers]'", file=sys.stderr)
        return 2

    head = banner()
    versions = _versions()
    print(head)
    print("versions: " + ", ".join(f"{k} {v}" for k, v in versions.items()))
    dt_default = mj.SimOptions().dt
    noas = [int(x) for x in args.noa.split(",")]
    batches = [int(x) for x in args.batch.split(",")]
    n_common = round(args.duration / args.dt_common)
    print(f"common: RK4 dt={args.dt_common * 1e3:g} ms; our swims T={args.duration:g} s ({n_common} steps at the common dt, "
          f"{round(args.duration / dt_default)} at {dt_default * 1e3:g} ms); MuJoCo C times {args.mj_steps} steps × "
          f"{args.mj_batch} rollouts on {args.mj_threads} threads; MJX {args.mjx_steps} steps × {args.mjx_batch}; "
          f"median of {args.repeats}")
    mjx_ok, mjx_reason = (False, "skipped (--no-mjx)") if args.no_mjx else mjx_status(args.mjx_any_version)
    if not mjx_ok:
        print(f"MJX: not available ({mjx_reason})")
    rng = np.random.default_rng(0)
    rows = []
    hdr = f"{'side':<7} {'NoA':>3} {'fluid':<10} {'batch':>6} {'dt ms':>6} {'steps':>6} {'compile s':>9} {'median s':>9} " \
          f"{'steps/s':>10} {f'{args.duration:g}-s roll/s':>13} {'diverged':>9}"
    print(hdr)

    def show(r):
        rows.append(r)
        comp = f"{r['compile_s']:>9.1f}" if "compile_s" in r else f"{'-':>9}"
        print(f"{r['side']:<7} {r['noa']:>3} {r['fluid']:<10} {r['batch']:>6} {r['dt'] * 1e3:>6g} {r['timed_steps']:>6} "
              f"{comp} {r['median_s']:>9.3f} {r['steps_per_s']:>10.4g} {r['rollouts_per_s']:>13.4g} "
              f"{r['diverged']:>4}/{r['diverged_of']:<4}", flush=True)

    for noa in noas:
        show(bench_mujoco(noa, "ellipsoid", args, rng))
        show(bench_mujoco(noa, "vacuum", args, rng))
        if mjx_ok:
            r = bench_mjx(noa, args, seed=noa)
            if r.get("available"):
                r.pop("available")
                show(r)
                print(f"        MJX replayed in MuJoCo C (4 rollouts, float64): max |qpos_mjx - qpos_c| = "
                      f"{r['max_abs_qpos_diff_vs_mujoco_c']:.2e}")
            else:
                print(f"MJX NoA {noa}: not available ({r['reason']})")
                mjx_ok, mjx_reason = False, r["reason"]
        for batch in batches:
            show(bench_ours(noa, batch, args.dt_common, False, args, rng))
            show(bench_ours(noa, batch, args.dt_common, True, args, rng))
            if abs(dt_default - args.dt_common) > 1e-12:
                show(bench_ours(noa, batch, dt_default, False, args, rng))

    # ratios
    def find(side, noa, fluid, dt=None, batch=None):
        for r in rows:
            if r["side"] == side and r["noa"] == noa and r["fluid"] == fluid and \
                    (dt is None or abs(r["dt"] - dt) < 1e-12) and (batch is None or r["batch"] == batch):
                return r
        return None

    ratios = []
    for noa in noas:
        mj_fl, mj_vac = find("mujoco", noa, "ellipsoid"), find("mujoco", noa, "vacuum")
        mjx_vac = find("mjx", noa, "vacuum")
        for batch in batches:
            o_fl = find("ours", noa, "ours HM-4", args.dt_common, batch)
            o_vac = find("ours", noa, "vacuum", args.dt_common, batch)
            o_def = find("ours", noa, "ours HM-4", dt_default, batch)
            ratios.append(dict(
                noa=noa, batch=batch,
                fluid_same_dt=o_fl["steps_per_s"] / mj_fl["steps_per_s"],
                vacuum_same_dt=o_vac["steps_per_s"] / mj_vac["steps_per_s"],
                ours_default_dt_vs_mujoco_common_dt=o_def["rollouts_per_s"] / mj_fl["rollouts_per_s"] if o_def else None,
                vacuum_vs_mjx=o_vac["steps_per_s"] / mjx_vac["steps_per_s"] if mjx_vac else None,
            ))
    print()
    print(f"ratios, ours ÷ peer (>1: ours faster); same dt = steps/s at {args.dt_common * 1e3:g} ms; "
          f"last-but-one column: our {args.duration:g}-s rollouts/s at {dt_default * 1e3:g} ms ÷ MuJoCo's at "
          f"{args.dt_common * 1e3:g} ms")
    print(f"{'NoA':>3} {'batch':>6} {'fluid÷MuJoCo ell.':>18} {'vacuum÷MuJoCo':>14} "
          f"{f'ours@{dt_default * 1e3:g}ms÷MuJoCo':>18} {'vacuum÷MJX':>11}")

    def fmt(x, w):
        return f"{x:>{w}.3g}" if x is not None else f"{'n/a':>{w}}"

    for r in ratios:
        print(f"{r['noa']:>3} {r['batch']:>6} {fmt(r['fluid_same_dt'], 18)} {fmt(r['vacuum_same_dt'], 14)} "
              f"{fmt(r['ours_default_dt_vs_mujoco_common_dt'], 18)} {fmt(r['vacuum_vs_mjx'], 11)}")
    if args.json:
        doc = dict(
            banner=head, versions=versions, argv=sys.argv[1:], quick=args.quick,
            settings=dict(dt_common=args.dt_common, dt_default=dt_default, duration=args.duration,
                          mj_batch=args.mj_batch, mj_steps=args.mj_steps, mj_threads=args.mj_threads,
                          mjx_batch=args.mjx_batch, mjx_steps=args.mjx_steps, repeats=args.repeats,
                          devices=len(jax.local_devices()), integrator="RK4"),
            mjx=dict(available=any(r["side"] == "mjx" for r in rows), reason=mjx_reason or None),
            notes=[
                "ours: batch_rewards float32, whole swims of `duration` s; steps/s = batch*n_steps/median_s",
                ("mujoco: mujoco.rollout float64, open-loop ctrl held over each step, timed_steps steps per rollout; "
                 "rollouts_per_s = steps_per_s / (duration/dt)"),
                ("fluid: ours = our full model (H, HM-4); mujoco = MuJoCo's ellipsoid model (different physics, "
                 "no added-mass acceleration term); vacuum = the same physics on both sides"),
                "mjx: vacuum only (MJX's JAX backend uses its inertia-box fluid model even with fluidshape=ellipsoid)",
                ("ours vacuum runs the same compiled program as ours fluid (coefficients are traced values), "
                 "so it does the fluid work on zeros"),
            ],
            rows=rows, ratios=ratios,
        )
        os.makedirs(os.path.dirname(os.path.abspath(args.json)), exist_ok=True)
        with open(args.json, "w") as f:
            json.dump(doc, f, indent=1)
            f.write("\n")
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
