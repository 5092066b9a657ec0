"""The true motor: motor-side constants, a gearbox, and an ODE solved by ``solve_ivp`` with events.

Parameterisation (the motor's own datasheet quantities, converted to the output shaft here)::

    Kt = eta N kt        output torque constant [N m/A]  (gear efficiency eta, ratio N)
    Ke = N ke            output back-EMF constant [V s/rad]
    J  = N^2 J_rotor + J_load                           [kg m^2]

Equations (output shaft; the same physics as the paper's Eqs. 1-5, with the effects of
:mod:`tests.refsim.effects` where they physically act)::

    L di/dt  = v(t, i) - R(T) i - Ke(T) omega              (armature; di/dt = 0 at the current limit)
    J domega/dt = Kt(T) i - b omega - Tf(omega) sgn omega + tau_ext(t, theta) + tau_s(t, omega)
                                                           while sliding
    omega = 0                                              while stuck, until |Kt i + tau_ext| > Ts
    dtheta/dt = omega
    Cth dT/dt = R(T) i^2 - T / Rth                         (winding temperature rise, thermal_drift)

with ``tau_ext = -load + a sin(k theta + phi) + d(t)`` (``d`` a small random disturbance torque:
brush and gear-mesh torque noise), ``tau_s`` the smooth torques of
:func:`tests.refsim.effects.smooth_torque` (fan, clutched pump, eddy-current brake; zero at rest),
``Tf`` the sliding friction (``Tc``, or the Stribeck curve falling from ``Ts`` to ``Tc``), and
``v(t, i) = d (V_supply - R_s |i|)`` behind a source resistance ``R_s`` (supply_sag; else
``v = d V_supply``, duty ``d``). Sliding carries the friction of a fixed sign until an
event at ``omega = 0``; there the shaft sticks if the driving torque is within the breakaway
band, else it reverses. A stuck shaft leaves by an event when the driving torque crosses the
breakaway torque. The current limit is entered and left by events as well, so every
discontinuity of the right-hand side is located by the solver, not smeared over a step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from scipy.integrate import solve_ivp

from .effects import ALPHA_CU, ALPHA_FERRITE, TrueEffects, smooth_torque, stribeck_friction


@dataclass(frozen=True)
class Motor:
    """A brushed DC gear motor, parameterised by its own (motor-side) constants.

    Attributes
    ----------
    name : str
    v_supply : float   supply of the driver [V]
    R : float          armature resistance at 20 C [ohm]
    L : float          armature inductance [H]
    kt : float         motor-side torque constant [N m/A]
    ke : float         motor-side back-EMF constant [V s/rad] (equal to kt in SI for an ideal motor)
    j_rotor : float    rotor inertia [kg m^2] (motor side)
    N : float          gear ratio [motor turns per output turn]
    eta : float        gearbox efficiency [-]
    j_load : float     load inertia at the output shaft [kg m^2]
    b : float          viscous friction at the output shaft [N m s/rad]
    tc : float         Coulomb friction at the output shaft [N m]
    cpr : int          encoder counts per output-shaft turn (quadrature, all edges)
    i_noise : float    current-sense noise, standard deviation [A]
    adc_lsb : float    current-sense resolution [A]
    dist : float       RMS of the random disturbance torque [N m]
    """

    name: str
    v_supply: float
    R: float
    L: float
    kt: float
    ke: float
    j_rotor: float
    N: float
    eta: float
    j_load: float
    b: float
    tc: float
    cpr: int
    i_noise: float
    adc_lsb: float
    dist: float

    @property
    def Kt(self) -> float:
        """Output-shaft torque constant ``eta N kt`` [N m/A]."""
        return self.eta * self.N * self.kt

    @property
    def Ke(self) -> float:
        """Output-shaft back-EMF constant ``N ke`` [V s/rad]."""
        return self.N * self.ke

    @property
    def J(self) -> float:
        """Output-shaft inertia ``N^2 J_rotor + J_load`` [kg m^2]."""
        return self.N ** 2 * self.j_rotor + self.j_load

    @property
    def tau_mech(self) -> float:
        """Mechanical time constant ``J R / (R b + Kt Ke)`` [s] (L neglected)."""
        return self.J * self.R / (self.R * self.b + self.Kt * self.Ke)

    def steady_speed(self, v: float) -> float:
        """Steady output speed [rad/s] at voltage ``v`` [V], no effects (``v`` beyond the friction)."""
        s = math.copysign(1.0, v)
        return (self.Kt * v / self.R - s * self.tc) / (self.b + self.Kt * self.Ke / self.R)

    def output_shaft(self) -> dict:
        """The output-shaft values labkit's base model would have (for truth.json)."""
        return {"Ra": self.R, "La": self.L, "Kt": self.Kt, "Ke": self.Ke, "J": self.J, "B": self.b,
                "Tc": self.tc, "gear_ratio": self.N, "counts_per_rev": self.cpr,
                "tau_mech": self.tau_mech}


# Three motors unlike the EMG30 (12 V, 30:1, 360 counts). Values are typical of their class
# (catalogue figures of small metal gear motors, 24 V industrial gear motors and direct-drive
# servo motors), chosen here, not taken from labkit.
MOTORS = {
    # a small 6 V 100:1 metal gear motor, 12-count motor encoder (x4) -> 1200 counts/turn,
    # a light arm; lossy gearbox
    "gm6v100": Motor("gm6v100", v_supply=6.0, R=3.6, L=1.1e-3, kt=1.9e-3, ke=1.9e-3, j_rotor=9e-9,
                     N=100.0, eta=0.62, j_load=4.0e-4, b=1.5e-4, tc=0.012, cpr=1200,
                     i_noise=0.006, adc_lsb=0.0049, dist=0.0012),
    # a 24 V 15:1 gear motor driving a flywheel (big inertia), 500-line output encoder -> 2000
    "gm24v15": Motor("gm24v15", v_supply=24.0, R=3.2, L=2.4e-3, kt=0.052, ke=0.052, j_rotor=6e-5,
                     N=15.0, eta=0.85, j_load=0.06, b=4e-3, tc=0.25, cpr=2000,
                     i_noise=0.02, adc_lsb=0.0196, dist=0.025),
    # a direct-drive 12 V motor (no gearbox) with a 1000-line encoder -> 4000 counts/turn
    "dd12v": Motor("dd12v", v_supply=12.0, R=2.2, L=1.6e-3, kt=0.34, ke=0.34, j_rotor=2.5e-4,
                   N=1.0, eta=1.0, j_load=2.6e-3, b=3e-4, tc=0.08, cpr=4000,
                   i_noise=0.01, adc_lsb=0.0098, dist=0.008),
}


@dataclass
class Disturbance:
    """A smooth random disturbance torque ``d(t) = sum a_j sin(2 pi f_j t + phi_j)`` [N m]."""

    amp: np.ndarray
    freq: np.ndarray
    phase: np.ndarray

    @classmethod
    def draw(cls, rms: float, rng: np.random.Generator, n: int = 6, fmin: float = 0.5, fmax: float = 15.0):
        """``n`` components, log-uniform frequencies in [fmin, fmax] Hz, total RMS ``rms`` [N m]."""
        f = np.exp(rng.uniform(math.log(fmin), math.log(fmax), n))
        a = rng.uniform(0.5, 1.0, n)
        a *= rms * math.sqrt(2.0) / math.sqrt(float(np.sum(a ** 2)))
        return cls(a, f, rng.uniform(0, 2 * math.pi, n))

    @classmethod
    def zero(cls):
        return cls(np.zeros(0), np.zeros(0), np.zeros(0))

    def __call__(self, t: float) -> float:
        if self.amp.size == 0:
            return 0.0
        return float(np.dot(self.amp, np.sin(2 * math.pi * self.freq * t + self.phase)))


def driver_voltage(u: np.ndarray, motor: Motor, eff: TrueEffects) -> np.ndarray:
    """Voltage the bridge applies for the command ``u`` [V]: dead band, headroom, supply."""
    v = np.asarray(u, dtype=float).copy()
    if eff.deadzone is not None:
        v = np.sign(v) * np.maximum(np.abs(v) - eff.deadzone, 0.0)
    vmax = motor.v_supply if eff.vmax is None else min(eff.vmax, motor.v_supply)
    return np.clip(v, -vmax, vmax)


@dataclass
class Trajectory:
    """True states at the sample times (what the sensors then read)."""

    t: np.ndarray       # [s]
    i: np.ndarray       # [A]
    omega: np.ndarray   # [rad/s]
    theta: np.ndarray   # [rad]
    temp: np.ndarray    # winding temperature rise [K]
    events: int         # number of mode switches (stick, slip, limit)


def simulate(motor: Motor, eff: TrueEffects, t_cmd: np.ndarray, u_cmd: np.ndarray, t_samples: np.ndarray,
             dist: Disturbance | None = None, rtol: float = 1e-7, max_step: float = 0.01,
             method: str = "LSODA", t_start: float = 0.0, state: tuple | None = None) -> Trajectory:
    """Integrate the true motor for a zero-order-hold command.

    Parameters
    ----------
    motor, eff : the motor and its effects.
    t_cmd, u_cmd : command ``u_cmd[k]`` [V] held on ``[t_cmd[k], t_cmd[k+1])`` [s]
        (the last value to the end); 0 V before ``t_cmd[0]``.
    t_samples : times at which the true state is returned [s].
    dist : disturbance torque (default none).
    rtol, max_step : solver tolerance and largest step [s] (events are found by sign changes
        between steps; 10 ms is well below the 67 ms period of the fastest disturbance).
    method : ``solve_ivp`` method. LSODA (stiff/non-stiff switching, fast); a piece on which it
        returns a non-finite state (it does, rarely, while a stuck shaft's current decays to
        zero) is redone with Radau.
    t_start, state : go on from ``t_start`` [s] in ``state``, the ``final_state`` of the trajectory
        that ended there (a closed loop, :mod:`tests.refsim.closedloop`, steps one sample at a time);
        default: at rest at 0 s.

    The returned trajectory's ``final_state`` is ``(y, sliding direction, current-limit side)`` at the end.
    """
    dist = dist or Disturbance.zero()
    t_samples = np.asarray(t_samples, dtype=float)
    t_end = float(t_samples[-1])
    v_cmd = driver_voltage(u_cmd, motor, eff)
    # breakpoints of the applied voltage: the command's, shifted by the transport delay
    tb = np.asarray(t_cmd, dtype=float) + eff.delay
    keep = np.r_[True, np.diff(v_cmd) != 0]
    tb, vb = tb[keep], v_cmd[keep]
    inner = [float(x) for x in tb if t_start < x < t_end]
    if eff.clutch_b:            # the clutch engages and releases at piece boundaries
        inner = sorted(set(inner) | {x for x in (eff.clutch_on, eff.clutch_off) if t_start < x < t_end})
    seg_t = [t_start] + inner + [t_end]

    def v_at(x):
        j = int(np.searchsorted(tb, x, side="right")) - 1
        return 0.0 if j < 0 else float(vb[j])

    seg_v = [v_at(x) for x in seg_t[:-1]]

    Kt, Ke, J, R, L, b = motor.Kt, motor.Ke, motor.J, motor.R, motor.L, motor.b
    tc_pos = motor.tc if eff.tc_pos is None else eff.tc_pos
    tc_neg = motor.tc if eff.tc_neg is None else eff.tc_neg
    brk_pos = tc_pos if eff.ts is None else max(eff.ts, tc_pos)
    brk_neg = tc_neg if eff.ts is None else max(eff.ts, tc_neg)
    # breakaway is "torque beyond the band by more than eps_t": a torque sitting exactly on the
    # band (e.g. 0 with no friction) must not trigger an event at every step
    eps_t = 1e-12 + 1e-9 * max(brk_pos, brk_neg)
    imax = eff.imax
    thermal = eff.rth is not None and eff.rth > 0
    rth, cth = (eff.rth, eff.cth) if thermal else (1.0, 1.0)
    load, ra, rk, rph = eff.load, eff.ripple_amp, eff.ripple_order, eff.ripple_phase
    ws = eff.stribeck_ws
    smooth = bool(eff.drag_c or eff.clutch_b or eff.eddy_tpk)
    rs, vsup = eff.sag_rs, motor.v_supply
    if rs is not None and imax is not None:
        raise ValueError("supply_sag with current_limit is not modelled (the limit's voltage would sag too)")

    def tau_ext(t, th):
        return -load + ra * math.sin(rk * th + rph) + dist(t)

    def consts(T):
        return R * (1 + ALPHA_CU * T), 1 + ALPHA_FERRITE * T

    def drive_torque(t, y):
        _, kf = consts(y[3])
        return Kt * kf * y[0] + tau_ext(t, y[2])

    y = np.zeros(4)
    s, c = 0, 0          # s: sliding direction (0 stuck); c: current-limit side (0 free)
    if state is not None:
        y, s, c = np.array(state[0], dtype=float), int(state[1]), int(state[2])
    pieces = []          # (t0, t1, dense solution or constant state)
    n_events = 0
    atol = np.array([1e-7, 1e-7, 1e-9, 1e-6])
    for k in range(len(seg_t) - 1):
        ta, tz, v = seg_t[k], seg_t[k + 1], seg_v[k]
        clutch = bool(eff.clutch_b) and eff.clutch_on <= ta < eff.clutch_off
        t = ta
        stall = 0
        while t < tz - 1e-13:
            # make the mode consistent with the state at the start of a piece. A drive torque that sits
            # on the breakaway threshold just as the shaft stops (a decaying current crossing it at that
            # instant) can restart and stop the shaft in pieces of no length: after three such pieces
            # the shaft restarts only beyond the threshold by eps_t, as the breakaway event does, and
            # stops just past zero speed (w_eps below); runs that never chatter are unchanged
            Rt, kf = consts(y[3])
            m_eps = eps_t if stall >= 3 else 0.0
            if s == 0:
                td = drive_torque(t, y)
                if td > brk_pos + m_eps:
                    s = 1
                elif td < -brk_neg - m_eps:
                    s = -1
            if c != 0 and c * (v - Rt * y[0] - Ke * kf * y[1]) < 0:
                c = 0

            def rhs(tt, yy, s=s, c=c, v=v, clutch=clutch):
                i, w, th, T = yy
                Rt, kf = consts(T)
                vv = v if rs is None else v * (1.0 - rs * abs(i) / vsup)
                di = 0.0 if c else (vv - Rt * i - Ke * kf * w) / L
                if s:
                    fr = (stribeck_friction(tc_pos, brk_pos, ws, w) if s > 0 else
                          stribeck_friction(tc_neg, brk_neg, ws, w))
                    tq = smooth_torque(eff, tt, w, clutch) if smooth else 0.0
                    dw = (Kt * kf * i + tau_ext(tt, th) + tq - b * w - fr * s) / J
                    dth = w
                else:
                    dw = dth = 0.0
                dT = (Rt * i * i - T / rth) / cth if thermal else 0.0
                return [di, dw, dth, dT]

            evs, kinds = [], []
            if s:
                # after chatter, a stop is a speed just past zero (w_eps): a shaft restarted by a drive
                # torque that falls below the friction at once moves by a hair and then stops, instead
                # of stopping again at the instant it started
                w_eps = 1e-9 if stall >= 3 else 0.0

                def stop(tt, yy, s=s, w_eps=w_eps):
                    return yy[1] + s * w_eps
                stop.terminal, stop.direction = True, -s
                evs.append(stop)
                kinds.append("stop")
            else:
                def brk_p(tt, yy):
                    return drive_torque(tt, yy) - brk_pos - eps_t
                brk_p.terminal, brk_p.direction = True, 1

                def brk_n(tt, yy):
                    return drive_torque(tt, yy) + brk_neg + eps_t
                brk_n.terminal, brk_n.direction = True, -1
                evs += [brk_p, brk_n]
                kinds += ["break+", "break-"]
            if imax is not None:
                if c == 0:
                    def lim_p(tt, yy):
                        return yy[0] - imax
                    lim_p.terminal, lim_p.direction = True, 1

                    def lim_n(tt, yy):
                        return yy[0] + imax
                    lim_n.terminal, lim_n.direction = True, -1
                    evs += [lim_p, lim_n]
                    kinds += ["lim+", "lim-"]
                else:
                    def lim_off(tt, yy, c=c, v=v):
                        Rt, kf = consts(yy[3])
                        return c * (v - Rt * yy[0] - Ke * kf * yy[1])
                    lim_off.terminal, lim_off.direction = True, -1
                    evs.append(lim_off)
                    kinds.append("free")
            sol = solve_piece(rhs, (t, tz), y, evs, rtol, atol, max_step, method)
            if sol.status < 0:
                raise RuntimeError(f"reference integration failed at t={t}: {sol.message}")
            t_new = float(sol.t[-1])
            pieces.append((t, t_new, sol.sol))
            y = sol.y[:, -1].copy()
            if sol.status == 1:
                hit = [j for j, te in enumerate(sol.t_events) if te.size]
                j = hit[0]
                kind = kinds[j]
                y = sol.y_events[j][0].copy()
                t_new = float(sol.t_events[j][0])
                n_events += 1
                if kind == "stop":
                    y[1] = 0.0
                    td = drive_torque(t_new, y)
                    s = 1 if td > brk_pos + m_eps else (-1 if td < -brk_neg - m_eps else 0)
                elif kind == "break+":
                    s = 1
                elif kind == "break-":
                    s = -1
                elif kind == "lim+":
                    c, y[0] = 1, imax
                elif kind == "lim-":
                    c, y[0] = -1, -imax
                elif kind == "free":
                    c = 0
                stall = stall + 1 if t_new - t < 1e-10 else 0
                if stall > 50:
                    raise RuntimeError(f"reference integration stalls at t={t_new} (mode chatter)")
            t = t_new

    # sample the pieces
    out = np.zeros((4, t_samples.size))
    starts = np.array([p[0] for p in pieces])
    idx = np.clip(np.searchsorted(starts, t_samples, side="right") - 1, 0, len(pieces) - 1)
    for j in np.unique(idx):
        m = idx == j
        t0, t1, f = pieces[j]
        out[:, m] = f(np.clip(t_samples[m], t0, t1))
    traj = Trajectory(t_samples, out[0], out[1], out[2], out[3], n_events)
    traj.final_state = (y.copy(), s, c)
    return traj


def solve_piece(rhs, span, y, events, rtol, atol, max_step, method="LSODA"):
    """``solve_ivp`` on one piece with dense output and events; a piece on which ``method`` returns a
    non-finite state (LSODA does, rarely, while a stuck shaft's current decays to zero) or whose event
    root cannot be bracketed (``ValueError`` from scipy's event search: the dense interpolant and the
    step's end disagree in sign by a rounding) or fails is redone with Radau, then with a tenth of the
    step. A run that passes at once is unchanged by the fallbacks (the corpus files stay the same)."""
    def run(m, step):
        return solve_ivp(rhs, span, y, method=m, events=events, dense_output=True, rtol=rtol, atol=atol,
                         max_step=step)

    def finite(sol):
        return np.isfinite(sol.y).all() and all(np.isfinite(ye).all() for ye in sol.y_events)

    sol, why = None, ""
    for m, step in ((method, max_step), ("Radau", max_step), ("Radau", max_step / 10)):
        try:
            sol = run(m, step)
        except ValueError as exc:
            why = str(exc)
            continue
        if sol.status >= 0 and finite(sol):
            return sol
    if sol is None:
        raise RuntimeError(f"reference integration failed on [{span[0]}, {span[1]}] s: {why}")
    return sol


def with_thermal(eff: TrueEffects, mean_power: float, target: float) -> TrueEffects:
    """Size thermal_drift: ``Rth`` so that ``mean_power`` [W] warms the winding by ``target`` [K];
    ``Cth = tau_th / Rth`` with the time constant ``tau_th`` [s] stored in ``eff.cth`` by
    :func:`tests.refsim.effects.draw_effects`."""
    rth = target / max(mean_power, 1e-6)
    return replace(eff, rth=float(rth), cth=float(eff.cth / rth))
