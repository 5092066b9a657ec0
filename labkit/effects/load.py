"""External torques on the output shaft."""

from __future__ import annotations

from labkit.effects.base import Effect, Param, register


@register
class LoadTorque(Effect):
    """Constant external torque on the output shaft (an offset load, a hanging mass, a
    belt preload).

    Physics
    -------
    Eq. (5) of the paper becomes ``J domega/dt = K_s i - T_c sgn(omega) - B omega + T_load``.
    ``T_load`` [N m] is positive when it pushes the shaft in the positive direction.

    Residual signature
    ------------------
    The base model's speed error has the same sign in both directions of motion and
    shifts the steady-state speed by ``T_load / (K_s^2/R_a + B)``; the apparent Coulomb
    friction differs between forward and reverse runs by ``2 |T_load|``. At rest with
    0 V a large enough load turns the shaft backwards.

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
