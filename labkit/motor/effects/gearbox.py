"""The gearbox between the motor and the load: its dead angle (backlash) and its efficiency."""

from __future__ import annotations

import math

from labkit.motor.effects.base import Effect, Param, register

#: Backlash of small spur gearheads measured at the output shaft: "typically 1-7 degrees"
#: (MICROMO, *Precision gearhead application considerations*); 1-4 degrees for the EMG30's class,
#: 2 degrees as the position-control lesson's bench (issue 19).
TYPICAL_GAP_DEG = (1.0, 4.0)


@register
class Backlash(Effect):
    """A dead angle in the gearbox between the motor-side encoder and the load.

    Physics
    -------
    The EMG30's encoder sits on the motor shaft, before the 30:1 gearbox, so it measures
    the motor side; the load turns on the output shaft, beyond the gearbox's dead
    angle ``g`` (the play between the gear teeth, seen at the output shaft). The inertia
    ``J`` of Eq. (5) is split there: the motor side (rotor and gears) has
    ``J_m = (1 - s) J``, the load ``J_l = s J``. With ``delta = theta_m - theta_l`` in
    ``[-g/2, g/2]``::

        inside the gap:   J_m domega_m/dt = K_s i - T_c sgn(omega_m) - B omega_m + T_ext   (Eqs. 2-5)
                          J_l domega_l/dt = 0                                        (the load coasts)
        gap closes:       omega' = (J_m omega_m + J_l omega_l) / J      (inelastic impact: momentum kept)
        in contact:       J domega/dt = K_s i - T_c sgn(omega) - B omega + T_ext          (Eqs. 2-5)

    Contact holds while the motor side pushes the load (at ``delta = +g/2`` while the common
    acceleration is ``>= 0``, at ``-g/2`` while it is ``<= 0``); when the drive falls back
    the motor side leaves the load and crosses the gap with its own inertia only. Friction
    and external torques are taken on the motor side (the gear train and the brushes
    carry the EMG30's friction); the load turns freely on its bearing. The kernel
    (:mod:`labkit.motor.kernel`) takes each part of a step exactly (zero-order hold) and finds
    the impact inside the step. A run from rest starts with the load in the middle of the gap.

    Parameters
    ----------
    gap : float
        Dead angle at the output shaft  [rad]. Typical 1-4 degrees (0.017-0.070 rad):
        small spur gearheads show 1-7 degrees at the output (MICROMO, *Precision
        gearhead application considerations*); the position-control lesson's bench has 2 degrees.
    load_share : float
        Share of the inertia ``J`` beyond the gap, ``J_l / J``  [1]. Typical 0.6-0.95: the lab's
        record-and-plates load is about 0.9 of ``J`` (lesson 02's ``J_motor`` is the rest).

    Residual signature
    ------------------
    Nothing while the shaft turns one way under a steady drive (then the two are in contact
    and the model is the base one). At every reversal of the drive torque (voltage reversals,
    braking, coasting to a stop) the encoder's side leaves the load and crosses the gap with a
    fraction ``1 - s`` of the inertia: the measured speed jumps ahead of the model (a spike of
    the new sign), then falls back when the gap closes and the load is picked up (momentum
    shared, the speed drops by ``s`` of the difference). Residuals sit at direction changes of the
    drive (``reversal``), not at high speed; in a position loop with integral action the motor
    hunts across the gap (a limit cycle of about the gap's size).

    Confirm on the bench
    --------------------
    With the motor unpowered, hold the load disc still and rock the motor side (or, with
    the motor shaft held, rock the load by hand): the load moves through the dead angle
    before the encoder counts (``g`` = the angle turned with no count change, at the output
    shaft). Or command slow reversals at a low voltage and read the counts: at each reversal
    the encoder runs ahead by about ``g`` before the load's marker moves.
    """

    name = "backlash"
    summary = "dead angle in the gearbox between the motor-side encoder and the load"
    parameters = (
        Param("gap", "rad", math.radians(2.0), (0.0, 0.35),
              tuple(math.radians(x) for x in TYPICAL_GAP_DEG), "dead angle of the gearbox at the output shaft"),
        Param("load_share", "1", 0.9, (0.0, 0.99), (0.6, 0.95), "share of the inertia beyond the gap (the load's)"),
    )

    #: the fine grid of :meth:`fit_starts`: the gap in steps of this many degrees [deg], three load shares
    START_STEP_DEG = 0.1
    START_SHARES = (0.6, 0.75, 0.9)

    @classmethod
    def fit_starts(cls, data, torque_residual) -> list[dict]:
        """A fine grid over the typical gap (0.1 degree steps) at three load shares, each tried by one
        simulation (labkit.fitting.add_effect): the speed's error is a rugged function of the gap (an impact
        moves from one sample to the next as the gap changes), so a coarse grid lands in the wrong valley and
        the fit cannot climb out of it."""
        lo, hi = (math.degrees(x) for x in cls.parameters[0].typical)
        gaps = [math.radians(g) for g in _frange(lo, hi, cls.START_STEP_DEG)]
        return [{"gap": g, "load_share": s} for g in gaps for s in cls.START_SHARES]

    def apply(self, coef) -> None:
        coef.gap = self.values["gap"]
        coef.load_share = self.values["load_share"]


def _frange(lo: float, hi: float, step: float) -> list[float]:
    n = int(round((hi - lo) / step))
    return [lo + k * step for k in range(n + 1)]


@register
class GearEfficiency(Effect):
    """A gearbox that passes only part of the motor's torque: ``K_t = eta K_e`` at the output shaft.

    Physics
    -------
    Tooth friction that grows with the transmitted torque takes a fixed share of it: the output
    shaft sees ``eta`` of the motor's torque, while the back-EMF (Eq. 4) is set by the speed alone.
    Eqs. (3)-(5) become::

        T_d = eta K_s i_a,     e = K_s omega,     J domega/dt = eta K_s i_a - T_c sgn(omega) - B omega

    Divided by ``eta`` this is the paper's model with ``J``, ``B`` and ``T_c`` divided by ``eta``
    (the kernel steps exactly that, :mod:`labkit.motor.kernel`). So **alone it is the base model with
    J, B and Tc scaled by 1/eta**: from the voltage and the speed no run can tell it. Only the current
    and a known inertia separate them: with ``i`` logged, ``K_s i`` is the motor's torque, and with
    ``J`` held at its declared value (``# fixed: J``, lesson 02's computed inertia) the torque the
    speed needs, ``J domega/dt``, is ``eta`` of it. :meth:`identifiable` says when that holds; the
    search does not try the effect otherwise and says why.

    Parameters
    ----------
    eta : float
        Gear efficiency  [1]. Typical 0.6-0.9: spur gearheads lose a few percent per stage, and a
        30:1 head has three or four stages (0.9^3 = 0.73).

    Residual signature
    ------------------
    With the current logged and ``J`` held: the model's acceleration is too large for the current
    it draws, everywhere the shaft accelerates or decelerates (pattern ``acceleration`` and
    ``current``), by the factor ``1/eta``; the fitted ``T_c`` and ``B`` come out too large by the
    same factor, and a free ``J`` would move to ``J / eta`` (a declared inertia the fit contradicts).
    Without a held ``J`` there is no signature at all.

    Confirm on the bench
    --------------------
    Measure the torque constant both ways: ``K_e`` from the no-load speed and voltage
    (``(U - R_a i) / omega``), and ``K_t`` from a stall torque with a lever and a scale
    (``T / i``) at the output shaft: ``eta = K_t / K_e``. Or hang a known mass on a pulley and
    compare the current it needs with ``m g r / K_e``.
    """

    name = "gear_efficiency"
    summary = "gearbox passing a share eta of the torque (Kt = eta Ke)"
    parameters = (
        Param("eta", "1", 0.8, (0.2, 1.0), (0.6, 0.9), "gear efficiency Kt / Ke"),
    )

    @classmethod
    def identifiable(cls, data) -> str | None:
        """``None`` when the run can tell ``eta`` (the current logged and ``J`` held), else why not."""
        held = tuple(getattr(data, "fixed", ()) or ())
        has_current = getattr(data, "i", None) is not None
        if has_current and "J" in held:
            return None
        missing = []
        if not has_current:
            missing.append("the current i is not logged")
        if "J" not in held:
            declared = "J" in tuple(getattr(data, "motor_keys", ()) or ())
            missing.append("the inertia is declared but not held (add '# fixed: J')" if declared
                           else "the inertia J is not declared and held ('# J: ...' and '# fixed: J')")
        return ("gear_efficiency (Kt = eta Ke) is the base model with J, B and Tc scaled by 1/eta unless the "
                "current is logged and J is held: " + " and ".join(missing))

    def apply(self, coef) -> None:
        coef.eta *= self.values["eta"]
