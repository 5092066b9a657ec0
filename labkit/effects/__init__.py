"""Catalogue of optional physical effects (see :mod:`labkit.effects.base`).

``labkit.effects.REGISTRY`` maps each CLI name to its class; ``create(name, **values)``
builds one.
"""

from labkit.effects.base import REGISTRY, Effect, Param, register
from labkit.effects import load as _load  # noqa: F401  (registers load_torque)
from labkit.errors import ParameterError

from labkit.effects.load import LoadTorque


def create(name: str, **values: float) -> Effect:
    """Make the effect called ``name`` (as the CLI prints it) with the given parameters."""
    try:
        cls = REGISTRY[name]
    except KeyError:
        raise ParameterError(
            f"unknown effect {name!r}; known effects: {sorted(REGISTRY)!r}."
        ) from None
    return cls(**values)


__all__ = ["Effect", "Param", "REGISTRY", "register", "create", "LoadTorque"]
