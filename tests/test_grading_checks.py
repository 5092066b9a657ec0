"""The grader's effect-parameter check on hand-made keys and claims (no class to simulate).

Pins the edges that mutation testing (`make mutate`) found unguarded: a claimed value on
the bound of its possible range, and the relative tolerance ``rtol |true|``.
"""

from __future__ import annotations

from types import SimpleNamespace

from labkit.instructor.grading_lessons import EFFECT_PARAM_TOLERANCES, _effect_param_outcome


def outcome(effect, truth, claimed_params):
    ctx = SimpleNamespace(values={"effect_params": claimed_params})
    return _effect_param_outcome(ctx, {"effect": effect, "params": truth}, effect)


def test_a_value_on_the_bound_of_its_range_is_inside_it():
    # deadzone u_dead may be 0 V to 6 V (labkit.motor.effects.driver); 0 V is allowed
    o = outcome("deadzone", {"u_dead": 0.0}, {"u_dead": 0.0})
    assert o.passed, o.reason
    o = outcome("deadzone", {"u_dead": 0.0}, {"u_dead": -0.01})
    assert not o.passed and "outside its possible range (0.0, 6.0)" in o.reason


def test_the_tolerance_is_relative_to_the_true_value():
    rtol, _ = EFFECT_PARAM_TOLERANCES["T_load"]
    assert rtol == 0.35
    truth = {"T_load": 0.02}                                     # [N m]
    assert outcome("load_torque", truth, {"T_load": 0.026}).passed          # 30 % off: within 35 %
    o = outcome("load_torque", truth, {"T_load": 0.03})                     # 50 % off
    assert not o.passed and "allowed +/-0.007" in o.reason


def test_a_claim_for_the_wrong_effect_or_without_numbers_fails():
    ctx = SimpleNamespace(values={"effect_params": {"u_dead": 0.6}})
    o = _effect_param_outcome(ctx, {"effect": "delay", "params": {"t_delay": 0.02}}, "deadzone")
    assert not o.passed and "wrong effect" in o.reason
    o = outcome("deadzone", {"u_dead": 0.6}, {"u_dead": "0.6"})
    assert not o.passed and "u_dead missing or not a number" in o.reason


def test_a_ripple_component_is_judged_against_the_ripple_magnitude():
    """T_sin, T_cos: atol = rtol * sqrt(T_sin^2 + T_cos^2), so a component whose true value is 0 may be
    off by 35 % of the magnitude, not by any amount."""
    truth = {"T_sin": 0.01, "T_cos": 0.0}                        # [N m]
    assert outcome("position_ripple", truth, {"T_sin": 0.01, "T_cos": 0.003}).passed
    o = outcome("position_ripple", truth, {"T_sin": 0.01, "T_cos": 0.005})
    assert not o.passed and "T_cos" in o.reason and "allowed +/-0.0035" in o.reason


def test_the_upper_bound_of_the_range_is_inside_it_too():
    assert outcome("deadzone", {"u_dead": 6.0}, {"u_dead": 6.0}).passed


def test_the_encoder_count_phase_wraps_around():
    """count_phase is a fraction of a count: 0.98 and 0.02 are 0.04 apart (atol 0.1), not 0.96."""
    truth = {"count_phase": 0.98, "counts_per_rev": 360.0}
    assert outcome("encoder_quantization", truth, {"count_phase": 0.02, "counts_per_rev": 360.0}).passed
    o = outcome("encoder_quantization", truth, {"count_phase": 0.5, "counts_per_rev": 360.0})
    assert not o.passed and "count_phase" in o.reason


def test_a_value_above_the_range_is_named_as_outside_it():
    o = outcome("deadzone", {"u_dead": 6.0}, {"u_dead": 7.0})
    assert not o.passed and "u_dead 7 is outside its possible range (0.0, 6.0)" in o.reason
