"""How the search fits models: the pluggable :class:`Fitter`, the candidate effects, the excitation check.

The default fitter is the output-error fit of a voltage-input run
(:mod:`labkit.fitting.output_error`, :mod:`labkit.fitting.add_effect`); a torque- or
force-input run is fitted by inverse dynamics (:mod:`labkit.fitting.torque_input`) over the
mechanical effects only (:data:`MECHANICAL`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from labkit.errors import DataFileError, ParameterError
from labkit.measurement.data import Data, as_data, is_torque_input
from labkit.motor.effects import CATALOGUE, REGISTRY
from labkit.fitting.add_effect import fit_with_effect
from labkit.fitting.output_error import fit_model
from labkit.fitting.simulator import Simulator

__all__ = ["MECHANICAL", "Fitter", "DEFAULT_FITTER", "torque_fitter", "fitter_for", "is_torque_input",
           "candidate_effects", "check_excitation"]

#: The effects a torque-input run (no driver, no electrical part) is searched over.
MECHANICAL = ("asymmetric_friction", "load_torque", "stiction", "position_ripple", "delay")


@dataclass(frozen=True)
class Fitter:
    """How the search fits models; pass another one (e.g. a torque-input fitter) to :func:`diagnose`.

    ``prepare(data)`` turns a DataFrame (or path) into what the other functions take;
    ``fit(data, model=None, *, starts=None, sim=None) -> FitResult`` fits a model (default: the base
    model); ``add(data, base, name, *, sim=None) -> FitResult`` adds effect ``name`` to ``base.model`` and
    refits everything; ``simulator(data)`` makes the ``sim`` object both accept (reused between fits).
    A fit result needs ``effects``, ``sse``, ``k``, ``n_eff``, ``rmse``, ``fit_percent``, ``params``,
    ``stderr`` and ``prediction[output]``, the predicted output (``unit``) compared with the data.
    """

    fit: Callable = fit_model
    add: Callable = fit_with_effect
    simulator: Callable = Simulator
    prepare: Callable = as_data
    output: str = "omega"
    unit: str = "rad/s"


DEFAULT_FITTER = Fitter()


def torque_fitter() -> Fitter:
    """The fitter of torque- or force-input runs: inverse dynamics (IDIM-LS) of
    ``labkit.fitting.torque_input``, the mechanical model only."""
    try:
        from labkit.fitting import torque_input as idim
    except ImportError:
        raise DataFileError("this run's input is a torque (current-controlled drive), and this labkit has no "
                            "torque-input fitter (labkit.fitting.torque_input); update labkit, or record the run "
                            "with a voltage command 'u' [V].") from None

    return Fitter(fit=lambda data, model=None, **kw: idim.fit_torque_model(data),
                  add=lambda data, base, name, **kw: idim.fit_torque_with_effect(data, base, name),
                  simulator=lambda data: None, prepare=idim.as_torque_data, output="tau_hat", unit="N m")


def fitter_for(data) -> Fitter:
    """:func:`torque_fitter` for a torque-input run, else the default (voltage-input, output-error) fitter."""
    return torque_fitter() if is_torque_input(data) else DEFAULT_FITTER


def candidate_effects(data, candidates=None, present=()) -> list[str]:
    """The effects to try: ``candidates`` (default: the catalogue; for torque-input runs
    :data:`MECHANICAL`, without ``position_ripple`` on a linear axis), minus those already in the model
    (``present``)."""
    torque = is_torque_input(data)
    attrs = getattr(data, "attrs", None)
    linear = getattr(data, "axis", None) == "linear" or (isinstance(attrs, dict) and attrs.get("axis") == "linear")
    allowed = tuple(n for n in MECHANICAL if not (linear and n == "position_ripple"))
    names = list((allowed if torque else CATALOGUE) if candidates is None else candidates)
    for n in names:
        if n not in REGISTRY:
            raise ParameterError(f"unknown effect {n!r}; known effects: {list(CATALOGUE)!r}.")
        if torque and n not in allowed:
            why = ("needs a rotary axis (periods per turn)" if n == "position_ripple" else
                   "acts on the driver or the voltage, but this run's input is a torque")
            raise ParameterError(f"effect {n!r} {why}; use mechanical effects only: {list(allowed)!r}.")
    return [n for n in dict.fromkeys(names) if n not in set(present)]


def check_excitation(data: Data) -> None:
    """Refuse a run that cannot be diagnosed: constant input (no excitation) or constant speed.

    Raises :class:`~labkit.errors.DataFileError` with one line saying what to record instead.
    """
    src = getattr(data, "source", "data")
    torque = is_torque_input(data)
    u = np.asarray(data.tau if torque and not hasattr(data, "u") else data.u, dtype=float)
    w = np.asarray(data.omega if hasattr(data, "omega") else np.gradient(data.theta, data.t), dtype=float)
    what = "torque" if torque else "voltage u"
    if not (np.all(np.isfinite(u)) and np.all(np.isfinite(w))):
        raise DataFileError(f"{src}: the input or the speed has missing (NaN) or infinite values; "
                            "remove those rows or record the run again.")
    peak_w = float(np.max(np.abs(w))) if w.size else 0.0
    span_u = float(np.ptp(u)) if u.size else 0.0
    peak_u = float(np.max(np.abs(u))) if u.size else 0.0
    tiny = 0.0 if what == "torque" else 0.01 * float(getattr(data, "v_supply", 12.0))
    if span_u <= 1e-9 * max(1.0, peak_u) or peak_u <= tiny:
        level = float(u[0]) if u.size else 0.0
        unit = "N m" if what == "torque" else "V"
        moving = (f" while the shaft moves (|omega| up to {peak_w:.3g} rad/s: something else drove it)"
                  if peak_w > 0 else "")
        raise DataFileError(f"{src}: no excitation: the {what} stays at {level!r} {unit}{moving}, so the run cannot "
                            "show how the motor responds to its input; record a run whose input changes "
                            "(steps, reversals, several levels).")
    if w.size < 20 or np.unique(w).size < 3:
        raise DataFileError(f"{src}: the speed is constant or takes fewer than 3 values "
                            f"({np.unique(w)[:3].tolist()!r}) in {w.size} samples, so no model can be compared "
                            "with it; check the speed/angle column and record a run in which the shaft "
                            "speeds up and slows down.")

