"""External torques on the output shaft: a constant load, a torque that varies with the angle, a fan's drag."""

from __future__ import annotations

import numpy as np

from labkit.motor.effects.base import Effect, Param, register


@register
class LoadTorque(Effect):
    """Constant external torque on the output shaft (an offset load, a hanging mass, a
    belt preload).

    Physics
    -------
    Eq. (5) of the paper becomes ``J domega/dt = K_s i - T_c sgn(omega) - B omega + T_load``.
    ``T_load`` [N m] is positive when it pushes the shaft in the positive direction.

    Parameters
    ----------
    T_load : float
        External torque  [N m]. Typical +/-(0.015-0.06) N m on the EMG30 bench (a 50 g
        mass on a 6 cm pulley gives 0.03 N m; the Coulomb friction is ~0.04 N m).

    Residual signature
    ------------------
    The base model's speed error has the same sign in both directions of motion and
    shifts the steady-state speed by ``T_load / (K_s^2/R_a + B)``; the apparent Coulomb
    friction differs between forward and reverse runs by ``2 |T_load|``: the residuals
    (measured minus model speed) have the same sign whichever way the shaft turns,
    the model being too slow one way and too fast the other. At rest with 0 V a load larger
    than the Coulomb friction turns the shaft. A load *smaller* than the friction is exactly
    an asymmetric Coulomb friction (forward ``T_c - T_load``, reverse ``T_c + T_load``) in
    every run, and ``labkit diagnose`` then calls it ``asymmetric_friction``
    (:mod:`labkit.discovery.names`); only a load that back-drives the shaft is
    named a load.

    Confirm on the bench
    --------------------
    Run the same step forwards and backwards: a load torque moves both steady speeds
    the same way; hang a known mass on a pulley and check the shift scales with it.
    """

    name = "load_torque"
    summary = "constant external torque or force offset on the shaft"
    parameters = (
        Param("T_load", "N m", -0.02, (-0.5, 0.5), (-0.06, 0.06),
              "external torque, positive in the positive direction of rotation"),
    )

    def apply(self, coef) -> None:
        coef.T_ext += self.values["T_load"]


@register
class PositionRipple(Effect):
    """Torque that varies with the shaft angle: an unbalanced load, cogging, a bent shaft.

    Physics
    -------
    An off-centre mass on the record (``m g r sin(theta)``), the motor's cogging
    and gear-tooth meshing add a periodic torque to Eq. (5)::

        J domega/dt = K_s i - T_c sgn(omega) - B omega + T_sin sin(n theta) + T_cos cos(n theta)

    with amplitude ``sqrt(T_sin^2 + T_cos^2)`` and ``n`` periods per output turn.

    Parameters
    ----------
    T_sin, T_cos : float
        Sine and cosine amplitudes of the ripple  [N m]. Typical amplitude
        0.01-0.04 N m (e.g. 10 g at 10 cm: 0.0098 N m).
    ripple_n : float
        Periods per output-shaft revolution  [1/rev]: 1 for an unbalanced load,
        2 for an elliptic or bent part. Chosen among 1-4 by the fit (not a
        continuous parameter).

    Residual signature
    ------------------
    Residuals against shaft angle (mod 2 pi) show a sinusoid with ``n`` periods;
    against time they oscillate at ``n`` times the rotation frequency, largest
    at low speed, where the shaft may even stop at the same angles every turn.

    Confirm on the bench
    --------------------
    Turn the shaft by hand with the motor unplugged: an unbalanced load has a
    preferred rest angle (it swings back). Log speed at a low constant voltage
    and plot it against the angle: the dips repeat at the same angles every turn.
    """

    name = "position_ripple"
    summary = "torque that varies with shaft angle (unbalanced load, cogging)"
    parameters = (
        Param("T_sin", "N m", 0.0, (-0.5, 0.5), (-0.04, 0.04), "sine amplitude of the ripple torque"),
        Param("T_cos", "N m", 0.0, (-0.5, 0.5), (-0.04, 0.04), "cosine amplitude of the ripple torque"),
        Param("ripple_n", "1/rev", 1.0, (1.0, 16.0), (1.0, 2.0), "ripple periods per output-shaft turn"),
    )
    #: discrete choices tried by the fit instead of a continuous search (see labkit.fitting.output_error)
    choices = {"ripple_n": (1.0, 2.0, 3.0, 4.0)}
    #: the ripple is evaluated at the shaft angle, which the encoder measures (see labkit.fitting.output_error)
    uses_angle = True

    @classmethod
    def fit_starts(cls, data, torque_residual) -> list[dict]:
        """Amplitudes for each ``ripple_n``, regressed on the unexplained torque against the measured
        (or integrated) angle: ``T_res ~ T_sin sin(n theta) + T_cos cos(n theta) + c``; the two that
        explain most come first."""
        if data.theta is None:
            return []
        res, m = torque_residual()
        if m.sum() < 20:
            return []
        out = []
        th = data.theta[m]
        for n in cls.choices["ripple_n"]:
            X = np.column_stack([np.sin(n * th), np.cos(n * th), np.ones(th.size)])
            coef, *_ = np.linalg.lstsq(X, res[m], rcond=None)
            gain = float(np.sum((X[:, :2] @ coef[:2]) ** 2))
            out.append((gain, {"T_sin": float(coef[0]), "T_cos": float(coef[1]), "ripple_n": float(n)}))
        out.sort(key=lambda g: -g[0])
        return [v for _, v in out[:2]]

    def apply(self, coef) -> None:
        import math

        a, b = self.values["T_sin"], self.values["T_cos"]
        # a sin(n th) + b cos(n th) = A sin(n th + phi), A = hypot(a, b), phi = atan2(b, a)
        coef.ripple_amp = math.hypot(a, b)
        coef.ripple_phase = math.atan2(b, a)
        coef.ripple_n = self.values["ripple_n"]


@register
class QuadraticDrag(Effect):
    """Aerodynamic drag of a fan or propeller on the shaft: a torque that grows with the square of the speed.

    Physics
    -------
    A fan (or propeller, or a paddle in water) absorbs a torque proportional to the square of its
    speed (the dynamic pressure ``rho v^2 / 2`` on its blades at a fixed flow pattern, turbulent
    regime), always against the motion. Eq. (5) of the paper becomes::

        J domega/dt = K_s i - T_c sgn(omega) - B omega - c omega |omega|

    (the viscous ``B omega`` of Eq. 2 is linear in the speed; this term is quadratic). The kernel
    holds it over each step at the step's starting speed (:mod:`labkit.motor.kernel`).

    Parameters
    ----------
    c_drag : float
        Drag coefficient ``c``  [N m s^2/rad^2]. Typical 2e-5-3e-4 on the EMG30 bench: a hobby fan or
        propeller absorbing 0.01-0.15 N m at the motor's 22 rad/s (1-18 % of its 0.86 N m stall torque).
        On a gearbox that passes a share ``eta`` of the motor's torque (without ``gear_efficiency`` in the
        model) the fit gives ``c / eta``, as it gives ``J, B, T_c`` divided by ``eta``: measured on the
        reference corpus's 100:1 motor (eta 0.62), the fitted ``c`` was 1.62-1.68 times the true one.

    Residual signature
    ------------------
    The base model fits a compromise friction: it is too fast at high speed and too slow at
    medium speed, so the residuals (measured minus model speed) against speed form a parabola in
    ``|omega|``, odd in the direction (negative at both ends, positive in the middle); the steady
    speed against voltage bends over at high voltage (compare ``voltage_saturation``, which clips
    at one voltage, and ``current_limit``, which acts during accelerations only). The pattern is
    ``speed_squared``.

    Confirm on the bench
    --------------------
    Run the paper's steady-state test (speed against voltage) with and without the fan: without
    it the points lie on a straight line; with it the line bends, and the torque deficit
    ``K_s (U - K_s omega) / R_a - T_c - B omega`` divided by ``omega^2`` is the same number ``c``
    at every speed. Or let the shaft coast from full speed: the fan's deceleration falls with the
    square of the speed.
    """

    name = "quadratic_drag"
    summary = "a fan or propeller: drag torque c omega |omega|"
    parameters = (
        Param("c_drag", "N m s^2/rad^2", 1e-4, (0.0, 1e-2), (2e-5, 3e-4), "quadratic drag coefficient"),
    )

    @classmethod
    def start_range(cls, p, scales: dict) -> tuple[float, float]:
        """``typical`` for the EMG30 scaled by this motor's stall torque over its no-load speed squared
        (the drag that absorbs the same share of the torque at the same share of the top speed)."""
        f = scales.get("N m", 1.0) / scales.get("rad/s", 1.0) ** 2
        lo, hi = p.typical[0] * f, p.typical[1] * f
        return max(lo, p.bounds[0]), min(hi, p.bounds[1])

    def apply(self, coef) -> None:
        coef.drag += self.values["c_drag"]
