"""Friction beyond the paper's Coulomb + viscous law (Eq. 2): stiction and direction dependence."""

from __future__ import annotations

import numpy as np

from labkit.motor.effects.base import Effect, Param, register


@register
class Stiction(Effect):
    """Breakaway (static) friction above the Coulomb level.

    Physics
    -------
    Real contacts (brushes, gearbox teeth, bearings) need more torque to start
    moving than to keep moving. At rest the shaft sticks while the driving torque
    stays below the breakaway torque ``T_brk = T_c + dT_break``; once moving, the
    friction falls to the Coulomb value ``T_c`` of Eq. (2)::

        omega = 0 while |K_s i + T_ext| <= T_c + dT_break           (stick)
        J domega/dt = K_s i - T_c sgn(omega) - B omega + T_ext       (slip, Eqs. 2-5)

    Parameters
    ----------
    dT_break : float
        Breakaway torque above the Coulomb friction  [N m]. Typical on an EMG30
        bench 0.02-0.08 N m (about 50-200 % of ``T_c``).

    Residual signature
    ------------------
    Only near zero speed: after every start from rest the measured shaft stays
    still longer than the model, then jumps and overshoots the model's speed
    (the excess torque ``dT_break`` is released at once). Residuals against
    speed are large at |omega| ~ 0 and near zero at high speed; steady-state
    speeds at high voltage are unaffected.

    Confirm on the bench
    --------------------
    Ramp the voltage slowly from 0 V and note the voltage at which the shaft
    starts; ramp it down and note where it stops. Starting voltage > stopping
    voltage means stiction: ``dT_break ~ K_s (U_start - U_stop) / R_a``.
    """

    name = "stiction"
    summary = "breakaway torque above the Coulomb friction"
    parameters = (
        Param("dT_break", "N m", 0.04, (0.0, 0.5), (0.02, 0.08),
              "breakaway torque above the Coulomb friction"),
    )

    def apply(self, coef) -> None:
        d = self.values["dT_break"]
        coef.Tbrk_pos = max(coef.Tbrk_pos, coef.Tc_pos + d)
        coef.Tbrk_neg = max(coef.Tbrk_neg, coef.Tc_neg + d)


@register
class AsymmetricFriction(Effect):
    """Coulomb and viscous friction that differ between the two directions of rotation.

    Physics
    -------
    Gearbox preload, brush timing and a worn bearing make friction depend on
    the direction of motion. Eq. (2) becomes::

        T_L = T_d - T_c,fwd - B_fwd omega          for omega > 0
        T_L = T_d + T_c,rev - B_rev omega          for omega < 0
        T_c,rev = T_c + dTc,   B_rev = B + dB

    with ``T_c``, ``B`` the forward values (the base model's parameters).

    Parameters
    ----------
    dTc : float
        Reverse minus forward Coulomb friction  [N m]. Typical +/-(0.01-0.06) N m.
    dB : float
        Reverse minus forward viscous friction  [N m s/rad]. Typical
        +/-(1e-3-4e-3) N m s/rad (the forward B of the EMG30 is about 9e-4).

    Residual signature
    ------------------
    The base model, with one friction for both directions, turns too fast in
    the stiffer direction and too slow in the other: the residuals (measured
    minus model speed) have the same sign in both directions (Coulomb part),
    and they grow with |speed| at different rates forwards and backwards
    (viscous part). A constant
    ``load_torque`` explains a Coulomb-only asymmetry equally well (a constant
    torque shifts the apparent friction of the two directions in opposite
    ways), so the viscous part is what tells the two apart.

    Confirm on the bench
    --------------------
    Steady-state speed against voltage (the paper's second test) for positive
    and negative voltages: fit a straight line to each half. Different
    intercepts mean a Coulomb asymmetry (or a load torque); different slopes
    mean a viscous asymmetry.
    """

    name = "asymmetric_friction"
    summary = "Coulomb and viscous friction that differ with the direction of motion"
    parameters = (
        Param("dTc", "N m", 0.0, (-1.0, 1.0), (-0.06, 0.06), "reverse minus forward Coulomb friction"),
        Param("dB", "N m s/rad", 0.0, (-0.02, 0.05), (-4e-3, 4e-3), "reverse minus forward viscous friction"),
    )

    @classmethod
    def start_range(cls, p, scales: dict) -> tuple[float, float]:
        """As :meth:`Effect.start_range`, but no start with a negative reverse friction (``Tc + dTc < 0``
        is clipped to 0 by :meth:`apply`, where the fit would find no slope)."""
        lo, hi = super().start_range(p, scales)
        if p.name == "dTc" and scales.get("Tc"):
            lo = max(lo, -0.9 * scales["Tc"])
        return lo, hi

    @classmethod
    def fit_starts(cls, data, torque_residual) -> list[dict]:
        """``dTc`` from the unexplained torque: regressed on ``[omega > 0]`` and ``[omega < 0]`` it gives
        ``p = Tc - Tc_fwd`` and ``n = Tc_rev - Tc``, so ``dTc = n + p`` (``dB`` starts at 0)."""
        res, moving = torque_residual()
        w = data.omega
        if moving is None or moving.sum() < 20:
            return []
        X = np.column_stack([(w > 0)[moving], (w < 0)[moving]]).astype(float)
        if np.linalg.matrix_rank(X) < 2:
            return []
        (pos, neg), *_ = np.linalg.lstsq(X, res[moving], rcond=None)
        dtc = float(np.clip(neg + pos, -1.0, 1.0))
        return [{"dTc": dtc, "dB": 0.0}]

    def apply(self, coef) -> None:
        old = coef.Tc_neg
        coef.Tc_neg = max(0.0, coef.Tc_pos + self.values["dTc"])
        coef.Tbrk_neg = max(coef.Tc_neg, coef.Tbrk_neg + (coef.Tc_neg - old))
        coef.B_neg = max(0.0, coef.B_pos + self.values["dB"])
