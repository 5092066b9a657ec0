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
