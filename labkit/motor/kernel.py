"""The per-step integrator of the motor model (compiled with numba when available).

The base physics is the paper's Eqs. (1)-(5)::

    U_a = e + R_a i_a + L_a di_a/dt        (1)
    T_L = T_d - T_c - B omega              (2)
    T_d = K_s i_a                          (3)
    e   = K_s omega                        (4)
    T_L = J domega/dt                      (5)

With the state x = [i_a, omega] the linear part is ``dx/dt = A x + b_v U + b_t T``
with ``A = [[-R/L, -Ks/L], [Ks/J, -B/J]]``, ``b_v = [1/L, 0]``, ``b_t = [0, 1/J]``,
where ``T`` collects the torques that are not linear in the state (Coulomb
friction, external torques). Over one internal step ``h`` the voltage and ``T``
are held, so the step is exact: ``x+ = Phi x + g_v U + g_t T`` with
``Phi = e^(A h)`` and ``[g_v g_t] = A^-1 (Phi - I) [b_v b_t]`` (closed form for
2x2, no matrix library needed inside the loop).

Coulomb friction (Eq. 2) truly sticks: while the shaft is still and the driving
torque ``|K_s i + T_ext|`` does not exceed the breakaway torque, omega stays
exactly 0 and only the current evolves. When a step would carry omega through
zero, the shaft stops there and the stick test decides the next step. No
``sign(omega)`` chatter.

The hook points used by :mod:`labkit.motor.effects` are, in order of the signal path:
drive (delay, deadzone, driver saturation, supply clamp), electrical (current
limit, thermal resistance rise), mechanical (direction-dependent friction,
breakaway torque, constant and angle-dependent external torque) and the
shaft (backlash: a dead angle between the motor side and the load, below). With
their neutral values the kernel is exactly the paper's model.

Backlash (``GAP > 0``)
----------------------
The inertia ``J`` is split at the gearbox: the motor side (rotor and gears, where
the EMG30's encoder sits: the angle the kernel reports) has ``J_m = (1 - s) J``, the
load beyond the dead angle ``J_l = s J`` (``s = LOAD_SHARE``). All friction and the
external torques act on the motor side; the load turns freely on its bearing. With
``delta = theta_motor - theta_load`` in ``[-g/2, g/2]``:

* inside the gap (no contact) the motor side moves by Eqs. (1)-(5) with ``J_m`` and
  the load keeps its speed;
* when ``delta`` reaches ``+/- g/2`` (found inside the step by interpolating
  ``delta`` linearly) the two meet in an inelastic impact that conserves angular
  momentum, ``omega' = (J_m omega + J_l omega_l) / J``, and from then on they turn
  together with ``J`` (Eqs. 1-5 as without backlash);
* the contact holds while the motor side pushes the load: at ``delta = +g/2`` while
  the common acceleration is ``>= 0``, at ``-g/2`` while it is ``<= 0`` (the load is
  pushed, never pulled); otherwise the motor side leaves the load and the step is
  taken with ``J_m`` alone.

A run from rest starts with the load in the middle of the gap; the state keeps the
load's speed, its place in the gap (as a fraction of ``g/2``) and the contact side.

The other gear-motor hooks
--------------------------
* Quadratic drag ``T = -c omega |omega|`` (a fan, a propeller) is held over a step as the
  other external torques are, at the step's starting speed, as the exact solution of the
  drag alone over the step (``dw/dt = -(c/J) w|w|`` gives ``w / (1 + (c/J)|w| h)``): the held
  torque is ``-c w|w| / (1 + c |w| h / J)``, which differs from ``-c w|w|`` by the relative
  ``c |w| h / J`` (3e-4 for a fan on the lab's load) and never reverses the speed, however
  coarse the step.
* Supply sag: with duty ``d = u / V_s`` the bridge applies ``d (V_s - R_s i_s)`` with
  ``i_s = sgn(d) i``: in Eq. (1) a resistance ``|d| R_s`` in series with the winding, so the
  step stays exact (re-discretised when the duty moves the resistance by 1e-5 of ``R_a``).
* Gear efficiency ``eta``: the gearbox passes ``eta`` of the motor's torque, ``T_d = eta K_s i``,
  while the back-EMF stays ``K_s omega``. Eq. (5) divided by ``eta`` is the paper's model with
  ``J, B, T_c`` and every external torque divided by ``eta``: the kernel steps exactly that.
* User effects: :func:`run_hooked` takes two compiled functions (numba ``cfunc`` of
  :data:`HOOK_SIGNATURE`): a torque added to the external torque (held over the step, like
  the others) and the voltage that reaches the winding from the driver's output (held over
  the step, like the command). Each sees the state at the step's start ``(omega, theta, i,
  u, t)`` and its parameters from the coefficient vector.
"""

from __future__ import annotations

import math

import numpy as np

try:  # numba: see pyproject.toml for why it is a dependency
    from numba import njit
except ImportError:  # pragma: no cover - exercised only without numba
    def njit(*args, **kwargs):
        if args and callable(args[0]):
            return args[0]
        return lambda f: f

# Indices into the coefficient vector (see labkit.motor.model.PlantCoefficients).
# Each direction-dependent coefficient has its reverse value right after the forward one
# (``B_NEG = B_POS + 1``, ...): ``coef[B_POS + side]`` with ``side`` 0 forwards, 1 backwards.
R, L, KS, J, B_POS, B_NEG, TC_POS, TC_NEG, TBRK_POS, TBRK_NEG = range(10)
V_SUPPLY, V_MAX, DEADZONE, DELAY_STEPS, I_MAX = range(10, 15)
T_EXT, RIPPLE_AMP, RIPPLE_N, RIPPLE_PHASE, THERMAL_GAIN, THERMAL_TAU = range(15, 21)
# Fraction of one internal step added to DELAY_STEPS (0 <= DELAY_FRAC < 1): the applied
# command is then interpolated between the two buffered commands around the delay.
DELAY_FRAC = 21
# Relative fall of K_s per relative rise of the winding resistance (the magnets weaken as they warm).
THERMAL_KS = 22
# Backlash: the dead angle g between the motor side and the load [rad] (0: none), and the share s of
# the inertia J beyond it (the load's) [1].
GAP, LOAD_SHARE = 23, 24
# Quadratic drag (fan, propeller): T = -c omega |omega|, c [N m s^2/rad^2].
DRAG = 25
# Supply sag: the source resistance R_s behind the bridge [ohm] and the supply voltage V_s the duty
# d = u / V_s refers to [V]: u_eff = d (V_s - R_s i_s), i_s = sgn(d) i the current drawn from the source.
SAG_R, SAG_V = 26, 27
# Gear efficiency eta [1]: the torque constant is eta K_s, the back-EMF constant K_s (Kt = eta Ke).
ETA = 28
# User effects (labkit.motor.effects.user): the parameters passed to the torque hook and to the
# voltage hook (N_HOOK_PARAMS slots each, unused ones 0).
N_HOOK_PARAMS = 8
TORQUE_PARAMS = 29
VOLTAGE_PARAMS = TORQUE_PARAMS + N_HOOK_PARAMS
N_COEF = VOLTAGE_PARAMS + N_HOOK_PARAMS

# Indices into the state vector. Backlash: the load's speed [rad/s], its place in the gap
# delta / (g/2) in [-1, 1] (0: the middle) and the contact (+1: the motor side pushes the load
# forwards at delta = +g/2, -1: backwards at -g/2, 0: none).
S_I, S_OMEGA, S_THETA, S_STUCK, S_RTH, S_BUFIDX = range(6)
S_LOAD_OMEGA, S_GAP, S_CONTACT = range(6, 9)
# The time [s] at the start of the next step (the user hooks see it).
S_TIME = 9
N_STATE = 10


def _hook_signature():
    from numba import types

    f8 = types.float64
    return f8(*([f8] * (5 + N_HOOK_PARAMS)))


try:
    #: The signature of a hook: ``(omega, theta, i, u, t, p0, ..., p7) -> float`` (all float64).
    HOOK_SIGNATURE = _hook_signature()
except ImportError:  # pragma: no cover - exercised only without numba
    HOOK_SIGNATURE = None


def advance(coef, hooks, state, buf, v_cmd, h, out_v, out_i, out_w, out_th) -> None:
    """:func:`run`, or :func:`run_hooked` with ``hooks = (torque_hook, voltage_hook)`` when not ``None``
    (:meth:`labkit.motor.model.PlantCoefficients.hooks`)."""
    if hooks is None:
        run(coef, state, buf, v_cmd, h, out_v, out_i, out_w, out_th)
    else:
        run_hooked(coef, state, buf, v_cmd, h, out_v, out_i, out_w, out_th, hooks[0], hooks[1])


def delay_buffer(coef) -> np.ndarray:
    """A zeroed command buffer long enough for the delay in ``coef`` (whole and fractional steps)."""
    return np.zeros(int(coef[DELAY_STEPS]) + 1)


@njit(cache=True)
def discretize(Ra, La, Ks, J, B, h, out):
    """Exact zero-order-hold discretisation of Eqs. (1)-(5) over ``h`` [s].

    Writes ``[phi11, phi12, phi21, phi22, gv1, gv2, gt1, gt2, e_i]`` into ``out``,
    where ``e_i = exp(-Ra h / La)`` is the current's decay while the shaft sticks.
    """
    a = -Ra / La
    b = -Ks / La
    c = Ks / J
    d = -B / J
    m = 0.5 * (a + d)
    p = a - m  # = (a - d) / 2
    disc = p * p + b * c  # eigenvalues are m +/- sqrt(disc)
    # e^(A h) = e^(m h) [C I + S (A - m I)], with (A - m I)^2 = disc I
    if disc > 1e-9 * (m * m):
        s = math.sqrt(disc)
        e1 = math.exp((m + s) * h)
        e2 = math.exp((m - s) * h)
        C = 0.5 * (e1 + e2)
        S = 0.5 * (e1 - e2) / s
    elif disc < -1e-9 * (m * m):
        w = math.sqrt(-disc)
        em = math.exp(m * h)
        C = em * math.cos(w * h)
        S = em * math.sin(w * h) / w
    else:
        em = math.exp(m * h)
        C = em * (1.0 + disc * h * h / 2.0)
        S = em * h * (1.0 + disc * h * h / 6.0)
    phi11 = C + S * (a - m)
    phi12 = S * b
    phi21 = S * c
    phi22 = C + S * (d - m)
    det = a * d - b * c
    # M = A^-1 (Phi - I);  A^-1 = [[d, -b], [-c, a]] / det
    q11 = phi11 - 1.0
    q12 = phi12
    q21 = phi21
    q22 = phi22 - 1.0
    m11 = (d * q11 - b * q21) / det
    m12 = (d * q12 - b * q22) / det
    m21 = (-c * q11 + a * q21) / det
    m22 = (-c * q12 + a * q22) / det
    out[0] = phi11
    out[1] = phi12
    out[2] = phi21
    out[3] = phi22
    out[4] = m11 / La
    out[5] = m21 / La
    out[6] = m12 / J
    out[7] = m22 / J
    out[8] = math.exp(-Ra * h / La)


@njit(cache=True)
def _from_rest(i, v, tx, hs, Rcur, La, Ks, Jm, coef, dtmp):
    """The shaft is at rest at the start of a sub-step of ``hs`` [s].

    While ``|K_s i + T_ext|`` stays within the breakaway torque the shaft sticks
    (omega = 0) and only the current moves, exactly:
    ``i -> i_inf + (i - i_inf) e^(-R hs / L)`` with ``i_inf = U / R`` (Eq. 1 with e = 0).
    If the drive torque reaches the breakaway torque inside the sub-step, the
    time it does so is solved for and the shaft moves for the rest of it.
    Returns ``(i, omega, dtheta, stuck)``.
    """
    i_inf = v / Rcur
    # expm1: with no time left (hs = 0) i_end is exactly i, and the shaft stays at rest (below)
    i_end = i + (i - i_inf) * math.expm1(-Rcur * hs / La)
    drive = Ks * i_end + tx
    if -coef[TBRK_NEG] <= drive <= coef[TBRK_POS]:
        return i_end, 0.0, 0.0, True
    sgn = math.copysign(1.0, drive)  # drive != 0: it is outside the breakaway band
    side = int(drive < 0.0)
    thr = coef[TBRK_POS + side]
    tau = 0.0
    if sgn * (Ks * i + tx) < thr:  # (so i != i_inf: with i = i_inf, i_end = i would not break away)
        ratio = ((sgn * thr - tx) / Ks - i_inf) / (i - i_inf)
        if 0.0 < ratio < 1.0:  # always, but for rounding: the threshold current lies between i and i_end
            tau = min(hs, -La / Rcur * math.log(ratio))
        i = (sgn * thr - tx) / Ks
    hm = hs - tau
    if hm <= 0.0:
        return i, 0.0, 0.0, True
    discretize(Rcur, La, Ks, Jm, coef[B_POS + side], hm, dtmp)
    T = tx - sgn * coef[TC_POS + side]
    i_new = dtmp[0] * i + dtmp[4] * v + dtmp[6] * T
    w_new = dtmp[2] * i + dtmp[5] * v + dtmp[7] * T
    if w_new * sgn <= 0.0:
        return i_end, 0.0, 0.0, True  # rounding only: past the breakaway the net torque drives omega
    return i_new, w_new, 0.5 * w_new * hm, False


@njit(cache=True)
def _advance(i, w, stuck, v, tx, hh, Rcur, La, Ks, Jk, coef, dpos, dneg, dtmp, imax):
    """One (sub-)step of ``hh`` [s] of Eqs. (1)-(5) with inertia ``Jk`` [kg m^2], the voltage ``v`` [V]
    and the torque ``tx`` [N m] held, from ``(i, omega, stuck)``.

    ``dpos``/``dneg`` hold :func:`discretize` of this ``Jk`` and ``hh`` for the forward and reverse
    viscous friction. Coulomb friction sticks (:func:`_from_rest`), a stop inside the step is found
    and the stick test decides the rest of it, and the driver current limit holds the torque at
    ``K_s i_max`` (exact for a held current). Returns ``(i, omega, dtheta, stuck)``; the current is
    clamped to the limit by the caller.
    """
    if stuck:
        i, w, dth, stuck = _from_rest(i, v, tx, hh, Rcur, La, Ks, Jk, coef, dtmp)
        if not stuck and abs(i) > imax:
            # breaking away while the driver limits the current: move under K_s i_lim
            ilim = math.copysign(imax, i)   # |i| > i_max: i != 0
            sgn = math.copysign(1.0, w)     # the shaft broke away: w != 0
            side = int(w < 0.0)
            bb = coef[B_POS + side]
            F = Ks * ilim + tx - sgn * coef[TC_POS + side]
            if F * sgn > 0.0:
                w = -F / bb * math.expm1(-bb * hh / Jk) if bb > 0.0 else hh * F / Jk
                dth = 0.5 * w * hh
            else:
                w = 0.0
                dth = 0.0
                stuck = True
            i = ilim
        return i, w, dth, stuck
    sgn = math.copysign(1.0, w)  # w != 0 while the shaft moves
    side = int(w < 0.0)
    d = dneg if side else dpos
    T = tx - sgn * coef[TC_POS + side]
    i_new = d[0] * i + d[1] * w + d[4] * v + d[6] * T
    w_new = d[2] * i + d[3] * w + d[5] * v + d[7] * T
    if abs(i_new) > imax:
        # the driver regulates the current at its limit: for this step the torque is
        # K_s i_lim and only Eq. (5) with friction moves omega (exact for held current)
        ilim = math.copysign(imax, i_new)  # |i_new| > i_max: i_new != 0
        bb = coef[B_POS + side]
        hl = hh
        dth = 0.0
        if abs(i) < imax:
            # the current reaches the limit part-way (about linearly): move freely until then
            # 0 < f < 1, since |i| < i_max < |i_new|
            f = (imax - abs(i)) / (abs(i_new) - abs(i))
            discretize(Rcur, La, Ks, Jk, bb, f * hh, dtmp)
            w1 = dtmp[2] * i + dtmp[3] * w + dtmp[5] * v + dtmp[7] * T
            if w1 * sgn > 0.0:
                dth += 0.5 * (w + w1) * f * hh
                w = w1
                hl = (1.0 - f) * hh
        F = Ks * ilim + T
        if bb > 0.0:
            winf = F / bb
            w_new = winf + (w - winf) * math.exp(-bb * hl / Jk)
        else:
            w_new = w + hl * F / Jk
        if w_new * sgn <= 0.0:
            # w != 0 while the shaft moves and w_new is 0 or of the other sign: w - w_new != 0
            dth += 0.5 * w * hl * (w / (w - w_new))
            return ilim, 0.0, dth, True
        return ilim, w_new, dth + 0.5 * (w + w_new) * hl, False
    if w_new * sgn <= 0.0:
        # omega reaches zero inside the step, at about tau: stop there, then
        # stick or break away (possibly the other way) for the rest of the step
        tau = hh * w / (w - w_new)
        discretize(Rcur, La, Ks, Jk, coef[B_POS + side], tau, dtmp)
        i_c = dtmp[0] * i + dtmp[1] * w + dtmp[4] * v + dtmp[6] * T
        dth = 0.5 * w * tau
        i, w, dth2, stuck = _from_rest(i_c, v, tx, hh - tau, Rcur, La, Ks, Jk, coef, dtmp)
        return i, w, dth + dth2, stuck
    return i_new, w_new, 0.5 * (w + w_new) * hh, False


@njit(cache=True)
def _discretize_pair(Rcur, La, Ks, Jk, coef, hh, dpos, dneg):
    """:func:`discretize` for the forward and the reverse viscous friction."""
    discretize(Rcur, La, Ks, Jk, coef[B_POS], hh, dpos)
    discretize(Rcur, La, Ks, Jk, coef[B_NEG], hh, dneg)


def run_hooked(coef, state, buf, v_cmd, h, out_v, out_i, out_w, out_th, torque_hook, voltage_hook):
    """:func:`run` with the compiled hooks of user effects (either may be ``None``: no effect of that kind)."""
    run(coef, state, buf, v_cmd, h, out_v, out_i, out_w, out_th, torque_hook, voltage_hook)


@njit(cache=True)
def _scaled_by_efficiency(coef):
    """A copy of ``coef`` with ``J``, ``B`` and the friction torques divided by the gear efficiency (the
    kernel then divides every external torque too): Eq. (5) with ``T_d = eta K_s i``, divided by ``eta``."""
    c = coef.copy()
    inv = 1.0 / coef[ETA]
    for j in (J, B_POS, B_NEG, TC_POS, TC_NEG, TBRK_POS, TBRK_NEG):
        c[j] = coef[j] * inv
    return c


@njit(cache=True)
def run(coef, state, buf, v_cmd, h, out_v, out_i, out_w, out_th, torque_hook=None, voltage_hook=None):
    """Advance the plant ``len(v_cmd)`` internal steps of ``h`` [s].

    ``v_cmd[k]`` is the commanded voltage [V] held over step k. ``state`` and the
    delay buffer ``buf`` are updated in place, so consecutive calls continue one
    trajectory. ``out_*[k]`` receive the applied voltage [V] at the start of step k and the
    current [A], speed [rad/s] and angle [rad] at its end (with backlash: of the motor
    side, where the encoder is). ``torque_hook``/``voltage_hook``: compiled user effects
    (:func:`run_hooked`); ``None`` compiles their calls out.
    """
    n = v_cmd.shape[0]
    inv_eta = 1.0 / coef[ETA]
    if inv_eta != 1.0:
        coef = _scaled_by_efficiency(coef)
    Ra0 = coef[R]
    La = coef[L]
    Ks = coef[KS]
    Jm = coef[J]
    drag = coef[DRAG]
    rs = coef[SAG_R]
    vs = coef[SAG_V]
    tp = coef[TORQUE_PARAMS:TORQUE_PARAMS + N_HOOK_PARAMS]
    vp = coef[VOLTAGE_PARAMS:VOLTAGE_PARAMS + N_HOOK_PARAMS]
    t0 = state[S_TIME]
    vlim = min(coef[V_MAX], coef[V_SUPPLY])  # driver saturation and supply clamp: the lower one acts
    dz = coef[DEADZONE]
    nd = int(coef[DELAY_STEPS])
    fr = coef[DELAY_FRAC]
    if fr > 0.0 and buf.shape[0] < nd + 1:
        fr = 0.0  # buffer too short for the fractional part: whole steps only
    nb = nd + 1
    imax = coef[I_MAX]
    text = coef[T_EXT]
    ramp = coef[RIPPLE_AMP]
    rn = coef[RIPPLE_N]
    rph = coef[RIPPLE_PHASE]
    gth = coef[THERMAL_GAIN]
    tth = coef[THERMAL_TAU]
    kth = coef[THERMAL_KS]
    gap = coef[GAP]
    hg = 0.5 * gap                       # half the dead angle [rad]
    Jf = (1.0 - coef[LOAD_SHARE]) * Jm   # backlash: the motor side's own inertia
    Jl = Jm - Jf                         # and the load's
    Ks0 = Ks
    Ks = Ks0 * (1.0 - kth * state[S_RTH])
    dpos = np.empty(9)
    dneg = np.empty(9)
    dtmp = np.empty(9)
    fpos = np.empty(9)   # backlash: the motor side alone, a whole step
    fneg = np.empty(9)
    spos = np.empty(9)   # backlash: a part of a step (up to an impact, and after it)
    sneg = np.empty(9)
    Rcur = Ra0 * (1.0 + state[S_RTH])
    _discretize_pair(Rcur, La, Ks, Jm, coef, h, dpos, dneg)
    if gap > 0.0:
        _discretize_pair(Rcur, La, Ks, Jf, coef, h, fpos, fneg)
    i = state[S_I]
    w = state[S_OMEGA]
    th = state[S_THETA]
    stuck = state[S_STUCK] > 0.5
    rth = state[S_RTH]
    bi = int(state[S_BUFIDX])
    wl = state[S_LOAD_OMEGA]
    delta = state[S_GAP] * hg
    contact = state[S_CONTACT]
    for k in range(n):
        tk = t0 + k * h
        # --- drive stage: delay, deadzone, driver saturation, supply clamp ---
        v = v_cmd[k]
        if fr > 0.0:
            # ring of nd+1 commands; buf[bi] is the oldest, v[k-nd-1]
            vold = buf[bi]
            if nd > 0:
                vnew = buf[bi + 1] if bi + 1 < nb else buf[0]
            else:
                vnew = v
            buf[bi] = v
            bi += 1
            if bi >= nb:
                bi = 0
            v = (1.0 - fr) * vnew + fr * vold
        elif nd > 0:
            vd = buf[bi]
            buf[bi] = v
            bi += 1
            if bi >= nd:
                bi = 0
            v = vd
        v = math.copysign(max(abs(v) - dz, 0.0), v)  # deadzone: |v| loses dz (0 inside it)
        v = min(max(v, -vlim), vlim)
        if voltage_hook is not None:
            v = voltage_hook(w, th, i, v, tk, vp[0], vp[1], vp[2], vp[3], vp[4], vp[5], vp[6], vp[7])
        # --- thermal: winding resistance rises with i^2 (first order), K_s falls with it ---
        # --- supply sag: the source resistance seen through the bridge, |d| R_s in series ---
        if gth > 0.0 or rs > 0.0:
            if gth > 0.0:
                rth += h / tth * (gth * i * i - rth)
            Rnew = Ra0 * (1.0 + rth)
            if rs > 0.0:
                Rnew += rs * abs(v) / vs
            if abs(Rnew - Rcur) > 1e-5 * Ra0:  # re-discretise when R moved by 0.001 %
                Rcur = Rnew
                Ks = Ks0 * (1.0 - kth * rth)
                _discretize_pair(Rcur, La, Ks, Jm, coef, h, dpos, dneg)
                if gap > 0.0:
                    _discretize_pair(Rcur, La, Ks, Jf, coef, h, fpos, fneg)
        # --- external torque on the shaft (constant + angle ripple) [N m] ---
        tx = text
        if ramp != 0.0:
            tx += ramp * math.sin(rn * th + rph)
        if drag != 0.0:
            # quadratic drag, held as the exact solution of the drag alone over the step (docstring)
            tx -= drag * w * abs(w) / (1.0 + drag * abs(w) * h * inv_eta / Jm)
        if torque_hook is not None:
            tx += torque_hook(w, th, i, v, tk, tp[0], tp[1], tp[2], tp[3], tp[4], tp[5], tp[6], tp[7])
        if inv_eta != 1.0:
            tx *= inv_eta      # every external torque, as J, B and T_c (_scaled_by_efficiency)
        vout = v
        if rs > 0.0:
            vout = v - rs * abs(v) / vs * i     # the voltage at the winding at the step's start
        # --- Eq. (2): Coulomb friction holds the shaft or opposes its motion ---
        if gap <= 0.0:
            fast = False
            if not stuck:
                # the common step, inline: turning, no stop and no current limit inside it (else _advance)
                side = int(w < 0.0)
                d = dneg if side else dpos
                T = tx - math.copysign(coef[TC_POS + side], w)
                i_new = d[0] * i + d[1] * w + d[4] * v + d[6] * T
                w_new = d[2] * i + d[3] * w + d[5] * v + d[7] * T
                if abs(i_new) <= imax and w_new * w > 0.0:
                    th += 0.5 * (w + w_new) * h
                    i = i_new
                    w = w_new
                    fast = True
            if not fast:
                i, w, dth, stuck = _advance(i, w, stuck, v, tx, h, Rcur, La, Ks, Jm, coef, dpos, dneg, dtmp, imax)
                th += dth
        else:
            # --- backlash: the motor side and the load, together or apart (module docstring) ---
            if contact != 0.0:
                i1, w1, dth, st1 = _advance(i, w, stuck, v, tx, h, Rcur, La, Ks, Jm, coef, dpos, dneg, dtmp, imax)
                if contact * (w1 - w) >= 0.0:
                    # the motor side pushes the load (or both rest): they turn together
                    i, w, stuck = i1, w1, st1
                    th += dth
                    wl = w
                else:
                    contact = 0.0   # the motor side falls back from the load: it moves alone
            if contact == 0.0:
                i1, w1, dth, st1 = _advance(i, w, stuck, v, tx, h, Rcur, La, Ks, Jf, coef, fpos, fneg, dtmp, imax)
                dnew = delta + dth - wl * h
                if -hg <= dnew <= hg:
                    i, w, stuck = i1, w1, st1
                    th += dth
                    delta = dnew
                else:
                    # the gap closes inside the step, at the fraction f of it (delta interpolated linearly;
                    # 0 <= f < 1: delta is inside the gap, dnew beyond it)
                    s = 1.0 if dnew > hg else -1.0
                    f = (s * hg - delta) / (dnew - delta)
                    _discretize_pair(Rcur, La, Ks, Jf, coef, f * h, spos, sneg)
                    i, w, dth, stuck = _advance(i, w, stuck, v, tx, f * h, Rcur, La, Ks, Jf, coef, spos, sneg,
                                                dtmp, imax)
                    i = min(max(i, -imax), imax)
                    th += dth
                    # inelastic impact: angular momentum is conserved, then the two turn together
                    w = (Jf * w + Jl * wl) / Jm
                    stuck = w == 0.0
                    delta = s * hg
                    contact = s
                    _discretize_pair(Rcur, La, Ks, Jm, coef, (1.0 - f) * h, spos, sneg)
                    i, w, dth, stuck = _advance(i, w, stuck, v, tx, (1.0 - f) * h, Rcur, La, Ks, Jm, coef, spos,
                                                sneg, dtmp, imax)
                    th += dth
                    wl = w
        # --- driver current limit ---
        i = min(max(i, -imax), imax)
        out_v[k] = vout
        out_i[k] = i
        out_w[k] = w
        out_th[k] = th
    state[S_I] = i
    state[S_OMEGA] = w
    state[S_THETA] = th
    state[S_STUCK] = 1.0 if stuck else 0.0
    state[S_RTH] = rth
    state[S_BUFIDX] = bi
    state[S_LOAD_OMEGA] = wl
    state[S_GAP] = delta / hg if gap > 0.0 else 0.0
    state[S_CONTACT] = contact
    state[S_TIME] = t0 + n * h
