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
backlash                a dead angle ``g`` between the motor side (rotor, gears, and the encoder,
                        on the motor shaft as the EMG30's) and the load: inside the gap the motor
                        turns its own inertia ``N^2 J_rotor`` only; at either end it meets the load
                        in a plastic impact and then drives both (:mod:`tests.refsim.backlash`)
quadratic_drag          a fan or propeller on the shaft: ``T = -c omega |omega|``
supply_sag              a source resistance ``R_s`` behind the H-bridge (no bulk capacitor: during
                        the PWM on-time the winding current flows through the source), so the
                        bridge applies ``d (V_supply - R_s |i|)``, duty ``d = u / V_supply``
gear_efficiency         a gearbox that passes the fraction ``eta`` of the motor torque:
                        ``Kt = eta Ke`` at the output shaft. Such files log the current and declare
                        the inertia (``# J:``, as lesson 02 computes it, within 2 %) as ``# fixed: J``:
                        without both it is J, B and Tc scaled by 1/eta and cannot be seen
stribeck                (scored as ``stiction``, its nearest catalogue model) a friction that falls
                        smoothly from the breakaway ``Ts`` at rest to the Coulomb ``Tc`` with speed:
                        ``Tc + (Ts - Tc) exp(-(omega/omega_s)^2)`` (the Gaussian Stribeck curve,
                        Armstrong-Helouvry, Dupont and Canudas de Wit, Automatica 30(7), 1994)
=====================  ====================================================================

Two further kinds of physics are left out of labkit's catalogue on purpose (``outside_a`` and
``outside_b``, :data:`OUTSIDE`); a diagnosis must say that the model still fails, and where
(``truth.json``'s ``where``). Their physics is written in :func:`smooth_torque`; keep them out
of labkit's catalogue and do not tune on them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, asdict

import numpy as np

#: Effect names scored by the corpus (labkit's catalogue names), plus "none".
EFFECTS = ("stiction", "deadzone", "voltage_saturation", "current_limit", "encoder_quantization",
           "delay", "position_ripple", "asymmetric_friction", "load_torque", "thermal_drift")
#: The gear-motor effects added to the catalogue by issue 17 (labkit's names).
NEW_EFFECTS = ("backlash", "quadratic_drag", "supply_sag", "gear_efficiency")
#: Physics whose nearest catalogue model has another name: kind -> the name it is scored as.
SCORED_AS = {"stribeck": "stiction"}
#: Physics left out of labkit's catalogue on purpose (scored by ``unexplained`` and its ``where``).
OUTSIDE = ("outside_a", "outside_b")
#: Every kind of physics the corpus has, in corpus order.
KINDS = EFFECTS + NEW_EFFECTS + tuple(SCORED_AS) + OUTSIDE


def catalogue_names(kinds) -> list[str]:
    """The labkit catalogue names the kinds ``kinds`` are scored as (sorted; outside kinds have none)."""
    return sorted({SCORED_AS.get(k, k) for k in kinds if k not in OUTSIDE})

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
    backlash : float or None
        Dead angle between the motor side and the load, at the output shaft [rad] (backlash).
    backlash_start : float
        Where the motor side sits in the gap at t = 0, ``theta_m - theta_load`` in
        ``[-backlash/2, backlash/2]`` [rad].
    motor_b_share : float
        Share of the viscous friction ``b`` on the motor side of the gap [-]; the rest is the
        load's bearing. The Coulomb friction (brushes, gear mesh) is all on the motor side.
    drag_c : float
        Fan drag coefficient [N m s^2/rad^2] (quadratic_drag; torque ``-drag_c omega |omega|``).
    sag_rs : float or None
        Source resistance behind the bridge [ohm] (supply_sag).
    eta : float or None
        Gearbox efficiency replacing the motor's [-] (gear_efficiency); ``None``: the motor's own.
    j_declared : float or None
        The inertia the file declares, ``# J:`` with ``# fixed: J`` [kg m^2] (gear_efficiency).
    stribeck_ws : float or None
        Stribeck speed [rad/s] of the friction curve falling from ``ts`` to ``tc`` (stribeck).
    clutch_b, clutch_on, clutch_off : float, float, float
        outside_a: viscous torque coefficient [N m s/rad] of a gear pump coupled by an electromagnetic
        clutch from ``clutch_on`` to ``clutch_off`` [s].
    eddy_tpk, eddy_wc : float, float
        outside_b: peak torque [N m] and critical speed [rad/s] of an eddy-current brake.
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
    backlash: float | None = None
    backlash_start: float = 0.0
    motor_b_share: float = 0.5
    drag_c: float = 0.0
    sag_rs: float | None = None
    eta: float | None = None
    j_declared: float | None = None
    stribeck_ws: float | None = None
    clutch_b: float = 0.0
    clutch_on: float = 0.0
    clutch_off: float = 0.0
    eddy_tpk: float = 0.0
    eddy_wc: float = 1.0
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
            "backlash": ["backlash", "backlash_start", "motor_b_share"], "quadratic_drag": ["drag_c"],
            "supply_sag": ["sag_rs"], "gear_efficiency": ["eta", "j_declared"],
            "stribeck": ["ts", "stribeck_ws"], "outside_a": ["clutch_b", "clutch_on", "clutch_off"],
            "outside_b": ["eddy_tpk", "eddy_wc"],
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
        if n not in KINDS:
            raise ValueError(f"unknown effect {n!r}; use one of {KINDS!r}")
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
    _draw_new(e, names, motor, duration, rng)
    return e


def _draw_new(e: TrueEffects, names, motor, duration: float, rng: np.random.Generator) -> None:
    """Parameters of the issue-17 kinds (drawn after the others', so older files keep their draws).

    Sizes: ``b_tot = b + Kt Ke / R`` is the motor's damping [N m s/rad] (viscous plus electrical),
    ``w_top`` its steady speed at 85 % of the supply [rad/s] (the excitation's highest level).
    """
    b_tot = motor.b + motor.Kt * motor.Ke / motor.R
    w_top = motor.steady_speed(0.85 * motor.v_supply)
    if "backlash" in names:
        # 2-4 degrees at the output: the play of a small spur gearbox or a worn jaw coupling
        e.backlash = float(np.radians(rng.uniform(2.0, 4.0)))
        e.backlash_start = float(e.backlash * rng.uniform(-0.4, 0.4))
    if "quadratic_drag" in names:
        # the fan's drag at the top speed is 60-100 % of the motor's own damping there
        e.drag_c = float(rng.uniform(0.6, 1.0) * b_tot / w_top)
    if "supply_sag" in names:
        # a small battery pack or long thin leads: 0.3-0.5 of the winding's resistance
        e.sag_rs = float(motor.R * rng.uniform(0.3, 0.5))
    if "gear_efficiency" in names:
        # multi-stage spur / planetary gearboxes pass 55-80 % of the torque (the bench: 0.68);
        # lesson 02's inertia (geometry plus the rotor's datasheet value) is within 2 %
        e.eta = float(rng.uniform(0.55, 0.80))
        e.j_declared = float(motor.J * (1.0 + rng.uniform(-0.02, 0.02)))
    if "stribeck" in names:
        e.ts = float(motor.tc * rng.uniform(2.2, 3.0))
        e.stribeck_ws = float(w_top * rng.uniform(0.03, 0.08))
    if "outside_a" in names:
        # a gear pump whose torque against its throttle is 0.6-1.0 b_tot omega, coupled for a
        # fifth to a quarter of the run, somewhere between the staircases and the reversals
        e.clutch_b = float(b_tot * rng.uniform(0.6, 1.0))
        e.clutch_on = float(duration * rng.uniform(0.15, 0.40))
        e.clutch_off = float(e.clutch_on + duration * rng.uniform(0.18, 0.28))
    if "outside_b" in names:
        # an eddy-current brake: its torque peaks at the critical speed and falls beyond it
        e.eddy_wc = float(w_top * rng.uniform(0.25, 0.40))
        e.eddy_tpk = float(rng.uniform(0.8, 1.3) * b_tot * e.eddy_wc)


def smooth_torque(e: TrueEffects, t: float, omega: float, clutch_on: bool | None = None) -> float:
    """The smooth speed- and time-dependent torques on the shaft [N m] (zero at rest).

    * quadratic_drag: ``-c omega |omega|`` (a fan: the air's drag grows with the square of the speed).
    * outside_a, a gear pump coupled by an electromagnetic clutch while ``clutch_on <= t < clutch_off``:
      ``-b_p omega`` (a positive-displacement pump against a throttle; its inertia is negligible).
    * outside_b, an eddy-current brake (a magnet over a conducting disc):
      ``-2 T_pk x / (1 + x^2)``, ``x = omega / omega_c``: linear at low speed, the largest torque
      ``T_pk`` at the critical speed ``omega_c``, falling as ``1/omega`` beyond it, where the eddy
      currents' own field pushes the flux out of the disc (Wouterse, IEE Proc. B 138(4), 1991).

    ``clutch_on`` overrides the time test (the simulator holds it per solver piece).
    """
    x = 0.0
    if e.drag_c:
        x -= e.drag_c * omega * abs(omega)
    if e.clutch_b:
        on = (e.clutch_on <= t < e.clutch_off) if clutch_on is None else clutch_on
        if on:
            x -= e.clutch_b * omega
    if e.eddy_tpk:
        z = omega / e.eddy_wc
        x -= 2.0 * e.eddy_tpk * z / (1.0 + z * z)
    return x


def where_truth(e: TrueEffects) -> list[dict]:
    """Where a model without the outside kinds of ``e`` must fail: a list of alternatives, each a
    ``where`` pattern (labkit's names) with its range where one applies; ``[]`` when ``e`` has none.

    * outside_a: ``time`` from the clutch's engagement to its release [s];
    * outside_b: ``speed`` or ``speed_squared`` (the law departs from every catalogue law of speed;
      no range, since the base model's viscous term takes up its linear part and the region left
      depends on that fit).
    """
    out = []
    if "outside_a" in e.names:
        out.append({"pattern": "time", "from": e.clutch_on, "to": e.clutch_off})
    if "outside_b" in e.names:
        out += [{"pattern": "speed"}, {"pattern": "speed_squared"}]
    return out


def stribeck_friction(tc: float, ts: float, ws: float | None, omega: float) -> float:
    """Sliding friction magnitude [N m] at speed ``omega`` [rad/s]: ``tc`` without a Stribeck speed
    ``ws``, else ``tc + (ts - tc) exp(-(omega/ws)^2)`` (``ts`` the breakaway torque at rest)."""
    if ws is None:
        return tc
    return tc + (ts - tc) * math.exp(-(omega / ws) ** 2)


#: Steady-state winding temperature rise [K] the thermal_drift runs are sized for.
THERMAL_TARGET = 70.0
