"""labkit: a DC-motor (EMG30) control lab in Python and Jupyter.

The modules, in the order of the course:

* :mod:`labkit.motor.params`: motor parameters (the paper's Eqs. 1-5) and the EMG30 defaults
* :mod:`labkit.motor.inertia`: the load's moment of inertia (record + plates)
* :mod:`labkit.motor.model`, :mod:`labkit.motor.kernel`, :mod:`labkit.motor.sim`: the motor model and its simulator
* :mod:`labkit.motor.effects`: optional physics (friction, deadzone, saturation, delay, ...)
"""

__version__ = "0.1.0"

from labkit.errors import LabkitError  # noqa: E402

#: The short names, imported when first used (PEP 562): ``import labkit`` (and every ``labkit.X``
#: module, the command line included) then does not load the compiled kernel (numba, ~200 MB of
#: memory) unless it is needed; ``labkit tune`` never needs it.
_LAZY = {"EMG30": "labkit.motor.params", "MotorParams": "labkit.motor.params", "lab_motor": "labkit.motor.params",
         "MotorModel": "labkit.motor.model", "Plant": "labkit.motor.sim", "State": "labkit.motor.sim",
         "simulate": "labkit.motor.sim"}


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'labkit' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_LAZY))


__all__ = ["__version__", "LabkitError", "EMG30", "MotorParams", "lab_motor", "MotorModel", "Plant", "State", "simulate"]
