"""labkit: a DC-motor (EMG30) control lab in Python and Jupyter.

The modules, in the order of the course:

* :mod:`labkit.motor.params`: motor parameters (the paper's Eqs. 1-5) and the EMG30 defaults
* :mod:`labkit.motor.inertia`: the load's moment of inertia (record + plates)
* :mod:`labkit.motor.model`, :mod:`labkit.motor.kernel`, :mod:`labkit.motor.sim`: the motor model and its simulator
* :mod:`labkit.motor.effects`: optional physics (friction, deadzone, saturation, delay, ...)
"""

__version__ = "0.1.0"

from labkit.errors import LabkitError  # noqa: E402
from labkit.motor.params import EMG30, MotorParams, lab_motor  # noqa: E402
from labkit.motor.model import MotorModel  # noqa: E402
from labkit.motor.sim import Plant, State, simulate  # noqa: E402

__all__ = ["__version__", "LabkitError", "EMG30", "MotorParams", "lab_motor", "MotorModel", "Plant", "State", "simulate"]
