"""Position control of the motor shaft: the controllers, their IMC tuning and the closed loop in simulation.

**The plant.** The speed follows the voltage as the step-test model of lesson 03 (Eq. 6),
``omega/u = K e^(-td s) / (tau s + 1)``, and the angle is the integral of the speed, so from the
voltage to the angle::

    theta / u = K e^(-td s) / (s (tau s + 1))            [rad/V]

An integrating plant: any constant voltage above the friction keeps the shaft turning, so a
proportional controller alone already drives the error to zero (without friction) -- the
integrator is in the plant. Coulomb friction stops the shaft wherever the drive is too weak
to move it (``|u| <= Tc Ra / Ks``): a P controller then stops ``Tc Ra / (Ks Kp)`` short at most.
Integral action removes that error, and brings its own trouble (hunting, limit cycles).

**Two structures** (:class:`PositionController`), run every ``Ts`` on the encoder count ``c``
and the setpoint ``r`` [counts], ``e = (r - c) 2 pi / cpr`` [rad]:

* ``"pid"``: a PID on the angle, the algorithm of :class:`labkit.control.controller.PID` with the
  angle as the measurement: ``u = Kp e + I - Kp Td (theta - theta_prev) / Ts``, ``I += Kp Ts e / Ti``
  (derivative on measurement, conditional integration while the output saturates).
* ``"cascade"``: the industrial structure, a P position loop around the lesson-04 PI speed loop:
  ``omega_sp = clamp(Kp e + ff (r - r_prev) 2 pi / (cpr Ts), +/- w_max)``, then the speed PI
  (lesson 04's gains) on the encoder speed ``(c - c_prev) 2 pi / (cpr Ts)``. The second term is
  velocity feedforward (``velocity_feedforward`` = ff, 0..1): the setpoint's own speed, so that a
  moving setpoint needs no error to be followed (the board does the same, ``PC ... ff``).

**The fix for rest** (``deadband`` [counts], 0: off): while ``|r - c| <= deadband`` the controller
outputs 0 V and clears its integral (no integral action at rest). Backlash and friction then have
nothing to cycle against. The same algorithm runs on the board (``firmware/labkit_motor/src/lk_pos.c``,
``POS``/``PP``/``PC``; ``tests/test_firmware.py`` compares the two).

**IMC tuning** (:func:`imc_position_tuning`): for ``K e^(-theta s) / (s (tau s + 1))`` the IMC
controller for a closed loop ``e^(-theta s) / (tau_cl s + 1)`` is a PD whose zero cancels the lag:
``Kp = 1 / (K (tau_cl + theta))``, ``Td = tau`` (Rivera, Morari & Skogestad 1986, Ind. Eng. Chem.
Process Des. Dev. 25:252; the integrating row of their table). ``theta`` is the dead time plus
half a sample (the zero-order hold). Integral action, when wanted, by the SIMC rule for
integrating processes: ``Ti = 4 (tau_cl + theta)`` (Skogestad 2003, J. Process Control 13:291,
Eq. 27). ``tau_cl`` is the only knob.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from labkit.control.controller import PID
from labkit.errors import ParameterError, SignalError

STRUCTURES = ("pid", "cascade")


def _number(name: str, value, unit: str, *, positive: bool = False, non_negative: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ParameterError(f"{name} must be a finite number [{unit}], got {value!r}.")
    value = float(value)
    if positive and value <= 0:
        raise ParameterError(f"{name} must be > 0 [{unit}], got {value!r}.")
    if non_negative and value < 0:
        raise ParameterError(f"{name} must be >= 0 [{unit}], got {value!r}.")
    return value


# --- the controller ---------------------------------------------------------------------
class PositionController:
    """A position controller run every ``Ts`` on encoder counts (module docstring).

    Parameters
    ----------
    structure : {"pid", "cascade"}
    Kp : float
        ``"pid"``: gain on the angle error [V/rad]. ``"cascade"``: position-loop gain
        [(rad/s)/rad = 1/s].
    Ti : float or None
        ``"pid"``: integral time [s] (None/0: PD, no integral).
    Td : float
        ``"pid"``: derivative time [s] (IMC: the plant's tau).
    speed_Kc, speed_Ti : float
        ``"cascade"``: the inner speed PI, gain [V/(rad/s)] and integral time [s] (None/0: P only),
        as lesson 04 tunes them (Eq. 7).
    w_max : float
        ``"cascade"``: limit of the speed setpoint [rad/s] (default 20, about the EMG30's
        no-load speed at 12 V).
    velocity_feedforward : float
        ``"cascade"``: share of the setpoint's own speed added to the speed setpoint, 0..1
        (default 0; 1 for motion profiles).
    deadband : int
        Dead band on the error [counts]: inside it, 0 V and no integral (0: none).
    anti_windup : str
        Integral behaviour while the output saturates (:class:`labkit.control.controller.PID`);
        default ``"conditional"``.
    counts_per_rev : int
        Encoder counts per output revolution (EMG30: 360).
    output_limits : (float, float)
        [V], default the 12 V supply.
    """

    def __init__(self, structure: str = "pid", Kp: float = 1.0, Ti: float | None = None, Td: float = 0.0, *,
                 speed_Kc: float | None = None, speed_Ti: float | None = None, w_max: float = 20.0,
                 velocity_feedforward: float = 0.0, deadband: int = 0, anti_windup: str = "conditional", counts_per_rev: int = 360,
                 output_limits: tuple = (-12.0, 12.0)) -> None:
        if structure not in STRUCTURES:
            raise ParameterError(f"structure must be one of {STRUCTURES!r}, got {structure!r}.")
        self.structure = structure
        self.Kp = _number("Kp", Kp, "V/rad" if structure == "pid" else "1/s", positive=True)
        self.Ti = None if Ti in (None, 0) else _number("Ti", Ti, "s", positive=True)
        self.Td = _number("Td", Td, "s", non_negative=True)
        if isinstance(deadband, bool) or not isinstance(deadband, (int, np.integer)) or deadband < 0:
            raise ParameterError(f"deadband must be a whole number of counts >= 0, got {deadband!r}.")
        self.deadband = int(deadband)
        self.w_max = _number("w_max", w_max, "rad/s", positive=True)
        self.velocity_feedforward = _number("velocity_feedforward", velocity_feedforward, "1", non_negative=True)
        if self.velocity_feedforward > 1:
            raise ParameterError(f"velocity_feedforward must be between 0 and 1, got {velocity_feedforward!r}.")
        if not (isinstance(counts_per_rev, (int, np.integer)) and counts_per_rev > 0):
            raise ParameterError(f"counts_per_rev must be a positive whole number, got {counts_per_rev!r}.")
        self.counts_per_rev = int(counts_per_rev)
        self.anti_windup = anti_windup
        self.output_limits = output_limits
        if structure == "pid":
            self._pid = PID(self.Kp, self.Ti, self.Td, sample_time=None, output_limits=output_limits,
                            anti_windup=anti_windup)
        else:
            if speed_Kc is None:
                raise ParameterError("the cascade needs the speed loop's gain: speed_Kc [V/(rad/s)] "
                                     "(lesson 04: labkit.control.tuning.imc_tuning(K, tau).Kc).")
            self._pid = PID(speed_Kc, speed_Ti, 0.0, sample_time=None, output_limits=output_limits,
                            anti_windup=anti_windup)
        self.speed_Kc = self._pid.Kc if structure == "cascade" else None
        self.speed_Ti = self._pid.Ti if structure == "cascade" else None
        self.reset()

    def reset(self) -> None:
        """Clear the integral and the memories (as entering position mode on the board)."""
        self._pid.reset()
        self._c_prev: int | None = None
        self._r_prev: float | None = None
        self.inside = False        #: the last update was inside the dead band
        self.speed_setpoint = 0.0  #: the cascade's last speed setpoint [rad/s]
        self.last_output = 0.0

    @property
    def integral(self) -> float:
        """The integral term [V] the next update uses (the speed PI's, in the cascade)."""
        return self._pid.integral

    def __call__(self, counts: int, setpoint: float, Ts: float) -> float:
        """One update: encoder ``counts``, ``setpoint`` [counts], period ``Ts`` [s]. Returns ``u`` [V]."""
        k_rad = 2.0 * math.pi / self.counts_per_rev
        err_counts = setpoint - counts
        c_prev = counts if self._c_prev is None else self._c_prev
        r_prev = setpoint if self._c_prev is None else self._r_prev
        self._c_prev = counts
        self._r_prev = setpoint
        self.inside = self.deadband > 0 and abs(err_counts) <= self.deadband
        if self.inside:
            self._pid.reset()            # no integral at rest, and 0 V
            self.speed_setpoint = 0.0
            self.last_output = 0.0
            return 0.0
        if self.structure == "pid":
            self._pid.setpoint = setpoint * k_rad
            u = self._pid(counts * k_rad, dt=Ts)
        else:
            w_sp = self.Kp * err_counts * k_rad + self.velocity_feedforward * (setpoint - r_prev) * k_rad / Ts
            w_sp = min(max(w_sp, -self.w_max), self.w_max)
            self.speed_setpoint = w_sp
            self._pid.setpoint = w_sp
            u = self._pid((counts - c_prev) * k_rad / Ts, dt=Ts)
        self.last_output = u
        return u

    def retune(self, other: "PositionController") -> None:
        """Take ``other``'s gains and dead band, keeping this controller's integral and memories (the
        board's ``PP``/``PC``/``PI`` in position mode; without integral action the integral is cleared)."""
        if not isinstance(other, PositionController) or other.structure != self.structure:
            raise ParameterError(f"retune needs a {self.structure!r} PositionController, got {other!r}.")
        self.Kp, self.Ti, self.Td = other.Kp, other.Ti, other.Td
        self.w_max, self.deadband = other.w_max, other.deadband
        self.velocity_feedforward = other.velocity_feedforward
        if self.structure == "pid":
            self._pid.tunings = (other.Kp, other.Ti, other.Td)
            no_integral = other.Ti is None
        else:
            self._pid.tunings = (other.speed_Kc, other.speed_Ti, 0.0)
            self._pid.anti_windup = other.anti_windup
            self.speed_Kc, self.speed_Ti = other.speed_Kc, other.speed_Ti
            no_integral = other.speed_Ti is None
        self.anti_windup = other.anti_windup
        if no_integral:
            self._pid.clear_integral()

    def describe(self) -> str:
        db = f", dead band {self.deadband} counts" if self.deadband else ""
        if self.structure == "pid":
            ti = f"{self.Ti:.3g} s" if self.Ti else "none"
            return f"PID on the angle: Kp = {self.Kp:.3g} V/rad, Ti = {ti}, Td = {self.Td:.3g} s{db}"
        ti = f"{self.speed_Ti:.3g} s" if self.speed_Ti else "none"
        ff = f", velocity feedforward {self.velocity_feedforward:g}" if self.velocity_feedforward else ""
        return (f"cascade: P position Kp = {self.Kp:.3g} 1/s around the speed PI Kc = {self.speed_Kc:.3g} "
                f"V/(rad/s), Ti = {ti}{ff}{db}")

    def copy(self, **changes) -> "PositionController":
        """A fresh controller with the same settings, some changed (e.g. ``deadband=1``)."""
        kw = dict(structure=self.structure, Kp=self.Kp, Ti=self.Ti, Td=self.Td, speed_Kc=self.speed_Kc,
                  speed_Ti=self.speed_Ti, w_max=self.w_max, velocity_feedforward=self.velocity_feedforward,
                  deadband=self.deadband,
                  anti_windup=self.anti_windup, counts_per_rev=self.counts_per_rev,
                  output_limits=self.output_limits)
        kw.update(changes)
        return PositionController(**kw)


# --- tuning --------------------------------------------------------------------------------
@dataclass(frozen=True)
class PositionTuning:
    """Gains for a position loop from the step-test model, and how they were obtained.

    Attributes
    ----------
    structure : "pid" or "cascade"
    Kp : float
        [V/rad] (pid) or [1/s] (cascade).
    Ti, Td : float or None
        [s] (pid); ``Ti`` None without integral action.
    speed_Kc, speed_Ti : float or None
        The inner speed PI (cascade) [V/(rad/s)], [s].
    tau_cl : float
        The closed-loop time constant asked for [s].
    theta : float
        The dead time the rule used [s]: the model's ``td`` plus half a sample (pid), or plus the
        speed loop's time constant and delay (cascade).
    K, tau, td, sample_time : float
        The model [(rad/s)/V], [s], [s] and the sample time [s].
    """

    structure: str
    Kp: float
    Ti: float | None
    Td: float
    speed_Kc: float | None
    speed_Ti: float | None
    tau_cl: float
    theta: float
    K: float
    tau: float
    td: float
    sample_time: float

    def controller(self, **kw) -> PositionController:
        """A :class:`PositionController` with these gains (``deadband=``, ``w_max=`` ... passed on)."""
        if self.structure == "pid":
            return PositionController("pid", self.Kp, self.Ti, self.Td, **kw)
        return PositionController("cascade", self.Kp, speed_Kc=self.speed_Kc, speed_Ti=self.speed_Ti, **kw)

    def as_dict(self) -> dict:
        return {k: getattr(self, k) for k in ("structure", "Kp", "Ti", "Td", "speed_Kc", "speed_Ti", "tau_cl",
                                              "theta", "K", "tau", "td", "sample_time")}


def imc_position_tuning(K, tau: float | None = None, td: float = 0.0, *, tau_cl: float,
                        sample_time: float = 0.05, structure: str = "pid", integral: bool = True,
                        speed_tau_cl: float | None = None) -> PositionTuning:
    """IMC gains for the integrating plant ``K e^(-td s) / (s (tau s + 1))`` (module docstring).

    Parameters
    ----------
    K : float or FOPDT
        Speed gain [(rad/s)/V] of the step-test model, or the fitted model itself
        (:class:`labkit.fitting.fopdt.FOPDT`: its ``K, tau, td``).
    tau, td : float
        Its time constant and dead time [s].
    tau_cl : float
        The closed-loop time constant you ask for [s]: the only knob.
    sample_time : float
        Controller period ``Ts`` [s] (default 0.05, the paper's).
    structure : {"pid", "cascade"}
    integral : bool
        ``"pid"``: add integral action by SIMC, ``Ti = 4 (tau_cl + theta)`` (default), or a PD.
    speed_tau_cl : float, optional
        ``"cascade"``: the inner speed loop's tau_cl (default ``tau``, lesson 04's choice).

    Examples
    --------
    >>> g = imc_position_tuning(1.912, 0.157, tau_cl=0.2)
    >>> round(g.Kp, 3), g.Td, round(g.Ti, 3)          # V/rad, s, s
    (2.325, 0.157, 0.9)
    """
    from labkit.control.tuning import imc_tuning

    if K is not None and hasattr(K, "K") and hasattr(K, "tau"):
        K, tau, td = K.K, K.tau, K.td
    K = _number("K", K, "(rad/s)/V", positive=True)
    if tau is None:
        raise ParameterError("pass tau [s], or a fitted FOPDT model (labkit.fitting.fopdt) as K.")
    tau = _number("tau", tau, "s", positive=True)
    td = _number("td", td, "s", non_negative=True)
    tau_cl = _number("tau_cl", tau_cl, "s", positive=True)
    Ts = _number("sample_time", sample_time, "s", positive=True)
    if structure == "pid":
        theta = td + Ts / 2.0                     # the zero-order hold delays by half a sample
        Kp = 1.0 / (K * (tau_cl + theta))         # IMC, integrating process (Rivera et al. 1986)
        Ti = 4.0 * (tau_cl + theta) if integral else None   # SIMC (Skogestad 2003, Eq. 27)
        return PositionTuning("pid", Kp, Ti, tau, None, None, tau_cl, theta, K, tau, td, Ts)
    if structure != "cascade":
        raise ParameterError(f"structure must be one of {STRUCTURES!r}, got {structure!r}.")
    inner = imc_tuning(K, tau, td, tau_cl=tau if speed_tau_cl is None else speed_tau_cl)   # Eq. (7)
    # the speed loop seen from the position loop: e^(-(td + Ts) s) / (tau_in s + 1) (its ZOH and the
    # counts-per-period speed add half a sample each), taken as a dead time (half-rule lumping)
    theta = inner.tau_cl + td + Ts + Ts / 2.0
    Kp = 1.0 / (tau_cl + theta)
    return PositionTuning("cascade", Kp, None, 0.0, inner.Kc, inner.Ti, tau_cl, theta, K, tau, td, Ts)


# --- the closed loop in simulation ------------------------------------------------------
@dataclass
class PositionResult:
    """A position-loop run, at the controller's samples (plant-rate arrays end in ``_fine``).

    ``t`` [s], ``setpoint`` [rad] (as the controller used it), ``counts`` (encoder), ``theta``
    [rad] (true angle of the motor side), ``u`` [V], ``speed_setpoint`` [rad/s] (cascade),
    ``inside`` (dead band), ``load`` [rad] (the load's angle at the samples: beyond the backlash when
    the model has it, else ``theta``), ``t_fine``, ``theta_fine`` [rad] (at the plant's rate).
    """

    t: np.ndarray
    setpoint: np.ndarray
    counts: np.ndarray
    theta: np.ndarray
    u: np.ndarray
    speed_setpoint: np.ndarray
    inside: np.ndarray
    load: np.ndarray
    t_fine: np.ndarray
    theta_fine: np.ndarray
    sample_time: float
    counts_per_rev: int
    controller: str = ""
    extra: dict = field(default_factory=dict)

    @property
    def setpoint_counts(self) -> np.ndarray:
        """The setpoint in counts (as sent to the board: rounded)."""
        return self.setpoint * self.counts_per_rev / (2 * math.pi)

    def metrics(self, band: float = 1.0, tail: float = 2.0) -> dict:
        """:func:`position_metrics` of this run."""
        return position_metrics(self.t, self.setpoint_counts, self.counts, band=band, tail=tail,
                                sample_time=self.sample_time)

    def limit_cycle(self, tail: float = 2.0) -> "LimitCycle":
        """:func:`limit_cycle` over the last ``tail`` seconds."""
        return limit_cycle(self.t, self.counts, t_from=self.t[-1] - tail, counts_per_rev=self.counts_per_rev)


def _setpoint_fn(setpoint) -> Callable:
    if callable(setpoint):
        return setpoint
    if isinstance(setpoint, (int, float)) and not isinstance(setpoint, bool) and math.isfinite(setpoint):
        level = float(setpoint)
        return lambda t: np.full(np.shape(t), level)
    raise ParameterError(
        f"setpoint must be an angle [rad], a move (labkit.control.profiles) or a function of t, got {setpoint!r}."
    )


def simulate_position(model=None, controller: PositionController | None = None, setpoint=math.pi / 2,
                      duration: float = 3.0, *, sample_time: float = 0.05, dt: float = 1e-3,
                      round_setpoint: bool = True, sensor: str = "motor", x0=None) -> PositionResult:
    """The position loop in simulation: the controller every ``Ts`` on the encoder, the motor at ``dt``.

    Parameters
    ----------
    model : MotorModel or MotorParams, optional
        The plant (default :func:`labkit.motor.params.lab_motor`), with any effects.
    controller : PositionController
        A fresh copy of it runs (the object passed is untouched).
    setpoint : float, move or callable
        Target angle [rad] (a step at t = 0), a :mod:`labkit.control.profiles` move, or ``r(t)`` [rad].
    duration : float
        Length [s].
    sample_time : float
        ``Ts`` [s] (default 0.05, the paper's); a whole number of ``dt``.
    round_setpoint : bool
        Round the setpoint to whole counts, as ``POS <counts>`` on the board (default True).
    sensor : {"motor", "load"}
        Where the encoder is: on the motor side (the EMG30's, default) or on the load, beyond the
        gearbox's backlash (a load-side encoder; the same without backlash).
    x0 : State, optional
        Initial plant state.
    """
    from labkit.motor.model import as_model
    from labkit.motor.params import lab_motor
    from labkit.motor.sim import Plant

    if not isinstance(controller, PositionController):
        raise ParameterError("pass controller=PositionController(...) or imc_position_tuning(...).controller().")
    for name, v in (("duration", duration), ("sample_time", sample_time)):
        _number(name, v, "s", positive=True)
    if sensor not in ("motor", "load"):
        raise ParameterError(f"sensor must be 'motor' (the EMG30's encoder) or 'load', got {sensor!r}.")
    model = as_model(lab_motor() if model is None else model)
    plant = Plant(model, dt=dt, x0=x0)
    n_per = int(round(sample_time / plant.dt))
    if n_per < 1 or abs(n_per * plant.dt - sample_time) > 1e-9:
        raise ParameterError(f"sample_time = {sample_time!r} s must be a whole number of dt = {plant.dt!r} s.")
    Ts = n_per * plant.dt
    n = int(math.floor(duration / Ts + 1e-9))
    if n < 2:
        raise ParameterError(f"duration = {duration!r} s is shorter than two controller periods of {Ts!r} s.")
    cpr = int(model.params.counts_per_rev)
    if cpr != controller.counts_per_rev:
        controller = controller.copy(counts_per_rev=cpr)
    else:
        controller = controller.copy()
    pos_fn = _setpoint_fn(setpoint)
    t = Ts * np.arange(n)
    sp = np.asarray(pos_fn(t), dtype=float).reshape(t.shape)
    if not np.all(np.isfinite(sp)):
        raise SignalError("the setpoint returned a non-finite angle; it must give an angle [rad] at every t.")
    sp_counts = sp * cpr / (2 * math.pi)
    if round_setpoint:
        sp_counts = np.round(sp_counts)
    k_rad = 2 * math.pi / cpr
    counts = np.empty(n, dtype=np.int64)
    theta = np.empty(n)
    u = np.empty(n)
    w_sp = np.empty(n)
    inside = np.zeros(n, dtype=bool)
    N = n * n_per
    th_fine = np.empty(N + 1)
    th_fine[0] = plant.theta
    load = np.empty(n)
    seg = np.empty(n_per)
    for k in range(n):
        th_load = plant.theta_load
        c = plant.counts if sensor == "motor" else int(math.floor(th_load * cpr / (2 * math.pi) + 1e-9))
        counts[k], theta[k], load[k] = c, plant.theta, th_load
        uk = controller(c, float(sp_counts[k]), Ts)
        u[k], w_sp[k], inside[k] = uk, controller.speed_setpoint, controller.inside
        seg[:] = uk
        r = plant.run(seg)
        th_fine[k * n_per + 1:(k + 1) * n_per + 1] = r["theta"]
    return PositionResult(t=t, setpoint=sp_counts * k_rad, counts=counts, theta=theta, u=u, speed_setpoint=w_sp,
                          inside=inside, load=load, t_fine=plant.dt * np.arange(N + 1), theta_fine=th_fine,
                          sample_time=Ts, counts_per_rev=cpr,
                          controller=controller.describe())


# --- metrics ------------------------------------------------------------------------------
@dataclass(frozen=True)
class LimitCycle:
    """A sustained oscillation of the encoder count, measured over a window.

    Attributes
    ----------
    cycling : bool
        At least two whole periods of a swing of 2 counts or more (more than the encoder's own
        1-count flicker).
    amplitude_counts : float
        Half the peak-to-peak swing [counts].
    amplitude_deg : float
        The same in degrees of the output shaft.
    period : float
        Mean time between upward crossings of the window's middle level [s] (NaN: fewer than two).
    cycles : int
        Whole periods seen.
    """

    cycling: bool
    amplitude_counts: float
    amplitude_deg: float
    period: float
    cycles: int

    def as_dict(self) -> dict:
        return {"cycling": self.cycling, "amplitude_counts": self.amplitude_counts,
                "amplitude_deg": self.amplitude_deg, "period": self.period, "cycles": self.cycles}


def limit_cycle(t, counts, *, t_from: float | None = None, counts_per_rev: int = 360) -> LimitCycle:
    """Is the count still oscillating after ``t_from`` [s], and how (:class:`LimitCycle`)?

    The middle level is halfway between the window's extremes; a crossing is counted each time the
    count rises from below it to above it (a hysteresis of the swing's quarter keeps the encoder's
    flicker from counting).
    """
    t = np.asarray(t, dtype=float)
    x = np.asarray(counts, dtype=float)
    if t.shape != x.shape or t.ndim != 1 or t.size < 4:
        raise SignalError(f"t and counts must be 1-D arrays of the same length (>= 4), got {t.shape} and {x.shape}.")
    m = t >= (t[0] if t_from is None else t_from)
    tt, xx = t[m], x[m]
    if tt.size < 4:
        raise SignalError(f"fewer than 4 samples after t_from = {t_from!r} s; record longer.")
    lo, hi = float(xx.min()), float(xx.max())
    swing = hi - lo
    amp = swing / 2.0
    mid = 0.5 * (lo + hi)
    hyst = max(swing / 4.0, 0.25)
    ups = []
    state = None
    for ti, xi in zip(tt, xx):
        if xi <= mid - hyst:
            state = "low"
        elif xi >= mid + hyst:
            if state == "low":
                ups.append(ti)
            state = "high"
    cycles = max(len(ups) - 1, 0)
    period = float(np.mean(np.diff(ups))) if len(ups) >= 2 else math.nan
    cycling = swing >= 2.0 and cycles >= 2
    return LimitCycle(bool(cycling), amp, amp * 360.0 / counts_per_rev, period, cycles)


def position_metrics(t, setpoint_counts, counts, *, band: float = 1.0, tail: float = 2.0,
                     sample_time: float | None = None) -> dict:
    """Settling, overshoot and errors of a position run (counts at the controller's samples).

    Parameters
    ----------
    t : array [s]
    setpoint_counts, counts : arrays
        The setpoint and the encoder count at each sample.
    band : float
        Settling band [counts] (default 1: the encoder's resolution, 1 degree on the EMG30).
    tail : float
        Window at the end for the limit-cycle check [s].

    Returns
    -------
    dict
        ``step`` [counts] (the target minus the count before the setpoint first moves; for a
        setpoint that is the target from the start, minus the first count), ``overshoot_counts``, ``overshoot``
        [% of the step], ``settling_time`` [s after the setpoint first moves; NaN if the count does not
        stay within ``band`` of the target until the end], ``final_error`` [counts] (target minus the
        last count), ``max_following_error`` [counts] (largest |setpoint - count| while the setpoint
        moves; for a step, 0 samples: NaN), ``cycling``, ``cycle_amplitude`` [counts],
        ``cycle_period`` [s].
    """
    t = np.asarray(t, dtype=float)
    r = np.asarray(setpoint_counts, dtype=float)
    c = np.asarray(counts, dtype=float)
    if not (t.shape == r.shape == c.shape) or t.ndim != 1 or t.size < 4:
        raise SignalError("t, setpoint_counts and counts must be 1-D arrays of one length (>= 4).")
    target = float(r[-1])
    moving = np.flatnonzero(np.abs(np.diff(r)) > 0)
    k0 = int(moving[0]) + 1 if moving.size else 0
    # a setpoint that starts at the target is a step at t[0] from where the shaft stands
    start = float(c[k0 - 1]) if k0 > 0 else float(c[0])
    step = target - start
    t_start = float(t[k0])
    k_end = int(moving[-1]) + 1 if moving.size else 0
    after = c[k0:]
    sgn = 1.0 if step >= 0 else -1.0
    over = max(0.0, float(np.max(sgn * (after - target)))) if after.size else 0.0
    outside = np.flatnonzero(np.abs(c[k0:] - target) > band)
    if outside.size == 0:
        settling = 0.0
    elif outside[-1] == c[k0:].size - 1:
        settling = math.nan
    else:
        settling = float(t[k0 + outside[-1] + 1] - t_start)
    follow = np.abs(r[k0:k_end] - c[k0:k_end])
    lc = limit_cycle(t, c, t_from=t[-1] - tail)
    return {
        "step": step,
        "overshoot_counts": over,
        "overshoot": 100.0 * over / abs(step) if step else math.nan,
        "settling_time": settling,
        "final_error": target - float(c[-1]),
        "max_following_error": float(follow.max()) if follow.size > 1 else math.nan,
        "cycling": lc.cycling,
        "cycle_amplitude": lc.amplitude_counts,
        "cycle_period": lc.period,
    }
