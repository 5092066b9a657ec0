"""The gear-motor effects in the search: a Stribeck friction (made by independent code) comes out as stiction,
gear_efficiency is not tried where a run cannot tell it (and the diagnosis says why), and the catalogue holds
the fourteen."""

from __future__ import annotations

import numpy as np
import pytest

from labkit.discovery.search import diagnose
from labkit.measurement.files import load_measurement
from labkit.motor.effects import CATALOGUE, REGISTRY
from labkit.motor.params import EMG30

from reference import solve_reference_gearmotor


def _stribeck_file(folder, Ts=0.10, ws=0.5, sigma=0.02, seed=3):
    """A 20 s, 10 ms run of a motor whose friction falls smoothly from Ts at rest to Tc = 0.04 N m with speed,
    Tc + (Ts - Tc) exp(-(omega/ws)^2), made by solve_ivp of that physics (tests/reference.py): a staircase of
    small voltages from rest, steps, reversals; white speed noise; our own CSV writer."""
    p = EMG30.replace(J=5e-3, Tc=0.04, B=9e-4)
    seg = [(0.5, v) for v in (0.4, 0.8, 1.2, 1.6, 2.0, 2.6)] + [(0.5, 0.0)] + [(0.5, -v) for v in (0.8, 1.6, 2.4)]
    seg += [(0.5, 0.0), (1.0, 6.0), (1.0, 2.0), (1.0, 10.0), (0.8, 0.0), (1.0, -8.0), (1.0, -1.5), (0.8, 0.0),
            (1.0, 3.0), (1.0, -3.0), (1.0, 12.0), (1.0, -12.0), (1.0, 0.0)]
    seg += [(0.5, v) for v in (0.6, 1.0, 1.4, 1.8)] + [(0.5, 0.0)]
    edges = np.round(np.cumsum([d for d, _ in seg]), 6)

    def u(t):
        return float(seg[min(int(np.searchsorted(edges, t, side="right")), len(seg) - 1)][1])

    ts = 0.01
    t = np.round(np.arange(int(round(edges[-1] / ts))) * ts, 9)
    w, _ = solve_reference_gearmotor(p, u, float(t[-1]), t, stribeck=(Ts, ws), breaks=tuple(edges[:-1]), rtol=1e-8)
    w = w + np.random.default_rng(seed).normal(0.0, sigma, t.size)
    path = folder / "stribeck.csv"
    # the command of each row is the one held over [t, t + Ts): read it in the middle of the sample
    rows = "".join(f"{a:.2f},{u(a + 0.5 * ts):g},{b:.6f}\n" for a, b in zip(t, w))
    path.write_text("# sample_time: 0.01\nt,u,omega\n" + rows, encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def stribeck_run(tmp_path_factory):
    return load_measurement(_stribeck_file(tmp_path_factory.mktemp("stribeck")))


def test_a_stribeck_friction_comes_out_as_stiction_among_the_friction_like_effects(stribeck_run):
    """Among the effects that change friction or low-speed behaviour, one round: stiction wins, its breakaway
    excess near the true Ts - Tc = 0.06 N m (measured 0.072), and the RMSE falls by more than half."""
    d = diagnose(stribeck_run, candidates=["stiction", "asymmetric_friction", "deadzone", "quadratic_drag",
                                           "backlash"], max_effects=1)
    assert d.verdict == "stiction", d.report()
    step = d.chain[0]
    assert 0.03 < step.params["dT_break"] < 0.12
    assert step.rmse < 0.5 * d.baseline.rmse


@pytest.mark.discovery
def test_a_stribeck_friction_comes_out_as_stiction_in_the_whole_search(stribeck_run):
    """The whole catalogue, the whole search: the chain is stiction alone (its nearest model), and what it
    leaves is said to be at low speed (measured: 'speed' 0.14-1.7 rad/s holds 89 % of the excess)."""
    js = diagnose(stribeck_run).to_json()
    assert js["verdict"] == "stiction" and [c["effect"] for c in js["chain"]] == ["stiction"], js["chain"]
    if js["unexplained"] is not None:
        speed = [w for w in js["unexplained"]["where"] if w["pattern"] == "speed"]
        assert speed and speed[0]["to"] < 5.0, js["unexplained"]


def test_the_catalogue_holds_the_gear_motor_effects_after_the_first_ten():
    assert CATALOGUE[10:] == ("backlash", "quadratic_drag", "supply_sag", "gear_efficiency")
    assert len(CATALOGUE) == len(set(CATALOGUE)) == 14
    for name in CATALOGUE:
        assert REGISTRY[name].name == name


def test_gear_efficiency_is_not_tried_without_the_current_and_a_held_inertia_and_the_diagnosis_says_so():
    from labkit.discovery.mystery import make_mystery

    df, _ = make_mystery("none", 4, n_samples=400)
    d = diagnose(df, candidates=["gear_efficiency"])
    js = d.to_json()
    assert d.fits == 1 and js["candidates"] == []             # the baseline only: nothing was fitted for it
    assert "current i is not logged" in js["not_tried"]["gear_efficiency"]
    assert "Not tried: gear_efficiency (Kt = eta Ke) is the base model with J, B and Tc scaled by 1/eta" in d.report()
