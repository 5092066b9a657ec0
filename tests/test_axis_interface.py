"""Position mode and sine excitation through the one motor interface: every test runs on the in-process
simulated motor and on the serial driver talking to the real firmware on the simulated Arduino
(real time, as test_device_interface.py)."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from labkit.control import frequency as fr
from labkit.control.position import imc_position_tuning, limit_cycle
from labkit.control.profiles import trapezoidal_move
from labkit.errors import ParameterError
from labkit.fitting.lockin import sweep_response
from labkit.hardware.axis import run_move, run_sweep
from tests.test_device_interface import PARAMS, Rig, need_firmware

K, TAU = PARAMS.static_gain, PARAMS.tau_mechanical


@pytest.fixture(params=["sim", "hil"])
def rig(request, tmp_path):
    if request.param == "hil":
        need_firmware()
    r = Rig(request.param, tmp_path)
    yield r
    r.close()


def cascade(**kw):
    return imc_position_tuning(K, TAU, tau_cl=0.2, structure="cascade").controller(**kw)


def test_a_90_degree_step_settles_within_one_count(rig, tmp_path):
    from labkit.measurement.files import load_measurement

    out = tmp_path / "runs" / "move.csv"
    got = run_move(rig.motor, cascade(), target=90, duration=3.0, record=out)
    c = np.array([s.counts for s in got])
    t = np.array([s.t for s in got]) - got[0].t
    assert all(s.setpoint == 90 for s in got)                       # the setpoint [counts] in every sample
    assert np.all(np.abs(c[t >= 2.0] - 90) <= 1)                    # settled to the encoder's resolution
    assert not limit_cycle(t, c, t_from=1.5).cycling
    assert c.max() <= 92                                            # no wild overshoot
    df = load_measurement(out)                                      # written as samples arrived
    assert len(df) == len(got) and df.attrs.get("setpoint_unit") == "counts"
    assert list(df["counts"].to_numpy()) == list(c)


def test_a_trapezoidal_move_follows_its_profile(rig):
    move = trapezoidal_move(math.pi, v_max=4.0, a_max=10.0)         # 180 degrees in 1.19 s
    got = run_move(rig.motor, cascade(velocity_feedforward=0.5), profile=move, duration=3.0)
    sp = np.array([s.setpoint for s in got])
    c = np.array([s.counts for s in got])
    assert sp[0] == 0 and sp[-1] == 180 and np.all(np.diff(sp) >= 0)
    assert np.max(np.abs(sp - c)) < 70                              # following error [counts] (ff 0 gives ~90)
    assert c.max() <= 182 and abs(c[-1] - 180) <= 1


def test_stepped_sines_give_the_models_bode_plot(rig):
    freqs = [0.5, 2.0, 4.0]
    df = run_sweep(rig.motor, freqs, offset=6.0, amplitude=3.0, min_seconds=2.0)
    assert sorted(set(np.round(df["f"][df["f"] > 0], 6))) == freqs  # each sample says its frequency
    pts = sweep_response(df)
    H = fr.response(fr.sampled_speed_model(fr.speed_tf(PARAMS), rig.motor.sample_time), freqs)
    for p, h in zip(pts, H):
        assert abs(p.gain_db - fr.gain_db(h)) < 1.0, p
        assert abs(p.phase_deg - math.degrees(np.angle(h))) < 5.0, p


def test_sine_and_position_arguments_are_checked(rig):
    m = rig.motor
    with pytest.raises(ParameterError, match="Nyquist"):
        m.run_sine(6.0, 2.0, 11.0)
    with pytest.raises(ParameterError, match="supply"):
        m.run_sine(10.0, 3.0, 1.0)
    with pytest.raises(ParameterError, match="whole number"):
        m.run_position(cascade(), 10.5)
    with pytest.raises(ParameterError, match="run_position"):
        m.set_position(5)


def test_leaving_the_with_block_in_position_mode_leaves_zero_volts(rig):
    m = rig.motor
    with pytest.raises(RuntimeError, match="student code"):
        with m:
            m.run_position(cascade(), 3600)                         # ten turns: still moving at the exit
            last = list(m.samples(0.6))[-1]
            raise RuntimeError("student code failed")
    assert m.closed and abs(last.u) > 5
    if rig.kind == "sim":
        assert m.voltage == 0.0
        return
    t_exit = m.device_t0 + last.t
    deadline = time.monotonic() + 10
    while rig.board.read_truth().t.iloc[-1] < t_exit + 0.5 and time.monotonic() < deadline:
        time.sleep(0.05)
    rig.board.close()
    truth = rig.board.read_truth()
    assert np.all(truth[truth.t > t_exit + 0.3].v == 0.0)
