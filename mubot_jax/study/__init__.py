"""Running studies on the simulator: a study's settings (:mod:`.settings`: the search protocol and
the model options), Table I's cases (:mod:`.cases`), the explore grid (:mod:`.grid`), the one
optimisation engine and run loop (:mod:`.engine`), the per-gait analyses (:mod:`.analysis`), and
the studies on it — the Table I sweep (:mod:`.sweep`), design-space grids (:mod:`.explore`) and the
speed–cost front (:mod:`.pareto`) — and their results folders read back (:mod:`.results`)."""
