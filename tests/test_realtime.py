"""The host-side fixed-period loop (labkit.control.realtime), on a fake clock: no test sleeps."""

from __future__ import annotations

import math

import numpy as np
import pytest

from labkit.errors import DeadlineMissed, ParameterError, SignalError
from labkit.control.realtime import RealTimeLoop, run_host_loop
from labkit.hardware.simdevice import SimulatedMotor


class FakeClock:
    """A monotonic clock that only moves when someone sleeps or works.

    ``sleep(s)`` advances it by ``s`` plus a fixed ``overshoot`` (the OS wakes a
    little late); ``work(s)`` stands for the loop body's computing time.
    """

    def __init__(self, start: float = 1000.0, overshoot: float = 0.0, short: float = 0.0) -> None:
        self.now = start
        self.overshoot = overshoot
        self.short = short          # a sleep that returns early by this much (signals, coarse timers)
        self.sleeps = 0

    def __call__(self) -> float:
        return self.now

    def sleep(self, seconds: float) -> None:
        assert seconds > 0, "the loop asked to sleep a non-positive time"
        self.sleeps += 1
        self.now += max(seconds - self.short, 1e-6) + self.overshoot

    def work(self, seconds: float) -> None:
        self.now += seconds


def test_absolute_deadlines_do_not_drift_but_a_sleep_loop_does():
    Ts, work, n = 0.05, 0.012, 1000
    clock = FakeClock(overshoot=1e-4)
    loop = RealTimeLoop(Ts, n=n, clock=clock, sleep=clock.sleep)
    for _tick in loop:
        clock.work(work)
    late = loop.stats.lateness()
    assert late.max() < 2e-4                    # each start within the sleep overshoot of k Ts
    assert abs(late[-1]) < 2e-4                 # no drift after 1000 periods
    assert loop.stats.n_missed == 0

    # the naive loop on the same clock: work, then sleep(Ts)
    naive = FakeClock(overshoot=1e-4)
    t0, starts = naive(), []
    for _ in range(n):
        starts.append(naive() - t0)
        naive.work(work)
        naive.sleep(Ts)
    drift = starts[-1] - (n - 1) * Ts
    assert drift == pytest.approx((n - 1) * (work + 1e-4), rel=1e-6)   # 12 s behind after 50 s
    assert np.percentile(np.abs(np.diff(starts) - Ts), 99) > 50 * np.percentile(np.abs(loop.stats.period_errors()), 99)


def test_ticks_report_period_number_scheduled_time_and_dt():
    clock = FakeClock()
    loop = RealTimeLoop(0.1, duration=0.5, clock=clock, sleep=clock.sleep)
    ticks = list(loop)
    assert [t.k for t in ticks] == [0, 1, 2, 3, 4]
    assert [round(t.t, 9) for t in ticks] == [0.0, 0.1, 0.2, 0.3, 0.4]
    assert all(t.dt == pytest.approx(0.1) and t.late == pytest.approx(0.0) for t in ticks)


def test_a_late_start_within_a_period_runs_at_once_and_is_reported():
    clock = FakeClock()
    loop = RealTimeLoop(0.05, n=6, clock=clock, sleep=clock.sleep)
    for tick in loop:
        if tick.k == 2:
            clock.work(0.08)          # overruns period 3's start by 30 ms
    stats = loop.stats
    assert stats.ks == [0, 1, 2, 3, 4, 5]       # nothing skipped
    assert [(m.k, m.skipped) for m in stats.missed] == [(3, False)]
    assert stats.missed[0].late == pytest.approx(0.03)
    # the grid is not moved: period 4 starts on time again
    assert stats.lateness()[4] == pytest.approx(0.0)


def test_an_overrun_of_whole_periods_skips_them_on_the_original_grid():
    clock = FakeClock()
    loop = RealTimeLoop(0.05, n=10, clock=clock, sleep=clock.sleep)
    seen = []
    for tick in loop:
        seen.append((tick.k, round(tick.dt, 9)))
        if tick.k == 3:
            clock.work(0.18)          # returns at 0.33 s: the slots of periods 4 and 5 are over
    assert [k for k, _ in seen] == [0, 1, 2, 3, 6, 7, 8, 9]
    assert dict(seen)[6] == pytest.approx(0.15)          # the controller is told 3 periods passed
    skipped = [m.k for m in loop.stats.missed if m.skipped]
    assert skipped == [4, 5]
    assert loop.stats.n_skipped == 2
    # period 6 (slot 0.30-0.35 s) runs at once, reported 30 ms late; then back on the grid
    assert loop.stats.lateness()[loop.stats.ks.index(6)] == pytest.approx(0.03)
    assert [m.k for m in loop.stats.missed if not m.skipped] == [6]
    assert loop.stats.lateness()[-1] == pytest.approx(0.0)


def test_overrun_can_be_run_late_or_raise():
    clock = FakeClock()
    loop = RealTimeLoop(0.05, n=6, clock=clock, sleep=clock.sleep, on_overrun="run")
    for tick in loop:
        if tick.k == 1:
            clock.work(0.12)
    assert loop.stats.ks == [0, 1, 2, 3, 4, 5] and loop.stats.n_skipped == 0
    assert loop.stats.n_missed >= 2

    clock = FakeClock()
    loop = RealTimeLoop(0.05, n=6, clock=clock, sleep=clock.sleep, on_overrun="raise")
    with pytest.raises(DeadlineMissed, match="too long"):
        for tick in loop:
            if tick.k == 1:
                clock.work(0.12)


def test_a_sleep_that_wakes_early_still_waits_for_the_deadline():
    clock = FakeClock(short=0.004)
    loop = RealTimeLoop(0.05, n=20, clock=clock, sleep=clock.sleep)
    for _ in loop:
        clock.work(0.001)
    assert np.all(loop.stats.lateness() >= 0)
    assert clock.sleeps > 20                   # it slept again after each early wake-up


def test_summary_numbers():
    clock = FakeClock(overshoot=5e-4)
    loop = RealTimeLoop(0.05, n=100, clock=clock, sleep=clock.sleep)
    for _ in loop:
        clock.work(0.002)
    s = loop.stats.summary()
    assert s["ticks"] == 100 and s["missed"] == 0
    assert s["late_max"] == pytest.approx(5e-4, abs=1e-9)
    # every period after the first wakes equally late: the periods themselves are exact
    assert s["period_error_p50"] == pytest.approx(0.0, abs=1e-9)
    assert s["period_error_max"] == pytest.approx(5e-4, abs=1e-9)   # only the first one is longer
    assert s["drift"] == pytest.approx(5e-4, abs=1e-9)


@pytest.mark.parametrize("kw", [dict(period=0), dict(period=-1), dict(period=math.nan), dict(period="50ms")])
def test_bad_period(kw):
    with pytest.raises(ParameterError, match="period"):
        RealTimeLoop(duration=1, **kw)


def test_bad_arguments():
    with pytest.raises(ParameterError, match="exactly one"):
        RealTimeLoop(0.05)
    with pytest.raises(ParameterError, match="on_overrun"):
        RealTimeLoop(0.05, n=3, on_overrun="later")


# ---------------------------------------------------------------- student controllers
def test_host_loop_runs_a_student_controller_on_the_realtime_simulator():
    clock = FakeClock()
    motor = SimulatedMotor(realtime=True, clock=clock, sleep=clock.sleep)
    target = 12.0

    def control(sample, tick):     # a plain proportional-plus-feedforward speed controller
        clock.work(0.003)
        return 0.6 * target + 0.8 * (target - sample.omega)

    run = run_host_loop(motor, control, duration=3.0, clock=clock, sleep=clock.sleep)
    df = run.to_frame()
    assert len(df) == 60 and run.stats.n_missed == 0
    assert df.seq.is_monotonic_increasing
    # it controls: the speed settles near the point where u = 0.6 r + 0.8 (r - w) meets the motor
    assert df.omega.iloc[-10:].mean() == pytest.approx(target, rel=0.25)
    assert motor.voltage == 0.0                  # stopped at the end
    assert motor.plant.t == pytest.approx(3.0, abs=0.06)   # the plant advanced with the wall clock


def test_host_loop_stops_the_motor_when_the_controller_fails():
    clock = FakeClock()
    motor = SimulatedMotor(realtime=True, clock=clock, sleep=clock.sleep)

    def control(sample, tick):
        if tick.k == 5:
            raise ZeroDivisionError("student bug")
        return 6.0

    with pytest.raises(ZeroDivisionError):
        run_host_loop(motor, control, duration=1.0, clock=clock, sleep=clock.sleep)
    assert motor.voltage == 0.0

    with pytest.raises(SignalError, match="finite voltage"):
        run_host_loop(motor, lambda s, t: math.nan if t.k == 3 else 4.0, duration=1.0,
                      clock=clock, sleep=clock.sleep)
    assert motor.voltage == 0.0


def test_realtime_simulator_paces_samples_by_the_clock():
    clock = FakeClock()
    motor = SimulatedMotor(realtime=True, clock=clock, sleep=clock.sleep)
    t0 = clock()
    s = [motor.read() for _ in range(5)]
    assert [x.seq for x in s] == [1, 2, 3, 4, 5]
    assert clock() - t0 == pytest.approx(0.25)
    clock.work(0.5)                      # the host was busy: 10 samples came meanwhile
    assert motor.read().seq == 6         # read() gives them in order ...
    assert motor.latest().seq == 15      # ... latest() jumps to the newest
    assert motor.latest().seq == 15      # and does not wait for a new one
    assert clock() - t0 == pytest.approx(0.75)
