"""Motion profiles for position control: the trapezoidal move and the S-curve (jerk-limited) move.

A **trapezoidal** move of a distance ``D`` [rad] with speed limit ``v_max`` [rad/s] and
acceleration limit ``a_max`` [rad/s^2] accelerates at ``a_max``, cruises at ``v_max`` and brakes
at ``a_max``; a short move never reaches ``v_max`` (a triangle)::

    t_a = v_max / a_max,  D_a = a_max t_a^2 / 2
    D >= 2 D_a:  cruise for (D - 2 D_a) / v_max         (trapezoid)
    D <  2 D_a:  t_a = sqrt(D / a_max), no cruise        (triangle, peak speed sqrt(D a_max))

An **S-curve** move limits the jerk too (``j_max`` [rad/s^3]): here it is the trapezoidal
move averaged over a sliding window of ``T_j = a_max / j_max`` seconds::

    s(t) = (1 / T_j) integral_{t - T_j}^{t} p(tau) d tau

Averaging a profile whose acceleration jumps by at most ``a_max`` turns every jump into a ramp
of ``T_j``: the jerk is at most ``a_max / T_j = j_max``, the speed and acceleration never exceed
those of the trapezoid, the distance is the same and the move lasts ``T_j`` longer. (A
time-optimal 7-segment S-curve is a little shorter; this one is exact, smooth and simple.)

Each profile is a :class:`MoveProfile`: ``position(t)``, ``velocity(t)``, ``acceleration(t)``
[rad, rad/s, rad/s^2] for any array of times, its ``duration`` [s] and peak values. It can
drive :func:`labkit.control.position.simulate_position` directly (a callable of ``t``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from labkit.errors import ParameterError


def _positive(name: str, value, unit: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
        raise ParameterError(f"{name} must be a positive number [{unit}], got {value!r}.")
    return float(value)


def _finite(name: str, value, unit: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ParameterError(f"{name} must be a finite number [{unit}], got {value!r}.")
    return float(value)


@dataclass(frozen=True)
class MoveProfile:
    """A point-to-point move from ``start`` [rad] by ``distance`` [rad], beginning at ``t0`` [s].

    Build it with :func:`trapezoidal_move` or :func:`s_curve_move`. Before ``t0`` the profile holds
    ``start``; after the move it holds ``start + distance``.

    Attributes
    ----------
    kind : {"trapezoid", "triangle", "s-curve"}
    distance, start : float  [rad]
    t0 : float  [s]
    v_max, a_max : float
        The limits asked for  [rad/s], [rad/s^2].
    j_max : float
        Jerk limit [rad/s^3] (``inf`` for the trapezoidal move).
    t_accel, t_cruise : float
        Acceleration and cruise time of the underlying trapezoid  [s].
    t_jerk : float
        Length of the averaging window ``T_j = a_max / j_max`` [s] (0: trapezoidal).
    """

    kind: str
    distance: float
    start: float
    t0: float
    v_max: float
    a_max: float
    j_max: float
    t_accel: float
    t_cruise: float
    t_jerk: float

    @property
    def duration(self) -> float:
        """Length of the move  [s]."""
        return 2.0 * self.t_accel + self.t_cruise + self.t_jerk

    @property
    def t_end(self) -> float:
        """Time the move ends  [s]."""
        return self.t0 + self.duration

    @property
    def peak_velocity(self) -> float:
        """Largest speed of the move  [rad/s] (signed like ``distance``)."""
        a = math.copysign(self.a_max, self.distance)
        return a * self.t_accel

    # --- the trapezoid (relative to t0, distance's sign) ---------------------------------------
    def _knots(self):
        ta, tc = self.t_accel, self.t_cruise
        return np.array([0.0, ta, ta + tc, 2 * ta + tc])

    def _trap(self, t, order: int) -> np.ndarray:
        """Position (order 0), speed (1), acceleration (2) of the trapezoid at times ``t`` after t0, or
        (order -1) its integral from 0 [rad s], for the unit-sign move."""
        t = np.asarray(t, dtype=float)
        a, ta, tc = self.a_max, self.t_accel, self.t_cruise
        k1, k2, k3 = ta, ta + tc, 2 * ta + tc
        D = abs(self.distance)
        v = a * ta
        x1 = 0.5 * a * ta * ta                # distance at the end of the acceleration
        x2 = x1 + v * tc                      # ... at the start of braking
        out = np.empty_like(t)
        tt = np.clip(t, 0.0, None)
        seg0 = t < 0
        seg1 = (t >= 0) & (t < k1)
        seg2 = (t >= k1) & (t < k2)
        seg3 = (t >= k2) & (t < k3)
        seg4 = t >= k3
        s1, s2, s3 = tt, tt - k1, tt - k2
        if order == 2:
            out[seg0 | seg2 | seg4] = 0.0
            out[seg1] = a
            out[seg3] = -a
        elif order == 1:
            out[seg0 | seg4] = 0.0
            out[seg1] = a * s1[seg1]
            out[seg2] = v
            out[seg3] = v - a * s3[seg3]
        elif order == 0:
            out[seg0] = 0.0
            out[seg1] = 0.5 * a * s1[seg1] ** 2
            out[seg2] = x1 + v * s2[seg2]
            out[seg3] = x2 + v * s3[seg3] - 0.5 * a * s3[seg3] ** 2
            out[seg4] = D
        else:  # the integral of the position from 0 to t
            I1 = a * k1 ** 3 / 6.0
            I2 = I1 + x1 * tc + 0.5 * v * tc * tc
            I3 = I2 + x2 * ta + 0.5 * v * ta * ta - a * ta ** 3 / 6.0
            out[seg0] = 0.0
            out[seg1] = a * s1[seg1] ** 3 / 6.0
            out[seg2] = I1 + x1 * s2[seg2] + 0.5 * v * s2[seg2] ** 2
            out[seg3] = I2 + x2 * s3[seg3] + 0.5 * v * s3[seg3] ** 2 - a * s3[seg3] ** 3 / 6.0
            out[seg4] = I3 + D * (tt[seg4] - k3)
        return out

    def _eval(self, t, order: int) -> np.ndarray:
        t = np.asarray(t, dtype=float) - self.t0
        sign = 1.0 if self.distance >= 0 else -1.0
        Tj = self.t_jerk
        if Tj > 0:
            # the sliding average of the trapezoid: s = (P(t) - P(t - Tj)) / Tj with P = integral of p
            r = (self._trap(t, order - 1) - self._trap(t - Tj, order - 1)) / Tj
        else:
            r = self._trap(t, order)
        return sign * r + (self.start if order == 0 else 0.0)

    def position(self, t) -> np.ndarray:
        """Position setpoint  [rad] at times ``t`` [s]."""
        return self._eval(t, 0)

    def velocity(self, t) -> np.ndarray:
        """Speed of the setpoint  [rad/s]."""
        return self._eval(t, 1)

    def acceleration(self, t) -> np.ndarray:
        """Acceleration of the setpoint  [rad/s^2] (for the S-curve: the average of the trapezoid's)."""
        if self.t_jerk > 0:
            t = np.asarray(t, dtype=float) - self.t0
            sign = 1.0 if self.distance >= 0 else -1.0
            return sign * (self._trap(t, 1) - self._trap(t - self.t_jerk, 1)) / self.t_jerk
        return self._eval(t, 2)

    def __call__(self, t) -> np.ndarray:
        return self.position(t)


def trapezoidal_move(distance: float, v_max: float, a_max: float, *, start: float = 0.0,
                     t0: float = 0.0) -> MoveProfile:
    """A trapezoidal move of ``distance`` [rad] within ``v_max`` [rad/s] and ``a_max`` [rad/s^2].

    Examples
    --------
    >>> m = trapezoidal_move(math.pi / 2, v_max=5.0, a_max=20.0)
    >>> m.kind, round(m.duration, 4), round(float(m.position(m.t_end)), 4)
    ('trapezoid', 0.5642, 1.5708)
    """
    distance = _finite("distance", distance, "rad")
    v_max = _positive("v_max", v_max, "rad/s")
    a_max = _positive("a_max", a_max, "rad/s^2")
    start = _finite("start", start, "rad")
    t0 = _finite("t0", t0, "s")
    D = abs(distance)
    ta = v_max / a_max
    if D >= a_max * ta * ta:
        kind, tc = "trapezoid", (D - a_max * ta * ta) / v_max
    else:
        kind, ta, tc = "triangle", math.sqrt(D / a_max), 0.0
    return MoveProfile(kind, distance, start, t0, v_max, a_max, math.inf, ta, tc, 0.0)


def s_curve_move(distance: float, v_max: float, a_max: float, j_max: float, *, start: float = 0.0,
                 t0: float = 0.0) -> MoveProfile:
    """A jerk-limited (S-curve) move: the trapezoidal move averaged over ``T_j = a_max / j_max`` [s].

    ``j_max`` [rad/s^3] is the jerk limit; speed and acceleration stay within ``v_max`` and ``a_max``.
    """
    j_max = _positive("j_max", j_max, "rad/s^3")
    trap = trapezoidal_move(distance, v_max, a_max, start=start, t0=t0)
    return MoveProfile("s-curve", trap.distance, trap.start, trap.t0, trap.v_max, trap.a_max, j_max,
                       trap.t_accel, trap.t_cruise, trap.a_max / j_max)


def hold(position: float) -> MoveProfile:
    """A setpoint that stays at ``position`` [rad] (a move of zero length)."""
    position = _finite("position", position, "rad")
    return MoveProfile("hold", 0.0, position, 0.0, 1.0, 1.0, math.inf, 0.0, 0.0, 0.0)
