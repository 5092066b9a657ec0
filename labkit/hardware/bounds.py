"""What a sample from the board may say: physical bounds, checked for every sample the driver receives.

A board with a faulty firmware, a wrong firmware that happens to speak the protocol, line noise
that still parses, or a hostile device on the port can send numbers no motor produces
(``u = 10^6 V``, counts jumping by 2^31, time going backwards). A driver that trusts them
records nonsense and reports "speed at the end 100931236 rad/s". :class:`SampleBounds` says
why a sample is impossible, or ``None``:

* ``|u| <= 1.1 v_supply``: the H-bridge applies at most the supply (10 % for the supply's own
  tolerance and the PWM rounding);
* ``|omega| <= 3 omega_0`` with ``omega_0 = v_supply / Ks``, the motor's no-load speed at the
  supply (Eqs. 1-5 at steady state without friction, an upper bound; the EMG30's is 23.5 rad/s
  at 12 V, its datasheet says 216 rpm = 22.6 rad/s); the counts may change by at most that
  speed over the samples since the last one (plus one count of rounding);
* the device time strictly increases, by about ``Ts`` per sample period (``periods`` after
  lost lines): within ``max(2 ms, 20 %)`` of ``periods x Ts``;
* ``|i| <= 10 v_supply / Ra`` (ten times the stall current, above any shield's current sense),
  ``|setpoint| <= 3 omega_0`` (in position mode: the position setpoints the driver may send), ``fault`` one of the protocol's codes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from labkit.hardware.interface import FAULTS
from labkit.motor.params import EMG30, MotorParams

#: Margins of the bounds (module docstring).
SUPPLY_MARGIN = 1.10
SPEED_FACTOR = 3.0
CURRENT_FACTOR = 10.0
TIME_TOLERANCE_MS = 2.0
TIME_TOLERANCE_FRACTION = 0.20


@dataclass(frozen=True)
class SampleBounds:
    """The bounds for one board: sample period ``Ts`` [s], encoder ``counts_per_rev``, supply [V], motor."""

    sample_time: float
    counts_per_rev: int
    v_supply: float
    motor: MotorParams = EMG30

    @property
    def max_speed(self) -> float:
        """``3 v_supply / Ks``  [rad/s]."""
        return SPEED_FACTOR * self.v_supply / self.motor.Ks

    def max_counts(self, periods: int) -> int:
        """Largest count change over ``periods`` sample periods at :attr:`max_speed`  [counts]."""
        return math.ceil(self.max_speed * periods * self.sample_time * self.counts_per_rev / (2 * math.pi)) + 1

    def check_values(self, u: float, i: float, setpoint: float, fault: int, position: bool = False) -> str | None:
        """Why the sample's own values are impossible (volts, amps, rad/s), or None.

        ``position``: the board runs its position loop, whose samples carry the setpoint in encoder
        counts; it is then bounded by the position setpoints the driver sends
        (:data:`labkit.hardware.validate.MAX_POSITION_COUNTS`), not by a speed."""
        if not abs(u) <= SUPPLY_MARGIN * self.v_supply:
            return f"u = {u:.6g} V is beyond the {self.v_supply:g} V supply + 10 %"
        i_max = CURRENT_FACTOR * self.v_supply / self.motor.Ra
        if not abs(i) <= i_max:
            return f"i = {i:.6g} A is beyond {i_max:.3g} A, ten times the motor's stall current"
        if position:
            from labkit.hardware.validate import MAX_POSITION_COUNTS

            if not abs(setpoint) <= MAX_POSITION_COUNTS:
                return f"setpoint = {setpoint:.6g} counts is beyond the +/-{MAX_POSITION_COUNTS} counts the driver sends"
        elif not abs(setpoint) <= self.max_speed:
            return f"setpoint = {setpoint:.6g} rad/s is beyond {self.max_speed:.3g} rad/s, 3x the no-load speed"
        if fault not in FAULTS:
            return f"fault code {fault!r} is not one of the protocol's {sorted(FAULTS)!r}"
        return None

    def check_step(self, dt_ms: int, periods: int, dcounts: int) -> str | None:
        """Why the step from the previous sample is impossible: time [ms] and counts over ``periods``."""
        expected = periods * self.sample_time * 1000.0
        if dt_ms <= 0 or dt_ms >= 1 << 31:
            return "the device time went backwards (or stood still)"
        if abs(dt_ms - expected) > max(TIME_TOLERANCE_MS, TIME_TOLERANCE_FRACTION * expected):
            return (f"the device time advanced by {dt_ms} ms over {periods} sample(s), not about "
                    f"{expected:g} ms (Ts = {self.sample_time * 1000:g} ms)")
        limit = self.max_counts(periods)
        if abs(dcounts) > limit:
            return (f"the encoder count changed by {dcounts} in {periods} sample(s), more than the {limit} counts "
                    f"3x the no-load speed ({self.max_speed:.3g} rad/s) allows")
        return None
