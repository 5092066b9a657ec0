"""The physical effects of the true motor, as parameters of the reference simulation.

Each effect is written the way it arises physically; the names are labkit's catalogue names only
so that a verdict can be scored. Every torque is at the output shaft [N m].

=====================  ====================================================================
name                    physics (where it acts in :mod:`tests.refsim.motor`)
=====================  ====================================================================
stiction                static friction ``Ts > Tc``: a shaft at rest breaks away only when the
                        driving torque exceeds ``Ts``; once sliding, the Coulomb ``Tc`` acts
                        (stick-slip). Sticking and breakaway are solver events.
deadzone                H-bridge dead band: the driver's output is ``sgn(u) max(|u| - d, 0)``
voltage_saturation      driver headroom: the output voltage is clipped to ``+/- vmax < v_supply``
current_limit           cycle-by-cycle current limit of the driver: ``|i| <= imax``; while at
                        the limit the driver lowers its voltage so that ``di/dt = 0``
encoder_quantization    the firmware registers only every ``m``-th encoder edge (x1 instead of
                        x4 decoding) and scales the count back, so the counts move in steps of
                        ``m`` while the file declares the full ``counts_per_rev``
delay                   transport delay of the command: the bridge applies ``u(t - d)``
position_ripple         an angle-periodic load torque ``a sin(k theta + phi)`` (an unbalanced
                        arm, ``k = 1``, or a two-lobed cam, ``k = 2``)
asymmetric_friction     Coulomb friction ``Tc+`` turning forward, ``Tc-`` backward
load_torque             a constant external torque ``-tl`` (a hanging weight on a drum),
                        large enough to back-drive the shaft at rest
thermal_drift           winding heating: ``R = R0 (1 + 0.00393 dT)`` (copper) and
                        ``k = k0 (1 - 0.002 dT)`` (ferrite magnet), ``Cth d(dT)/dt = R i^2 - dT/Rth``
=====================  ====================================================================
"""

from __future__ import annotations

from dataclasses import dataclass, field, asdict

import numpy as np

#: Effect names scored by the corpus (labkit's catalogue names), plus "none".
EFFECTS = ("stiction", "deadzone", "voltage_saturation", "current_limit", "encoder_quantization",
           "delay", "position_ripple", "asymmetric_friction", "load_torque", "thermal_drift")

#: Temperature coefficient of copper resistance [1/K] (0.00393 at 20 C, CRC Handbook).
ALPHA_CU = 0.00393
#: Temperature coefficient of a ferrite magnet's flux, hence of kt and ke [1/K] (about -0.2 %/K).
ALPHA_FERRITE = -0.002


@dataclass
class TrueEffects:
    """Parameters of the effects present in one run (``None``: absent).

    Attributes
    ----------
    ts : float or None
        Breakaway (static) friction torque [N m] (stiction); ``None``: breakaway at ``Tc``.
    deadzone : float or None
        Driver dead band [V].
    vmax : float or None
        Largest driver output voltage [V] (voltage_saturation).
    imax : float or None
        Driver current limit [A].
    edge_step : int
        Counts registered per edge group (1: all edges; encoder_quantization: 4).
    delay : float
        Transport delay of the command [s].
    ripple_amp, ripple_order, ripple_phase : float, int, float
        Position ripple torque amplitude [N m], lobes per output turn [-], phase [rad].
    tc_pos, tc_neg : float or None
        Coulomb friction forward / backward [N m] (asymmetric_friction); ``None``: the motor's ``tc``.
    load : float
        Constant external torque [N m] (acts as ``-load``).
    rth, cth : float or None
        Winding thermal resistance [K/W] and capacity [J/K] (thermal_drift).
    """

    ts: float | None = None
    deadzone: float | None = None
    vmax: float | None = None
    imax: float | None = None
    edge_step: int = 1
    delay: float = 0.0
    ripple_amp: float = 0.0
    ripple_order: int = 1
    ripple_phase: float = 0.0
    tc_pos: float | None = None
    tc_neg: float | None = None
    load: float = 0.0
    rth: float | None = None
    cth: float | None = None
    names: tuple = field(default_factory=tuple)

    def as_dict(self) -> dict:
        """The parameters of the present effects (for truth.json)."""
        d = asdict(self)
        keep = {
            "stiction": ["ts"], "deadzone": ["deadzone"], "voltage_saturation": ["vmax"],
            "current_limit": ["imax"], "encoder_quantization": ["edge_step"], "delay": ["delay"],
            "position_ripple": ["ripple_amp", "ripple_order", "ripple_phase"],
            "asymmetric_friction": ["tc_pos", "tc_neg"], "load_torque": ["load"],
            "thermal_drift": ["rth", "cth"],
        }
        out = {}
        for n in self.names:
            out[n] = {k: d[k] for k in keep[n]}
        return out


def draw_effects(names, motor, ts_sample: float, rng: np.random.Generator, duration: float) -> TrueEffects:
    """Parameters for the effects ``names`` on ``motor``, sized to be plainly visible.

    Sizes are relative to the motor (its Coulomb friction ``tc`` [N m], supply ``v_supply``
    [V], stall current ``v_supply / R`` [A]) so that each effect is a physical, clear case on
    every motor; the thermal constants are set later by :func:`tests.refsim.motor.simulate_run`
    from the run's mean heating (see ``thermal_target``).
    """
    names = tuple(names)
    for n in names:
        if n not in EFFECTS:
            raise ValueError(f"unknown effect {n!r}; use one of {EFFECTS!r}")
    e = TrueEffects(names=names)
    tc = motor.tc
    if "stiction" in names:
        e.ts = float(tc * rng.uniform(2.2, 3.0))
    if "deadzone" in names:
        e.deadzone = float(motor.v_supply * rng.uniform(0.10, 0.15))
    if "voltage_saturation" in names:
        e.vmax = float(motor.v_supply * rng.uniform(0.55, 0.68))
    if "current_limit" in names:
        e.imax = float(motor.v_supply / motor.R * rng.uniform(0.25, 0.33))
    if "encoder_quantization" in names:
        e.edge_step = 4
    if "delay" in names:
        e.delay = float(0.02 + ts_sample * rng.uniform(1.0, 1.6))
    if "position_ripple" in names:
        e.ripple_amp = float(tc * rng.uniform(0.9, 1.3))
        e.ripple_order = int(rng.integers(1, 3))
        e.ripple_phase = float(rng.uniform(0, 2 * np.pi))
    if "asymmetric_friction" in names:
        a = float(rng.uniform(0.5, 0.65)) * (1 if rng.random() < 0.5 else -1)
        e.tc_pos, e.tc_neg = float(tc * (1 + a)), float(tc * (1 - a))
    if "load_torque" in names:
        e.load = float(tc * rng.uniform(1.6, 2.2)) * (1 if rng.random() < 0.5 else -1)
    if "thermal_drift" in names:
        # placeholder: simulate_run sizes Rth from the run's heating so the winding warms by
        # thermal_target [K] at steady state, with a thermal time constant of about the run
        e.rth = -1.0
        e.cth = float(duration * rng.uniform(0.6, 0.9))  # stored as tau_th [s] until sized
    return e


#: Steady-state winding temperature rise [K] the thermal_drift runs are sized for.
THERMAL_TARGET = 70.0
