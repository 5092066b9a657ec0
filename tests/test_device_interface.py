"""One interface, two motors: every test here runs on the in-process simulated motor
(labkit.hardware.simdevice) and on the serial driver talking to the real firmware on the
simulated Arduino (labkit.hardware.hil, ``make firmware``).

The simulated Arduino runs in real time, as a board. The driver is opened with the
firmware's longest watchdog (5 s) so that a busy CI machine stalling this process
cannot trip it; the watchdog itself is tested in test_serial_driver.py.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from labkit.hardware.connect import open_motor
from labkit.hardware.interface import Motor, Sample
from labkit.motor.params import lab_motor
from labkit.hardware.simdevice import SimulatedMotor

from labkit.hardware.hil import SimulatedArduino, build_dir

PARAMS = lab_motor()      # what both simulations run (SimulatedArduino's default too)


def need_firmware() -> None:
    """Fail (never skip): the firmware build is labkit's own, and ``make test`` builds it first."""
    for name in ("labkit-hil", "labkit_motor.elf"):
        if not (build_dir() / name).is_file():
            pytest.fail(f"{build_dir() / name} is missing: run `make firmware` (make test does it first).")


class Rig:
    """A motor under test and, for the serial driver, the simulated Arduino behind it."""

    def __init__(self, kind: str, tmp_path) -> None:
        self.kind = kind
        self.board = None
        if kind == "sim":
            self.motor = SimulatedMotor(PARAMS)
        else:
            self.truth = tmp_path / "truth.csv"
            self.board = SimulatedArduino(PARAMS, realtime=True, truth_log=self.truth, truth_period=0.01).start()
            self.motor = open_motor(self.board.port, watchdog=5.0)

    def close(self) -> None:
        self.motor.close()
        if self.board is not None:
            self.board.close()


@pytest.fixture(params=["sim", "hil"])
def rig(request, tmp_path):
    if request.param == "hil":
        need_firmware()
    r = Rig(request.param, tmp_path)
    yield r
    r.close()


def mean_omega(samples) -> float:
    return float(np.mean([s.omega for s in samples]))


def since(samples, pred) -> list:
    """The samples from the first one for which ``pred`` holds: a command takes effect at the board's
    next sample, and lines already on their way (a few in fast mode) still show the old state."""
    i = next(i for i, s in enumerate(samples) if pred(s))
    assert i <= 3, f"the command took {i} samples to show"
    return samples[i:]


def test_both_follow_the_protocol(rig):
    m = rig.motor
    assert isinstance(m, Motor)
    assert m.sample_time == 0.05 and m.counts_per_rev == 360 and m.v_supply == 12.0
    s = m.read()
    assert isinstance(s, Sample) and s.fault == 0
    meta = m.metadata
    assert {"sample_time", "counts_per_rev", "v_supply", "source", "firmware"} <= set(meta)


def test_open_loop_step_reaches_the_model_steady_speed(rig):
    m = rig.motor
    m.set_voltage(2.0)
    low = list(m.samples(1.0))
    m.set_voltage(10.0)
    high = list(m.samples(2.0))
    assert len(low) == 20 and len(high) == 40
    high = since(high, lambda s: abs(s.u - 10.0) < 0.05)
    assert all(abs(s.u - 10.0) < 0.05 for s in high)
    # the last 0.5 s: ~3 time constants after the step
    w2, w10 = mean_omega(low[-10:]), mean_omega(high[-10:])
    assert w2 == pytest.approx(PARAMS.steady_speed(2.0), rel=0.10)
    assert w10 == pytest.approx(PARAMS.steady_speed(10.0), rel=0.05)
    # and it got there like a first-order system with tau ~ 157 ms: 63 % after ~tau
    t_step = high[0].t - m.sample_time / 2     # the voltage changed within the period before
    t63 = next(s.t for s in high if s.omega >= w2 + 0.632 * (w10 - w2)) - t_step
    assert 0.08 < t63 < 0.30


def test_stop_sets_zero_volts_and_the_shaft_coasts_to_rest(rig):
    m = rig.motor
    m.set_voltage(8.0)
    running = list(m.samples(1.0))
    assert mean_omega(running[-5:]) > 10
    m.stop()
    after = list(m.samples(1.2))
    first_zero = next(i for i, s in enumerate(after) if s.u == 0.0)
    assert first_zero <= 2                         # at most a sample line already on its way
    assert all(s.u == 0.0 for s in after[first_zero:])
    assert abs(after[-1].omega) < 0.4              # at rest (one encoder count per period is 0.35 rad/s)


def test_on_board_pi_tracks_its_setpoint(rig):
    m = rig.motor
    # IMC (paper Eq. 7) with tau_cl = tau on the model's own first-order gain and time constant
    K, tau = PARAMS.static_gain, PARAMS.tau_mechanical
    kc, ti = tau / (K * tau), tau
    m.run_pi(kc, ti, 10.0, anti_windup="conditional")
    run = since(list(m.samples(2.5)), lambda s: s.setpoint != 0)
    assert all(s.setpoint == pytest.approx(10.0) for s in run)
    end = [s.omega for s in run if s.t - run[0].t >= 1.5]
    assert np.mean(end) == pytest.approx(10.0, rel=0.03)
    assert max(s.omega for s in run) < 12.0        # no wild overshoot
    m.set_setpoint(6.0)
    later = list(m.samples(1.5))
    assert np.mean([s.omega for s in later[-10:]]) == pytest.approx(6.0, rel=0.05)


def test_leaving_the_with_block_leaves_zero_volts(rig):
    m = rig.motor
    with pytest.raises(RuntimeError, match="student code"):
        with m:
            m.set_voltage(9.0)
            last = list(m.samples(0.5))[-1]
            raise RuntimeError("student code failed")
    assert m.closed
    if rig.kind == "sim":
        assert m.voltage == 0.0
        return
    # the simulated motor's own record: 9 V while running, 0 V soon after the exit,
    # long before the 5 s watchdog could have acted
    t_exit = m.device_t0 + last.t
    deadline = time.monotonic() + 10
    while True:
        truth = rig.board.read_truth()
        if truth.t.iloc[-1] > t_exit + 0.5 or time.monotonic() > deadline:
            break
        time.sleep(0.05)
    rig.board.close()
    truth = rig.board.read_truth()
    before = truth[(truth.t > t_exit - 0.3) & (truth.t < t_exit - 0.05)]
    after = truth[truth.t > t_exit + 0.3]
    assert len(before) and len(after)
    assert np.all(np.abs(before.v - 9.0) < 0.1)
    assert np.all(after.v == 0.0)


def test_recorder_writes_every_sample(rig, tmp_path):
    from labkit.measurement.files import load_measurement

    m = rig.motor
    out = tmp_path / "runs" / "rec.csv"
    m.record_to(out, experiment="interface test")
    m.set_voltage(6.0)
    got = [m.read() for _ in range(30)]
    m.close()
    df = load_measurement(out)
    assert len(df) >= 30                       # samples that came after the last read are kept too
    assert df["counts"].iloc[:30].tolist() == [s.counts for s in got]
    assert np.allclose(df["omega"].iloc[:30], [s.omega for s in got], rtol=1e-5)
    assert np.allclose(df["t"].iloc[:30], [s.t - got[0].t for s in got], atol=1e-6)
    assert df.attrs["sample_time"] == pytest.approx(0.05)
    assert df.attrs["counts_per_rev"] == 360 and df.attrs["v_supply"] == pytest.approx(12.0)
    assert m.lost_samples == 0


def _model_step_speeds(n: int, Ts: float, delay: float) -> np.ndarray:
    """Encoder speed per period (as both devices measure it) of the model, steady at 2 V, stepped
    to 10 V ``delay`` [s] before the first sample; ``n`` samples from there."""
    from labkit.motor.sim import simulate_arrays

    w2 = PARAMS.steady_speed(2.0)
    x0 = {"i": (PARAMS.Tc + PARAMS.B * w2) / PARAMS.Ks, "omega": w2, "theta": 0.0}
    lead = 2 * Ts
    out = simulate_arrays(PARAMS, lambda t: 2.0 if t < lead - delay else 10.0, duration=lead + n * Ts, x0=x0)
    t_samples = lead - Ts + Ts * np.arange(n + 1)                   # window edges
    theta = np.interp(t_samples, out["t"], out["theta"])
    counts = np.floor(theta * PARAMS.counts_per_rev / (2 * math.pi))
    return np.diff(counts) * 2 * math.pi / (PARAMS.counts_per_rev * Ts)


def test_sim_and_board_agree(tmp_path):
    """The in-process motor and the firmware on the simulated Arduino give the same step response.

    Each is compared with the model's encoder speed for a step whose instant within the period
    before the first 10 V sample is fitted: the host reacts to a sample a little later on the
    board (serial round trip, machine load), which is timing, not physics.
    """
    need_firmware()
    curves = {}
    for kind in ("sim", "hil"):
        r = Rig(kind, tmp_path)
        try:
            r.motor.set_voltage(2.0)
            list(r.motor.samples(1.5))                                 # ~10 tau: steady at 2 V
            r.motor.set_voltage(10.0)
            run = since(list(r.motor.samples(1.5)), lambda s: s.u > 9)
            curves[kind] = np.array([s.omega for s in run[:25]])
        finally:
            r.close()
    Ts = 0.05
    delays = np.linspace(0.0, Ts, 26)
    for kind, w in curves.items():
        rms = min(math.sqrt(np.mean((w - _model_step_speeds(w.size, Ts, d)) ** 2)) for d in delays)
        assert rms < 1.0, f"{kind}: RMS {rms:.2f} rad/s from the model (1 count per period = 0.35 rad/s)"
    a, b = curves["sim"], curves["hil"]
    assert abs(a[-10:].mean() - b[-10:].mean()) < 0.3


def test_run_plot_follows_the_run():
    """The live plot, driven from Python: every sample lands on its lines, redrawn every `every` samples."""
    from labkit.hardware.runs import run_step
    from labkit.hardware.recorder import RunPlot

    plot = RunPlot("test", every=5, clock=lambda: 0.0)      # redraws that take no time: every 5 samples
    with SimulatedMotor(PARAMS) as m:
        got = run_step(m, 2.0, 10.0, at=1.0, duration=3.0, on_sample=plot.add)
    assert len(got) == 60 and plot.redraws == 12
    t, w = plot.line_w.get_data()
    assert list(w) == [s.omega for s in got]
    assert t[0] == 0.0 and t[-1] == pytest.approx(2.95)
    assert list(plot.line_u.get_data()[1]) == [s.u for s in got]
    lo, hi = plot.ax_w.get_ylim()
    assert lo <= min(w) and hi >= max(w)             # rescaled to the data
    # an open-loop run has no setpoint: no "setpoint" line stuck at 0 (issue 18), in the legend neither
    assert not plot.line_sp.get_visible()
    assert [t.get_text() for t in plot.ax_w.get_legend().get_texts()] == ["measured omega"]


def test_a_slow_redraw_waits_twice_as_long_as_it_took():
    """A redraw taking d seconds holds the next one off for 2 d, so a slow page keeps up with the samples."""
    from labkit.hardware.interface import Sample
    from labkit.hardware.recorder import RunPlot

    now = [0.0]
    plot = RunPlot("slow", every=1, clock=lambda: now[0])
    rescale = plot.ax_u.autoscale_view

    def slow_rescale(*args, **kw):   # each redraw takes 0.1 s of the fake clock
        now[0] += 0.1
        rescale(*args, **kw)

    plot.ax_u.autoscale_view = slow_rescale
    for k in range(20):         # a sample every 50 ms
        plot.add(Sample(t=0.05 * k, seq=k, counts=0, omega=0.0, u=0.0, i=0.0, setpoint=0.0, fault=0))
        now[0] += 0.05
    assert len(plot.t) == 20                        # every sample kept
    assert 4 <= plot.redraws <= 6                   # about one in three periods, not 20


def test_run_plot_draws_the_setpoint_of_a_closed_loop_run():
    from labkit.hardware.runs import run_pi_steps
    from labkit.hardware.recorder import RunPlot

    plot = RunPlot("pi", every=5)
    with SimulatedMotor(PARAMS) as m:
        got = run_pi_steps(m, 0.5, 0.16, [(0.0, 0.0), (0.5, 10.0)], duration=1.5, on_sample=plot.add)
    plot.redraw()
    assert plot.line_sp.get_visible() and list(plot.line_sp.get_data()[1]) == [s.setpoint for s in got]
    assert "setpoint" in [t.get_text() for t in plot.ax_w.get_legend().get_texts()]
    assert not RunPlot("pi", setpoint=False).setpoint_shown and RunPlot("pi", setpoint=True).setpoint_shown


def test_open_kit_uses_the_simulated_arduino_and_stops_it():
    need_firmware()
    from labkit.hardware.connect import open_kit

    m = open_kit(None)
    board = m._owned[0]
    assert m.source.startswith("simulated Arduino") and board.alive
    assert m.metadata["firmware"] == "labkit-motor 1.1.0"
    m.close()
    assert not board.alive


def test_open_kit_falls_back_to_the_in_process_simulator(monkeypatch, tmp_path):
    import labkit.hardware.hil
    from labkit.hardware.connect import open_kit

    monkeypatch.setenv("LABKIT_FIRMWARE_BUILD", str(tmp_path))       # no firmware there
    with pytest.warns(RuntimeWarning, match="make firmware"):
        m = open_kit(None, realtime=False)
    with m:
        assert isinstance(m, SimulatedMotor)
    assert labkit.hardware.hil.build_dir() == tmp_path


def test_step_recording_holds_exactly_the_run(rig, tmp_path):
    """The step file ends with the run: the 0 V samples after it (the motor is stopped) are not in it,
    so identification does not mistake the stop for the step."""
    from labkit.hardware.runs import run_step
    from labkit.measurement.files import load_measurement

    path = tmp_path / "runs" / "step.csv"
    got = run_step(rig.motor, 2.0, 10.0, at=0.5, duration=1.0, record=path)
    after = [rig.motor.read() for _ in range(4)]            # the board keeps streaming after the run
    assert all(abs(s.u) < 0.05 for s in after[1:])
    df = load_measurement(path)
    assert len(df) == len(got)
    np.testing.assert_array_equal(df["counts"], [s.counts for s in got])
    assert set(np.round(df.u, 1)) <= {2.0, 10.0}


def test_a_slow_live_plot_does_not_delay_a_step_or_a_setpoint(tmp_path):
    """Lesson 06 on the simulated Arduino (real time): the planned step at 1.0 s and setpoint at
    0.5 s land where planned (within one sample) although every sample's plot takes longer than a
    sample period, holding the interpreter (issue 18: they had come at 1.15-1.70 s and 0.75-1.05 s)."""
    need_firmware()
    from labkit.fitting.fopdt import find_step
    from labkit.hardware.runs import run_pi_steps, run_step
    from labkit.measurement.files import load_measurement

    def slow_plot(sample):                  # 70 ms per 50 ms sample, 20 ms of it holding the GIL
        time.sleep(0.05)
        t = time.perf_counter()
        while time.perf_counter() - t < 0.02:
            pass

    with SimulatedArduino(PARAMS, realtime=True) as board, open_motor(board.port, watchdog=5.0) as m:
        got = run_step(m, 2.0, 10.0, at=1.0, duration=2.0, record=tmp_path / "step.csv", on_sample=slow_plot)
        pi = run_pi_steps(m, 0.52, 0.157, [(0.0, 0.0), (0.5, 10.0)], duration=1.0, record=tmp_path / "pi.csv",
                          on_sample=slow_plot)
    step = load_measurement(tmp_path / "step.csv")
    assert len(step) == len(got) == 40
    w = find_step(step.t, step.u, step.omega)
    assert abs(w.t_step - 1.0) <= 0.05 + 1e-9, (w.t_step, step.u.tolist())
    run = load_measurement(tmp_path / "pi.csv")
    assert len(run) == len(pi) == 20
    t_sp = float(run.t[run.setpoint > 0].iloc[0])
    assert 0.5 - 1e-9 <= t_sp <= 0.55 + 1e-9, (t_sp, run.setpoint.tolist())
