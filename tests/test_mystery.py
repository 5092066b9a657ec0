"""Mystery measurements: realistic, reproducible, effect hidden from the file, key kept apart."""

import json
import math
from pathlib import Path

import numpy as np
import pytest

from labkit.motor.effects import CATALOGUE, REGISTRY
from labkit.errors import ParameterError
from labkit.measurement.files import load_measurement
from labkit.discovery.mystery import KEY_SCHEMA, make_mystery, sha256_of, write_mystery

REPO = Path(__file__).resolve().parents[1]


def test_same_seed_same_data_different_seed_different_data():
    a, ka = make_mystery("delay", 5, n_samples=500)
    b, kb = make_mystery("delay", 5, n_samples=500)
    c, kc = make_mystery("delay", 6, n_samples=500)
    np.testing.assert_array_equal(a.omega, b.omega)
    assert ka == kb
    assert not np.array_equal(a.u, c.u)
    assert ka["motor"] != kc["motor"]


def test_excitation_and_motor_do_not_depend_on_the_hidden_effect():
    """So the input signal gives nothing away."""
    a, ka = make_mystery("stiction", 11, n_samples=800)
    b, kb = make_mystery("thermal_drift", 11, n_samples=800)
    c, kc = make_mystery("none", 11, n_samples=800)
    np.testing.assert_array_equal(a.u, b.u)
    np.testing.assert_array_equal(a.u, c.u)
    assert ka["motor"] == kc["motor"] and ka["excitation"] == kb["excitation"]


@pytest.mark.parametrize("name", CATALOGUE)
def test_hidden_parameters_are_within_their_realistic_range(name):
    for seed in range(4):
        # gear_efficiency shows only with the current logged (and J held): make_mystery refuses it without
        _, key = make_mystery(name, seed, n_samples=300, with_current=name == "gear_efficiency")
        assert key["effect"] == name
        for p in REGISTRY[name].parameters:
            v = key["params"][p.name]
            lo, hi = p.typical
            if name == "asymmetric_friction":   # drawn as ratios between the two directions
                assert p.bounds[0] <= v <= p.bounds[1]
            elif name == "load_torque":          # 1.3-2.5 x the friction: it turns the shaft at 0 V
                assert 1.3 * key["motor"]["Tc"] <= abs(v) <= 2.5 * key["motor"]["Tc"], (v, key["motor"])
            elif name == "position_ripple" and p.name in ("T_sin", "T_cos"):
                assert math.hypot(key["params"]["T_sin"], key["params"]["T_cos"]) <= hi * math.sqrt(2)
            else:
                assert lo <= v <= hi, (name, p.name, v)


def test_motor_and_sampling_vary_within_realistic_ranges():
    seen_ts = set()
    for seed in range(8):
        df, key = make_mystery("none", seed, n_samples=300)
        m = key["motor"]
        assert 5.5 <= m["Ra"] <= 8.0 and 0.46 <= m["Ks"] <= 0.56 and 3e-3 <= m["J"] <= 8e-3
        tau = m["J"] * m["Ra"] / (m["Ks"] ** 2 + m["B"] * m["Ra"])
        assert 0.05 < tau < 0.25   # the paper reports about 150 ms
        seen_ts.add(key["sample_time"])
        assert 0.015 <= key["noise"]["omega_std"] <= 0.05
        assert np.abs(df.u).max() <= 12.0
    assert seen_ts == {0.01, 0.02}


def test_excitation_covers_both_directions_low_speed_and_reversals():
    df, key = make_mystery("none", 3)
    assert {"paper_step", "steps", "creep", "slow_ramp", "low", "reversals", "coast"} <= set(key["excitation"])
    assert (df.u > 9).any() and (df.u < -9).any()
    assert ((np.abs(df.u) > 0) & (np.abs(df.u) < 1.0)).mean() > 0.02     # near the breakaway voltage
    assert (np.sign(df.u).diff().abs() == 2).sum() >= 10                 # direct reversals
    assert (df.omega.abs() < 1.0).mean() > 0.1                            # slow parts


def test_encoder_quantization_reports_counts_per_sample_and_others_a_smooth_speed():
    q_df, key = make_mystery("encoder_quantization", 2, n_samples=1000, sample_time=0.01)
    q = 2 * math.pi / (360 * 0.01)
    np.testing.assert_allclose(q_df.omega / q, np.round(q_df.omega / q), atol=1e-3)
    np.testing.assert_allclose(np.cumsum(q_df.omega) * 0.01 * 360 / (2 * math.pi), q_df.counts - q_df.counts[0],
                               atol=1e-3)
    s_df, _ = make_mystery("none", 2, n_samples=1000, sample_time=0.01)
    assert not np.allclose(s_df.omega / q, np.round(s_df.omega / q), atol=1e-3)


def test_two_effects_at_once_and_validation():
    df, key = make_mystery("delay,load_torque", 4, n_samples=300)
    assert key["effects"] == ["delay", "load_torque"] and set(key["params"]) == {"t_delay", "T_load"}
    with pytest.raises(ParameterError, match="unknown effect 'wobble'"):
        make_mystery("wobble", 1)
    with pytest.raises(ParameterError, match="seed must be a whole number"):
        make_mystery("none", -1)
    _, key = make_mystery("random", 9, n_samples=300)
    assert key["effect"] in CATALOGUE


def test_written_file_hides_the_effect_and_the_key_records_its_hash(tmp_path):
    out, key_path = write_mystery(tmp_path / "m.csv", "stiction", 7, n_samples=400, command="labkit mystery ...")
    assert key_path == tmp_path / "m.key.json"
    text = out.read_text()
    for name in CATALOGUE:
        assert name not in text
    key = json.loads(key_path.read_text())
    assert key["schema"] == KEY_SCHEMA and key["effect"] == "stiction" and key["seed"] == 7
    assert key["sha256"] == sha256_of(out) and key["file"] == "m.csv"
    df = load_measurement(out)
    assert list(df.columns) == ["t", "u", "omega", "theta", "counts"]
    assert df.attrs["sample_time"] == key["sample_time"] and df.attrs["counts_per_rev"] == 360


def test_gear_efficiency_is_hidden_only_with_the_current_and_a_declared_held_inertia():
    from labkit.errors import ParameterError

    with pytest.raises(ParameterError, match="only with the current logged"):
        make_mystery("gear_efficiency", 1, n_samples=300)
    df, key = make_mystery("gear_efficiency", 1, n_samples=300, with_current=True)
    assert "i" in df and df.attrs["fixed"] == "J" and df.attrs["J"] == pytest.approx(key["motor"]["J"], rel=1e-3)


def test_random_draws_from_the_first_ten_effects_so_old_seeds_keep_their_files():
    from labkit.discovery.mystery import RANDOM_EFFECTS

    assert RANDOM_EFFECTS == CATALOGUE[:10] and "backlash" not in RANDOM_EFFECTS
    assert {make_mystery("random", s, n_samples=200)[1]["effect"] for s in range(30)} <= set(RANDOM_EFFECTS)


def test_current_can_be_recorded_like_the_driver_current_sense():
    df, _ = make_mystery("none", 1, n_samples=500, with_current=True)
    lsb = 5.0 / 1024 / 0.525
    np.testing.assert_allclose(df.i / lsb, np.round(df.i / lsb), atol=1e-3)


def test_shipped_mystery_sets_are_documented_and_their_keys_kept_apart():
    data = REPO / "data" / "mystery"
    keys = REPO / "data" / "mystery-keys"
    files = sorted(data.glob("*.csv"))
    assert len(files) >= 3
    readme = (data / "README.md").read_text()
    assert "generated" in readme and "labkit mystery" in readme
    assert not list(data.glob("*key*")), "answer keys must not sit next to the students' files"
    for f in files:
        key = json.loads((keys / (f.stem + ".key.json")).read_text())
        assert key["sha256"] == sha256_of(f), f"{f.name} changed since its key was written"
        assert f.name in readme
        if key.get("outside"):      # physics outside the catalogue (labkit mystery --outside)
            from labkit.discovery.outside import make_outside_mystery

            regenerated, _ = make_outside_mystery(key["outside"]["kind"], key["seed"], n_samples=key["n_samples"],
                                                  sample_time=key["sample_time"])
        else:
            regenerated, _ = make_mystery(key["effect"], key["seed"], n_samples=key["n_samples"],
                                          sample_time=key["sample_time"])
        shipped = load_measurement(f)
        np.testing.assert_allclose(shipped.omega, regenerated.omega, rtol=1e-5, atol=1e-5)
