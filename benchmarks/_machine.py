"""Machine and version banner printed by every benchmark."""

from __future__ import annotations

import os
import platform


def banner() -> str:
    import jax
    import jaxlib
    import numpy

    cpu = "unknown"
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return (
        f"machine: {platform.node()} | {cpu} | {os.cpu_count()} cores | {platform.system()} {platform.release()}\n"
        f"python {platform.python_version()} | jax {jax.__version__} | jaxlib {jaxlib.__version__} | numpy {numpy.__version__}\n"
        f"devices: {jax.devices()} | XLA_FLAGS={os.environ.get('XLA_FLAGS', '')!r} | x64={jax.config.jax_enable_x64}"
    )


#: Random benchmark gaits: amplitudes U(0, 5) V, phases U(0, 1), frequencies U(0.5, 2.5) Hz — the
#: workload every quoted benchmark number was measured with (a rollout's cost does not depend on
#: the gait; 5 V is above the calibrated cap, so these swims are at least as vigorous as EPHE's).
GAIT_RANGES = {"amplitude": (0.0, 5.0), "phase": (0.0, 1.0), "frequency": (0.5, 2.5)}


def random_gait_arrays(rng, batch: int, noa: int):
    """(amplitude (B, NoA) V, phase (B, NoA) cycles, frequency (B,) Hz) as numpy arrays, drawn in
    that order from ``rng`` (a ``numpy.random.Generator``)."""
    (a0, a1), (p0, p1), (f0, f1) = GAIT_RANGES["amplitude"], GAIT_RANGES["phase"], GAIT_RANGES["frequency"]
    return rng.uniform(a0, a1, (batch, noa)), rng.uniform(p0, p1, (batch, noa)), rng.uniform(f0, f1, batch)


def random_gaits(rng, batch: int, noa: int, dtype="float32"):
    """:func:`random_gait_arrays` as a batched :class:`mubot_jax.Gait` of jax arrays."""
    import jax.numpy as jnp

    import mubot_jax as mj

    a, p, f = random_gait_arrays(rng, batch, noa)
    return mj.Gait(amplitude=jnp.asarray(a, dtype), phase=jnp.asarray(p, dtype), frequency=jnp.asarray(f, dtype))


def add_swim_args(parser, *, repeats: int = 5) -> None:
    """The flags of the one-case gradient benchmarks (grad_cost.py, transform_compile.py): the case,
    the swim, the timed repeats and the precision."""
    parser.add_argument("--noa", type=int, default=4)
    parser.add_argument("--hm", default="HM-3")
    parser.add_argument("--stiffness", default="H")
    parser.add_argument("--duration", type=float, default=6.0)
    parser.add_argument("--window", type=float, default=2.0)
    parser.add_argument("--dt", type=float, default=4e-3)
    parser.add_argument("--repeats", type=int, default=repeats)
    parser.add_argument("--x64", action="store_true", help="float64 (default float32, the library's default)")


def swim_case(args):
    """From :func:`add_swim_args`' flags: set the precision, print the banner, and return
    ``(options, model, gait)`` — the case's model and a travelling-wave gait (3 V, 2 Hz), as floats."""
    import jax

    if args.x64:
        jax.config.update("jax_enable_x64", True)
    print(banner())
    import mubot_jax as mj
    from mubot_jax.physics import gradients

    opts = mj.SimOptions(dt=args.dt, duration=args.duration, window=args.window)
    model = gradients.as_float(mj.make_model(noa=args.noa, stiffness=args.stiffness, hm=args.hm))
    gait = gradients.as_float(mj.travelling_wave_gait(args.noa, amplitude=3.0, frequency=2.0))
    return opts, model, gait
