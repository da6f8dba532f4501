"""mubot-jax: a JAX-vectorised, differentiable simulator of the μBot multi-link swimming robot.

Python API (the CLI and notebooks use the same functions)::

    from mubot_jax import make_model, make_gait, SimOptions, simulate, reward, batch_rewards
    model = make_model(noa=4, stiffness="H", hm="HM-3")
    gait = make_gait(amplitude=[4, 4, 4, 4], phase=[0, 0.75, 0.5, 0.25], frequency=2.0)
    speed = reward(model, gait, options=SimOptions())      # m/s, the paper's reward
    traj = simulate(model, gait, options=SimOptions())     # decimated states, centre of mass
"""

from .diagnostics import Diagnostics, diagnose, link_geometry
from .gait import Gait, gait_to_vector, make_gait, travelling_wave_gait, vector_to_gait, voltages
from .model import HYDRO_PRESETS, STIFFNESS_PRESETS_NMM, Model, make_model, stack_models
from .rollout import SimOptions, State, Trajectory, batch_rewards, rest_state, reward, simulate

__all__ = [
    "Diagnostics", "Gait", "HYDRO_PRESETS", "Model", "STIFFNESS_PRESETS_NMM", "SimOptions", "State",
    "Trajectory", "batch_rewards", "diagnose", "gait_to_vector", "link_geometry", "make_gait",
    "make_model", "stack_models", "rest_state", "reward", "simulate", "travelling_wave_gait", "vector_to_gait",
    "voltages",
]
__version__ = "0.1.0"
