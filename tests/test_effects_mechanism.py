"""The effects mechanism: add/remove without touching base code; neutral = the paper's model."""

import numpy as np
import pytest

from labkit import MotorModel, lab_motor, simulate
from labkit.motor.effects import REGISTRY, Effect, LoadTorque, Param, create
from labkit.motor.effects.base import register
from labkit.errors import ParameterError


def test_load_torque_shifts_steady_speed_by_the_predicted_amount():
    p = lab_motor()
    base = simulate(p, u=8.0, duration=2.0).omega.iloc[-1]
    model = MotorModel(p).with_effects(LoadTorque(T_load=-0.03))
    loaded = simulate(model, u=8.0, duration=2.0).omega.iloc[-1]
    # extra torque T shifts omega_ss by T Ra / (Ks^2 + B Ra)
    assert loaded - base == pytest.approx(-0.03 * p.Ra / (p.Ks**2 + p.B * p.Ra), rel=1e-4)


def test_adding_and_removing_an_effect_restores_the_base_model():
    m0 = MotorModel(lab_motor())
    m1 = m0.with_effects(LoadTorque(T_load=0.02))
    m2 = m1.without("load_torque")
    a = simulate(m0, u=6.0, duration=0.5).omega
    b = simulate(m2, u=6.0, duration=0.5).omega
    c = simulate(m1, u=6.0, duration=0.5).omega
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)
    assert m1.effect("load_torque").T_load == 0.02
    # same name replaces
    assert len(m1.with_effects(LoadTorque(T_load=0.01)).effects) == 1


def test_effect_parameters_are_validated():
    with pytest.raises(ParameterError, match=r"load_torque\.T_load = 3\.0 N m is outside"):
        LoadTorque(T_load=3.0)
    with pytest.raises(ParameterError, match="no parameter"):
        LoadTorque(torque=0.1)
    with pytest.raises(ParameterError, match="unknown effect 'wobble'"):
        create("wobble")


def test_a_new_effect_plugs_in_without_touching_base_code():
    @register
    class _ExtraViscous(Effect):
        name = "_test_extra_viscous"
        parameters = (Param("dB", "N m s/rad", 1e-3, (0.0, 1.0), (0.0, 1e-2)),)

        def apply(self, coef):
            coef.B_pos += self.dB
            coef.B_neg += self.dB

    try:
        p = lab_motor()
        m = MotorModel(p).with_effects(create("_test_extra_viscous", dB=2e-3))
        w = simulate(m, u=12.0, duration=3.0).omega.iloc[-1]
        expected = p.replace(B=p.B + 2e-3).steady_speed(12.0)
        assert w == pytest.approx(expected, rel=1e-4)
    finally:
        REGISTRY.pop("_test_extra_viscous", None)
