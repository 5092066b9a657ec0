"""The PI(D) controller: the fixed algorithm (shared with the firmware), limits, modes, switching."""

import math

import numpy as np
import pytest

from labkit.control.controller import PID
from labkit.errors import ParameterError, SignalError


class FakeClock:
    def __init__(self, t=0.0):
        self.t = t

    def __call__(self):
        return self.t


def reference_pid(Kc, Ti, Td, Ts, lo, hi, mode, Tt, sp, ys):
    """The contract written out independently, for comparison."""
    integ, y_prev, out = 0.0, None, []
    for y in ys:
        e = sp - y
        P = Kc * e
        D = 0.0 if y_prev is None else -Kc * Td * (y - y_prev) / Ts
        uu = P + integ + D
        u = min(max(uu, lo), hi)
        Ki = Kc * Ts / Ti
        if mode == "none":
            integ += Ki * e
        elif mode == "conditional":
            if not ((uu > hi and e > 0) or (uu < lo and e < 0)):
                integ += Ki * e
        else:
            integ += Ki * e + (Ts / (Tt or Ti)) * (u - uu)
        y_prev = y
        out.append(u)
    return np.array(out)


@pytest.mark.parametrize("mode", ["none", "conditional", "back-calculation"])
def test_matches_the_contract_on_a_random_measurement_sequence(mode):
    rng = np.random.default_rng(3)
    ys = np.cumsum(rng.normal(0, 3, 300))
    pid = PID(0.8, 0.15, Td=0.01, setpoint=12.0, output_limits=(-5, 5), anti_windup=mode, Tt=0.3 if mode != "none" else None)
    got = np.array([pid(float(y), dt=0.05) for y in ys])
    want = reference_pid(0.8, 0.15, 0.01, 0.05, -5, 5, mode, 0.3, 12.0, ys)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)


def test_first_step_by_hand():
    pid = PID(Kc=0.9, Ti=0.15, setpoint=10.0)
    assert pid(0.0, dt=0.05) == pytest.approx(9.0)
    assert pid.components == pytest.approx((9.0, 0.0, 0.0))
    assert pid.integral == pytest.approx(0.9 * 0.05 / 0.15 * 10)
    # second step: y = 4 -> P = 5.4, I = 3.0
    assert pid(4.0, dt=0.05) == pytest.approx(8.4)


def test_derivative_on_measurement_has_no_setpoint_kick():
    pid = PID(1.0, None, Td=0.1, setpoint=0.0)
    pid(2.0, dt=0.05)
    pid.setpoint = 50.0
    u = pid(2.0, dt=0.05)
    P, _, D = pid.components
    assert D == 0.0 and P == pytest.approx(48.0) and u == 12.0   # no derivative kick from the setpoint step
    pid(3.0, dt=0.05)
    assert pid.components[2] == pytest.approx(-1.0 * 0.1 * 1.0 / 0.05)


@pytest.mark.parametrize("mode", ["none", "conditional", "back-calculation"])
def test_output_never_leaves_the_limits(mode):
    rng = np.random.default_rng(11)
    pid = PID(5.0, 0.05, Td=0.02, output_limits=(-12, 12), anti_windup=mode)
    for k in range(2000):
        if k % 50 == 0:
            pid.setpoint = float(rng.uniform(-100, 100))
        u = pid(float(rng.normal(0, 40)), dt=float(rng.uniform(0.01, 0.1)))
        assert -12.0 <= u <= 12.0


def test_without_integral_time_there_is_no_integral():
    pid = PID(0.5, 0, setpoint=10.0)
    for _ in range(10):
        pid(0.0, dt=0.05)
    assert pid.integral == 0.0
    assert PID(0.5, None).Ti is None


def test_conditional_stops_integrating_only_when_pushing_further_into_saturation():
    pid = PID(1.0, 0.1, setpoint=100.0, output_limits=(-12, 12), anti_windup="conditional")
    pid(0.0, dt=0.05)          # u_unsat = 100 > 12, e > 0: frozen
    assert pid.integral == 0.0
    pid.setpoint = -100.0
    pid(0.0, dt=0.05)          # u_unsat = -100 < -12 and e < 0: frozen
    assert pid.integral == 0.0
    pid.setpoint = 5.0
    pid(0.0, dt=0.05)          # not saturated: integrates
    assert pid.integral == pytest.approx(1.0 * 0.05 / 0.1 * 5.0)


def test_none_winds_up_and_back_calculation_bleeds_it_off():
    runs = {}
    for mode in ("none", "back-calculation"):
        pid = PID(1.0, 0.1, setpoint=100.0, anti_windup=mode)
        for _ in range(20):
            pid(0.0, dt=0.05)
        runs[mode] = pid.integral
    assert runs["none"] == pytest.approx(20 * 0.5 * 100)
    assert runs["back-calculation"] < 0.2 * runs["none"]


def test_sample_time_from_the_injected_clock():
    clock = FakeClock(0.0)
    pid = PID(1.0, 0.5, setpoint=1.0, sample_time=0.05, time_fn=clock)
    clock.t = 0.05
    u1 = pid(0.0)
    i1 = pid.integral
    assert i1 == pytest.approx(1.0 * 0.05 / 0.5)
    clock.t = 0.07            # too early: same output, no update
    assert pid(0.5) == u1 and pid.integral == i1
    clock.t = 0.15            # 100 ms since the last update
    pid(0.0)
    assert pid.integral == pytest.approx(i1 + 1.0 * 0.10 / 0.5)


def test_bumpless_manual_to_auto():
    pid = PID(0.9, 0.15, setpoint=20.0, auto_mode=False)
    assert pid(14.0, dt=0.05) is None       # manual: remembers the measurement
    pid.set_auto_mode(True, last_output=7.3)
    u = pid(14.0, dt=0.05)
    assert u == pytest.approx(7.3, abs=1e-12)
    # and it then moves smoothly, not by a jump
    u2 = pid(14.1, dt=0.05)
    assert abs(u2 - u) < 0.9 * 0.2 + 0.9 * 0.05 / 0.15 * 6.0 + 1e-9


def test_switching_without_last_output_clears_the_integral():
    pid = PID(0.9, 0.15, setpoint=20.0)
    for _ in range(5):
        pid(0.0, dt=0.05)
    pid.auto_mode = False
    pid.auto_mode = True
    assert pid.integral == 0.0


def test_reset():
    pid = PID(0.9, 0.15, setpoint=20.0, Td=0.01)
    pid(1.0, dt=0.05)
    pid(2.0, dt=0.05)
    pid.reset()
    assert pid.integral == 0.0 and pid.last_output is None
    pid(5.0, dt=0.05)
    assert pid.components[2] == 0.0


@pytest.mark.parametrize(
    "kwargs, words",
    [
        ({"Kc": -1.0, "Ti": 0.1}, "Kc must be > 0"),
        ({"Kc": "fast", "Ti": 0.1}, "Kc must be a number"),
        ({"Kc": 1.0, "Ti": -0.1}, "Ti must be > 0"),
        ({"Kc": 1.0, "Ti": 0.1, "Td": -1}, "Td must be >= 0"),
        ({"Kc": 1.0, "Ti": 0.1, "output_limits": (12, -12)}, "umin < umax"),
        ({"Kc": 1.0, "Ti": 0.1, "output_limits": 12}, "pair"),
        ({"Kc": 1.0, "Ti": 0.1, "anti_windup": "clamp-it"}, "anti_windup must be one of"),
        ({"Kc": 1.0, "Ti": 0.1, "sample_time": 0}, "sample_time must be a positive"),
        ({"Kc": 1.0, "Ti": 0.1, "Tt": -2}, "Tt must be a positive"),
        ({"Kc": math.nan, "Ti": 0.1}, "finite"),
    ],
)
def test_bad_settings_raise_clear_errors(kwargs, words):
    with pytest.raises(ParameterError, match=words):
        PID(**kwargs)


def test_bad_calls_raise_clear_errors():
    pid = PID(1.0, 0.1)
    with pytest.raises(ParameterError, match="dt must be a positive"):
        pid(1.0, dt=0.0)
    with pytest.raises(SignalError, match="finite speed"):
        pid(float("nan"), dt=0.05)


def test_mode_aliases():
    assert PID(1.0, 0.1, anti_windup="back_calculation").anti_windup == "back-calculation"
    assert PID(1.0, 0.1, anti_windup="Conditional").anti_windup == "conditional"


# --- edges found by mutation testing (make mutate) ------------------------------------------
def test_zero_and_negative_gain_are_rejected():
    for kc in (0, -0.5):
        with pytest.raises(ParameterError, match="Kc must be > 0"):
            PID(kc, 0.15)


@pytest.mark.parametrize("limits, words", [
    ((math.nan, 12.0), "output_limits umin must be a number"),
    ((-12.0, True), "output_limits umax must be a number"),
    ((5.0, 5.0), "umin < umax"),
    ((6.0, 5.0), "umin < umax"),
])
def test_bad_output_limits(limits, words):
    with pytest.raises(ParameterError, match=words):
        PID(0.5, 0.15, output_limits=limits)


def test_saturated_says_whether_the_last_output_was_clamped_either_way():
    pid = PID(0.5, 0.15, setpoint=10.0, output_limits=(-2.0, 4.0))
    assert pid.saturated is False                      # no output yet
    assert pid(9.0, dt=0.05) == 0.5 and pid.saturated is False
    assert pid(0.0, dt=0.05) == 4.0 and pid.saturated is True        # above umax
    pid.reset()
    pid.setpoint = -20.0
    assert pid(0.0, dt=0.05) == -2.0 and pid.saturated is True       # below umin


def test_reset_clears_every_term():
    pid = PID(0.5, 0.15, Td=0.01, setpoint=10.0)
    pid(0.0, dt=0.05)
    pid(3.0, dt=0.05)
    assert all(c != 0.0 for c in pid.components)
    pid.reset()
    assert pid.components == (0.0, 0.0, 0.0)
    assert (pid.integral, pid.last_output, pid.u_unsat, pid.saturated) == (0.0, None, None, False)


def test_switch_to_auto_without_a_manual_measurement_puts_the_whole_output_in_the_integral():
    pid = PID(0.9, 0.15, setpoint=20.0, auto_mode=False)
    pid.set_auto_mode(True, last_output=7.3)           # no pid(y) in manual: P is taken as 0
    assert pid.integral == 7.3 and pid.last_output == 7.3
    p_only = PID(0.9, None, setpoint=20.0, auto_mode=False)
    p_only(14.0)
    p_only.set_auto_mode(True, last_output=7.3)        # no integral action: nothing to preload
    assert p_only.integral == 0.0
    assert p_only(14.0, dt=0.05) == pytest.approx(0.9 * 6.0, abs=1e-12)


def test_conditional_integration_stops_below_the_lower_limit_for_a_small_negative_error():
    pid = PID(2.0, 0.1, setpoint=5.0, output_limits=(0.0, 12.0), anti_windup="conditional")
    assert pid(5.5, dt=0.05) == 0.0                    # P = -1 V: clamped at 0 V, e = -0.5 rad/s
    assert pid.integral == 0.0                         # pushing further into the limit: frozen
    free = PID(2.0, 0.1, setpoint=5.0, output_limits=(0.0, 12.0), anti_windup="none")
    free(5.5, dt=0.05)
    assert free.integral == pytest.approx(2.0 * 0.05 / 0.1 * -0.5, abs=1e-15)


def test_clock_updates_at_exactly_one_sample_time_and_not_before():
    clock = FakeClock(0.0)
    pid = PID(0.5, 0.25, setpoint=10.0, sample_time=0.0625, time_fn=clock)   # binary-exact times
    clock.t = 0.0625
    u1 = pid(0.0)
    clock.t = 0.0625 + 0.03125                          # half a period: the last output again
    assert pid(8.0) == u1
    clock.t = 0.125                                     # exactly one period after the update
    u2 = pid(8.0)
    assert u2 == pytest.approx(0.5 * 2.0 + 0.5 * 0.0625 / 0.25 * 10.0, abs=1e-12) and u2 != u1


def test_no_time_passed_and_no_sample_time_integrates_nothing():
    clock = FakeClock(1.0)
    pid = PID(0.5, 0.25, setpoint=10.0, sample_time=None, time_fn=clock)
    assert pid(0.0) == pytest.approx(5.0, abs=1e-12)   # dt = 0 is taken as 1e-16 s
    assert abs(pid.integral) < 1e-12


def test_defaults_are_setpoint_zero_and_the_12_volt_supply():
    pid = PID(0.5, 0.15)
    assert pid.setpoint == 0.0
    assert pid(-100.0, dt=0.05) == 12.0
    pid.reset()
    assert pid(100.0, dt=0.05) == -12.0


def test_tunings_of_the_wrong_length_or_type_are_one_clear_error():
    pid = PID(0.5, 0.15)
    for bad in ((0.5, 0.15), (0.5, 0.15, 0.0, 1.0), 0.5):
        with pytest.raises(ParameterError, match=r"tunings must be \(Kc, Ti, Td\)"):
            pid.tunings = bad
    pid.tunings = (0.7, 0.2, 0.0)
    assert pid.tunings == (0.7, 0.2, 0.0)


@pytest.mark.parametrize("dt", [float("nan"), float("inf"), 0.0, -0.05, True, "0.05"])
def test_a_given_dt_must_be_a_positive_finite_number(dt):
    with pytest.raises(ParameterError, match="dt must be a positive number of seconds"):
        PID(0.5, 0.15)(1.0, dt=dt)


def test_two_calls_at_the_same_clock_time_use_a_tiny_period_not_zero():
    clock = FakeClock(2.0)
    pid = PID(0.5, 0.25, Td=0.01, setpoint=10.0, sample_time=None, time_fn=clock)
    pid(0.0)
    assert pid(1.0) == -12.0          # D = -Kc Td dy / 1e-16 s: hugely negative, clamped (no ZeroDivisionError)


def test_conditional_integration_keeps_integrating_out_of_the_upper_limit():
    """Above umax with a negative error the integral must run (it brings the output back)."""
    pid = PID(1.0, 0.1, setpoint=5.0, output_limits=(0.0, 12.0), anti_windup="conditional", auto_mode=False)
    pid(20.0)                                            # manual, speed far above the setpoint
    pid.set_auto_mode(True, last_output=12.0)            # I = 12 - Kc (5 - 20) = 27 V
    assert pid.integral == 27.0
    assert pid(6.0, dt=0.05) == 12.0                     # P + I = -1 + 27 = 26 V: clamped
    assert pid.integral == pytest.approx(27.0 - 0.5, abs=1e-12)   # Ki e = 1 * 0.05 / 0.1 * -1


def test_a_missing_limit_means_unbounded_on_that_side():
    pid = PID(1.0, None, setpoint=0.0, output_limits=(None, 12.0))
    assert pid(100.0, dt=0.05) == -100.0
    assert PID(1.0, None, setpoint=0.0, output_limits=(-12.0, None))(-100.0, dt=0.05) == 100.0


def test_conditional_integration_at_exactly_the_limit_still_integrates():
    pid = PID(1.0, 0.1, setpoint=12.0, output_limits=(-12.0, 12.0), anti_windup="conditional")
    assert pid(0.0, dt=0.05) == 12.0 and pid.u_unsat == 12.0     # on the limit, not beyond it
    assert pid.integral == pytest.approx(0.5 * 12.0, abs=1e-12)


def test_conditional_integration_keeps_integrating_up_from_below_the_lower_limit():
    pid = PID(1.0, 0.1, setpoint=5.0, output_limits=(0.0, 12.0), anti_windup="conditional", auto_mode=False)
    pid(-20.0)
    pid.set_auto_mode(True, last_output=0.0)            # I = 0 - Kc (5 + 20) = -25 V
    assert pid(4.5, dt=0.05) == 0.0                     # P + I = 0.5 - 25: clamped at 0 V
    assert pid.integral == pytest.approx(-25.0 + 0.5 * 0.5, abs=1e-12)   # e = +0.5 pulls it back up


def test_tt_can_be_set_back_to_none():
    pid = PID(0.5, 0.15, anti_windup="back-calculation", Tt=0.3)
    pid.Tt = None                                       # back to Tt = Ti
    assert pid.Tt is None


def test_conditional_integration_stops_above_the_upper_limit_for_a_small_positive_error():
    pid = PID(1.0, 0.1, setpoint=5.0, output_limits=(0.0, 12.0), anti_windup="conditional", auto_mode=False)
    pid.set_auto_mode(True, last_output=12.0)            # no manual measurement: I = 12 V
    assert pid(4.5, dt=0.05) == 12.0 and pid.u_unsat == 12.5   # e = +0.5: pushing further into the limit
    assert pid.integral == 12.0                          # frozen
