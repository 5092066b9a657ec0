"""Frequency response: the model's Bode plot as the kit measures it, loop margins, describing functions.

**What the kit measures.** The board holds each voltage ``u_k`` for one sample period (zero-order
hold) and measures the speed as encoder counts per period, ``y_k = (theta_k - theta_(k-1)) / Ts``.
From ``u_k`` to ``y_k`` the model is therefore the discrete system::

    P(z) = (1 - z^-1) / Ts  *  ZOH{ G(s) / s }(z)          (G: voltage to speed, Eqs. 1-5 or Eq. 6)

(:func:`sampled_speed_model`; the angle plant ``G/s`` sampled exactly with the hold, then the
firmware's difference). Against the continuous ``G(j w)`` the hold and the averaging each add
about half a sample of delay, so the phase falls by ``360 f Ts`` degrees more, a straight line in
``f`` -- the kit's own dead time (plus the model's ``td``).

**Loop margins** (:func:`margins_from_response`): the loop gain ``L = C P`` of the speed PI
``C(z) = Kc + Kc (Ts / Ti) / (z - 1)`` (:func:`pi_response`, the algorithm of
:class:`labkit.control.controller.PID` without saturation) times a measured or modelled plant.
The phase margin is ``180 deg + angle L`` where ``|L| = 1``; the gain margin ``1 / |L|`` where the
phase reaches -180 deg.

**Describing functions** (:func:`describing_function`): a static nonlinearity driven by
``x = x0 + A sin(w t)`` passes on the first harmonic ``N(A) A sin(w t + phi)``; ``N`` is its
gain for that amplitude (Gelb & Vander Velde 1968, ch. 2). A deadzone of half-width ``d``
(:func:`deadzone_df`, for ``x0 = 0``)::

    N(A) = 1 - (2 / pi) (asin(d / A) + (d / A) sqrt(1 - (d / A)^2))        (A >= d; 0 below)

so small amplitudes lose more of their gain: a plant with a deadzone has an amplitude-dependent
Bode plot; a linear one has not.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from labkit.errors import ParameterError, SignalError


def _positive(name: str, value, unit: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
        raise ParameterError(f"{name} must be a positive number [{unit}], got {value!r}.")
    return float(value)


def _frequencies(f) -> np.ndarray:
    f = np.atleast_1d(np.asarray(f, dtype=float))
    if f.ndim != 1 or f.size == 0 or not np.all(np.isfinite(f)) or np.any(f <= 0):
        raise SignalError(f"frequencies must be positive numbers [Hz], got {f!r}.")
    return f


# --- models -------------------------------------------------------------------------------
def speed_tf(params):
    """Voltage to speed of the paper's model while the shaft turns one way, Eqs. (1)-(5)::

        omega / U = Ks / ((La s + Ra)(J s + B) + Ks^2)          [(rad/s)/V]

    (Coulomb friction is then a constant torque: it shifts the operating point, not the dynamics.)
    A :class:`control.TransferFunction`.
    """
    import control

    p = getattr(params, "params", params)
    return control.tf([p.Ks], [p.La * p.J, p.La * p.B + p.Ra * p.J, p.Ra * p.B + p.Ks ** 2])


def fopdt_tf(K: float, tau: float, td: float = 0.0, *, pade_order: int = 3):
    """The step-test model of Eq. (6), ``K e^(-td s) / (tau s + 1)``, as a transfer function
    (the dead time as a Pade approximant of ``pade_order``; exact in phase to a few degrees up to
    ``f td`` ~ 0.3)."""
    import control

    K = _positive("K", K, "(rad/s)/V")
    tau = _positive("tau", tau, "s")
    if isinstance(td, bool) or not isinstance(td, (int, float)) or not math.isfinite(td) or td < 0:
        raise ParameterError(f"td must be a number of seconds >= 0, got {td!r}.")
    G = control.tf([K], [tau, 1.0])
    if td > 0:
        num, den = control.pade(td, pade_order)
        G = G * control.tf(num, den)
    return G


def sampled_speed_model(G, sample_time: float):
    """The discrete model from the held voltage ``u_k`` to the encoder speed ``y_k`` (module docstring).

    Parameters
    ----------
    G : control.TransferFunction
        Continuous voltage-to-speed model (:func:`speed_tf`, :func:`fopdt_tf`).
    sample_time : float
        ``Ts`` [s].
    """
    import control

    Ts = _positive("sample_time", sample_time, "s")
    theta = control.sample_system(G * control.tf([1.0], [1.0, 0.0]), Ts, method="zoh")
    diff = control.tf([1.0, -1.0], [Ts, 0.0], Ts)            # (1 - z^-1) / Ts
    return control.minreal(diff * theta, verbose=False)


def response(sys, f) -> np.ndarray:
    """Complex frequency response of a python-control system at frequencies ``f`` [Hz]
    (``control.frequency_response``; a discrete system at ``z = e^(j 2 pi f Ts)``)."""
    import control

    f = _frequencies(f)
    fr = control.frequency_response(sys, 2 * math.pi * f)
    return np.asarray(fr.complex, dtype=complex).reshape(f.shape)


def pi_response(Kc: float, Ti: float | None, sample_time: float, f) -> np.ndarray:
    """The discrete PI ``C(z) = Kc + Kc (Ts / Ti) / (z - 1)`` at ``f`` [Hz] (``Ti`` None/0: P only)."""
    Kc = _positive("Kc", Kc, "V/(rad/s)")
    Ts = _positive("sample_time", sample_time, "s")
    z = np.exp(2j * math.pi * _frequencies(f) * Ts)
    C = np.full(z.shape, Kc, dtype=complex)
    if Ti:
        C = C + Kc * Ts / _positive("Ti", Ti, "s") / (z - 1.0)
    return C


def pi_tf(Kc: float, Ti: float | None, sample_time: float):
    """The same PI as a discrete :class:`control.TransferFunction`."""
    import control

    Ts = _positive("sample_time", sample_time, "s")
    if not Ti:
        return control.tf([Kc], [1.0], Ts)
    Ki = Kc * Ts / Ti
    return control.tf([Kc, Ki - Kc], [1.0, -1.0], Ts)


def gain_db(H) -> np.ndarray:
    """20 log10 |H|  [dB]."""
    return 20.0 * np.log10(np.abs(np.asarray(H)))


def phase_deg(H, *, near: float | None = None) -> np.ndarray:
    """Unwrapped phase of ``H`` along the frequency axis [deg]; ``near``: shift by whole turns so that
    the first value is within 180 deg of it (e.g. ``near=0`` for a low-pass plant)."""
    ph = np.degrees(np.unwrap(np.angle(np.asarray(H, dtype=complex))))
    if near is not None and ph.size:
        ph = ph - 360.0 * np.round((ph[0] - near) / 360.0)
    return ph


# --- margins ------------------------------------------------------------------------------
@dataclass(frozen=True)
class Margins:
    """Stability margins of a loop gain.

    Attributes
    ----------
    gain_margin : float
        ``1 / |L|`` at the phase crossover (inf: the phase never reaches -180 deg in the data).
    gain_margin_db : float
        The same in dB.
    phase_margin : float
        ``180 + angle L`` at the gain crossover  [deg] (NaN: ``|L|`` never crosses 1).
    f_gain_crossover, f_phase_crossover : float
        Where ``|L| = 1`` and where the phase is -180 deg  [Hz].
    """

    gain_margin: float
    gain_margin_db: float
    phase_margin: float
    f_gain_crossover: float
    f_phase_crossover: float

    def as_dict(self) -> dict:
        return {"gain_margin": self.gain_margin, "gain_margin_db": self.gain_margin_db,
                "phase_margin": self.phase_margin, "f_gain_crossover": self.f_gain_crossover,
                "f_phase_crossover": self.f_phase_crossover}


def _crossing(x, y, level):
    """First x where y crosses ``level`` going down (linear interpolation), or None."""
    for k in range(len(y) - 1):
        if y[k] >= level > y[k + 1]:
            a = (y[k] - level) / (y[k] - y[k + 1])
            return k, a, x[k] + a * (x[k + 1] - x[k])
    return None


def margins_from_response(f, L) -> Margins:
    """Gain and phase margins of a loop gain ``L`` known at frequencies ``f`` [Hz] (measured or modelled).

    Between the points, ``log |L|`` and the unwrapped phase are interpolated linearly in
    ``log f``. The phase is unwrapped from the lowest frequency, starting within (-360, 0] deg.
    """
    f = _frequencies(f)
    L = np.asarray(L, dtype=complex).reshape(f.shape)
    order = np.argsort(f)
    f, L = f[order], L[order]
    lf = np.log(f)
    mag = np.log(np.abs(L))
    ph = phase_deg(L)
    ph = ph - 360.0 * np.ceil(ph[0] / 360.0)                 # first value in (-360, 0]
    gc = _crossing(lf, mag, 0.0)
    if gc is None:
        pm, fgc = math.nan, math.nan
    else:
        k, a, x = gc
        pm, fgc = 180.0 + ph[k] + a * (ph[k + 1] - ph[k]), math.exp(x)
    pc = _crossing(lf, ph, -180.0)
    if pc is None:
        gm, fpc = math.inf, math.nan
    else:
        k, a, x = pc
        gm, fpc = 1.0 / math.exp(mag[k] + a * (mag[k + 1] - mag[k])), math.exp(x)
    return Margins(gm, 20 * math.log10(gm) if math.isfinite(gm) else math.inf, pm, fgc, fpc)


def model_margins(L_sys) -> Margins:
    """Margins of a python-control loop ``L_sys`` by ``control.stability_margins`` (exact crossings)."""
    import control

    gm, pm, _sm, wpc, wgc, _wms = control.stability_margins(L_sys)
    gm = float(gm) if gm is not None and np.isfinite(gm) else math.inf
    return Margins(gm, 20 * math.log10(gm) if math.isfinite(gm) else math.inf, float(pm),
                   float(wgc) / (2 * math.pi), float(wpc) / (2 * math.pi))


def overshoot_from_phase_margin(pm_deg: float) -> float:
    """The step overshoot [%] a second-order closed loop with this phase margin has, by the usual
    rule ``zeta ~ PM / 100`` (PM in degrees, up to ~70 deg; Franklin, Powell & Emami-Naeini,
    Feedback Control of Dynamic Systems, Sect. 6.4): ``100 exp(-pi zeta / sqrt(1 - zeta^2))``."""
    if not math.isfinite(pm_deg):
        return math.nan
    zeta = min(max(pm_deg / 100.0, 0.0), 0.999)
    return 100.0 * math.exp(-math.pi * zeta / math.sqrt(1 - zeta * zeta))


# --- describing functions -----------------------------------------------------------------
def describing_function(nonlinearity: Callable[[np.ndarray], np.ndarray], amplitude: float,
                        offset: float = 0.0, *, points: int = 4096) -> complex:
    """First-harmonic gain of a static ``nonlinearity`` for the input ``offset + amplitude sin(theta)``.

    ``N = (b1 + j a1) / amplitude`` with ``a1, b1`` the cosine and sine Fourier coefficients of
    the output (computed on ``points`` phases). Real for a single-valued nonlinearity.
    """
    A = _positive("amplitude", amplitude, "input unit")
    th = 2 * math.pi * (np.arange(points) + 0.5) / points
    y = np.asarray(nonlinearity(offset + A * np.sin(th)), dtype=float)
    b1 = 2.0 * np.mean(y * np.sin(th))
    a1 = 2.0 * np.mean(y * np.cos(th))
    return complex(b1, a1) / A


def deadzone(u, u_dead: float) -> np.ndarray:
    """The driver deadzone of :class:`labkit.motor.effects.Deadzone`: 0 within ``u_dead``, ``u - u_dead sgn(u)`` beyond."""
    u = np.asarray(u, dtype=float)
    return np.where(np.abs(u) <= u_dead, 0.0, u - u_dead * np.sign(u))


def deadzone_df(amplitude: float, u_dead: float) -> float:
    """The closed-form describing function of a deadzone of half-width ``u_dead`` for a zero-mean sine
    of ``amplitude`` (module docstring)."""
    A = _positive("amplitude", amplitude, "V")
    if u_dead < 0 or not math.isfinite(u_dead):
        raise ParameterError(f"u_dead must be >= 0 [V], got {u_dead!r}.")
    if A <= u_dead:
        return 0.0
    r = u_dead / A
    return 1.0 - (2.0 / math.pi) * (math.asin(r) + r * math.sqrt(1.0 - r * r))
