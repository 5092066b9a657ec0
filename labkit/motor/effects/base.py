"""The effects mechanism: optional physics added to the paper's base model.

An effect is a small object with named parameters (each with a unit and a
range). It changes the plant in one of two ways, never by editing base code:

* :meth:`Effect.apply` edits the :class:`~labkit.motor.model.PlantCoefficients`
  that the integrator reads at its hook points (drive, electrical, mechanical);
  the neutral coefficient values give exactly the paper's Eqs. (1)-(5).
* :meth:`Effect.sense` post-processes the simulated outputs (the sensor stage),
  for effects of the measurement chain such as encoder quantisation.

Subclasses declare ``name`` (as the CLI prints it), ``summary`` and
``parameters``, and are registered with :func:`register`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from labkit.errors import ParameterError


@dataclass(frozen=True)
class Param:
    """One parameter of an effect.

    Attributes
    ----------
    name : str
        Python name of the parameter.
    unit : str
        Unit, e.g. ``"N m"``.
    default : float
        A typical value, also the fit's starting point.
    bounds : (float, float)
        Physically possible range; values outside raise :class:`ParameterError`
        and fits stay inside it.
    typical : (float, float)
        Realistic range on an EMG30 bench, used to draw mystery data.
    doc : str
        One line of meaning.
    """

    name: str
    unit: str
    default: float
    bounds: tuple[float, float]
    typical: tuple[float, float]
    doc: str = ""


REGISTRY: dict[str, type["Effect"]] = {}


def register(cls: type["Effect"]) -> type["Effect"]:
    """Class decorator: make an effect available by its ``name``."""
    if not getattr(cls, "name", None):
        raise TypeError(f"effect class {cls.__name__} has no name")
    REGISTRY[cls.name] = cls
    return cls


class Effect:
    """Base class of all effects. See the module docstring."""

    name: ClassVar[str] = ""
    summary: ClassVar[str] = ""
    parameters: ClassVar[tuple[Param, ...]] = ()

    def __init__(self, **values: float) -> None:
        known = {p.name: p for p in self.parameters}
        unknown = set(values) - set(known)
        if unknown:
            raise ParameterError(
                f"effect {self.name!r} has no parameter(s) {sorted(unknown)!r}; "
                f"its parameters are {sorted(known)!r}."
            )
        self.values: dict[str, float] = {}
        for p in self.parameters:
            v = values.get(p.name, p.default)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ParameterError(
                    f"{self.name}.{p.name} must be a finite number in [{p.unit}], got {v!r}."
                )
            lo, hi = p.bounds
            if not lo <= v <= hi:
                raise ParameterError(
                    f"{self.name}.{p.name} = {v!r} {p.unit} is outside its possible range "
                    f"[{lo!r}, {hi!r}] {p.unit} ({p.doc}). Typical bench values: {p.typical!r}."
                )
            self.values[p.name] = float(v)

    def __getattr__(self, item: str) -> float:
        values = self.__dict__.get("values")
        if values is not None and item in values:
            return values[item]
        raise AttributeError(item)

    def replace(self, **values: float) -> "Effect":
        """A copy with some parameters changed."""
        return type(self)(**{**self.values, **values})

    #: Fitting hooks (used by :mod:`labkit.fitting.output_error`; the generic fitter knows no effect).
    #: ``fit_stages``: for an effect fitted on its own output rather than the speed (the encoder's
    #: counts), the stages of that fit as ``(stage name, least-squares options)``; empty: the speed.
    fit_stages: ClassVar[tuple] = ()

    @classmethod
    def fixed_from_data(cls, data) -> dict:
        """Parameters set from the measurement, not fitted (e.g. the encoder resolution)."""
        return {}

    @classmethod
    def start_range(cls, p: Param, scales: dict) -> tuple[float, float]:
        """Range of starting values of ``p`` on the motor at hand: ``p.typical`` (set for the EMG30
        bench) times ``scales[p.unit]``, the ratio of this motor's size in that unit to the EMG30's
        (see :func:`labkit.fitting.add_effect.effect_starts`), kept inside ``p.bounds``."""
        f = scales.get(p.unit, 1.0)
        lo, hi = sorted((p.typical[0] * f, p.typical[1] * f))
        return max(lo, p.bounds[0]), min(hi, p.bounds[1])

    @classmethod
    def identifiable(cls, data) -> str | None:
        """``None`` when a run like ``data`` can tell this effect from the base model at all, else a
        sentence saying why not (the search then does not try it and says so)."""
        return None

    @classmethod
    def fit_starts(cls, data, torque_residual) -> list[dict]:
        """Effect-specific starting values, tried before the generic grid (best first).

        ``torque_residual()`` returns ``(T_res [N m], moving)``: the torque the base model leaves
        unexplained at each sample (inverse dynamics on the measured speed) and where the shaft turns.
        """
        return []

    def fit_residual(self, stage: str, pre: dict, data) -> np.ndarray:
        """Residual rows of fit stage ``stage`` from the outputs ``pre`` before the sensor stage."""
        raise NotImplementedError(f"effect {self.name!r} declares no fit stages")

    def apply(self, coef) -> None:
        """Edit the plant coefficients (``labkit.motor.model.PlantCoefficients``) in place."""

    def sense(self, out: dict, *, counts_per_rev: int, dt: float) -> None:
        """Edit the simulated outputs (``t, u, omega, theta, i, counts`` arrays) in place."""

    def __repr__(self) -> str:
        vals = ", ".join(f"{k}={v:.4g}" for k, v in self.values.items())
        return f"{type(self).__name__}({vals})"

    def __eq__(self, other: object) -> bool:
        return type(self) is type(other) and self.values == other.values  # type: ignore[attr-defined]

    def __hash__(self) -> int:
        return hash((type(self), tuple(sorted(self.values.items()))))
