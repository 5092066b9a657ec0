"""Position control on the simulated Arduino through the real firmware, with the harness's own backlash.

The harness's motor (firmware/hil/motor.c) has the gearbox's dead angle of labkit's ``backlash``
effect (labkit.motor.effects.gearbox, labkit.motor.kernel): checked here against labkit's kernel on
the firmware's own voltages. Then the issue's gate: a 90 degree step settles to +/-1 count with no
limit cycle without backlash; with 2 degrees of backlash and integral action the load-side encoder
sees a limit cycle, whose amplitude and period are measured; the dead band with no integral at rest
removes it. The simulation runs unthrottled (``realtime=False``) and everything is timed by the
device clock; like test_hil_harness.py, this file runs alone (Makefile ALONE).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from labkit.control.position import imc_position_tuning, limit_cycle
from labkit.hardware.axis import run_move
from labkit.hardware.connect import open_motor
from labkit.hardware.hil import SimulatedArduino, build_dir, read_truth_log
from labkit.hardware.simdevice import SimulatedMotor
from labkit.motor.effects import create
from labkit.motor.model import MotorModel
from labkit.motor.params import lab_motor
from labkit.motor.sim import Plant
from tests.test_hil_harness import Link

pytestmark = pytest.mark.hil

PARAMS = lab_motor()
GAP = math.radians(2.0)
BACKLASH = MotorModel(PARAMS).with_effects(create("backlash", gap=GAP, load_share=0.9))
#: a fast PID on the angle (IMC tau_cl = 50 ms, SIMC integral): the loop that hunts across the gap
FAST = imc_position_tuning(PARAMS.static_gain, PARAMS.tau_mechanical, tau_cl=0.05)


@pytest.fixture(autouse=True)
def _built():
    for name in ("labkit-hil", "labkit_motor.elf"):
        if not (build_dir() / name).is_file():
            pytest.fail(f"{build_dir() / name} is missing: run `make firmware` (make test does it first).")


def test_the_harness_backlash_is_labkits(tmp_path):
    """The harness's two inertias, driven by the firmware's voltages through reversals, stops and a
    stuck pair, follow labkit's kernel (Plant at the harness's 50 us step) on both sides of the gap."""
    step = 50e-6
    model = MotorModel(PARAMS).with_effects(create("backlash", gap=GAP, load_share=0.6))   # impacts that show
    with SimulatedArduino(model, realtime=False, truth_log=tmp_path / "truth.csv", truth_period=step) as board:
        link = Link(board.port)
        link.cmd("WD 5000")
        link.cmd("STREAM 1")
        for v in ("V 4", "V -3", "V 0", "V 2.5", "V 0.3", "V -5", "V 1"):
            link.cmd(v)
            link.wait_ms(300)
        link.close()
    truth = read_truth_log(tmp_path / "truth.csv")
    v = truth["v"].to_numpy()
    plant = Plant(model, dt=step)
    motor, load, speed = np.empty(v.size), np.empty(v.size), np.empty(v.size)
    for k in range(v.size - 1):          # row k is the state after v[k]; the next step holds v[k + 1]
        motor[k], load[k], speed[k] = plant.theta, plant.theta_load, plant.omega
        plant.hold(v[k + 1], step)
    motor[-1], load[-1], speed[-1] = plant.theta, plant.theta_load, plant.omega
    gap_side = truth["theta"] - truth["theta_load"]
    assert gap_side.min() == pytest.approx(-GAP / 2, abs=1e-6) and gap_side.max() == pytest.approx(GAP / 2, abs=1e-6)
    # crossings of the gap happened (the model was exercised), and both sides agree to 0.1 degree
    assert np.count_nonzero(np.abs(np.diff(np.sign(gap_side.round(6))))) >= 4
    assert np.max(np.abs(truth["theta"] - motor)) < math.radians(0.1)
    assert np.max(np.abs(truth["theta_load"] - load)) < math.radians(0.1)
    # the motor side's speed, through every impact (momentum shared) and separation
    assert np.percentile(np.abs(truth["omega"] - speed), 99) < 0.02 * np.abs(speed).max()


def _step(model, controller, duration=30.0):
    """A 90 degree step through the firmware, the encoder on the load; (t [s], counts).

    The unthrottled simulation runs ~10x faster than the wall clock, so a host stalled for ~0.4 s
    (a machine loaded far beyond its cores) lets the board's 5 s watchdog latch: that is the host's
    pause, not the loop under test, and the run is repeated (at most three times). Any other fault
    fails the test."""
    from labkit.errors import DeviceFault

    for attempt in range(3):
        try:
            with SimulatedArduino(model, realtime=False, encoder="load") as board:
                with open_motor(board.port, watchdog=5.0) as m:
                    got = run_move(m, controller, target=90, duration=duration)
            break
        except DeviceFault as exc:
            if "watchdog" not in str(exc) or attempt == 2:
                raise
    t = np.array([s.t for s in got])
    return t - t[0], np.array([s.counts for s in got])


def test_without_backlash_a_90_degree_step_settles_within_one_count():
    t, c = _step(MotorModel(PARAMS), FAST.controller())
    assert np.all(np.abs(c[t >= 5.0] - 90) <= 1)
    lc = limit_cycle(t, c, t_from=10.0)
    assert not lc.cycling and lc.amplitude_counts <= 0.5


def test_with_backlash_and_integral_action_it_limit_cycles_and_the_dead_band_fixes_it():
    t, c = _step(BACKLASH, FAST.controller())
    lc = limit_cycle(t, c, t_from=10.0)
    assert lc.cycling, lc
    assert lc.amplitude_counts >= 1.5 and lc.cycles >= 3           # about the gap: 2 degrees
    # the same cycle as the in-process model of the same loop (amplitude, period within 20 %)
    with SimulatedMotor(BACKLASH, encoder="load") as m:
        got = run_move(m, FAST.controller(), target=90, duration=30.0)
    ref = limit_cycle([s.t for s in got], [s.counts for s in got], t_from=got[0].t + 10.0)
    assert ref.cycling and ref.amplitude_counts == lc.amplitude_counts
    assert lc.period == pytest.approx(ref.period, rel=0.2)
    # without integral action (a PD) there is no cycle; with the dead band neither
    t_pd, c_pd = _step(BACKLASH, imc_position_tuning(PARAMS.static_gain, PARAMS.tau_mechanical, tau_cl=0.05,
                                                     integral=False).controller())
    assert not limit_cycle(t_pd, c_pd, t_from=10.0).cycling
    t_fix, c_fix = _step(BACKLASH, FAST.controller(deadband=1))
    fixed = limit_cycle(t_fix, c_fix, t_from=10.0)
    assert not fixed.cycling and fixed.amplitude_counts == 0.0
    assert np.all(np.abs(c_fix[t_fix >= 5.0] - 90) <= 1)


@pytest.mark.parametrize("mode", ["POS 3600", "SINE 6 3 1"])
def test_the_watchdog_stops_position_and_sine_modes(tmp_path, mode):
    with SimulatedArduino(PARAMS, realtime=False, truth_log=tmp_path / "truth.csv") as board:
        link = Link(board.port)
        assert link.cmd("STREAM 1") == "OK STREAM 1"
        assert link.cmd("PI 0.55 0.157 conditional") == "OK PI"
        assert link.cmd("PC 2.3 20 0") == "OK PC"
        assert link.cmd(mode).startswith("OK ")
        link.wait(lambda s: s.faults)                                 # the host goes silent
        assert link.faults == ["F 1 watchdog"]
        link.wait_ms(200)
        assert link.samples[-1][3] == 0 and link.samples[-1][6] == 1 and link.samples[-1][5] == 0
        assert link.cmd(mode).startswith("ERR 5 ")
        link.close()
    truth = read_truth_log(tmp_path / "truth.csv")
    t, v = truth["t"].to_numpy(), truth["v"].to_numpy()
    on = np.flatnonzero(np.abs(v) > 0.5)[0]
    off = on + np.flatnonzero(v[on:] == 0.0)[0]
    assert 0.45 <= t[off] - t[on] <= 0.501
    assert np.all(v[off:] == 0.0)


def test_the_harness_gets_the_backlash_and_the_encoder_side():
    cmd = SimulatedArduino(BACKLASH, realtime=False, encoder="load").command()
    k = cmd.index("--backlash")
    assert float(cmd[k + 1]) == pytest.approx(GAP) and cmd[cmd.index("--load-share") + 1] == "0.9"
    assert cmd[cmd.index("--encoder") + 1] == "load"
    assert "--backlash" not in SimulatedArduino(PARAMS).command()
    from labkit.errors import ParameterError

    with pytest.raises(ParameterError, match="cannot reproduce"):
        SimulatedArduino(BACKLASH.with_effects(create("deadzone", u_dead=0.5)))
    with pytest.raises(ParameterError, match="encoder"):
        SimulatedArduino(PARAMS, encoder="shaft")


def test_cli_hil_with_backlash(tmp_path):
    import os
    import signal
    import subprocess
    import sys

    link = tmp_path / "uno"
    p = subprocess.Popen([sys.executable, "-m", "labkit.cli", "hil", "--fast", "--backlash", "2", "--encoder", "load",
                          "--link", str(link)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         env=dict(os.environ, PYTHONUNBUFFERED="1"))
    try:
        lines = [p.stdout.readline() for _ in range(4)]     # PTY, link, motor, backlash
        assert " on /dev/pts/" in lines[0], lines
        lk = Link(str(link))
        assert lk.cmd("ID").startswith("OK ID labkit-motor 1.1.0")
        lk.close()
        p.send_signal(signal.SIGINT)
        out, err = p.communicate(timeout=20)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 0 and "Traceback" not in err
    assert "gearbox backlash 2 deg, encoder on the load side" in lines[3]
