"""An independent reference "true motor" simulator and the discovery corpus built with it.

Nothing here imports labkit's model, kernel, effects or mystery code: the physics is written
from scratch (motor-side constants, gearbox, output-shaft conversion, friction with sticking by
events of :func:`scipy.integrate.solve_ivp`), so that a diagnosis scored on these files is scored
on data labkit did not make (issue 9, part 7).

Modules
-------
motor      motor-side parameters, the three reference motors, the ODE with sticking/current-limit events
effects    the physical effects (driver, friction, load, sensor, thermal, the gear-motor effects, two kinds
           outside labkit's catalogue), as parameters of the true motor
backlash   the two-body motor with a dead angle between the encoder's side and the load
excitation realistic inputs: rest, steps, staircases, reversals, a PRBS-like section
sensors    encoder counting, firmware speed, current ADC
layouts    the four file layouts written as measurement CSVs
linear     a force-input linear axis under position control (1 kHz), exact piecewise solution
corpus     the corpus builder: ``python -m tests.refsim.corpus OUTDIR [--small|--test|--held-out]``
score      scoring a diagnosis JSON against truth.json (effect sets, equivalents, unexplained and where)
"""
