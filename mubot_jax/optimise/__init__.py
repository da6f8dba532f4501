"""Gait optimisers: EPHE (pure ask/tell, :mod:`.ephe`), its driver on the simulator
(:mod:`.policy_search`) and gradient ascent through the simulator (:mod:`.gradient_ascent`), over
the search space both share (:mod:`.gait_space`)."""
