"""Heating of the winding: the armature resistance of Eq. (1) rises with the current."""

from __future__ import annotations

from labkit.motor.effects.base import Effect, Param, register

#: Relative fall of ``K_s`` per relative rise of ``R_a``: the remanence of ferrite magnets (those of small
#: brushed motors such as the EMG30) falls about 0.2 %/K (ferrite grades: -0.18 to -0.20 %/K of B_r),
#: copper's resistance rises 0.393 %/K (IEC 60028): 0.2 / 0.393 = 0.51.
KS_DROP = 0.51


@register
class ThermalDrift(Effect):
    """Winding resistance rising as the copper heats up.

    Physics
    -------
    Copper's resistance rises by 0.39 %/K. The winding heats with the copper
    loss ``R_a i^2`` and cools towards ambient with a thermal time constant, so
    ``R_a`` of Eq. (1) becomes ``R_a (1 + r)`` with the relative rise ``r``, and the
    warming magnets lower ``K_s`` of Eqs. (3)-(4) to ``K_s (1 - k_s r)``::

        dr/dt = (g i_a^2 - r) / tau_th,      r(0) = 0 (cold start)

    where ``g = 0.0039/K x R_th x R_a`` is the steady rise per A^2 (``R_th`` the
    winding's thermal resistance [K/W]).

    Parameters
    ----------
    thermal_gain : float
        Steady-state relative resistance rise per A^2 of mean squared current
        [1/A^2]. Typical 0.1-0.5 /A^2 for a motor of this size (R_th 5-20 K/W).
    thermal_tau : float
        Thermal time constant of the winding  [s]. Typical 10-60 s.
    ks_drop : float
        ``k_s``, relative fall of ``K_s`` per relative rise of ``R_a``  [1]; held at
        :data:`KS_DROP` = 0.51 (ferrite magnets), not fitted.

    Residual signature
    ------------------
    Residuals against time: the model is right at the start of the run and
    grows wrong as the run goes on, most after phases of high current
    (reversals, stalls). A hotter winding gives less current for the same
    voltage, so the measured accelerations get slower than the model's; the
    fitted base model is a compromise between the cold start and the hot end.

    Confirm on the bench
    --------------------
    Measure the winding resistance with the shaft blocked (``R = U / i`` at a low
    voltage) before and right after a minute of hard reversals; or repeat the
    same step test cold and hot.
    """

    name = "thermal_drift"
    summary = "resistance rising as the winding heats"
    parameters = (
        Param("thermal_gain", "1/A^2", 0.25, (0.0, 5.0), (0.1, 0.5),
              "steady relative resistance rise per A^2"),
        Param("thermal_tau", "s", 30.0, (0.5, 3600.0), (10.0, 60.0),
              "thermal time constant of the winding"),
        Param("ks_drop", "1", KS_DROP, (0.0, 1.0), (KS_DROP, KS_DROP),
              "relative fall of the torque constant per relative rise of the resistance (held)"),
    )
    #: held at :data:`KS_DROP`, not fitted (see labkit.fitting.output_error): speed data cannot separate
    #: it from ``thermal_gain``
    fixed = ("ks_drop",)

    @classmethod
    def fixed_from_data(cls, data) -> dict:
        return {"ks_drop": KS_DROP}

    @classmethod
    def start_range(cls, p, scales: dict) -> tuple[float, float]:
        """The winding's time constant is seen only when it is comparable with the run: 0.3-1x its duration."""
        if p.name == "thermal_tau" and scales.get("duration"):
            d = scales["duration"]
            return max(p.bounds[0], 0.3 * d), min(p.bounds[1], d)
        return super().start_range(p, scales)

    def apply(self, coef) -> None:
        coef.thermal_gain += self.values["thermal_gain"]
        coef.thermal_tau = self.values["thermal_tau"]
        coef.thermal_ks = self.values["ks_drop"]
