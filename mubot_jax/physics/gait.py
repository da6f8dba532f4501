"""Sinusoidal voltage gaits (Eq. 14) and their EPHE parameter vector (Eq. 15)."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Gait:
    """Voltage gait of Eq. 14, E_j(t) = e_j sin(2π(f t + Ψ_j)), Ψ_1 = 0.

    Attributes:
      amplitude: e_j, V, shape (..., NoA).
      phase: Ψ_j in cycles (fraction of a period), shape (..., NoA); Ψ_1 is ignored (taken as 0).
      frequency: f, Hz, shape (...).
    Leading axes are batch axes (vmapped outside the physics).
    """

    amplitude: Any
    phase: Any
    frequency: Any

    @property
    def noa(self) -> int:
        return int(np.shape(self.amplitude)[-1])


def _holds_bool_or_complex(v) -> bool:
    """Whether a (nested) list or tuple holds a bool or a complex number (NumPy would cast them)."""
    if isinstance(v, (bool, np.bool_, complex)):
        return True
    return isinstance(v, (list, tuple)) and any(_holds_bool_or_complex(x) for x in v)


def make_gait(amplitude, phase, frequency) -> Gait:
    """Build and check a concrete gait (numpy float arrays).

    Args:
      amplitude: e_j, V: shape (NoA,) for one gait, or (B, NoA) for a batch of B gaits (any
        leading batch axes ``...``; the last axis is always the actuators).
      phase: Ψ_j, cycles (fractions of a period): shape (..., NoA), or (..., NoA−1) giving
        Ψ_2..Ψ_NoA (Ψ_1 = 0 is then prepended); same leading axes as ``amplitude``.
      frequency: f, Hz, > 0: shape (...) — a scalar for one gait, (B,) for a batch.

    A batch, ``make_gait(a, p, f)`` with a, p of shape (B, NoA) and f of shape (B,), is what
    :func:`~mubot_jax.physics.rollout.batch_rewards` and
    :func:`~mubot_jax.physics.gradients.batch_reward_and_grad` take (B rollouts in one call).
    ``ValueError`` naming the argument for a wrong shape, a non-number, a non-finite value or a
    frequency <= 0.
    """
    arrays = {}
    for name, v in (("amplitude", amplitude), ("phase", phase), ("frequency", frequency)):
        try:
            kind = np.asarray(v).dtype.kind
            # complex and boolean values would be cast silently (the imaginary part dropped, True = 1 V)
            if kind in "cbSUV" or _holds_bool_or_complex(v):
                raise TypeError
            arrays[name] = np.asarray(v, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"gait {name} must be real numbers, got {v!r}") from None
    amplitude, phase, frequency = (np.atleast_1d(arrays["amplitude"]), np.atleast_1d(arrays["phase"]),
                                   arrays["frequency"])
    noa = amplitude.shape[-1]
    if noa < 1:
        raise ValueError("gait amplitude needs at least one actuator (shape (..., NoA) with NoA >= 1)")
    if phase.shape[-1] == noa - 1:
        phase = np.concatenate([np.zeros(phase.shape[:-1] + (1,)), phase], axis=-1)
    if phase.shape[-1] != noa:
        raise ValueError(f"phase must have NoA={noa} or NoA-1={noa - 1} entries, got {phase.shape[-1]}")
    batch = amplitude.shape[:-1]
    if phase.shape[:-1] != batch or frequency.shape != batch:
        raise ValueError(f"gait batch shapes differ: amplitude {amplitude.shape} and phase {phase.shape} need the "
                         f"same leading shape, and frequency {frequency.shape} must be that leading shape {batch}")
    for name, v in (("amplitude", amplitude), ("phase", phase), ("frequency", frequency)):
        if not np.all(np.isfinite(v)):
            raise ValueError(f"gait {name} must be finite, got {v.tolist()!r}")
    if np.any(frequency <= 0):
        raise ValueError(f"gait frequency must be > 0 Hz, got {frequency.tolist()!r}")
    return Gait(amplitude=amplitude, phase=phase, frequency=frequency)


def voltage_coefficients(gait: Gait):
    """Per-actuator (a_j, b_j) with E_j(t) = a_j sin(2πft) + b_j cos(2πft) (Eq. 14 expanded).

    Expanding once per rollout keeps one sin/cos pair per time instead of one per actuator.
    Returns two tuples of NoA scalars.
    """
    noa = gait.noa
    a, b = [], []
    for j in range(noa):
        e = gait.amplitude[..., j]
        if j == 0:  # Ψ_1 = 0 by Eq. 14
            a.append(e)
            b.append(jnp.zeros_like(e))
        else:
            psi = 2.0 * math.pi * gait.phase[..., j]
            a.append(e * jnp.cos(psi))
            b.append(e * jnp.sin(psi))
    return tuple(a), tuple(b)


def voltages(gait: Gait, t) -> Any:
    """E_j(t) of Eq. 14, shape (..., NoA) (for plotting and diagnostics; not the hot path)."""
    t = jnp.asarray(t)[..., None]
    phase = jnp.asarray(gait.phase).at[..., 0].set(0.0)  # Ψ_1 = 0 (Eq. 14)
    frequency = jnp.asarray(gait.frequency)[..., None]
    return jnp.asarray(gait.amplitude) * jnp.sin(2.0 * math.pi * (frequency * t + phase))


def gait_to_vector(gait: Gait) -> Any:
    """γ = [e_1, Ψ_2, e_2, …, Ψ_NoA, e_NoA, f] of Eq. 15, shape (..., 2·NoA)."""
    parts = [gait.amplitude[..., :1]]
    for j in range(1, gait.noa):
        parts += [gait.phase[..., j : j + 1], gait.amplitude[..., j : j + 1]]
    parts.append(jnp.asarray(gait.frequency)[..., None])
    return jnp.concatenate(parts, axis=-1)


def vector_to_gait(gamma) -> Gait:
    """Inverse of :func:`gait_to_vector`; ``gamma`` has shape (..., 2·NoA)."""
    gamma = jnp.asarray(gamma)
    dim = gamma.shape[-1]
    if dim % 2:
        raise ValueError(f"a gait vector has 2·NoA entries, got {dim}")
    noa = dim // 2
    amplitude = jnp.stack([gamma[..., 0]] + [gamma[..., 2 * j] for j in range(1, noa)], axis=-1)
    phase = jnp.stack(
        [jnp.zeros_like(gamma[..., 0])] + [gamma[..., 2 * j - 1] for j in range(1, noa)], axis=-1
    )
    return Gait(amplitude=amplitude, phase=phase, frequency=gamma[..., -1])


def travelling_wave_gait(noa: int, amplitude: float = 3.0, frequency: float = 2.0, waves_per_segment: float = 0.25) -> Gait:
    """A reasonable hand-made gait: equal amplitudes ``amplitude`` V at ``frequency`` Hz, phase lag
    ``waves_per_segment`` cycles per joint."""
    if not (isinstance(noa, (int, np.integer)) and not isinstance(noa, bool) and noa >= 1):
        raise ValueError(f"noa must be an integer >= 1, got {noa!r}")
    phase = -waves_per_segment * np.arange(noa)
    return make_gait(np.full(noa, amplitude), phase % 1.0, frequency)


def stack_gaits(gaits) -> Gait:
    """One batched :class:`Gait` (leading axis B) from a sequence of B one-swimmer gaits of one NoA:
    what :func:`~mubot_jax.physics.rollout.batch_rewards` takes.  ``ValueError`` for an empty
    sequence, an entry that is not a one-swimmer Gait, or mixed NoA."""
    gaits = list(gaits)
    if not gaits:
        raise ValueError("stack_gaits needs at least one gait")
    for i, g in enumerate(gaits):
        if not isinstance(g, Gait) or np.ndim(g.frequency) != 0:
            raise ValueError(f"stack_gaits takes one-swimmer Gaits (make_gait of (NoA,) arrays); entry {i} is "
                             f"{type(g).__name__ if not isinstance(g, Gait) else 'a batch'}")
    noas = sorted({int(np.shape(g.amplitude)[-1]) for g in gaits})
    if len(noas) != 1:
        raise ValueError(f"gaits to stack must share NoA, got NoA {noas}")
    return make_gait(np.stack([np.asarray(g.amplitude) for g in gaits]), np.stack([np.asarray(g.phase) for g in gaits]),
                     np.stack([np.asarray(g.frequency) for g in gaits]))


def gait_to_dict(gait: Gait) -> dict:
    """The JSON form of one gait (the one schema of every results file): ``amplitude_V`` (NoA),
    ``phase_cycles`` (NoA, Ψ_1 = 0), ``frequency_Hz``.  Inverse: :func:`gait_from_dict`."""
    return {"amplitude_V": np.asarray(gait.amplitude).tolist(), "phase_cycles": np.asarray(gait.phase).tolist(),
            "frequency_Hz": float(np.asarray(gait.frequency))}


def gait_from_dict(record: dict) -> Gait:
    """A checked :class:`Gait` from :func:`gait_to_dict`'s form; ``ValueError`` naming a missing key."""
    missing = [k for k in ("amplitude_V", "phase_cycles", "frequency_Hz") if k not in record]
    if missing:
        raise ValueError(f"a gait record needs {', '.join(missing)}")
    return make_gait(record["amplitude_V"], record["phase_cycles"], record["frequency_Hz"])
