"""The search space both gait optimisers share: EPHE's unbounded vectors z ↔ bounded gaits.

Parameters live in EPHE's unbounded space z (Eq. 15 layout) and are mapped to the bounded gait
vector γ by :func:`mubot_jax.optimise.ephe.to_gait_vector` (amplitude e_max·sigmoid, phase z mod 1,
frequency f_min + Δ·sigmoid), then to a :class:`~mubot_jax.physics.gait.Gait`.  Policy search and
gradient ascent therefore search the same gaits and start from the same initial distribution
(``ephe.init``'s mean).  ``mod`` is differentiable almost everywhere (derivative 1), so phases
move freely across the 0/1 seam under gradient ascent.
"""

from __future__ import annotations

import jax
import numpy as np

from ..physics.gait import Gait, vector_to_gait
from ..defaults import SEED_MAX, check_seed  # noqa: F401 (re-exported: the optimisers' seed check)
from ..xla import jit
from . import ephe


def z_to_gait(z, config: ephe.EPHEConfig) -> Gait:
    """Unbounded z (…, 2·NoA) → :class:`Gait` through EPHE's bounded mapping (traceable)."""
    return vector_to_gait(ephe.to_gait_vector(z, config))


@jit(static_argnames=("config",))
def z_gaits(z, config: ephe.EPHEConfig) -> Gait:
    """:func:`z_to_gait`, jitted (for a batch of z outside a trace)."""
    return z_to_gait(z, config)


@jit(static_argnames=("config",))
def z_pullback(z, grad_gait: Gait, config: ephe.EPHEConfig):
    """∂reward/∂z from ∂reward/∂gait through EPHE's mapping (the vjp of :func:`z_to_gait`)."""
    _, vjp = jax.vjp(lambda zz: z_to_gait(zz, config), z)
    return vjp(grad_gait)[0]


def initial_z(key, config: ephe.EPHEConfig, restarts: int):
    """EPHE's initial means (:func:`~mubot_jax.optimise.ephe.init`) for ``restarts`` keys split from
    ``key``: (restarts, 2·NoA)."""
    keys = jax.random.split(key, restarts)
    return jax.vmap(lambda k: ephe.init(k, config).mean)(keys)


def numpy_gait(gait: Gait) -> Gait:
    """A :class:`Gait` with numpy leaves (for results that outlive the device buffers)."""
    return Gait(amplitude=np.asarray(gait.amplitude), phase=np.asarray(gait.phase),
                frequency=np.asarray(gait.frequency))


def check_search(noa: int, config: ephe.EPHEConfig | None, restarts, key=None, **counts) -> ephe.EPHEConfig:
    """Validate the arguments both optimisers share (``key``: None or a JAX PRNG key); returns the
    EPHE config to use.

    ``counts`` maps a name to (value, minimum), e.g. ``steps=(steps, 0)``.
    """
    for name, (value, minimum) in {"restarts": (restarts, 1), **counts}.items():
        if not (isinstance(value, int) and not isinstance(value, bool) and value >= minimum):
            raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    if config is not None and not isinstance(config, ephe.EPHEConfig):
        raise ValueError(f"config must be an ephe.EPHEConfig or None, got {config!r}")
    if key is not None:
        ephe.check_key(key)
    config = config or ephe.EPHEConfig(noa=noa)
    if config.noa != noa:
        raise ValueError(f"config.noa={config.noa} but the model has NoA={noa}")
    return config


