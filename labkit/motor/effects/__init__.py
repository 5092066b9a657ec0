"""Catalogue of optional physical effects (see :mod:`labkit.motor.effects.base`).

``labkit.motor.effects.REGISTRY`` maps each CLI name to its class; ``create(name, **values)``
builds one; :data:`CATALOGUE` lists the fourteen effects the diagnosis tries: the ten of the first
catalogue, then the four a gear-motor bench adds.

=====================  ======================================================
name                   what is missing from the paper's Eqs. (1)-(5)
=====================  ======================================================
stiction               breakaway torque above the Coulomb friction
deadzone               driver deadband
voltage_saturation     driver output below the command at high voltage
current_limit          driver current limit
encoder_quantization   speed from few encoder counts per sample
delay                  transport/computation delay
position_ripple        torque that varies with shaft angle
asymmetric_friction    friction that differs with the direction of motion
load_torque            constant external torque
thermal_drift          resistance rising as the winding heats
backlash               dead angle between the motor-side encoder and the load
quadratic_drag         a fan or propeller: drag torque ``c omega |omega|``
supply_sag             source resistance behind the bridge (the supply sags)
gear_efficiency        gearbox passing a share eta of the torque (``Kt = eta Ke``);
                       tried only with the current logged and ``J`` held
=====================  ======================================================

Users write their own effects with :func:`torque_effect` and :func:`voltage_effect`
(:mod:`labkit.motor.effects.user`): they are registered by name and fitted, searched and simulated like
these.
"""

from labkit.motor.effects.base import REGISTRY, Effect, Param, register
from labkit.motor.effects.driver import CurrentLimit, Deadzone, Delay, SupplySag, VoltageSaturation
from labkit.motor.effects.friction import AsymmetricFriction, Stiction
from labkit.motor.effects.gearbox import Backlash, GearEfficiency
from labkit.motor.effects.load import LoadTorque, PositionRipple, QuadraticDrag
from labkit.motor.effects.sensor import EncoderQuantization
from labkit.motor.effects.thermal import ThermalDrift
# last: user effects may not take the built-in names above
from labkit.motor.effects.user import UserEffect, load_effects, torque_effect, user_effects, voltage_effect
from labkit.errors import ParameterError

#: The effects the diagnosis tries, by CLI name.
CATALOGUE = (
    "stiction",
    "deadzone",
    "voltage_saturation",
    "current_limit",
    "encoder_quantization",
    "delay",
    "position_ripple",
    "asymmetric_friction",
    "load_torque",
    "thermal_drift",
    "backlash",
    "quadratic_drag",
    "supply_sag",
    "gear_efficiency",
)


def create(name: str, **values: float) -> Effect:
    """Make the effect called ``name`` (as the CLI prints it) with the given parameters."""
    try:
        cls = REGISTRY[name]
    except KeyError:
        raise ParameterError(
            f"unknown effect {name!r}; known effects: {sorted(REGISTRY)!r}."
        ) from None
    return cls(**values)


__all__ = [
    "Effect", "Param", "REGISTRY", "register", "create", "CATALOGUE",
    "LoadTorque", "PositionRipple", "Stiction", "AsymmetricFriction", "Deadzone",
    "VoltageSaturation", "CurrentLimit", "Delay", "EncoderQuantization", "ThermalDrift",
    "Backlash", "QuadraticDrag", "SupplySag", "GearEfficiency",
    "UserEffect", "torque_effect", "voltage_effect", "load_effects", "user_effects",
]
