"""The flags of one swim and the lines that describe it.

* :func:`add_model_args` — the model flags (NoA, stiffness, HM or C_a/C_p, AR, C_f, C_d, R) of
  ``simulate``, ``animate``, ``optimize`` and ``pareto``; :func:`build_model` turns them into a model.
* :func:`add_gait_args` / :func:`build_gait` — a hand-made gait or a gait file (``simulate``,
  ``animate``); a gait file is a complete swimmer (:mod:`.swimmer_file`): :func:`build` takes its
  robot and swim, with the typed flags over them.
* :func:`add_integration_args` / :func:`build_options` — duration, window, dt (and save-every).
* :func:`add_model_gait_args` / :func:`build` — all three, as ``simulate`` and ``animate`` use them.

Defaults come from :mod:`mubot_jax.defaults`, never re-typed here.  Values the API validates
(NoA, C_a …, dt …) are not re-checked: its ``ValueError`` already becomes one line and exit code 2.
Only :mod:`mubot_jax.defaults` at import time: the parser is built, and the arguments checked,
before JAX loads (the functions that build models and gaits import the physics when they run).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from .. import defaults as _d
from . import UsageError
from .arguments import MAX_CLI_NOA, Given, noa_type, parse_floats, path_type, positive_int_type
from .work import MAX_SWIM_ESTIMATE_S, check_work

if TYPE_CHECKING:
    from ..physics.swim import SimOptions


# Defaults of the hand-made travelling wave (mubot_jax.physics.gait.travelling_wave_gait).
DEFAULT_AMPLITUDE = 3.0  # V


DEFAULT_FREQUENCY = 2.0  # Hz


DEFAULT_PHASE_LAG = 0.25  # cycles per joint (a quarter wave per segment)


def add_model_args(parser) -> None:
    """Add the model flags (Table I presets and the Eq. 1/Eq. 7 coefficients)."""
    m = parser.add_argument_group("model")
    m.add_argument("--noa", action=Given, type=noa_type, default=4, help=f"number of actuators NoA, 1..{MAX_CLI_NOA} (default 4)")
    m.add_argument("--stiffness", action=Given, default="H",
                   help="H, M, L (Table I) or the normalised stiffness K̂b in N·mm/rad (default H)")
    m.add_argument("--hm", action=Given, default=None,
                   help="hydrodynamic preset 1-4 or HM-1..HM-4 (default HM-4 unless both --ca and --cp are given)")
    m.add_argument("--ca", action=Given, type=float, default=None, help="added-mass coefficient C_a (overrides --hm)")
    m.add_argument("--cp", action=Given, type=float, default=None, help="pressure coefficient C_p (overrides --hm)")
    m.add_argument("--ar", action=Given, type=float, default=_d.PAPER_AR, help=f"segment aspect ratio AR = l/h (default {_d.PAPER_AR:g})")
    m.add_argument("--cf", action=Given, type=float, default=_d.PAPER_CF, help=f"friction coefficient C_f (default {_d.PAPER_CF:g})")
    m.add_argument("--cd", action=Given, type=float, default=_d.PAPER_CD, help=f"drag coefficient C_d (default {_d.PAPER_CD:g})")
    m.add_argument("--resistance", action=Given, type=float, default=_d.COIL_RESISTANCE,
                   help=f"coil resistance R, ohm (default {_d.COIL_RESISTANCE:g}, docs/calibration.md)")


def add_gait_args(parser) -> None:
    """Add the flags of a hand-made gait (Eq. 14)."""
    g = parser.add_argument_group("gait (Eq. 14: E_j = e_j sin(2π(f t + Ψ_j)), Ψ_1 = 0)")
    g.add_argument("--amplitude", default=str(DEFAULT_AMPLITUDE),
                   help=f"e_j in volts: one value for all actuators or a comma list of NoA values (default {DEFAULT_AMPLITUDE})")
    ph = g.add_mutually_exclusive_group()
    ph.add_argument("--phase", default=None,
                    help="Ψ_2..Ψ_NoA in cycles, comma list of NoA-1 values (or NoA values, Ψ_1 ignored)")
    ph.add_argument("--phase-lag", type=float, default=None,
                    help=f"one phase lag per joint in cycles: Ψ_j = -(j-1)·lag mod 1 (default {DEFAULT_PHASE_LAG})")
    g.add_argument("--gait", default=None, metavar="FILE.json", type=path_type,
                   help="swim the robot, gait and swim of a JSON file: 'mubot-jax optimize --out' (co-design "
                        "included), a sweep's cases/*.json, an explore's points/*.json, or a bare gait record "
                        "(amplitude_V, phase_cycles, frequency_Hz: the flags are the model). Replaces --amplitude, "
                        "--phase, --phase-lag and --frequency; a model or swim flag given overrides the file's, "
                        "and is reported")
    g.add_argument("--frequency", type=float, default=DEFAULT_FREQUENCY,
                   help=f"input frequency f, Hz, > 0 and resolved by at least 10 steps of --dt per cycle "
                        f"(default {DEFAULT_FREQUENCY})")


def add_integration_args(parser, *, save_every: bool = True) -> None:
    """Add the integration flags (defaults: :class:`~mubot_jax.physics.rollout.SimOptions`)."""
    s = parser.add_argument_group("integration")
    s.add_argument("--duration", action=Given, type=float, default=_d.DURATION,
                   help=f"swim length, s, a whole number of --dt steps; work estimated over 24 h is refused "
                        f"(default {_d.DURATION:g}, the paper's)")
    s.add_argument("--window", action=Given, type=float, default=_d.WINDOW,
                   help=f"reward window at the end of the swim, s, 0 < window <= duration (default {_d.WINDOW:g}, "
                        "the paper's)")
    s.add_argument("--dt", action=Given, type=float, default=_d.DT, help=f"time step, s, > 0 (default {_d.DT:g}, "
                   "docs/convergence.md)")
    if save_every:
        s.add_argument("--save-every", action=Given, type=positive_int_type, default=_d.SAVE_EVERY,
                       help=f"steps between stored samples, >= 1 (default {_d.SAVE_EVERY})")


def add_model_gait_args(parser) -> None:
    """Add the model, gait and integration flags to an argparse parser."""
    add_model_args(parser)
    add_gait_args(parser)
    add_integration_args(parser)


def build_model(args):
    """Namespace (of :func:`add_model_args`) → ``(model, labels)``; ``labels`` holds the stiffness
    and HM labels for printing."""
    from ..study.cases import make_model, parse_hm, parse_stiffness

    stiffness = parse_stiffness(args.stiffness)
    hm = args.hm
    if hm is None and not (args.ca is not None and args.cp is not None):
        hm = "HM-4"
    if hm is not None:
        hm = parse_hm(hm)
    model = make_model(noa=args.noa, stiffness=stiffness, hm=hm, ca=args.ca, cp=args.cp, ar=args.ar,
                       cf=args.cf, cd=args.cd, resistance=args.resistance)
    labels = {"stiffness": stiffness if isinstance(stiffness, str) else f"{stiffness:g}", "hm": hm or ""}
    return model, labels


def build_gait(args, noa: int):
    """Namespace (of :func:`add_gait_args`, without ``--gait``: :func:`build` reads a gait file) → a
    checked hand-made gait for NoA actuators."""
    from ..physics.gait import make_gait

    amplitude = parse_floats(args.amplitude, "--amplitude")
    if len(amplitude) == 1:
        amplitude = amplitude * noa
    if len(amplitude) != noa:
        raise UsageError(f"--amplitude needs 1 or NoA={noa} values, got {len(amplitude)} ({args.amplitude!r})")
    if args.phase is not None:
        phase = parse_floats(args.phase, "--phase")
        if len(phase) == noa - 1:
            phase = [0.0] + phase
        if len(phase) != noa:
            raise UsageError(f"--phase needs NoA-1={noa - 1} values (Ψ_2..Ψ_NoA), got {len(phase)} ({args.phase!r})")
        phase[0] = 0.0
    else:
        lag = DEFAULT_PHASE_LAG if args.phase_lag is None else args.phase_lag
        if not math.isfinite(lag):
            raise UsageError(f"--phase-lag must be finite, got {lag!r}")
        phase = [(-lag * j) % 1.0 for j in range(noa)]
    return make_gait(amplitude=amplitude, phase=phase, frequency=args.frequency)


def build_options(args, swim: dict | None = None) -> SimOptions:
    """Namespace (of :func:`add_integration_args`) → :class:`SimOptions` (validated there); a flag
    not typed takes its value from ``swim`` (a gait file's duration, window, dt) when given."""
    from ..physics.rollout import SimOptions
    from .swimmer_file import given

    typed = given(args)
    value = {k: getattr(args, k) if k in typed or not swim else swim[k] for k in ("dt", "duration", "window")}
    return SimOptions(**value, save_every=getattr(args, "save_every", _d.SAVE_EVERY))


def _from_gait_file(args):
    """``(model, gait, options, labels)`` of ``--gait FILE`` (:mod:`.swimmer_file`): the file's robot
    and swim, with each typed model or swim flag over it; prints what came from where."""
    from .swimmer_file import SWIM_FLAGS, given, load_swimmer_file, swimmer_model

    file = load_swimmer_file(args.gait)
    if file.model is None:  # a bare gait: the flags are the model, as they always were
        model, labels = build_model(args)
        if file.gait.noa != model.noa:
            raise UsageError(f"--gait {args.gait!r} holds a gait for NoA={file.gait.noa}, but the model has "
                             f"NoA={model.noa} (the file's model: --noa {file.gait.noa})")
        print(f"--gait {args.gait}: a bare gait record; the model and swim are the flags'")
        return model, file.gait, build_options(args), labels
    model, labels, notes = swimmer_model(file, args)
    notes += [f"--{k} {getattr(args, k):g} (the file's {file.swim[k]:g})" for k in SWIM_FLAGS
              if k in given(args) and getattr(args, k) != file.swim[k]]
    recorded = "" if file.speed_m_s is None else f", which records {100 * file.speed_m_s:.3f} cm/s"
    print(f"--gait {args.gait}: the robot, gait and swim of this {file.kind}{recorded}")
    if notes:
        print("  overridden by the flags given: " + "; ".join(notes))
    return model, file.gait, build_options(args, file.swim), labels


def build(args):
    """Namespace → ``(model, gait, options, labels)``, checked to be one swim this machine can
    simulate (resolution of the drive, run time, memory); UsageError/ValueError on bad input."""
    from ..physics.integrate import check_resolution

    if getattr(args, "gait", None) is not None:
        model, gait, options, labels = _from_gait_file(args)
    else:
        model, labels = build_model(args)
        gait, options = build_gait(args, model.noa), build_options(args)
    check_resolution(float(gait.frequency), options.dt, "--frequency")
    samples = options.n_steps // options.save_every + 1
    # stored samples: q, qd (NoA+4 each), com (2), the polyline (NoA+3 points × 2), float64 on the host
    check_work("this swim", 1, options.n_steps, limit_s=MAX_SWIM_ESTIMATE_S,
               memory_bytes=samples * 8 * (2 * (model.noa + 4) + 2 + 2 * (model.noa + 3)) * 3)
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
