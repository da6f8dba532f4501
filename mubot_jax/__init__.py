"""mubot-jax: a JAX-vectorised, differentiable simulator of the μBot multi-link swimming robot.

The package is layered (docs/architecture.md); each layer imports only from the ones below it::

    cli → commands → study → optimise → physics → xla

Python API (the CLI and notebooks use the same functions)::

    from mubot_jax import make_model, make_gait, SimOptions, simulate, reward, batch_rewards
    model = make_model(noa=4, stiffness="H", hm="HM-3")
    gait = make_gait(amplitude=[2, 2, 2, 2], phase=[0, 0.75, 0.5, 0.25], frequency=2.0)
    speed = reward(model, gait, options=SimOptions())      # m/s, the paper's reward
    traj = simulate(model, gait, options=SimOptions())     # decimated states, centre of mass

All of them compose with ``jax.jit``, ``jax.vmap`` and ``jax.grad``; the gradient of ``reward`` and
``batch_rewards`` runs the batched adjoint.  Inside your own ``jax.jit`` on the CPU use
:func:`jit` (``jax.jit`` with the package's XLA options, :func:`mubot_jax.xla.compiler_options`)::

    grad = jit(jax.grad(lambda e: reward(model, Gait(e, gait.phase, gait.frequency), SimOptions())))

Gradients: :mod:`mubot_jax.physics.gradients`; optimisers: :mod:`mubot_jax.optimise`; the
paper's study (sweep, report, calibration, animation): :mod:`mubot_jax.study`.
"""

__version__ = "0.1.0"

from .physics.diagnostics import Diagnostics, diagnose, link_geometry
from .physics.gait import (Gait, gait_from_dict, gait_to_dict, gait_to_vector, make_gait, travelling_wave_gait,
                           vector_to_gait, voltages)
from .physics.model import Model, stack_models
from .physics.rollout import SimOptions, State, Trajectory, batch_rewards, rest_state, reward, simulate
from .study.protocol import HYDRO_PRESETS, STIFFNESS_PRESETS_NMM, make_model
from .xla import jit

__all__ = [
    "Diagnostics", "Gait", "HYDRO_PRESETS", "Model", "STIFFNESS_PRESETS_NMM", "SimOptions", "State",
    "Trajectory", "batch_rewards", "diagnose", "gait_from_dict", "gait_to_dict", "gait_to_vector", "link_geometry",
    "jit", "make_gait", "make_model", "rest_state", "reward", "simulate", "stack_models", "travelling_wave_gait",
    "vector_to_gait", "voltages",
]
