"""The checks of a swim's times and an EPHE search's settings, importable without JAX.

Why a module of its own: :class:`~mubot_jax.physics.swim.SimOptions` and
:class:`~mubot_jax.optimise.ephe.EPHEConfig` validate these values, and so does a study's
:class:`~mubot_jax.study.settings.SearchProtocol`, which the command line builds and checks before
JAX loads.  One implementation here serves all three, so the rules and their messages cannot drift
apart.  Like :mod:`mubot_jax.defaults`, it imports nothing but the standard library.
"""

from __future__ import annotations

import math

#: the fewest steps per drive period a fixed step may take: below this the sampled drive and the
#: response it excites are aliased (a 1e9 Hz drive at 4 ms gives a meaningless, finite speed)
MIN_STEPS_PER_CYCLE = 10
#: the most steps of one swim (the loop counter is a 32-bit integer)
MAX_STEPS = 2**31 - 1
#: how EPHE weights its elite when a reward is <= 0 (optimise.ephe)
NEGATIVE_REWARDS = ("shift", "clip")


def check_count(name: str, value, minimum: int = 1) -> int:
    """``value`` when it is an integer >= ``minimum`` (not a bool), else ``ValueError`` naming it."""
    if isinstance(value, bool) or not hasattr(value, "__index__") or int(value) < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def check_swim_times(dt, duration, window) -> None:
    """``ValueError`` unless dt, duration and window (s) are finite and > 0, the swim and its reward
    window are whole numbers of steps, the window fits in the swim and the swim in a 32-bit counter."""
    for name, v in (("dt", dt), ("duration", duration), ("window", window)):
        if not (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v > 0):
            raise ValueError(f"{name} must be a finite number > 0, got {v!r}")
    if abs(duration / dt - round(duration / dt)) > 1e-6:
        raise ValueError(f"duration {duration} s is not a whole number of dt={dt} s steps")
    if abs(window / dt - round(window / dt)) > 1e-6:
        raise ValueError(f"window {window} s is not a whole number of dt={dt} s steps")
    if window > duration:
        raise ValueError(f"window ({window} s) must not exceed duration ({duration} s)")
    if duration / dt > MAX_STEPS:
        raise ValueError(f"duration/dt = {duration:g}/{dt:g} = {duration / dt:.3g} steps; a swim "
                         f"takes at most {MAX_STEPS} (the loop counter is a 32-bit integer)")


def check_resolution(frequency_hz: float, dt: float, name: str = "frequency") -> None:
    """``ValueError`` when a drive of ``frequency_hz`` is resolved by fewer than
    :data:`MIN_STEPS_PER_CYCLE` steps of ``dt`` (s), saying the largest frequency ``dt`` resolves."""
    if frequency_hz * dt * MIN_STEPS_PER_CYCLE > 1.0:
        raise ValueError(f"{name} {frequency_hz:g} Hz is not resolved by dt {dt:g} s ({1 / (frequency_hz * dt):.3g} "
                         f"steps per cycle; at least {MIN_STEPS_PER_CYCLE} needed): use f <= "
                         f"{1 / (MIN_STEPS_PER_CYCLE * dt):g} Hz or dt <= {1 / (MIN_STEPS_PER_CYCLE * frequency_hz):.3g} s")


#: the widest search distribution EPHE accepts (logit units and cycles; docs/ephe.md): the sigmoid of
#: Eq. 15's map is flat beyond |z| ≈ 10, and a phase width of one cycle already covers the circle
MAX_SIGMA = 100.0


def check_ephe(*, rollouts, elite, amplitude_max, frequency_min, frequency_max, sigma_floor,
               negative_rewards, initial_sigmas: dict | None = None) -> None:
    """``ValueError`` naming the field for EPHE settings that cannot run: rollouts M and elite K
    (1 <= K <= M), a finite cap e_max > 0 and band 0 < f_min < f_max (Hz), finite widths > 0, and
    the negative-reward rule.  ``initial_sigmas``: further widths to check (name → value)."""
    if not (isinstance(rollouts, int) and not isinstance(rollouts, bool) and rollouts >= 1):
        raise ValueError(f"rollouts must be an integer >= 1, got {rollouts!r}")
    if not (isinstance(elite, int) and not isinstance(elite, bool) and 1 <= elite <= rollouts):
        raise ValueError(f"elite must be an integer in [1, rollouts={rollouts}], got {elite!r}")
    widths = {**(initial_sigmas or {}), "sigma_floor": sigma_floor}
    # finite bounds only: an infinite cap or band has no logistic map, and would not round-trip
    # through settings.json (JSON has no inf)
    for name, v in {"amplitude_max": amplitude_max, "frequency_min": frequency_min,
                    "frequency_max": frequency_max, **widths}.items():
        if not math.isfinite(v):
            raise ValueError(f"{name} must be finite, got {v!r}")
    if not amplitude_max > 0:
        raise ValueError(f"amplitude_max must be > 0, got {amplitude_max!r}")
    if not 0 < frequency_min < frequency_max:
        raise ValueError(f"need 0 < frequency_min < frequency_max, got {frequency_min!r}, {frequency_max!r}")
    for name, v in widths.items():
        if not 0 < v <= MAX_SIGMA:
            raise ValueError(f"{name} must be in (0, {MAX_SIGMA:g}], got {v!r} (a width in the search's logit and "
                             "cycle coordinates: beyond a few units the sigmoid saturates and a phase wraps)")
    if negative_rewards not in NEGATIVE_REWARDS:
        raise ValueError(f"negative_rewards must be 'shift' or 'clip', got {negative_rewards!r}")
