"""Scoring a diagnosis JSON against the reference corpus's truth (shared by the tests and the benchmark).

Pure functions of the JSON ``labkit diagnose FILE --json`` prints and of a ``truth.json`` entry.
The rules (issue 17, "Done when"):

* **Right effect set** (catalogue and no-effect files): the set of the chain's effects equals the
  true set, where an effect of the chain also counts as any effect labkit declares equivalent to it
  in that JSON's ``equivalents`` (``{"asymmetric_friction": ["load_torque"]}``: no run tells the two
  apart). ``strict`` is the same without equivalents. The verdict ``unexplained`` names no effect.
* **Unexplained**: the JSON's ``"unexplained"`` is ``null`` (the residual is noise) or an object
  ``{"ratio", "where": [{"pattern", "share", "from", "to"}, ...]}``; a JSON without the key comes
  from a labkit that does not say it yet: :data:`NA`, reported as "n/a", never as a pass or a fail.
* **Points at** (out-of-catalogue files): the ``where`` entry with the largest ``share`` (the first
  of equal ones) has the pattern of one of the truth's ``where`` alternatives, and, when that
  alternative has a range (``time``: ``from``/``to`` [s]), the entry's interval overlaps the true one
  by at least half of the longer of the two (so each covers at least half of the other: a region
  that is the whole run does not point at a quarter of it).
* **Leave-one-out**: effect E's files are diagnosed with E's equivalence class (E and the effects
  labkit names for the same model, :data:`STATIC_EQUIVALENTS`) removed from the candidates. A file
  is *bad* when its verdict is outside that class and ``unexplained`` is ``null``: a wrong name or a
  false ``none`` that claims the model is enough.
"""

from __future__ import annotations

import itertools
import math
from collections import defaultdict

#: The JSON has no "unexplained" key: the labkit that wrote it does not say what is left (yet).
NA = "n/a"

#: Models labkit gives one name (labkit/discovery/names.py): a constant load below the Coulomb
#: friction is term for term an asymmetric friction. Each effect's class for the leave-one-out.
STATIC_EQUIVALENTS = {"load_torque": ("asymmetric_friction",), "asymmetric_friction": ("load_torque",)}

#: Targets of issue 17 (shares of files).
#: ("unexplained is set in at least 90 %, with a where that points at the right region": pointing
#: implies set, so outside_points_at is the stricter of the two.)
TARGETS = {"right": 0.95, "none_null": 0.95, "outside_set": 0.90, "outside_points_at": 0.90, "loo_set": 0.90}


def effect_set(js: dict) -> set:
    """Effects a diagnosis JSON names: the chain's effects (new engine) or the verdict (current)."""
    if isinstance(js.get("chain"), list):
        return {c["effect"] for c in js["chain"]}
    v = js.get("verdict", "none")
    return set() if v in (None, "none", "unexplained") else {v}


def chain_names(js: dict) -> list:
    """The chain's effects in order (or the verdict's effect for a JSON without a chain)."""
    if isinstance(js.get("chain"), list):
        return [c["effect"] for c in js["chain"]]
    return sorted(effect_set(js))


def right_set(js: dict, truth_effects, equivalents: bool = True) -> bool:
    """True when the diagnosed set equals ``truth_effects``; with ``equivalents`` an effect of the chain
    may stand for any effect the JSON's ``equivalents`` lists for it (each chain effect stands for one)."""
    truth = set(truth_effects)
    names = chain_names(js)
    if not equivalents:
        return set(names) == truth
    eq = js.get("equivalents") or {}
    options = [[n] + [e for e in (eq.get(n) or []) if e != n] for n in names]
    return any(set(pick) == truth and len(set(pick)) == len(pick) for pick in itertools.product(*options))


def unexplained_state(js: dict):
    """``NA`` (no "unexplained" key), ``None`` (null: the residual is noise) or the object."""
    if "unexplained" not in js:
        return NA
    u = js["unexplained"]
    return u if isinstance(u, dict) else None


def top_where(unexplained) -> dict | None:
    """The ``where`` entry with the largest share (the first of equal ones), or None."""
    if not isinstance(unexplained, dict):
        return None
    entries = [w for w in (unexplained.get("where") or []) if isinstance(w, dict)]
    if not entries:
        return None
    best = entries[0]
    for w in entries[1:]:
        if _num(w.get("share")) > _num(best.get("share")):
            best = w
    return best


def _num(x) -> float:
    try:
        v = float(x)
    except (TypeError, ValueError):
        return -math.inf
    return v if math.isfinite(v) else -math.inf


def overlap(a_from: float, a_to: float, b_from: float, b_to: float) -> float:
    """Length of the intersection of the intervals ``[a_from, a_to]`` and ``[b_from, b_to]`` (0 if apart)."""
    lo_a, hi_a = sorted((a_from, a_to))
    lo_b, hi_b = sorted((b_from, b_to))
    return max(0.0, min(hi_a, hi_b) - max(lo_a, lo_b))


def matches(entry: dict, region: dict) -> bool:
    """A ``where`` entry matches a truth region: the same pattern and, when the region has a range,
    an interval that overlaps it by at least half of the longer of the two."""
    if entry.get("pattern") != region.get("pattern"):
        return False
    if "from" not in region or "to" not in region:
        return True
    f, t = _num(entry.get("from")), _num(entry.get("to"))
    if not (math.isfinite(f) and math.isfinite(t)):
        return False
    longer = max(abs(t - f), abs(region["to"] - region["from"]))
    return longer > 0 and overlap(f, t, region["from"], region["to"]) >= 0.5 * longer


def points_at(unexplained, truth_where) -> bool:
    """The top-share ``where`` entry matches one of the truth's alternatives (see the module docstring)."""
    top = top_where(unexplained)
    return top is not None and any(matches(top, r) for r in truth_where or [])


def equivalence_class(effect: str) -> set:
    """``effect`` and the effects labkit names for the same model (:data:`STATIC_EQUIVALENTS`)."""
    return {effect, *STATIC_EQUIVALENTS.get(effect, ())}


def loo_candidates(effect: str, catalogue) -> list:
    """The candidates of the leave-one-out run for ``effect``: the catalogue without its class."""
    drop = equivalence_class(effect)
    return [c for c in catalogue if c not in drop]


def file_class(entry: dict) -> str:
    """``outside``, ``none`` or ``catalogue`` (which targets a file counts towards)."""
    if entry.get("outside"):
        return "outside"
    return "catalogue" if entry["effects"] else "none"


def score(js: dict | None, entry: dict, error: str | None = None, loo: str | None = None) -> dict:
    """One file's row: the diagnosed set, right (with equivalents) and strict, the unexplained state,
    whether its where points at the truth (outside files), and for a leave-one-out run ``loo`` = E
    whether it is *bad* (verdict outside E's class with unexplained null; ``NA`` without the key).
    ``js`` None (with ``error``): the file was refused or crashed, a miss."""
    row = {"kind": entry.get("kind", "+".join(entry["effects"]) or "none"), "class": file_class(entry),
           "truth": sorted(entry["effects"]), "error": error}
    if js is None:
        row.update(got=None, verdict=None, right=False, strict=False, unexplained=None, ratio=None,
                   points_at=False, top=None)
        if loo:
            row["bad"] = False
        return row
    u = unexplained_state(js)
    top = top_where(u)
    row.update(got=sorted(effect_set(js)), verdict=js.get("verdict"),
               right=right_set(js, entry["effects"]), strict=right_set(js, entry["effects"], equivalents=False),
               unexplained=NA if u == NA else (u is not None),
               ratio=u.get("ratio") if isinstance(u, dict) else None,
               points_at=(None if not entry.get("outside") else NA if u == NA else points_at(u, entry.get("where"))),
               top=None if top is None else {k: top.get(k) for k in ("pattern", "share", "from", "to") if k in top})
    if loo:
        outside_class = js.get("verdict") not in equivalence_class(loo)
        row["bad"] = NA if u == NA else (outside_class and u is None)
    return row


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


# ----------------------------------------------------------------------------- aggregation

def share(rows: list, key: str):
    """``(k, n)``: how many of ``rows`` have ``row[key]`` true; ``(None, n)`` when any row has ``NA``."""
    n = len(rows)
    if any(r.get(key) == NA for r in rows):
        return None, n
    return sum(bool(r.get(key)) for r in rows), n


def grouped(rows: list, group, key: str) -> dict:
    """``{group value: (k, n)}`` of :func:`share` over the rows grouped by ``group(row)``."""
    by = defaultdict(list)
    for r in rows:
        by[group(r)].append(r)
    return {g: share(rs, key) for g, rs in sorted(by.items(), key=lambda kv: str(kv[0]))}


def summary(rows: list) -> dict:
    """The numbers of the targets: right set over catalogue and no-effect files; unexplained null over
    the no-effect files; unexplained set and points-at over the outside files (``(k, n)``; ``k`` None
    for "n/a")."""
    scored = [r for r in rows if r["class"] != "outside"]
    none = [r for r in rows if r["class"] == "none"]
    outside = [r for r in rows if r["class"] == "outside"]
    null = [dict(r, null=NA if r["unexplained"] == NA else (r["unexplained"] is False)) for r in none]
    return {"right": share(scored, "right"), "strict": share(scored, "strict"),
            "none_null": share(null, "null"), "outside_set": share(outside, "unexplained"),
            "outside_points_at": share(outside, "points_at"),
            "catalogue_unexplained_set": share([r for r in scored if r["class"] == "catalogue"], "unexplained")}


def loo_summary(rows: list) -> dict:
    """Per left-out effect: ``{"set": (k, n), "bad": (k, n), "verdicts": {verdict: count}}``."""
    by = defaultdict(list)
    for r in rows:
        by[r["left_out"]].append(r)
    out = {}
    for e, rs in sorted(by.items()):
        verdicts = defaultdict(int)
        for r in rs:
            verdicts[str(r["verdict"]) if r["error"] is None else "ERROR"] += 1
        out[e] = {"set": share(rs, "unexplained"), "bad": share(rs, "bad"), "verdicts": dict(verdicts)}
    return out


def fmt_share(kn, target: float | None = None) -> str:
    """``'k/n = p %'`` (or ``'n/a (of n)'``), with ``[target >= t %: met|NOT met]``."""
    k, n = kn
    if k is None:
        return f"n/a (of {n})"
    text = f"{k}/{n} = {100 * k / n:.0f} %" if n else "0/0"
    if target is not None and n:
        text += f"  [target >= {100 * target:.0f} %: {'met' if k / n >= target else 'NOT met'}]"
    return text
