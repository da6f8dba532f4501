"""Gait optimisers: EPHE (pure ask/tell, :mod:`.ephe`), its driver on the simulator
(:mod:`.policy_search`) and gradient ascent through the simulator (:mod:`.gradient_ascent`), over
the search space both share (:mod:`.gait_space`); and gradient co-design of the gait with design
fields of the robot (joint stiffness, fin stiffness ratio, aspect ratio, fin length;
:mod:`.codesign`, also ``mubot_jax.optimize_codesign``)."""
