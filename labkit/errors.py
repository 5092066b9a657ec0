"""Exceptions a student, instructor or lab technician can cause.

Every labkit error says what is wrong, names the offending value with ``!r``
and says how to fix it. The CLI prints the message on one line (no traceback)
and exits with code 2.
"""


class LabkitError(Exception):
    """Base class of every error labkit raises on purpose."""


class ParameterError(LabkitError, ValueError):
    """A physical parameter or option has an impossible value (negative inertia, zero resistance, ...)."""


class DataFileError(LabkitError, ValueError):
    """A measurement, results or survey file cannot be used as it is (missing column, bad cell, ...)."""


class SignalError(LabkitError, ValueError):
    """A time vector or signal array is unusable (not monotonic, NaN, wrong length, ...)."""


class DeviceError(LabkitError, RuntimeError):
    """The motor board cannot be reached or answered wrongly (unplugged, wrong port, lost USB, ...)."""


class FirmwareVersionError(DeviceError):
    """The board runs a firmware version this labkit does not speak."""


class DeviceTimeout(DeviceError):
    """The board did not answer a command, or stopped streaming samples, within the timeout."""


class DeviceReset(DeviceError):
    """The board rebooted during a run (boot banner seen, sequence restarted): its settings are gone."""


class PortLost(DeviceError):
    """The serial port vanished during a run (USB cable pulled, board lost power, harness killed)."""


class DeviceFault(DeviceError):
    """The board latched a fault (watchdog or motor-driver fault) and refuses to drive the motor."""


class DeadlineMissed(LabkitError, RuntimeError):
    """A real-time loop started a period later than allowed and was asked to stop instead of skipping."""


class SimulatorError(DeviceError):
    """The simulated Arduino (simavr harness) is not built, did not start, or stopped unexpectedly."""


class EffectError(LabkitError, ValueError):
    """A user's effect (a file of ``@torque_effect``/``@voltage_effect`` functions) cannot be used: a syntax
    error, a wrong signature, an exception or a non-finite result; the message names the file and effect."""


class ImplausibleSample(DeviceError):
    """The board sent a sample no motor can produce (a voltage beyond the supply, a speed far beyond the
    motor's, a time that goes backwards): the run is stopped at 0 V and the sample named."""


class CommandFailed(LabkitError, RuntimeError):
    """A ``labkit`` command run from Python (a notebook cell) exited with a code other than 0.

    The command has already printed why (one ``labkit CMD: error: ...`` line). In IPython only
    this message is shown, without a traceback: the cell stops, and Run All stops with it.
    """

    def __init__(self, argv, code: int) -> None:
        self.argv = list(argv)
        self.code = int(code)
        cmd = " ".join(str(a) for a in self.argv)
        super().__init__(f"`labkit {cmd}` exited with code {self.code}: the line above says why. "
                         "Fix that, then run this cell again.")

    def _render_traceback_(self) -> list[str]:   # IPython: the message instead of a traceback
        return [f"CommandFailed: {self}"]
