"""mubot-jax: a JAX-vectorised, differentiable simulator of the μBot multi-link swimming robot.

The package is layered (docs/architecture.md); each layer imports only from the ones below it::

    cli → commands → campaign → presentation → study → optimise → physics → xla → ground floor
    (ground floor: defaults, checks, io, trajectory_file — no JAX)

Python API (the CLI and notebooks use the same functions)::

    from mubot_jax import make_model, make_gait, SimOptions, simulate, reward, batch_rewards
    model = make_model(noa=4, stiffness="H", hm="HM-3")
    gait = make_gait(amplitude=[2, 2, 2, 2], phase=[0, 0.75, 0.5, 0.25], frequency=2.0)
    speed = reward(model, gait, options=SimOptions())      # m/s, the paper's reward
    traj = simulate(model, gait, options=SimOptions())     # decimated states, centre of mass

All of them compose with ``jax.jit``, ``jax.vmap`` and ``jax.grad``; the gradient of ``reward`` and
``batch_rewards`` runs the batched adjoint, and under your own ``jax.jit`` their kernels run as the
package's compiled executables (the package's XLA options kept)::

    grad = jax.jit(jax.grad(lambda e: reward(model, Gait(e, gait.phase, gait.frequency), SimOptions())))

Around code that differentiates ``simulate`` on the CPU use :func:`jit` (``jax.jit`` with the
package's XLA options, :func:`mubot_jax.xla.compiler_options`).

A results folder of ``sweep``, ``explore``, ``pareto`` or ``reproduce`` comes back as a tidy table
with units in its column names, the settings and the software that made it::

    res = load_study("results/sweep")    # res.table: a pandas.DataFrame if installed, else a dict
    res.table["speed_cm_s"], res.units["speed_cm_s"], res.settings["amplitude_max"]

Gradients: :mod:`mubot_jax.physics.gradients`; optimisers: :mod:`mubot_jax.optimise` (gradient
co-design of gait and design: :func:`optimize_codesign`, :mod:`mubot_jax.optimise.codesign`); running
studies (sweep, explore, Pareto front): :mod:`mubot_jax.study`; their figures and movies:
:mod:`mubot_jax.presentation`; the paper-reproduction campaign (scorecard, report, calibration):
:mod:`mubot_jax.campaign`.
"""

__version__ = "0.1.0"

import importlib

# The public names, loaded on first use (PEP 562): ``import mubot_jax`` stays cheap (no JAX) until a
# name is touched, so the CLI can parse its arguments before JAX loads.  ``from mubot_jax import
# make_model`` and ``mubot_jax.make_model`` work as with eager imports.
_EXPORTS = {
    "Diagnostics": ".physics.diagnostics", "diagnose": ".physics.diagnostics", "link_geometry": ".physics.diagnostics",
    "Gait": ".physics.gait", "gait_from_dict": ".physics.gait", "gait_to_dict": ".physics.gait",
    "gait_to_vector": ".physics.gait", "make_gait": ".physics.gait", "stack_gaits": ".physics.gait",
    "travelling_wave_gait": ".physics.gait",
    "vector_to_gait": ".physics.gait", "voltages": ".physics.gait",
    "Model": ".physics.model", "model_from_dict": ".physics.model", "model_to_dict": ".physics.model",
    "stack_models": ".physics.model",
    "optimize_codesign": ".optimise.codesign",
    "Objective": ".physics.rollout", "SimOptions": ".physics.rollout", "State": ".physics.rollout", "Trajectory": ".physics.rollout",
    "batch_rewards": ".physics.rollout", "rest_state": ".physics.rollout", "reward": ".physics.rollout",
    "simulate": ".physics.rollout",
    "HYDRO_PRESETS": ".study.cases", "STIFFNESS_PRESETS_NMM": ".study.cases", "make_model": ".study.cases",
    "ModelOptions": ".study.settings", "SearchProtocol": ".study.settings",
    "StudyResults": ".study.results", "load_study": ".study.results",
    "jit": ".xla",
}
_SUBPACKAGES = ("defaults", "checks", "io", "provenance", "trajectory_file", "xla", "physics", "optimise", "study", "presentation",
                "campaign", "commands", "cli")

__all__ = list(sorted(_EXPORTS))  # a list literal type, as __all__ must be


def __getattr__(name):
    if name in _EXPORTS:
        value = getattr(importlib.import_module(_EXPORTS[name], __name__), name)
        globals()[name] = value  # later look-ups are plain attribute reads
        return value
    if name in _SUBPACKAGES:
        return importlib.import_module(f".{name}", __name__)
    raise AttributeError(f"module 'mubot_jax' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_EXPORTS) | set(_SUBPACKAGES))
