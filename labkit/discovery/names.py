"""One name for models that are the same model: a load smaller than the friction is an asymmetry.

A constant load torque ``T_load`` on a shaft with Coulomb friction ``T_c`` (the
paper's Eq. 2 plus the load) gives, for the two directions of motion::

    omega > 0:  J domega/dt = K_s i - (T_c - T_load) - B omega
    omega < 0:  J domega/dt = K_s i + (T_c + T_load) - B omega
    at rest:    stuck while  -(T_brk + T_load) <= K_s i <= T_brk - T_load

which is, term for term, an asymmetric Coulomb friction (``asymmetric_friction``
with ``dB = 0``) whose forward friction is ``T_c - T_load`` and whose reverse
friction is ``T_c + T_load``::

    T_c,fwd = T_c - T_load,   dTc = T_c,rev - T_c,fwd = 2 T_load,   dB = 0

as long as both frictions are positive, i.e. ``|T_load| < T_c``: a load that
cannot turn the shaft against the friction. No run can tell the two apart then:
the simulated speeds are identical for every input. labkit names this model
``asymmetric_friction`` (the load is reported as its equivalent): a torque that
never turns the shaft by itself shows only as friction that differs with the
direction. A load larger than the friction back-drives the shaft at 0 V; no
friction can do that, and it keeps its name ``load_torque``.

The same holds for the inverse-dynamics fit of torque-input runs
(:mod:`labkit.fitting.torque_input`), whose regressors span the same model.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from labkit.motor.effects import REGISTRY
from labkit.motor.model import MotorModel
from labkit.discovery import rule

LOAD, FRICTION = "load_torque", "asymmetric_friction"


def load_below_friction(fit) -> bool:
    """True when ``fit`` has a ``load_torque`` (and no ``asymmetric_friction``) smaller than its
    Coulomb friction: ``|T_load| < T_c`` (both from the fit, [N m] or [N])."""
    effects = tuple(fit.effects)
    if LOAD not in effects or FRICTION in effects:
        return False
    tl = fit.params.get("T_load")
    tc = fit.params.get("Tc", getattr(getattr(fit.model, "params", None), "Tc", None))
    return tl is not None and tc is not None and abs(tl) < abs(tc)


def as_friction(fit):
    """``fit`` re-expressed as the identical model with ``asymmetric_friction`` in place of its load.

    Parameters
    ----------
    fit : FitResult or TorqueFitResult
        A fit whose model has ``load_torque`` below the friction (:func:`load_below_friction`).

    Returns
    -------
    The same kind of result, with ``Tc`` the forward friction ``T_c - T_load``, ``dTc = 2 T_load``
    and ``dB = 0`` (held, not fitted: the number of fitted parameters ``k`` is unchanged), the load's
    parameter removed; the prediction and residuals are those of ``fit`` (the model is the same).
    Standard errors: ``se(dTc) = 2 se(T_load)``, ``se(Tc)`` combines those of ``T_c`` and ``T_load``
    as if uncorrelated (an approximation).
    """
    if not load_below_friction(fit):
        raise ValueError(f"as_friction needs a load_torque below the friction; effects {fit.effects!r}, "
                         f"T_load {fit.params.get('T_load')!r}, Tc {fit.params.get('Tc')!r}")
    p, s, u = dict(fit.params), dict(fit.stderr), dict(fit.units)
    tl = p.pop("T_load")
    s_tl = s.pop("T_load", 0.0)
    unit = u.pop("T_load", "N m")
    tc = p.get("Tc", fit.model.params.Tc if fit.model is not None else 0.0)
    p["Tc"] = tc - tl
    if "Tc" in s:
        s["Tc"] = math.hypot(s["Tc"], s_tl)
    p["dTc"], s["dTc"], u["dTc"] = 2.0 * tl, 2.0 * s_tl, unit
    p["dB"], s["dB"] = 0.0, 0.0
    u["dB"] = u.get("B", "N m s/rad")
    note = (f"a constant load of {tl:.4g} {unit}, smaller than the Coulomb friction {tc:.4g} {unit}, is the same "
            f"model as an asymmetric Coulomb friction: forward {tc - tl:.4g}, reverse {tc + tl:.4g} {unit} "
            "(labkit.discovery.names)")
    changes = dict(params=p, stderr=s, units=u, notes=list(fit.notes) + [note], held=tuple(fit.held) + ("dB",))
    if fit.model is not None:
        friction = REGISTRY[FRICTION](dTc=2.0 * tl, dB=0.0)
        effects = tuple(friction if e.name == LOAD else e for e in fit.model.effects)
        changes["model"] = MotorModel(fit.model.params.replace(Tc=tc - tl), effects)
    else:
        changes["effects"] = tuple(FRICTION if e == LOAD else e for e in fit.effects)
    return replace(fit, **changes)


#: What would tell two often-confused effects apart (in words; ``separating_input`` designs the run).
SEPARATE_HINTS = {
    frozenset(("load_torque", "asymmetric_friction")):
        "a load acts at standstill too (with u = 0 a load larger than the friction turns the shaft "
        "backwards) and changes when the load is changed, a friction does not; a run with the load removed "
        "or changed, or slow reversals through zero speed, separates them",
    frozenset(("stiction", "deadzone")):
        "stiction holds only a shaft at rest (a moving shaft slowed by a small voltage keeps turning), a "
        "deadband cuts small voltages at any speed; lower the voltage slowly while the shaft turns",
    frozenset(("delay", "current_limit")):
        "a delay shifts every change by the same time, a current limit only slows large steps; use small "
        "and large steps",
    frozenset(("voltage_saturation", "current_limit")):
        "saturation caps the speed at high voltage for good, a current limit only during accelerations; "
        "hold a high voltage long enough to reach steady speed",
}



# ----------------------------------------------------------------------------- equivalent explanations

def equivalent_effects(best, alternatives: dict, n_eff: float, noise: float,
                 output: str = "omega") -> dict[str, list[str]]:
    """For each chain effect, the effects that can replace it with predictions within the noise and a fit
    as good within the margin (:func:`labkit.discovery.rule.equivalent`); ``best`` is the chain's fit."""
    out: dict[str, list[str]] = {}
    for effect, swaps in alternatives.items():
        same = []
        for name, f in sorted(swaps.items(), key=lambda kv: kv[1].sse):
            if rule.equivalent(rms_difference(best, f, output), noise, best.sse, f.sse, n_eff):
                same.append(name)
        if same:
            out[effect] = same
    return out


def one_name(chain: list, cands: list, tried: list[list], alternatives: dict):
    """Every model with a load below the friction under its one name, ``asymmetric_friction``
    (:mod:`labkit.discovery.names`): in the chain (when its final model has such a load), the
    round-1 candidates and the lists tried (where the relabelled candidate and the two-parameter friction
    fit share the name, the better-ranked one is kept); the load becomes an alternative of the friction."""
    def relabel(c):
        if not load_below_friction(c.fit):
            return c
        name = FRICTION if c.effect == LOAD else c.effect
        return replace(c, effect=name, fit=as_friction(c.fit))

    def listed(cs: list) -> list:
        out, names = [], set()
        for c in map(relabel, cs):
            if c.effect not in names:
                names.add(c.effect)
                out.append(c)
        return out

    if chain and load_below_friction(chain[-1].fit):
        load_fit = chain[-1].fit
        chain = [relabel(c) for c in chain]
        swaps = {k: v for k, v in alternatives.pop(LOAD, {}).items() if k != FRICTION}
        alternatives[FRICTION] = {LOAD: load_fit, **swaps}
    return chain, listed(cands), [listed(t) for t in tried], alternatives


def rms_difference(a, b, output: str = "omega") -> float:
    d = np.asarray(a.prediction[output]) - np.asarray(b.prediction[output])
    return float(np.sqrt(np.mean(d * d)))


