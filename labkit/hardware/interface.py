"""The one motor interface for the simulator and the real board: :class:`Motor`, :class:`Sample`, faults.

A notebook switches between them with one line, as with TCLab, but without
global flags or a hidden clock speed-up::

    from labkit.hardware.connect import open_motor
    with open_motor(PORT) as motor:          # PORT = "sim", "auto" or "/dev/ttyACM0"
        motor.record_to("runs/step.csv")
        motor.set_voltage(2.0)
        for s in motor.samples(3.0):        # one Sample per sample period Ts
            if s.t > 1.0:
                motor.set_voltage(10.0)
    # leaving the block (normally, by an exception or Ctrl-C) sets 0 V

Both implementations -- :class:`labkit.hardware.simdevice.SimulatedMotor` (the model
in-process) and :class:`labkit.hardware.serial_motor.SerialMotor` (the Arduino running
``firmware/labkit_motor``, or the simulated Arduino's pty) -- follow the
:class:`Motor` protocol below and share :class:`labkit.hardware.base.MotorBase`.

Speed is measured as the firmware measures it, from encoder counts per sample
period (``PROTOCOL_SPEC``/``firmware/PROTOCOL.md``)::

    omega_k = (counts_k - counts_{k-1}) 2 pi / (cpr Ts)        [rad/s]
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Iterator, Protocol, runtime_checkable

#: Default sample period [s]: the paper's 50 ms (Sect. 3, long against tau ~ 150 ms but
#: needed for enough encoder transitions at low speed, Fig. 5); also the firmware default.
DEFAULT_SAMPLE_TIME = 0.05

@dataclass(frozen=True)
class Sample:
    """One sample period's measurement, as the board streams it.

    Attributes
    ----------
    t : float
        Time of the sample [s] on the device's clock, from the start of the stream.
    seq : int
        Sequence number of the sample line (consecutive; a gap means lost lines).
    counts : int
        Cumulative encoder count (360 per output revolution on the EMG30).
    omega : float
        Output-shaft speed [rad/s] from the counts over the last sample period.
    u : float
        Voltage applied to the motor from this sample on [V].
    i : float
        Measured motor current [A] (signed by direction).
    setpoint : float
        Speed setpoint of the on-board PI [rad/s]; in position mode the position setpoint
        [counts]; while a sine excites the motor its frequency [Hz]; 0 in open-loop mode.
    fault : int
        0 none, 1 watchdog (host went silent), 2 motor-driver fault.
    """

    t: float
    seq: int
    counts: int
    omega: float
    u: float
    i: float
    setpoint: float
    fault: int = 0


FAULTS = {
    0: "none",
    1: "watchdog: the board heard no command from the host for longer than its watchdog time and set 0 V",
    2: "motor-driver fault: the MC33926 pulled nSF low (over-temperature, short circuit or under-voltage) and the board set 0 V",
}


def omega_from_counts(delta_counts: int, periods: int, sample_time: float, counts_per_rev: int) -> float:
    """Speed [rad/s] from an encoder-count difference over ``periods`` sample periods of ``sample_time`` [s].

    ``omega = delta_counts 2 pi / (cpr periods Ts)``, the firmware's formula.
    """
    return delta_counts * 2.0 * math.pi / (counts_per_rev * periods * sample_time)


@runtime_checkable
class Motor(Protocol):
    """What every labkit motor offers (simulated or real). Units: V, A, rad/s, s."""

    sample_time: float       #: sample period Ts [s]
    counts_per_rev: int      #: encoder counts per output revolution
    v_supply: float          #: supply voltage [V], the largest |u|
    source: str              #: where the data comes from (for the CSV metadata)
    lost_samples: int        #: sample lines lost so far (sequence gaps)

    def set_voltage(self, volts: float) -> float:
        """Open-loop: apply ``volts`` [V] (clamped to the supply); returns the applied voltage."""

    def stop(self) -> None:
        """0 V, open-loop mode."""

    def run_pi(self, kc: float, ti: float, setpoint: float, anti_windup: str = "conditional",
               tt: float | None = None) -> None:
        """Closed loop on the board: PI with gain ``kc`` [V/(rad/s)], integral time ``ti`` [s]."""

    def set_setpoint(self, setpoint: float) -> None:
        """New speed setpoint [rad/s] for the running on-board PI."""

    def run_position(self, controller, target: int) -> None:
        """Position loop on the board (``labkit.control.position.PositionController``) on ``target`` [counts]."""

    def set_position(self, target: int) -> None:
        """New position setpoint [counts] for the running position loop."""

    def run_sine(self, offset: float, amplitude: float, frequency: float, *, f_end: float | None = None,
                 duration: float | None = None) -> None:
        """Open loop: ``offset + amplitude sin(2 pi f t)`` [V] set at every sample (a chirp to ``f_end``)."""

    def read(self, timeout: float | None = None) -> Sample:
        """The next sample in order (none is skipped)."""

    def latest(self, timeout: float | None = None) -> Sample:
        """The newest sample (older unread ones are dropped from the queue, not from the recording)."""

    def samples(self, duration: float) -> Iterator[Sample]:
        """The next ``duration`` seconds of samples."""

    def drain(self) -> int:
        """Drop the queued, unread samples (they stay in the recording); returns how many."""

    def record_to(self, path, **metadata): ...

    def stop_recording(self, complete: bool = False, through=None) -> None: ...

    @property
    def metadata(self) -> dict: ...

    def close(self) -> None:
        """0 V and release the device."""

    def __enter__(self): ...

    def __exit__(self, *exc) -> None: ...
