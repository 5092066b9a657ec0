"""Realistic voltage excitation: rests, a slow ramp from rest, a step, staircases up and down, a
small level from rest, reversals, a slow reversal ramp, a PRBS-like section and a final rest,
quantised to 8-bit PWM and held per sample."""

from __future__ import annotations

import numpy as np

#: (level as a fraction of the supply, hold as a fraction of the run) before jitter; a pair
#: of levels ``(a, b)`` is a slow ramp from a to b (a friction test: breakaway, slow reversal)
_PLAN = [
    (0.0, 0.025), ((0.0, 0.3), 0.06), (0.0, 0.02),              # rest, slow ramp from rest, rest
    (0.5, 0.05),                                                 # a step
    (0.12, 0.025), (0.25, 0.025), (0.4, 0.025), (0.55, 0.025), (0.7, 0.025), (0.85, 0.035),  # up
    (0.6, 0.025), (0.35, 0.025), (0.18, 0.025), (0.08, 0.025),  # staircase down to near the dead band
    (0.0, 0.04),                                                 # a rest period
    (0.1, 0.03), (0.0, 0.015),                                   # a small level from rest
    (-0.5, 0.035), (0.5, 0.035), (-0.6, 0.035),                  # reversals
    ((-0.3, 0.3), 0.06),                                         # a slow reversal ramp
    (-0.15, 0.025), (-0.3, 0.025), (-0.7, 0.025), (-0.1, 0.025),  # negative staircase
    (0.0, 0.035),                                                # rest
]
_PRBS_SHARE = 0.22
_TAIL = 0.035


def make_excitation(v_supply: float, ts: float, duration: float, rng: np.random.Generator,
                    min_hold: float = 0.08) -> tuple[np.ndarray, np.ndarray]:
    """Commanded voltage on the sample grid.

    Parameters
    ----------
    v_supply : supply [V]; levels are fractions of it.
    ts : sample time [s]; the command is held per sample (firmware ZOH).
    duration : length of the run [s].
    rng : random generator (levels jittered by +/-10 %, PRBS levels and holds drawn).
    min_hold : shortest PRBS hold [s] (also at least 2 samples).

    Returns
    -------
    t [s], u [V] : ``u[k]`` applied from ``t[k]`` to ``t[k+1]``.
    """
    n = int(round(duration / ts))
    t = np.arange(n) * ts
    u = np.zeros(n)
    plan_share = sum(h for _, h in _PLAN)
    scale = (1.0 - _PRBS_SHARE - _TAIL) / plan_share
    k = 0
    for level, hold in _PLAN:
        m = max(1, int(round(hold * scale * duration / ts)))
        jitter = 1.0 + 0.1 * rng.uniform(-1, 1)
        if isinstance(level, tuple):
            u[k:k + m] = np.linspace(level[0], level[1], m) * jitter * v_supply
        else:
            u[k:k + m] = level * jitter * v_supply
        k += m
    # PRBS-like: random sign and amplitude, random holds of 1-4 base holds
    end_prbs = n - max(1, int(round(_TAIL * duration / ts)))
    base = max(2, int(round(max(min_hold, 2 * ts) / ts)))
    amp = rng.uniform(0.35, 0.6) * v_supply
    sign = 1.0
    while k < end_prbs:
        m = base * int(rng.integers(1, 5))
        if rng.random() < 0.6:
            sign = -sign
        u[k:min(k + m, end_prbs)] = sign * amp * rng.uniform(0.7, 1.0)
        k += m
    u[end_prbs:] = 0.0
    # 8-bit PWM: the firmware can command only multiples of v_supply / 255
    u = np.round(u / v_supply * 255.0) * v_supply / 255.0
    return t, u
