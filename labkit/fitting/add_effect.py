"""One more effect added to a fitted model, and everything refitted (:func:`fit_with_effect`).

A coarse grid over the effect's realistic range on this motor (``Effect.start_range``:
``Param.typical`` scaled by :func:`motor_scales`), one simulation per point, picks the
start; the base parameters and the effect's are then fitted together by
:func:`labkit.fitting.output_error.fit_model`.
"""

from __future__ import annotations

import time

import numpy as np

from labkit.errors import ParameterError
from labkit.motor.effects import REGISTRY
from labkit.motor.model import MotorModel
from labkit.motor.params import EMG30, MotorParams
from labkit.measurement.data import Data, as_data
from labkit.fitting.inverse_dynamics import _smooth
from labkit.fitting.output_error import FitResult, _stages, fit_model
from labkit.fitting.residuals import smooth_derivative
from labkit.fitting.simulator import Simulator

def effect_starts(name: str, base: FitResult, data: Data, sim: Simulator, n_grid: int | None = None,
                  budget: int = 9) -> list[MotorModel]:
    """Starting models for the fit of ``base.model`` + effect ``name``, best first.

    A coarse grid over each free effect parameter's realistic range
    (``Param.typical``; 4 points for one parameter, 3 x 3 for two), over each
    ``choices`` value, is evaluated with the base parameters kept at ``base``'s
    values (one simulation per point); at most ``budget`` points (a random
    subset beyond that) plus the effect's own starts from the inverse-dynamics
    residual. The best points come first.
    """
    cls = REGISTRY[name]
    budget = max(budget, getattr(cls, "start_budget", 0))
    fixed = cls.fixed_from_data(data)
    scales = motor_scales(base.model.params, data)
    if n_grid is None:
        free_cont = [p for p in cls.parameters if p.name not in fixed and p.name not in getattr(cls, "choices", {})
                     and p.name not in getattr(cls, "start_grid", {})]
        n_grid = 4 if len(free_cont) <= 1 else 3
    grid_axes = {}
    for p in cls.parameters:
        if p.name in fixed:
            continue
        if p.name in getattr(cls, "choices", {}):
            grid_axes[p.name] = list(cls.choices[p.name])
            continue
        if p.name in getattr(cls, "start_grid", {}):
            grid_axes[p.name] = list(cls.start_grid[p.name])
            continue
        lo, hi = cls.start_range(p, scales)
        if lo == hi:
            grid_axes[p.name] = [lo]
        elif lo < 0 < hi:
            grid_axes[p.name] = list(np.linspace(lo, hi, n_grid if n_grid % 2 else n_grid + 1))
        else:
            grid_axes[p.name] = list(np.linspace(lo, hi, n_grid))
    names = list(grid_axes)
    mesh = np.array(np.meshgrid(*[grid_axes[k] for k in names], indexing="ij")).reshape(len(names), -1).T \
        if names else np.zeros((1, 0))
    if len(mesh) > budget:
        rng = np.random.default_rng(0)
        mesh = mesh[rng.choice(len(mesh), budget, replace=False)]
    trials = [dict(zip(names, map(float, row))) for row in mesh]
    trials = cls.fit_starts(data, lambda: _torque_residual(base, data)) + trials
    stage = _stages(base.model.with_effects(cls(**fixed)))[0][0]
    scored = []
    for trial in trials:
        values = dict(fixed)
        values.update(trial)
        try:
            eff = cls(**values)
        except ParameterError:
            continue
        m = base.model.with_effects(eff)
        if stage is not None:
            # an effect fitted on its own output is started by the cost of its first fit stage
            keep = {}
            sim.run(m, before_sense=lambda o, keep=keep: keep.update(theta=o["theta"].copy(), omega=o["omega"].copy()))
            # the stage belongs to whichever effect declares it (already in the chain, or this one)
            owner = next(e for e in m.effects if e.fit_stages)
            cost = float(np.mean(owner.fit_residual(stage, keep, data) ** 2))
        else:
            out = sim.run(m)
            cost = float(np.mean((out["omega"] - data.omega) ** 2))
        scored.append((cost, m))
    scored.sort(key=lambda s: s[0])
    return [m for _, m in scored]


def motor_scales(params: MotorParams, data: Data) -> dict:
    """This motor's size relative to the EMG30's, per unit, for the effects' starting ranges.

    ``"N m"``: the stall torque ``Ks v_supply / Ra`` (fitted ``Ks``, declared ``Ra``) over the EMG30's;
    ``"V"``: supply over 12 V; ``"A"``: stall current ``v_supply / Ra`` over
    the EMG30's; ``"1/A^2"``: its inverse square; ``"N m s/rad"``: the total damping
    ``Ks^2/Ra + B`` over the EMG30's. Also ``sample_time`` and ``duration`` [s] of the run and the
    base fit's ``Tc`` [N m].
    """
    ref_stall_i = EMG30.v_supply / EMG30.Ra
    stall_i = data.v_supply / params.Ra
    # the stall torque, not the fitted friction: a hidden friction effect inflates the base fit's Tc
    torque = params.Ks * stall_i / (EMG30.Ks * ref_stall_i)
    return {"N m": torque, "V": data.v_supply / EMG30.v_supply, "A": stall_i / ref_stall_i,
            "1/A^2": (ref_stall_i / stall_i) ** 2,
            "N m s/rad": (params.Ks ** 2 / params.Ra + params.B) / (EMG30.Ks ** 2 / EMG30.Ra + EMG30.B),
            "rad/s": (data.v_supply / params.Ks) / (EMG30.v_supply / EMG30.Ks), "ohm": params.Ra / EMG30.Ra,
            "sample_time": data.sample_time, "duration": float(data.t[-1] - data.t[0]), "Tc": params.Tc}


def _torque_residual(base: FitResult, data: Data) -> tuple[np.ndarray, np.ndarray]:
    """Inverse-dynamics torque the base model leaves unexplained [N m], and where the shaft turns.

    ``T_res = J a + B omega + T_c sgn(omega) - K_s (u - K_s omega) / R_a`` (Eqs. 1-5, ``L_a`` neglected)
    from the measured speed; an extra torque on the shaft shows up here directly.
    """
    p = base.model.params
    a = smooth_derivative(data.t, data.omega, 0.06)
    w = _smooth(data.t, data.omega, 0.06)
    i = data.i if data.i is not None else (data.u - p.Ks * w) / p.Ra
    res = p.J * a + p.B * w + p.Tc * np.sign(w) - p.Ks * i
    moving = np.abs(w) > 0.05 * float(np.max(np.abs(w)))
    return res, moving


def fit_with_effect(data, base: FitResult, name: str, *, sim: Simulator | None = None, n_starts: int = 1,
                    max_nfev: int = 60) -> FitResult:
    """Add effect ``name`` to ``base.model`` and refit everything (base parameters and the effect's).

    Starts from the best points of :func:`effect_starts`; for an effect with
    discrete ``choices`` (the ripple's ``n``) the best start of each choice is
    tried when ``n_starts`` > 1. ``max_nfev`` (60) bounds the solver's evaluations per start: 25
    stopped an asymmetric friction 5 % short of the load torque it equals (a tie read as a loss).
    """
    t0 = time.perf_counter()
    data = as_data(data)
    sim = sim or Simulator(data)
    starts = effect_starts(name, base, data, sim)
    if not starts:
        raise ParameterError(f"no valid starting point for effect {name!r}.")
    chosen = starts[:n_starts]
    best = None
    base_free = tuple(k for k in ("Ks", "J", "B", "Tc", "Ra") if k in base.params and
                      any(f == k for f in base.params))
    for s in chosen:
        r = fit_model(data, s, base_free=base_free, starts=[s], max_nfev=max_nfev, sim=sim, ks_prior=base.ks_prior)
        if best is None or r.sse < best.sse:
            best = r
    best.seconds = time.perf_counter() - t0
    return best
