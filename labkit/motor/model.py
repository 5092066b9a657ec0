"""A motor model: the paper's base physics plus a list of optional effects."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

import numpy as np

from labkit.motor import kernel
from labkit.motor.effects.base import Effect
from labkit.errors import ParameterError
from labkit.motor.params import EMG30, MotorParams


@dataclass
class PlantCoefficients:
    """What the integrator reads (:mod:`labkit.motor.kernel`), in SI units.

    Built from :class:`MotorParams` (base physics, Eqs. 1-5); effects then edit
    the hook fields. Neutral values reproduce the base model exactly.

    Attributes
    ----------
    R [ohm], L [H], Ks [N m/A], J [kg m^2]
        Eqs. (1), (3)-(5).
    B_pos, B_neg [N m s/rad]
        Viscous friction for omega > 0 and omega < 0 (Eq. 2; equal in the base model).
    Tc_pos, Tc_neg [N m]
        Coulomb friction magnitude while moving forwards / backwards (Eq. 2).
    Tbrk_pos, Tbrk_neg [N m]
        Breakaway torque: the shaft sticks at rest until the driving torque exceeds
        it (base model: equal to Tc).
    v_supply [V]
        The driver cannot apply more than the supply.
    v_max [V]
        Driver output limit below the supply (``inf``: none).
    deadzone [V]
        Driver deadband: commands with ``|u| <= deadzone`` give 0 V, larger ones
        lose ``deadzone`` volts (0: none).
    delay [s]
        Transport/computation delay of the command (0: none); a fraction of an
        internal step interpolates linearly between the two buffered commands.
    i_max [A]
        Driver current limit (``inf``: none).
    T_ext [N m]
        Constant external torque, positive in the positive direction.
    ripple_amp [N m], ripple_n [1/rev], ripple_phase [rad]
        Angle-dependent torque ``ripple_amp sin(ripple_n theta + ripple_phase)``.
    thermal_gain [1/A^2], thermal_tau [s]
        Winding resistance ``R (1 + r)`` with ``dr/dt = (thermal_gain i^2 - r) / thermal_tau``.
    thermal_ks [1]
        Torque constant ``K_s (1 - thermal_ks r)`` at the same time (magnets weaken as they warm).
    gap [rad], load_share [1]
        Backlash: dead angle between the motor side (encoder) and the load, and the share of
        ``J`` beyond it (0: none; :class:`labkit.motor.effects.gearbox.Backlash`).
    drag [N m s^2/rad^2]
        Quadratic drag ``-drag omega |omega|`` (0: none).
    sag_R [ohm], sag_V [V]
        Source resistance behind the bridge and the supply voltage the duty refers to
        (``sag_V`` 0: the motor's ``v_supply``).
    eta [1]
        Gear efficiency: torque constant ``eta K_s``, back-EMF constant ``K_s`` (1: none).
    user_torque, user_voltage
        User effects (:mod:`labkit.motor.effects.user`) of each kind, in order, with their values:
        tuples of ``(effect class, values)``; compiled into the kernel's hooks by :meth:`hooks`.
    """

    R: float
    L: float
    Ks: float
    J: float
    B_pos: float
    B_neg: float
    Tc_pos: float
    Tc_neg: float
    Tbrk_pos: float
    Tbrk_neg: float
    v_supply: float
    v_max: float = math.inf
    deadzone: float = 0.0
    delay: float = 0.0
    i_max: float = math.inf
    T_ext: float = 0.0
    ripple_amp: float = 0.0
    ripple_n: float = 1.0
    ripple_phase: float = 0.0
    thermal_gain: float = 0.0
    thermal_tau: float = 30.0
    thermal_ks: float = 0.0
    gap: float = 0.0
    load_share: float = 0.0
    drag: float = 0.0
    sag_R: float = 0.0
    sag_V: float = 0.0
    eta: float = 1.0
    user_torque: tuple = ()
    user_voltage: tuple = ()

    @classmethod
    def from_params(cls, p: MotorParams) -> "PlantCoefficients":
        return cls(
            R=p.Ra, L=p.La, Ks=p.Ks, J=p.J, B_pos=p.B, B_neg=p.B,
            Tc_pos=p.Tc, Tc_neg=p.Tc, Tbrk_pos=p.Tc, Tbrk_neg=p.Tc, v_supply=p.v_supply,
        )

    def to_array(self, dt: float) -> np.ndarray:
        """The kernel's coefficient vector for internal step ``dt`` [s]."""
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, float) and math.isnan(v):
                raise ParameterError(f"plant coefficient {f.name} is NaN; an effect set an invalid value.")
        c = np.empty(kernel.N_COEF)
        c[kernel.R] = self.R
        c[kernel.L] = self.L
        c[kernel.KS] = self.Ks
        c[kernel.J] = self.J
        c[kernel.B_POS] = self.B_pos
        c[kernel.B_NEG] = self.B_neg
        c[kernel.TC_POS] = self.Tc_pos
        c[kernel.TC_NEG] = self.Tc_neg
        # the shaft cannot hold against less than the sliding friction
        c[kernel.TBRK_POS] = max(self.Tbrk_pos, self.Tc_pos)
        c[kernel.TBRK_NEG] = max(self.Tbrk_neg, self.Tc_neg)
        c[kernel.V_SUPPLY] = self.v_supply
        c[kernel.V_MAX] = self.v_max
        c[kernel.DEADZONE] = self.deadzone
        steps = self.delay / dt
        whole = math.floor(steps + 1e-9)
        frac = steps - whole
        c[kernel.DELAY_STEPS] = whole
        # a delay between whole steps interpolates the command (see kernel.DELAY_FRAC)
        c[kernel.DELAY_FRAC] = frac if frac > 1e-9 else 0.0
        c[kernel.I_MAX] = self.i_max
        c[kernel.T_EXT] = self.T_ext
        c[kernel.RIPPLE_AMP] = self.ripple_amp
        c[kernel.RIPPLE_N] = self.ripple_n
        c[kernel.RIPPLE_PHASE] = self.ripple_phase
        c[kernel.THERMAL_GAIN] = self.thermal_gain
        c[kernel.THERMAL_TAU] = self.thermal_tau
        c[kernel.THERMAL_KS] = self.thermal_ks
        c[kernel.GAP] = self.gap
        c[kernel.LOAD_SHARE] = self.load_share
        c[kernel.DRAG] = self.drag
        c[kernel.SAG_R] = self.sag_R
        c[kernel.SAG_V] = self.sag_V if self.sag_V > 0 else self.v_supply
        c[kernel.ETA] = self.eta
        c[kernel.TORQUE_PARAMS:] = 0.0
        for slot, hooked in ((kernel.TORQUE_PARAMS, self.user_torque), (kernel.VOLTAGE_PARAMS, self.user_voltage)):
            values = [v for _cls, vals in hooked for v in vals]
            if len(values) > kernel.N_HOOK_PARAMS:
                names = [cls.name for cls, _ in hooked]
                raise ParameterError(f"the user effects {names!r} have {len(values)} parameters together; one model "
                                     f"takes at most {kernel.N_HOOK_PARAMS} of each kind (torque, voltage).")
            c[slot:slot + len(values)] = values
        return c

    def hooks(self):
        """``None`` without user effects, else the compiled ``(torque_hook, voltage_hook)`` for
        :func:`labkit.motor.kernel.run_hooked` (:mod:`labkit.motor.effects.user`)."""
        if not self.user_torque and not self.user_voltage:
            return None
        from labkit.motor.effects.user import compiled_hooks

        return compiled_hooks(tuple(cls for cls, _ in self.user_torque), tuple(cls for cls, _ in self.user_voltage))


@dataclass(frozen=True)
class MotorModel:
    """The paper's base model (Eqs. 1-5) with ``params`` plus optional ``effects``.

    Examples
    --------
    >>> from labkit.motor.effects import LoadTorque
    >>> m = MotorModel().with_effects(LoadTorque(T_load=-0.02))
    >>> [e.name for e in m.effects]
    ['load_torque']
    """

    params: MotorParams = EMG30
    effects: tuple[Effect, ...] = field(default_factory=tuple)

    def __post_init__(self) -> None:
        if not isinstance(self.params, MotorParams):
            raise ParameterError(
                f"params must be a labkit MotorParams, got {type(self.params).__name__} {self.params!r}."
            )
        for e in self.effects:
            if not isinstance(e, Effect):
                raise ParameterError(f"effects must be labkit Effect objects, got {e!r}.")
        object.__setattr__(self, "effects", tuple(self.effects))

    def with_effects(self, *effects: Effect) -> "MotorModel":
        """A model with these effects added; an effect of the same name is replaced."""
        names = {e.name for e in effects}
        kept = tuple(e for e in self.effects if e.name not in names)
        return MotorModel(self.params, kept + tuple(effects))

    def without(self, *names: str) -> "MotorModel":
        """A model with the named effects removed."""
        return MotorModel(self.params, tuple(e for e in self.effects if e.name not in names))

    def with_params(self, **changes) -> "MotorModel":
        return MotorModel(self.params.replace(**changes), self.effects)

    def effect(self, name: str) -> Effect | None:
        for e in self.effects:
            if e.name == name:
                return e
        return None

    def coefficients(self) -> PlantCoefficients:
        coef = PlantCoefficients.from_params(self.params)
        for e in self.effects:
            e.apply(coef)
        return coef

    def __repr__(self) -> str:
        eff = ", ".join(repr(e) for e in self.effects) or "none"
        return f"MotorModel(params={self.params!r}, effects=[{eff}])"


def as_model(model_or_params) -> MotorModel:
    """Accept a :class:`MotorModel`, a :class:`MotorParams` or ``None`` (the EMG30)."""
    if model_or_params is None:
        return MotorModel()
    if isinstance(model_or_params, MotorModel):
        return model_or_params
    if isinstance(model_or_params, MotorParams):
        return MotorModel(model_or_params)
    raise ParameterError(
        f"expected a MotorModel or MotorParams, got {type(model_or_params).__name__} {model_or_params!r}."
    )
