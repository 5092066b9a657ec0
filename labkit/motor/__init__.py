"""Layer 1, motor physics: parameters, inertia, the exact-ZOH kernel of Eqs. (1)-(5), the model, the simulator, the effects.
What a DC motor does, in SI units at the output shaft; nothing here knows about data files, control or hardware.
May import: labkit.errors, labkit.live (the ground floor) only."""
