"""Opening a motor: the simulated motor, the simulated Arduino or the real board, with one interface.

:func:`open_motor` picks the implementation from ``port``; :func:`open_kit` is the
course's default kit (the real firmware on the simulated Arduino). Both return a
:class:`labkit.hardware.base.MotorBase` whose ``close()`` (or the end of a ``with`` block) sets 0 V.
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path

from labkit.errors import LabkitError, ParameterError
from labkit.hardware.base import MotorBase
from labkit.hardware.hil import SimulatedArduino
from labkit.hardware.interface import DEFAULT_SAMPLE_TIME
from labkit.hardware.ports import find_board
from labkit.hardware.serial_motor import SerialMotor
from labkit.hardware.simdevice import SimulatedMotor


def open_motor(port=None, *, sample_time: float = DEFAULT_SAMPLE_TIME, record=None, **options) -> MotorBase:
    """Open the simulated motor or the real board, with the same interface.

    Parameters
    ----------
    port : None, "sim", "auto" or str
        ``None`` or ``"sim"``: the in-process simulated motor
        (:class:`labkit.hardware.simdevice.SimulatedMotor`). ``"auto"``: the one Arduino
        found by USB vendor/product id (:func:`labkit.hardware.ports.find_board`). Anything
        else: a serial device path (``"/dev/ttyACM0"``, ``"COM3"``, the simulated
        Arduino's pty) for :class:`labkit.hardware.serial_motor.SerialMotor`.
    sample_time : float
        Sample (and on-board controller) period Ts [s]; default 0.05 (the paper's).
    record : path, optional
        Start recording to this CSV file at once (see :meth:`MotorBase.record_to`).
    **options
        Passed on: ``model``, ``realtime``, ``dt`` for the simulator; ``watchdog``,
        ``keepalive``, ``reply_timeout``, ``connect_timeout`` for the board.
    """
    if port is None or (isinstance(port, str) and port.strip().lower() == "sim"):
        motor = SimulatedMotor(sample_time=sample_time, **options)
    else:
        if not isinstance(port, (str, os.PathLike)):
            raise ParameterError(
                f"port must be None/'sim' (simulator), 'auto' or a serial device path such as '/dev/ttyACM0', got {port!r}."
            )
        device = find_board(str(port) if isinstance(port, Path) else os.fspath(port))
        motor = SerialMotor(device, sample_time=sample_time, **options)
    return _recording(motor, record)


def open_kit(port=None, *, sample_time: float = DEFAULT_SAMPLE_TIME, record=None, realtime: bool = True,
             params=None, truth_log=None) -> MotorBase:
    """The course's kit: the simulated Arduino by default, the real board when ``port`` is given.

    Parameters
    ----------
    port : None, "auto" or str
        ``None``: start a simulated Arduino (:class:`labkit.hardware.hil.SimulatedArduino`,
        the real firmware on a simulated ATmega328P and EMG30) and connect to it
        through the serial driver, exactly as to a board. If the firmware is not
        built (``make firmware``), the in-process simulator is used instead and a
        warning says so. ``"sim"``: the in-process simulator. ``"auto"`` or a
        device path: the real board (:func:`open_motor`).
    sample_time : float
        Ts [s] (default 0.05).
    record : path, optional
        CSV file to record to from the start.
    realtime : bool
        Simulated Arduino only: real-time pacing (default) or as fast as it computes
        (then the watchdog is set to 5 s of board time, its maximum).
    params : MotorParams, optional
        The simulated motor (default :func:`labkit.motor.params.lab_motor`).
    truth_log : path, optional
        Simulated Arduino only: CSV of the true motor state (see ``labkit.hardware.hil``).

    Returns
    -------
    MotorBase
        The motor; closing it sets 0 V and stops the simulated Arduino.
    """
    if port is not None:
        options = {"model": params} if params is not None and str(port).strip().lower() == "sim" else {}
        return open_motor(port, sample_time=sample_time, record=record, **options)
    try:
        board = SimulatedArduino(params, realtime=realtime, truth_log=truth_log).start()
    except LabkitError as exc:      # firmware not built, simavr missing: said in the warning
        warnings.warn(f"the simulated Arduino is not available ({exc}); using the in-process simulator instead.",
                      RuntimeWarning, stacklevel=2)
        return open_motor("sim", sample_time=sample_time, record=record, model=params, realtime=realtime)
    try:
        motor = open_motor(board.port, sample_time=sample_time, watchdog=0.5 if realtime else 5.0)
    except BaseException:
        board.close()
        raise
    motor.source = f"simulated Arduino {board.port} (labkit.hardware.hil, {'real time' if realtime else 'fast'})"
    motor.attach(board)
    return _recording(motor, record)


def _recording(motor: MotorBase, record) -> MotorBase:
    """``motor``, recording to ``record`` if given; closed (0 V) if the recording cannot start."""
    if record is not None:
        try:
            motor.record_to(record)
        except BaseException:
            motor.close()
            raise
    return motor
