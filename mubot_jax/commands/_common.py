"""Model / gait / integration flags shared by ``simulate`` and ``animate`` (and any other command).

``add_model_gait_args(parser)`` adds the flags; ``build(args)`` turns the parsed namespace into
``(model, gait, options, labels)`` and raises :class:`mubot_jax.cli.UsageError` with one readable
line for bad input.  ``save_npz`` / ``load_npz`` write and read the documented trajectory file.
"""

from __future__ import annotations

import math
import os

import numpy as np

# Defaults of the hand-made travelling wave (mubot_jax.gait.travelling_wave_gait).
DEFAULT_AMPLITUDE = 3.0  # V
DEFAULT_FREQUENCY = 2.0  # Hz
DEFAULT_PHASE_LAG = 0.25  # cycles per joint (a quarter wave per segment)

NPZ_KEYS = (
    "t", "q", "qd", "com", "points",
    "noa", "stiffness", "stiffness_label", "stiffness_nm", "hm", "ca", "cp", "ar", "cf", "cd", "resistance",
    "amplitude", "phase", "frequency",
    "dt", "duration", "window", "save_every",
    "speed_m_s", "body_length_m",
)


def _usage(msg):
    from ..cli import UsageError

    return UsageError(msg)


def add_model_gait_args(parser) -> None:
    """Add the model, gait and integration flags to an argparse parser."""
    m = parser.add_argument_group("model")
    m.add_argument("--noa", type=int, default=4, help="number of actuators NoA >= 1 (default 4)")
    m.add_argument("--stiffness", default="H",
                   help="H, M, L (Table I) or the normalised stiffness K̂b in N·mm/rad (default H)")
    m.add_argument("--hm", default=None,
                   help="hydrodynamic preset 1-4 or HM-1..HM-4 (default HM-4 unless both --ca and --cp given)")
    m.add_argument("--ca", type=float, default=None, help="added-mass coefficient C_a (overrides --hm)")
    m.add_argument("--cp", type=float, default=None, help="pressure coefficient C_p (overrides --hm)")
    m.add_argument("--ar", type=float, default=2.0, help="segment aspect ratio AR = l/h (default 2)")
    m.add_argument("--cf", type=float, default=0.06, help="friction coefficient C_f (default 0.06)")
    m.add_argument("--cd", type=float, default=2.25, help="drag coefficient C_d (default 2.25)")
    m.add_argument("--resistance", type=float, default=10.0, help="coil resistance R, ohm (default 10)")

    g = parser.add_argument_group("gait (Eq. 14: E_j = e_j sin(2π(f t + Ψ_j)), Ψ_1 = 0)")
    g.add_argument("--amplitude", default=str(DEFAULT_AMPLITUDE),
                   help=f"e_j in volts: one value for all actuators or a comma list of NoA values (default {DEFAULT_AMPLITUDE})")
    ph = g.add_mutually_exclusive_group()
    ph.add_argument("--phase", default=None,
                    help="Ψ_2..Ψ_NoA in cycles, comma list of NoA-1 values (or NoA values, Ψ_1 ignored)")
    ph.add_argument("--phase-lag", type=float, default=None,
                    help=f"one phase lag per joint in cycles: Ψ_j = -(j-1)·lag mod 1 (default {DEFAULT_PHASE_LAG})")
    g.add_argument("--frequency", type=float, default=DEFAULT_FREQUENCY,
                   help=f"input frequency f, Hz (default {DEFAULT_FREQUENCY})")

    s = parser.add_argument_group("integration")
    s.add_argument("--duration", type=float, default=6.0, help="swim length, s (default 6, the paper's)")
    s.add_argument("--window", type=float, default=2.0,
                   help="reward window at the end of the swim, s (default 2, the paper's)")
    s.add_argument("--dt", type=float, default=4e-3, help="time step, s (default 0.004)")
    s.add_argument("--save-every", type=int, default=10,
                   help="steps between stored samples (default 10: 25 samples/s at dt 0.004)")


def parse_floats(text, name: str) -> list[float]:
    """``"1,2.5, 3"`` → ``[1.0, 2.5, 3.0]``; UsageError naming the flag otherwise."""
    if isinstance(text, (int, float)):
        return [float(text)]
    parts = [p.strip() for p in str(text).split(",")]
    if parts == [""]:
        return []
    try:
        values = [float(p) for p in parts]
    except ValueError:
        raise _usage(f"{name} must be a number or a comma list of numbers, got {text!r}") from None
    if not all(math.isfinite(v) for v in values):
        raise _usage(f"{name} values must be finite, got {text!r}")
    return values


def parse_stiffness(text):
    """``"H"``/``"M"``/``"L"`` (case-insensitive) or a number K̂b (N·mm/rad)."""
    key = str(text).strip().upper()
    if key in ("H", "M", "L"):
        return key
    try:
        value = float(key)
    except ValueError:
        raise _usage(f"--stiffness must be H, M, L or a number (K̂b, N·mm/rad), got {text!r}") from None
    if not math.isfinite(value) or value < 0:
        raise _usage(f"--stiffness must be a finite number >= 0, got {text!r}")
    return value


def build(args):
    """Namespace → ``(model, gait, options, labels)``; UsageError/ValueError on bad input.

    ``labels`` is a dict of human-readable settings (stiffness and hm labels) for printing.
    """
    import mubot_jax as mj

    noa = args.noa
    if noa is None or noa < 1:
        raise _usage(f"--noa must be an integer >= 1, got {noa!r}")
    stiffness = parse_stiffness(args.stiffness)

    hm = args.hm
    if hm is None and not (args.ca is not None and args.cp is not None):
        hm = "HM-4"
    if hm is not None:
        key = str(hm).strip().upper()
        hm = key if key.startswith("HM-") else "HM-" + key
        if hm not in mj.HYDRO_PRESETS:
            raise _usage(f"--hm must be one of 1-4 or {', '.join(mj.HYDRO_PRESETS)}, got {args.hm!r}")
    model = mj.make_model(noa=noa, stiffness=stiffness, hm=hm, ca=args.ca, cp=args.cp, ar=args.ar,
                          cf=args.cf, cd=args.cd, resistance=args.resistance)

    amplitude = parse_floats(args.amplitude, "--amplitude")
    if len(amplitude) == 1:
        amplitude = amplitude * noa
    if len(amplitude) != noa:
        raise _usage(f"--amplitude needs 1 or NoA={noa} values, got {len(amplitude)} ({args.amplitude!r})")
    if args.phase is not None:
        phase = parse_floats(args.phase, "--phase")
        if len(phase) == noa - 1:
            phase = [0.0] + phase
        if len(phase) != noa:
            raise _usage(f"--phase needs NoA-1={noa - 1} values (Ψ_2..Ψ_NoA), got {len(phase)} ({args.phase!r})")
        phase[0] = 0.0
    else:
        lag = DEFAULT_PHASE_LAG if args.phase_lag is None else args.phase_lag
        if not math.isfinite(lag):
            raise _usage(f"--phase-lag must be finite, got {lag!r}")
        phase = [(-lag * j) % 1.0 for j in range(noa)]
    if not (math.isfinite(args.frequency) and args.frequency > 0):
        raise _usage(f"--frequency must be a finite number > 0 Hz, got {args.frequency!r}")
    gait = mj.make_gait(amplitude=amplitude, phase=phase, frequency=args.frequency)

    for name in ("duration", "window", "dt"):
        v = getattr(args, name)
        if not (math.isfinite(v) and v > 0):
            raise _usage(f"--{name} must be a finite number > 0, got {v!r}")
    options = mj.SimOptions(dt=args.dt, duration=args.duration, window=args.window, save_every=args.save_every)
    labels = {
        "stiffness": stiffness if isinstance(stiffness, str) else f"{stiffness:g}",
        "hm": hm or "",
    }
    return model, gait, options, labels


def describe(model, gait, options, labels) -> list[str]:
    """Human-readable lines describing the run (printed by the commands)."""
    k_hat = float(model.normalized_stiffness_nmm)
    hm = labels.get("hm") or "custom"
    amp = ", ".join(f"{float(a):.3g}" for a in np.asarray(gait.amplitude))
    phase = ", ".join(f"{float(p):.3f}" for p in np.asarray(gait.phase))
    return [
        f"model: NoA {model.noa}, stiffness {labels.get('stiffness', '')} (K̂b {k_hat:.4g} N·mm/rad), "
        f"{hm} (Ca {float(model.ca):g}, Cp {float(model.cp):g}), AR {float(model.aspect_ratio):g}, "
        f"R {float(model.resistance):g} Ω, BL {100 * float(model.body_length):.2f} cm",
        f"gait: f {float(gait.frequency):.3g} Hz, e [{amp}] V, Ψ [{phase}] cycles",
        f"swim: {options.duration:g} s at dt {options.dt:g} s, speed = mean over the last {options.window:g} s",
    ]


def speed_line(speed_m_s: float, body_length_m: float) -> str:
    return f"speed: {100 * speed_m_s:.3f} cm/s = {speed_m_s / body_length_m:.4f} BL/s"


def check_out_path(path: str, suffixes: tuple[str, ...], flag: str = "--out") -> str:
    """Check the extension and that the parent folder exists (before any slow work)."""
    ext = os.path.splitext(path)[1].lower()
    if ext not in suffixes:
        raise _usage(f"{flag} must end in {' or '.join(suffixes)}, got {path!r}")
    parent = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(parent):
        raise _usage(f"{flag}: folder {parent!r} does not exist")
    return path


def save_npz(path, model, gait, options, labels, traj, points, speed_m_s) -> None:
    """Write the documented trajectory file (see README, "The .npz file")."""
    np.savez_compressed(
        path,
        t=np.asarray(traj.t), q=np.asarray(traj.q), qd=np.asarray(traj.qd), com=np.asarray(traj.com),
        points=np.asarray(points),
        noa=np.int64(model.noa),
        stiffness=np.float64(model.normalized_stiffness_nmm),
        stiffness_label=np.str_(labels.get("stiffness", "")),
        stiffness_nm=np.float64(model.stiffness),
        hm=np.str_(labels.get("hm", "")),
        ca=np.float64(model.ca), cp=np.float64(model.cp), ar=np.float64(model.aspect_ratio),
        cf=np.float64(model.cf), cd=np.float64(model.cd), resistance=np.float64(model.resistance),
        amplitude=np.asarray(gait.amplitude, dtype=np.float64),
        phase=np.asarray(gait.phase, dtype=np.float64),
        frequency=np.float64(gait.frequency),
        dt=np.float64(options.dt), duration=np.float64(options.duration), window=np.float64(options.window),
        save_every=np.int64(options.save_every),
        speed_m_s=np.float64(speed_m_s), body_length_m=np.float64(model.body_length),
    )


def load_npz(path) -> dict:
    """Read a file written by :func:`save_npz`; UsageError when it is not one."""
    if not os.path.isfile(path):
        raise FileNotFoundError(f"no such file: {path!r}")
    try:
        with np.load(path, allow_pickle=False) as data:
            out = {k: data[k] for k in data.files}
    except Exception as exc:  # noqa: BLE001 - any unreadable file is a usage error here
        raise _usage(f"cannot read {path!r} as .npz: {exc}") from None
    missing = [k for k in ("t", "com", "points", "noa", "frequency", "amplitude", "phase",
                           "speed_m_s", "body_length_m") if k not in out]
    if missing:
        raise _usage(f"{path!r} is not a mubot-jax trajectory file (missing {', '.join(missing)})")
    return out
