"""Scoring a diagnosis JSON against the reference corpus's truth (shared by the test and the benchmark)."""

from __future__ import annotations


def effect_set(js: dict) -> set:
    """Effects a diagnosis JSON names: the chain's effects (new engine) or the verdict (current)."""
    if isinstance(js.get("chain"), list):
        return {c["effect"] for c in js["chain"]}
    v = js.get("verdict", "none")
    return set() if v in (None, "none") else {v}


def fitted_mass(js: dict):
    """The fitted mass [kg] of a linear-axis diagnosis: the last chain step's params, else the
    baseline's, under the first of the keys M, mass, m, J that is present (None if absent)."""
    sources = []
    if js.get("chain"):
        sources.append(js["chain"][-1].get("params") or {})
    sources.append((js.get("baseline") or {}).get("params") or {})
    for params in sources:
        for key in ("M", "mass", "m", "J"):
            if params.get(key) is not None:
                return float(params[key])
    return None
