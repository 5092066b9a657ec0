"""The motor driver and the command path: deadband, output saturation, current limit, delay.

The paper's Eq. (1) takes the converter output ``U_a`` as the commanded voltage;
a real H-bridge (the paper's L6207 and Pololu MC33926) and a real controller
differ from that in the ways modelled here.
"""

from __future__ import annotations

from labkit.motor.effects.base import Effect, Param, register


@register
class Deadzone(Effect):
    """Driver deadband: small commands give no voltage, larger ones lose a fixed amount.

    Physics
    -------
    H-bridge drivers switch with dead time and need a minimum PWM duty before
    the bridge conducts; many firmwares also clip small duties. The applied
    voltage of Eq. (1) becomes::

        U_a = 0                          for |u| <= u_dead
        U_a = u - u_dead sgn(u)          for |u| >  u_dead

    Parameters
    ----------
    u_dead : float
        Deadband half-width  [V]. Typical 0.3-1.5 V for a 12 V PWM driver
        (a few percent of the duty range).

    Residual signature
    ------------------
    The model is too fast at every voltage by the same ``u_dead`` worth of
    speed, which the base fit partly hides by raising the Coulomb friction
    ``T_c``. What friction cannot copy: with a command below ``u_dead`` while
    the shaft turns (coasting, voltage reversals, small commands) the driver
    applies 0 V, and a reversed command brakes ``u_dead`` volts less hard.
    Residuals against input voltage jump around u = 0 and the model turns at
    small commands where the shaft stays still.

    Confirm on the bench
    --------------------
    With the shaft free, raise the command from 0 V in 0.1 V steps and measure the
    driver's output voltage with a multimeter (or the motor current): nothing
    until ``u_dead``, then a straight line of slope 1.
    """

    name = "deadzone"
    summary = "driver deadband: small commands give no output voltage"
    parameters = (
        Param("u_dead", "V", 0.6, (0.0, 6.0), (0.3, 1.5), "deadband half-width of the driver"),
    )

    def apply(self, coef) -> None:
        coef.deadzone += self.values["u_dead"]


@register
class VoltageSaturation(Effect):
    """Driver output limited below the commanded voltage at high voltage.

    Physics
    -------
    A bipolar H-bridge (the L6207 or MC33926) loses about 1-3 V across its
    switches, and firmware often caps the duty cycle, so the motor never sees
    the full supply. The applied voltage of Eq. (1) is clipped::

        U_a = max(-v_max, min(v_max, u))

    Parameters
    ----------
    v_max : float
        Largest voltage the driver delivers  [V]. Typical 7-10.5 V on a 12 V supply.

    Residual signature
    ------------------
    Residuals against input voltage: zero up to ``v_max``, then the measured
    speed falls short of the model in proportion to ``|u| - v_max``. The
    base fit lowers the gain ``K_s`` to compromise, so it over-predicts at
    high voltage and under-predicts at medium voltage; the speed at high
    voltages is flat in the data.

    Confirm on the bench
    --------------------
    Measure the motor terminal voltage with a multimeter at 6, 9 and 12 V
    commands: it follows the command and then stops rising at ``v_max``.
    The steady-state speed-versus-voltage line of the paper bends flat at the top.
    """

    name = "voltage_saturation"
    summary = "driver output below the command at high voltage"
    parameters = (
        Param("v_max", "V", 9.0, (0.5, 50.0), (7.0, 10.5), "largest output voltage of the driver"),
    )

    def apply(self, coef) -> None:
        coef.v_max = min(coef.v_max, self.values["v_max"])


@register
class CurrentLimit(Effect):
    """Driver current limit: the armature current cannot exceed ``i_max``.

    Physics
    -------
    Drivers (and bench supplies) chop or fold back the output when the current
    reaches a limit; SimTwo's EMG30 model clamps it at ``imax = 1 A``. Eqs. (1)
    and (3) hold while ``|i| < i_max``; at the limit ``i = +/- i_max`` and the
    torque ``K_s i_max`` caps the acceleration::

        |i_a| <= i_max   =>   |J domega/dt + T_c sgn(omega) + B omega| <= K_s i_max

    Parameters
    ----------
    i_max : float
        Current limit  [A]. Typical 0.5-1.5 A (EMG30 rated 0.53 A, stall 2.5 A,
        SimTwo ``imax`` 1 A).

    Residual signature
    ------------------
    Only during large transients (big steps, reversals): the measured speed
    rises along a straight ramp (constant acceleration) while the model's rises
    exponentially and faster; residuals against acceleration grow at high
    |acceleration|. Steady-state speeds are unaffected.

    Confirm on the bench
    --------------------
    Measure the current (the MC33926's FB pin gives 525 mV/A) during a 0 -> 12 V
    step or a reversal: it flattens at ``i_max`` instead of peaking near ``U / R_a``.
    """

    name = "current_limit"
    summary = "driver current limit"
    parameters = (
        Param("i_max", "A", 1.0, (0.01, 20.0), (0.5, 1.5), "driver current limit"),
    )

    def apply(self, coef) -> None:
        coef.i_max = min(coef.i_max, self.values["i_max"])


@register
class Delay(Effect):
    """Transport / computation delay between the command and the applied voltage.

    Physics
    -------
    The controller computes, transmits and applies a command a little later
    than it is logged (serial link, PWM update period, sampling). The applied
    voltage of Eq. (1) is the command ``t_delay`` seconds earlier (the dead
    time ``t_d`` of the paper's Eq. 6)::

        U_a(t) = u(t - t_delay)

    Parameters
    ----------
    t_delay : float
        Delay  [s]. Typical 0.01-0.06 s (one published EMG30 fit uses a
        converter delay of 0.05 s; REFERENCE.md).

    Residual signature
    ------------------
    After every step of the command the model moves first: residuals are
    spikes of the sign of the step, proportional to the acceleration
    (residuals against acceleration are a straight line through zero), and
    the input cross-correlation of the residuals has a peak at small positive
    lags. Steady-state speeds are unaffected.

    Confirm on the bench
    --------------------
    Log the command and the encoder count at a high rate (1 kHz) across a step
    and read the time from the command change to the first count.
    """

    name = "delay"
    summary = "transport/computation delay of the command"
    parameters = (
        Param("t_delay", "s", 0.02, (0.0, 1.0), (0.01, 0.06), "delay from command to applied voltage"),
    )

    @classmethod
    def start_range(cls, p, scales: dict) -> tuple[float, float]:
        """A delay of a few sample periods is common (a command computed in one sample, applied in
        the next): the range reaches 0.02 s + 2 T_s."""
        lo, hi = super().start_range(p, scales)
        return lo, min(p.bounds[1], max(hi, 0.02 + 2 * scales.get("sample_time", 0.0)))

    def apply(self, coef) -> None:
        coef.delay += self.values["t_delay"]


@register
class SupplySag(Effect):
    """A source resistance behind the bridge: the supply voltage sags with the current drawn.

    Physics
    -------
    A battery pack (or a weak bench supply, or long thin leads) has an internal resistance
    ``R_s``. The H-bridge switches the source onto the winding with duty ``d = u / V_s`` (the
    firmware computes the duty from the command and the supply voltage ``V_s``), so while it
    conducts the bridge passes on the source's terminal voltage, not ``V_s``::

        U_a = d (V_s - R_s i_s),      i_s = sgn(d) i_a  (the current drawn from the source)

    which is ``d (V_s - R_s |i_a|)`` while the motor draws current (``i_a`` of the duty's sign); while
    it brakes or regenerates (``i_a`` against the duty) the source takes current back and its voltage
    rises by ``R_s |i_a|``. In Eq. (1) this is a resistance ``|d| R_s`` in series with the winding,
    ``U_a = d V_s - |d| R_s i_a``: the more duty, the more of the source's resistance the winding sees.
    ``V_s`` is the file's ``# supply_voltage:`` line (else ``# v_supply:``), held, not fitted.

    Parameters
    ----------
    R_s : float
        Source resistance seen by the bridge  [ohm]. Typical 0.3-3 ohm: an alkaline AA cell has
        0.15-0.3 ohm (Energizer E91 datasheet), so a pack of eight 1.2-2.4 ohm, more when worn or
        cold; a lead-acid battery or a good bench supply has < 0.1 ohm (invisible).
    supply_voltage : float
        The source's voltage with no current  [V], from the file (``# supply_voltage: 12``).

    Residual signature
    ------------------
    Where the motor draws much current at a large duty (starts and reversals at high voltage,
    a stalled shaft) the measured speed lags the model; at steady speed the current is small
    and the sag with it, so the steady speeds are nearly right. The residuals follow the
    current times the duty (pattern ``current``), unlike a ``current_limit`` (a hard cap at one
    current, a straight-line speed ramp) or ``voltage_saturation`` (a cap at one voltage, also
    at steady speed).

    Confirm on the bench
    --------------------
    Measure the bridge's supply terminals with a multimeter (or the MC33926's VIN on a scope)
    during a 12 V start from rest: it dips by ``R_s i`` while the current is large. Or measure
    the source's open-circuit voltage, then its voltage with a known resistor as load:
    ``R_s = (V_open / V_load - 1) R_load``.
    """

    name = "supply_sag"
    summary = "source resistance behind the bridge: the supply sags with the current"
    parameters = (
        Param("R_s", "ohm", 1.0, (0.0, 50.0), (0.3, 3.0), "source resistance behind the bridge"),
        Param("supply_voltage", "V", 12.0, (0.5, 100.0), (12.0, 12.0),
              "the source's voltage with no current (from the file)"),
    )
    #: read from the file, not fitted (see labkit.fitting.output_error)
    fixed = ("supply_voltage",)

    @classmethod
    def fixed_from_data(cls, data) -> dict:
        """``# supply_voltage:`` of the file (``Data.supply_voltage``), else its ``v_supply``."""
        return {"supply_voltage": float(getattr(data, "supply_voltage", None) or data.v_supply)}

    @classmethod
    def start_range(cls, p, scales: dict) -> tuple[float, float]:
        """``typical`` scaled by this motor's winding resistance over the EMG30's (a sag that matters
        is a fraction of ``R_a``)."""
        if p.name == "R_s":
            f = scales.get("ohm", 1.0)
            return max(p.bounds[0], p.typical[0] * f), min(p.bounds[1], p.typical[1] * f)
        return super().start_range(p, scales)

    def apply(self, coef) -> None:
        coef.sag_R += self.values["R_s"]
        coef.sag_V = self.values["supply_voltage"]
