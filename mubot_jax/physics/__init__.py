"""The simulator of one μBot: model, gait, hydrodynamics, dynamics, integration, rollouts,
diagnostics and reverse mode through a swim.  Pure, jittable functions of one swimmer, vmapped
at the batched entry points; imports nothing from the layers above (optimise, study, commands)."""
