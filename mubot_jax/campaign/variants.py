"""The reproduction study's design as data: the model variants (each an alternative reading of the
paper) and the controlled experiments (one model field changed from the default model).

Plain data, importable without JAX, so ``mubot-jax reproduce --help`` can list them before JAX
loads; :mod:`mubot_jax.campaign.reproduction` and :mod:`mubot_jax.campaign.experiments` run them.
"""

from __future__ import annotations

from ..defaults import PAPER_CD

#: variant name → (label, the SweepSettings fields it changes from the default model)
VARIANTS = {
    "default": ("default model", {}),
    "every_plane": ("pressure on every AMV plane (Eq. 5 as written)", {"pressure_planes": "every_plane"}),
    "no_nose": ("pressure on every plane but the nose", {"pressure_planes": "no_nose"}),
    "ar2": ("stiffness K̃b = K̂b·AR² (Eq. 13 read with AR²)", {"stiffness_scale": "ar2"}),
    "literal": ("stiffness K̃b = K̂b (Table I's value as the joint stiffness)", {"stiffness_scale": "literal"}),
}

#: sweep experiment name → (label, the one field changed, the claims it is about)
SWEEP_EXPERIMENTS = {
    "fin_spring_1": ("fin spring Γ(N+1) = 1 instead of 5 (Eq. 12)", {"fin_stiffness_ratio": 1.0}, ("C8", "C6")),
    "drag_quarter": (f"C_d = {PAPER_CD / 4:g} instead of {PAPER_CD:g} (Eq. 7)", {"cd": PAPER_CD / 4},
                     ("C6", "C5", "C4")),
}

#: every experiment, in the order they run and are reported
EXPERIMENT_KEYS = (*SWEEP_EXPERIMENTS, "slowest_cap", "added_mass_window")
