"""Declared values are evidence (issue 17, part 3): ``# fixed:`` holds declared values in every fit of the
search, a declared value the fit moves beyond its uncertainty is reported, both channels are reported.

The gear-motor file comes from the independent simulator (tests/refsim): its gearbox passes only
``eta = Kt / Ke`` = 0.62 of the motor torque, which labkit's model (one ``Ks``) cannot say, so a fit with
the current logged moves ``J`` to about ``J / eta``; the file declares the true ``J``, as lesson 02 would.
"""

import pytest

from labkit.cli.app import main
from labkit.discovery import rule
from labkit.discovery.declared import contradictions
from labkit.discovery.search import diagnose
from labkit.errors import DataFileError
from labkit.fitting.add_effect import fit_with_effect
from labkit.fitting.output_error import fit_model
from labkit.measurement.data import as_data
from labkit.measurement.files import load_measurement
from labkit.discovery.mystery import make_mystery
from labkit.measurement.files import write_measurement
from refsim.corpus import Spec, build_one


@pytest.fixture(scope="module")
def gear(tmp_path_factory):
    """(folder, the refsim run's text, its output-shaft truth) of a 6 V 100:1 gear motor with the current
    logged, 10 ms samples, no effect (a spec of its own: not a file of the reference corpus)."""
    folder = tmp_path_factory.mktemp("gear")
    (name, entry), = build_one(Spec("declared-test__speed_current__10ms__gm6v100", (), "gm6v100",
                                    "speed_current", 0.01, True), folder).items()
    return folder, (folder / name).read_text(encoding="utf-8"), entry["motor_params"]


def with_header(gear, name, lines):
    folder, text, _ = gear
    path = folder / name
    path.write_text("".join(f"# {line}\n" for line in lines) + text, encoding="utf-8")
    return path


def test_the_fit_moves_a_declared_inertia_to_j_over_eta_and_says_so(gear):
    truth = gear[2]
    eta = truth["Kt"] / truth["Ke"]
    assert eta < 0.7
    data = as_data(load_measurement(with_header(gear, "declared.csv", [f"J: {truth['J']}"])))
    fit = fit_model(data)
    found = contradictions(data, fit)
    assert set(found) == {"J"}, found
    assert found["J"]["declared"] == truth["J"]
    assert found["J"]["fitted"] / truth["J"] == pytest.approx(1 / eta, rel=0.1)
    assert found["J"]["unit"] == "kg m^2" and found["J"]["stderr"] > 0
    # declaring what the fit needs contradicts nothing
    data = as_data(load_measurement(with_header(gear, "agreed.csv", [f"J: {fit.params['J']:.6g}"])))
    assert contradictions(data, fit_model(data)) == {}


def test_fixed_holds_the_declared_values_in_every_fit_of_the_search(gear):
    truth = gear[2]
    path = with_header(gear, "fixed.csv", [f"J: {truth['J']}", "fixed: J, Ra"])
    data = as_data(load_measurement(path))
    assert data.fixed == ("J", "Ra")
    d = diagnose(data, candidates=["load_torque", "delay"], max_effects=2)
    fits = [d.baseline] + [c.fit for c in d.candidates] + [c.fit for c in d.chain]
    for f in fits:
        assert f.params["J"] == truth["J"] and f.stderr["J"] == 0.0
        assert f.params["Ra"] == truth["Ra"]
        assert {"J", "Ra"} <= set(f.held)
    assert d.baseline.k == 3            # Ks, B, Tc: the current is logged, but Ra is held too
    assert "J" not in d.contradicts and "Ra" not in d.contradicts
    # held at the true inertia, the model without the gear's efficiency cannot follow the run: it says so
    assert d.unexplained is not None, d.report()
    j = d.to_json()
    assert j["unexplained"]["ratio"] > rule.NOISE_RATIO and j["unexplained"]["where"]
    assert j["baseline"]["params"]["J"] == truth["J"]


def test_fixed_holds_in_an_effect_fit_too():
    df, _ = make_mystery("load_torque", 33, n_samples=1500)
    df.attrs.update({"j": 8e-4, "fixed": "J"})
    data = as_data(df)
    base = fit_model(data)
    assert base.params["J"] == 8e-4 and "J" in base.held
    assert fit_with_effect(data, base, "load_torque").params["J"] == 8e-4


def test_both_channels_are_reported(gear):
    data = as_data(load_measurement(with_header(gear, "plain.csv", [])))
    d = diagnose(data, candidates=["delay"], max_effects=1)
    j = d.to_json()
    assert j["baseline"]["rmse_current"] > 0 and j["candidates"][0]["rmse_current"] > 0
    chans = j["residual"]["channels"]
    assert set(chans) == {"speed", "current"}
    assert chans["current"]["unit"] == "A" and chans["current"]["floor"] == pytest.approx(
        data.current_noise_std(), rel=1e-6)
    text = d.report()
    assert "RMSE i [A]" in text and "current" in text and "against a noise floor of" in text


@pytest.mark.parametrize("line, message", [
    ("fixed: J, Foo", "'Foo', which is not a motor parameter"),
    ("fixed: Tc", "holds 'Tc', but the file declares no value for it; add a line '# Tc:"),
])
def test_a_fixed_key_that_is_unknown_or_not_declared_is_one_clear_line(gear, line, message, capsys):
    path = with_header(gear, "bad.csv", ["J: 5e-4", line])
    with pytest.raises(DataFileError, match=message.replace("(", r"\(").replace("'", "'")):
        as_data(load_measurement(path))
    assert main(["diagnose", str(path)]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1 and "Traceback" not in err


def test_fixed_is_read_whatever_the_spelling(tmp_path):
    df, _ = make_mystery("none", 34, n_samples=400)
    path = write_measurement(df, tmp_path / "m.csv", {**df.attrs, "J": 8e-4, "Ks": 0.5, "fixed": "j ks"})
    data = as_data(load_measurement(path))
    assert data.fixed == ("J", "Ks")


def test_a_torque_input_run_says_it_cannot_hold_values(tmp_path, capsys):
    import numpy as np

    t = np.arange(2000) * 1e-3
    tau = 0.2 * np.sign(np.sin(2 * np.pi * t))
    theta = np.cumsum(np.cumsum(tau - 0.05 * np.sign(np.sin(2 * np.pi * t))) * 1e-3) * 1e-3
    path = tmp_path / "torque.csv"
    rows = "\n".join(f"{a:.6g},{b:.6g},{c:.8g}" for a, b, c in zip(t, tau, theta))
    path.write_text(f"# J: 0.001\n# fixed: J\nt,torque,theta\n{rows}\n", encoding="utf-8")
    with pytest.raises(DataFileError, match="this run's input is a torque"):
        diagnose(load_measurement(path))
    assert main(["diagnose", str(path)]) == 2
    err = capsys.readouterr().err
    assert "remove the '# fixed:' line" in err and err.count("\n") == 1
