"""IMC tuning of the speed PI controller (the paper's Sect. 3, Eq. 7).

For the FOPDT model of Eq. (6), ``K e^(-td s) / (tau s + 1)``, the Internal Model
Control rule gives a PI controller::

    Kc = tau / (K (tau_cl + td))        (7)
    Ti = tau,  Td = 0

``tau_cl`` is the closed-loop time constant the student asks for; the paper's
students chose ``tau_cl = tau`` so the loop keeps the open loop's speed.

With ``Ti = tau`` the controller's zero cancels the plant's pole, the loop gain is
``Kc K e^(-td s) / (tau s)`` and, for ``td = 0``, the closed loop is exactly
first order with time constant ``tau / (Kc K) = tau_cl``. With dead time it is,
to first order, ``e^(-td s) / (tau_cl s + 1)``. The sampled loop (controller every ``Ts``, encoder
speed averaged over each period) deviates from this design; simulate it with
:func:`labkit.control.closedloop.simulate_closed_loop` to see by how much.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from labkit.errors import ParameterError


def _positive(name: str, value, unit: str, allow_zero: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParameterError(f"{name} must be a number [{unit}], got {value!r}.")
    value = float(value)
    if not math.isfinite(value) or value < 0 or (value == 0 and not allow_zero):
        need = ">= 0" if allow_zero else "> 0"
        raise ParameterError(f"{name} must be finite and {need} [{unit}], got {value!r}.")
    return value


@dataclass(frozen=True)
class IMCTuning:
    """PI gains from the IMC rule, Eq. (7), and the model they came from.

    Attributes
    ----------
    Kc : float
        Controller gain  [V/(rad/s)].
    Ti : float
        Integral time  [s] (= tau).
    Td : float
        Derivative time  [s] (0).
    tau_cl : float
        Requested closed-loop time constant  [s].
    K : float
        Process gain  [(rad/s)/V].
    tau : float
        Process time constant  [s].
    td : float
        Process dead time  [s].
    """

    Kc: float
    Ti: float
    Td: float
    tau_cl: float
    K: float
    tau: float
    td: float

    @property
    def closed_loop_time_constant(self) -> float:
        """The closed loop's time constant by design  [s]: ``tau / (Kc K) - td`` (= ``tau_cl``).

        The loop gain is ``Kc K e^(-td s) / (tau s)``; with ``e^(-td s) ~ 1 - td s`` the
        closed loop is ``(1 - td s) / (tau_cl s + 1) ~ e^(-td s) / (tau_cl s + 1)``:
        first order with time constant ``tau_cl`` after the dead time (exact for
        ``td = 0``). The sampled loop (:func:`labkit.control.closedloop.simulate_closed_loop`)
        shows how sampling at ``Ts`` changes it (``time_constant`` in its metrics).
        """
        return self.tau / (self.Kc * self.K) - self.td

    def closed_loop_step(self, t) -> np.ndarray:
        """Unit-step response of the closed loop by design, ``e^(-td s) / (tau_cl s + 1)``, at times ``t`` [s]."""
        t = np.asarray(t, dtype=float)
        x = np.maximum(t - self.td, 0.0)
        return -np.expm1(-x / self.closed_loop_time_constant)

    def pid(self, **kwargs):
        """A :class:`labkit.control.controller.PID` with these gains (keyword arguments passed on)."""
        from labkit.control.controller import PID

        return PID(self.Kc, self.Ti, self.Td, **kwargs)

    def as_dict(self) -> dict:
        return {"Kc": self.Kc, "Ti": self.Ti, "Td": self.Td, "tau_cl": self.tau_cl,
                "K": self.K, "tau": self.tau, "td": self.td,
                "closed_loop_time_constant": self.closed_loop_time_constant}


def imc_tuning(K=None, tau: float | None = None, td: float = 0.0, *, tau_cl: float | None = None) -> IMCTuning:
    """PI gains by IMC, Eq. (7): ``Kc = tau / (K (tau_cl + td))``, ``Ti = tau``, ``Td = 0``.

    Parameters
    ----------
    K : float or FOPDT
        Process gain  [(rad/s)/V] (physical units, not the percent gain); or a
        fitted model (:class:`labkit.fitting.fopdt.FOPDT`), whose ``K, tau, td`` are used.
    tau : float
        Process time constant  [s].
    td : float
        Dead time  [s] (the paper takes 0).
    tau_cl : float, optional
        Desired closed-loop time constant  [s]; default ``tau`` (the paper's choice).

    Returns
    -------
    IMCTuning
        ``Kc`` [V/(rad/s)], ``Ti`` [s], ``Td`` [s], in the units :class:`labkit.control.controller.PID` uses.

    Examples
    --------
    >>> g = imc_tuning(1.876, 0.157)          # tau_cl = tau
    >>> round(g.Kc, 4), g.Ti, g.Td             # Kc = 1/K
    (0.533, 0.157, 0.0)
    """
    if K is not None and hasattr(K, "K") and hasattr(K, "tau"):
        model = K
        K, tau, td = model.K, model.tau, model.td
    if K is None or tau is None:
        raise ParameterError("pass K [(rad/s)/V] and tau [s], or a fitted FOPDT model from labkit.fitting.fopdt.")
    K = _positive("K", K, "(rad/s)/V")
    tau = _positive("tau", tau, "s")
    td = _positive("td", td, "s", allow_zero=True)
    tau_cl = tau if tau_cl is None else _positive("tau_cl", tau_cl, "s")
    Kc = tau / (K * (tau_cl + td))  # Eq. (7)
    return IMCTuning(Kc=Kc, Ti=tau, Td=0.0, tau_cl=tau_cl, K=K, tau=tau, td=td)
