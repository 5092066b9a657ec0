"""Any motor: metadata keys and a MotorParams JSON fix or start the fit; EMG30 only when nothing is given."""

import io
import json
import math

import numpy as np
import pandas as pd
import pytest

from labkit.errors import DataFileError
from labkit.measurement.data import Data
from labkit.fitting.output_error import fit_model
from labkit.measurement.files import load_measurement
from labkit.measurement.motorfile import attach_motor, declared_motor, motor_from_json
from labkit.discovery.mystery import excitation
from labkit.motor.model import MotorModel
from labkit.motor.params import EMG30
from labkit.motor.sim import simulate_arrays

#: a motor unlike the EMG30: 24 V, 15:1, low resistance, faster
OTHER = EMG30.replace(Ra=3.2, La=2.4e-3, Ks=0.9, J=1.1e-3, B=2e-3, Tc=0.08, gear_ratio=15.0, v_supply=24.0)


def _text(motor, header_keys=("Ra", "La"), seed=3, n_noise=0.02):
    rng = np.random.default_rng(seed)
    t, u, _ = excitation(rng, 20.0, 0.01, v_supply=motor.v_supply)
    w = simulate_arrays(MotorModel(motor), u, t)["omega"] + rng.normal(0, n_noise, t.size)
    head = "".join(f"# {k}: {getattr(motor, k)!r}\n" for k in header_keys) + f"# v_supply: {motor.v_supply}\n"
    return head + pd.DataFrame({"t": t, "u": u, "omega": w}).to_csv(index=False, float_format="%.7g")


def test_declared_ra_la_are_fixed_and_the_source_says_so():
    data = Data.from_frame(load_measurement(io.StringIO(_text(OTHER))))
    assert data.motor.Ra == 3.2 and data.motor.La == 2.4e-3
    assert data.motor_keys == ("Ra", "La")
    fit = fit_model(data)
    assert fit.model.params.Ra == 3.2 and fit.model.params.La == 2.4e-3
    assert "declared in the file (Ra = 3.2 ohm, La = 0.0024 H)" in fit.motor_source
    # what speed data determine (gain, time constant, friction voltage) comes out right for this motor
    p, q = fit.params, OTHER
    for f in (lambda m: m["Ks"] / (m["Ks"] ** 2 + m["B"] * 3.2), lambda m: m["Tc"] * 3.2 / m["Ks"]):
        assert f(p) == pytest.approx(f(q.as_dict()), rel=0.05)


def test_declared_ks_centres_the_prior_and_nothing_declared_falls_back_to_the_emg30():
    data = Data.from_frame(load_measurement(io.StringIO(_text(OTHER, ("Ra", "La", "Ks")))))
    fit = fit_model(data)
    assert fit.ks_prior == 0.9
    assert fit.params["Ks"] == pytest.approx(0.9, rel=0.1)
    plain = Data.from_frame(load_measurement(io.StringIO(_text(EMG30, ()))))
    base = fit_model(plain)
    assert base.ks_prior == EMG30.Ks
    assert base.motor_source.startswith("EMG30 datasheet values")


def test_prior_follows_the_model_passed_not_the_emg30():
    data = Data.from_frame(load_measurement(io.StringIO(_text(OTHER))))
    start = MotorModel(OTHER.replace(Ks=1.2))
    fit = fit_model(data, start)
    assert fit.ks_prior == 1.2


def test_json_motor_file(tmp_path):
    p = tmp_path / "motor.json"
    p.write_text(json.dumps({"Ra": 3.2, "La": 0.0024, "Ks": 0.9, "counts_per_rev": 2000.0}))
    m = motor_from_json(p)
    assert (m.Ra, m.La, m.Ks, m.counts_per_rev) == (3.2, 0.0024, 0.9, 2000)
    df = attach_motor(load_measurement(io.StringIO(_text(OTHER, ()))), m, str(p))
    params, src, keys = declared_motor(df.attrs)
    assert params.Ra == 3.2 and src == str(p) and "Ks" in keys
    data = Data.from_frame(df)
    assert data.motor.Ks == 0.9 and fit_model(data).ks_prior == 0.9


@pytest.mark.parametrize("content, message", [
    ("{not json", "is not valid JSON"),
    ("[1, 2]", "must hold one JSON object"),
    ('{"Rr": 3}', r"unknown key\(s\) \['Rr'\]"),
    ('{"Ra": -1}', r"Ra = -1.0 ohm is not a value a bench gives; accepted: 0.001 to 1000 ohm"),
    ('{"Ra": 1e300}', r"accepted: 0.001 to 1000 ohm"),
    ('{"counts_per_rev": 1e12}', r"accepted: 1 to 1e\+07 counts/rev"),
    ('{"Ra": "2.4"}', r"\['Ra'\] must be a number, got str"),
    ('{"Ra": true}', r"must be a number, got true/false"),
    ("[" * 100 + "]" * 100, "levels deep"),
])
def test_bad_json_motor_gets_one_clear_message(tmp_path, content, message):
    p = tmp_path / "m.json"
    p.write_text(content)
    with pytest.raises(DataFileError, match=message):
        motor_from_json(p)
    with pytest.raises(DataFileError, match="does not exist"):
        motor_from_json(tmp_path / "nope.json")


def test_unit_checks_compare_with_the_declared_motor():
    fast = EMG30.replace(Ks=0.1, Ra=1.0, Tc=0.005, J=5e-5)        # no-load 120 rad/s at 12 V
    text = _text(fast, ("Ra", "La", "Ks"), n_noise=0.0)
    df = load_measurement(io.StringIO(text))
    assert df["omega"].abs().max() > 60                              # past the EMG30's limit
    with pytest.raises(DataFileError, match="EMG30's no-load"):
        load_measurement(io.StringIO(text.replace("# Ks: 0.1\n", "").replace("# Ra: 1.0\n", "")
                                     .replace("# La: 0.0034\n", "")))
    # a torque-input drive is not judged against the EMG30's 1.3 N m
    t = np.arange(100) * 0.001
    big = "t,torque,theta\n" + "\n".join(f"{a:.3f},{150 * math.sin(a * 30):.4f},{a:.4f}" for a in t)
    assert load_measurement(io.StringIO(big)).attrs["input"] == "torque"
    with pytest.raises(DataFileError, match="declared motor's .* stall torque"):
        load_measurement(io.StringIO("# Ra: 7.1\n# Ks: 0.5\n" + big))


def test_a_speed_is_judged_by_the_declared_motor_only_when_it_declares_ks(tmp_path):
    """A 6 V gear motor with a small Ks (no-load 40 rad/s) declaring Ra and La but not Ks is not refused by
    the EMG30's Ks at its 6 V supply (11.8 rad/s): found by the held-out corpus (a valid run refused)."""
    small = EMG30.replace(Ks=0.15, Ra=3.6, La=0.0011, Tc=0.005, J=4e-4, v_supply=6.0)
    t, u, _ = excitation(np.random.default_rng(3), 20.0, 0.01)
    u = 0.5 * u                                                        # the 12 V excitation at 6 V
    w = simulate_arrays(MotorModel(small), u, t)["omega"]
    text = ("# Ra: 3.6\n# La: 0.0011\n# v_supply: 6.0\n"
            + pd.DataFrame({"t": t, "u": u, "omega": w}).to_csv(index=False, float_format="%.7g"))
    df = load_measurement(io.StringIO(text))
    assert df["omega"].abs().max() > 2.5 * 6.0 / EMG30.Ks           # past what the EMG30's Ks allows at 6 V
    with pytest.raises(DataFileError, match="declared motor's no-load"):
        load_measurement(io.StringIO("# Ks: 0.6\n" + text))           # a declared Ks is the bound


def test_bad_declared_value_names_the_key():
    with pytest.raises(DataFileError, match="metadata 'Ra' must be a number"):
        load_measurement(io.StringIO("# Ra: lots\n" + _text(EMG30, ())))
