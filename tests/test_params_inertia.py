"""Parameters (validation, derived quantities) and the load-inertia helpers."""

import math

import pytest

from labkit import EMG30, MotorParams, lab_motor
from labkit.errors import ParameterError
from labkit.motor.inertia import Load, disc, estimate_inertia, motor_inertia, paper_load, parallel_axis, plate
from labkit.motor.params import SOURCES, UNITS, parameter_table


def test_every_default_names_a_source_and_unit():
    for name in UNITS:
        assert SOURCES[name]
    table = parameter_table()
    assert set(table.index) == set(UNITS)


def test_emg30_defaults_reproduce_the_datasheet_no_load_speed():
    # datasheet: 216 rpm no-load at 12 V; the SimTwo parameter set gives ~209 rpm (3 % off)
    rpm = EMG30.steady_speed(12.0) * 60 / (2 * math.pi)
    assert rpm == pytest.approx(216, rel=0.05)


def test_lab_load_time_constant_is_the_papers_150_ms():
    assert lab_motor().tau_mechanical == pytest.approx(0.150, rel=0.1)


@pytest.mark.parametrize("field,value,match", [
    ("J", -1e-3, r"J must be > 0 .*got -0\.001.*cannot be negative"),
    ("J", 0.0, r"J must be > 0"),
    ("Ra", 0.0, r"Ra must be > 0 .*got 0\.0.*resistance"),
    ("La", -1.0, r"La must be > 0"),
    ("B", -1e-4, r"B must be >= 0"),
    ("Tc", -0.1, r"Tc must be >= 0"),
    ("Ks", float("nan"), r"Ks must be finite"),
    ("J", "0.001", r"J must be a number .*'0\.001'"),
    ("counts_per_rev", 360.5, r"whole number"),
])
def test_bad_parameters_are_rejected_with_the_value(field, value, match):
    with pytest.raises(ParameterError, match=match):
        MotorParams(**{field: value})


def test_replace_validates_and_rejects_unknown_names():
    with pytest.raises(ParameterError, match="unknown motor parameter"):
        EMG30.replace(inertia=1.0)
    with pytest.raises(ParameterError):
        EMG30.replace(J=-1.0)
    assert EMG30.replace(J=1e-3).J == 1e-3


def test_steady_speed_dead_band_and_sign():
    p = EMG30
    v0 = p.Tc * p.Ra / p.Ks
    assert p.steady_speed(0.99 * v0) == 0.0
    assert p.steady_speed(1.01 * v0) > 0.0
    assert p.steady_speed(-6.0) == -p.steady_speed(6.0)


def test_disc_plate_parallel_axis_formulas():
    assert disc(2.0, 0.5) == pytest.approx(0.5 * 2.0 * 0.25)
    assert plate(1.2, 0.3, 0.4) == pytest.approx(1.2 * (0.09 + 0.16) / 12)
    assert parallel_axis(0.01, 2.0, 0.1) == pytest.approx(0.01 + 0.02)


def test_load_sums_its_parts_and_round_trips():
    load = paper_load()
    expected = disc(0.14, 0.15) + 2 * parallel_axis(plate(0.15, 0.10, 0.05), 0.15, 0.11)
    assert load.J == pytest.approx(expected)
    again = Load.from_dict(load.to_dict())
    assert again.J == pytest.approx(load.J)
    assert list(load.table()["part"])[-1] == "total J_load"


@pytest.mark.parametrize("call,match", [
    (lambda: disc(-0.14, 0.15), r"m \(disc mass\) must be > 0 \[kg\], got -0\.14"),
    (lambda: plate(0.15, -0.1, 0.05), r"a \(plate side\) must be > 0 \[m\], got -0\.1"),
    (lambda: parallel_axis(0.0, 0.1, -0.2), r"r_p \(axis offset\) must be >= 0"),
    (lambda: disc(float("nan"), 0.1), r"finite number"),
    (lambda: Load().add_disc("record", m=-1, r=0.1), r"got -1"),
])
def test_negative_mass_or_size_is_one_clear_error(call, match):
    with pytest.raises(ParameterError, match=match):
        call()


def test_motor_inertia_and_its_error_names_the_numbers():
    assert motor_inertia(6e-3, 5.5e-3) == pytest.approx(5e-4)
    with pytest.raises(ParameterError, match=r"0\.004 - 0\.0055175 = .* is not positive.*re-check"):
        motor_inertia(0.004, paper_load().J)


def test_estimate_inertia_inverts_the_time_constant():
    p = lab_motor()
    assert estimate_inertia(p.tau_mechanical, p.Ra, p.Ks, p.B) == pytest.approx(p.J)


def test_load_from_bad_dict():
    with pytest.raises(ParameterError, match="kind 'cube'"):
        Load.from_dict({"parts": [{"kind": "cube", "m": 1}]})
    with pytest.raises(ParameterError, match=r"lacks \['r'\]"):
        Load.from_dict({"parts": [{"kind": "disc", "m": 1}]})
