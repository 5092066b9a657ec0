"""The grader's effect-parameter check on hand-made keys and claims (no class to simulate).

Pins the edges that mutation testing (`make mutate`) found unguarded: a claimed value on
the bound of its possible range, and the relative tolerance ``rtol |true|``.
"""

from __future__ import annotations

from types import SimpleNamespace

import pytest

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


def test_a_nuisance_parameter_listed_first_does_not_stop_the_others_being_checked():
    """The key lists latch_offset (not compared) before count_phase: count_phase is still judged."""
    truth = {"latch_offset": 0.001, "counts_per_rev": 360.0, "count_phase": 0.3}
    assert outcome("encoder_quantization", truth, {"counts_per_rev": 360.0, "count_phase": 0.3}).passed
    o = outcome("encoder_quantization", truth, {"counts_per_rev": 360.0, "count_phase": 0.8})
    assert not o.passed and "count_phase" in o.reason


class _Grader:
    """The part of the grader a lesson function uses: the cache (here: always recompute)."""

    keys = None

    def cached(self, name, path, fn):
        return fn(path)


@pytest.fixture(scope="module")
def delayed_step(tmp_path_factory):
    """The lesson's 2 V -> 10 V step recorded at 50 ms from the lab motor with 0.1 s of dead time:
    (file, {method: FOPDT} as the grader identifies it)."""
    from labkit import MotorModel, lab_motor
    from labkit.hardware.connect import open_motor
    from labkit.fitting.fopdt import identify_step
    from labkit.instructor.grading_lessons import read_table
    from labkit.motor.effects import create

    path = tmp_path_factory.mktemp("imc") / "step.csv"
    with open_motor(None, record=path, model=MotorModel(lab_motor(), (create("delay", t_delay=0.1),))) as motor:
        motor.set_voltage(2.0)
        for s in motor.samples(3.0):
            if s.t >= 1.0 and s.u != 10.0:
                motor.set_voltage(10.0)
    return path, {m.method: m for m in identify_step(read_table(path)).methods}


def grade_imc(path, kc, ti, tau_cl):
    from labkit.instructor.grading_core import LessonContext
    from labkit.instructor.grading_lessons import TOLERANCES, grade_imc_tuning

    ctx = LessonContext("04-imc-tuning", {"Kc": kc, "Ti": ti, "tau_cl": tau_cl}, [path], ["runs/step.csv"],
                        _Grader(), path.parent, TOLERANCES)
    return grade_imc_tuning(ctx)


def test_imc_gains_tuned_with_the_identified_dead_time_are_accepted(delayed_step):
    """A step with 0.1 s of dead time (tau ~ 0.16 s): Eq. (7) with a method's own td gives a Kc far
    (> 20 %) from the td = 0 one, and both are what a student may have done; each passes and the
    reason names the candidate used."""
    from labkit.control.tuning import imc_tuning

    path, methods = delayed_step
    tau_cl = 0.2                                                    # [s]
    ls = methods["least squares"]
    assert 0.05 < ls.td < 0.15                                      # the dead time is seen
    kc_td = imc_tuning(ls.K, ls.tau, ls.td, tau_cl=tau_cl).Kc
    assert all(abs(kc_td / imc_tuning(m.K, m.tau, 0.0, tau_cl=tau_cl).Kc - 1) > 0.2 for m in methods.values())

    def grade(kc, ti):
        return grade_imc(path, kc, ti, tau_cl)

    out = grade(kc_td, ls.tau)
    assert out["Kc"].passed and f"(least squares, td={ls.td:.3g} s)" in out["Kc"].reason, out["Kc"].reason
    assert out["Ti"].passed
    out = grade(imc_tuning(ls.K, ls.tau, 0.0, tau_cl=tau_cl).Kc, ls.tau)           # the paper's td = 0
    assert out["Kc"].passed and "(least squares, td=0)" in out["Kc"].reason, out["Kc"].reason
    assert not grade(0.7 * kc_td, ls.tau)["Kc"].passed                            # and not any number


def test_the_count_phase_distance_is_the_shorter_way_round_from_either_side():
    truth = {"count_phase": 0.3, "counts_per_rev": 360.0}
    assert outcome("encoder_quantization", truth, {"count_phase": 0.38, "counts_per_rev": 360.0}).passed
    for claimed in (0.7, 0.9, 0.02):                 # 0.4, 0.4 and 0.28 of a count away
        o = outcome("encoder_quantization", truth, {"count_phase": claimed, "counts_per_rev": 360.0})
        assert not o.passed and "count_phase" in o.reason
    # a key given as an unwrapped phase (2.3 counts = 0.3): 0.25 is 0.05 away
    assert outcome("encoder_quantization", {"count_phase": 2.3, "counts_per_rev": 360.0},
                   {"count_phase": 0.25, "counts_per_rev": 360.0}).passed


def test_a_parameter_without_a_listed_tolerance_is_judged_at_35_percent_of_its_value():
    """A key parameter that EFFECT_PARAM_TOLERANCES does not list (a newer effect's): rtol 0.35, no
    absolute floor."""
    assert "T_extra" not in EFFECT_PARAM_TOLERANCES
    truth = {"T_load": 0.02, "T_extra": 0.004}                                  # [N m]
    assert outcome("load_torque", truth, {"T_load": 0.02, "T_extra": 0.005}).passed      # 25 % off
    o = outcome("load_torque", truth, {"T_load": 0.02, "T_extra": 0.006})                # 50 % off
    assert not o.passed and "T_extra" in o.reason and "allowed +/-0.0014" in o.reason


def test_a_ripple_component_missing_from_the_key_counts_as_zero():
    """Only T_sin in the key: the ripple magnitude is |T_sin|, so T_sin may be off by 35 % of it."""
    truth = {"T_sin": 0.01}
    assert outcome("position_ripple", truth, {"T_sin": 0.013}).passed
    o = outcome("position_ripple", truth, {"T_sin": 0.02})
    assert not o.passed and "allowed +/-0.0035" in o.reason


def test_imc_gains_from_the_percent_gain_are_named_as_that_mistake(delayed_step):
    """Eq. (7) with the percent gain K%/% in place of K [(rad/s)/V]: Kc off by K / K%, and the reason
    says so."""
    from labkit.control.tuning import imc_tuning

    path, methods = delayed_step
    m = methods["63.2%"]
    kc = imc_tuning(m.K_percent, m.tau, 0.0, tau_cl=0.2).Kc
    assert abs(m.K / m.K_percent - 1) > 0.5                         # far from the right gain
    o = grade_imc(path, kc, m.tau, 0.2)["Kc"]
    assert not o.passed and "looks like Eq. (7) with the percent gain" in o.reason, o.reason


def test_every_bad_parameter_is_named_not_only_the_first():
    """The reason lists each parameter that fails: missing, outside its range, or too far from the key."""
    truth = {"dTc": 0.01, "dB": 0.004}
    o = outcome("asymmetric_friction", truth, {"dB": 0.008})                     # dTc missing, dB 100 % off
    assert not o.passed and "dTc missing or not a number" in o.reason and "dB 0.008 vs key 0.004" in o.reason
    o = outcome("asymmetric_friction", truth, {"dTc": -2.0, "dB": 0.008})        # dTc outside its range
    assert not o.passed and "dTc -2 is outside its possible range" in o.reason and "dB 0.008 vs key" in o.reason
