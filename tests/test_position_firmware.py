"""The firmware's position loop (lk_pos.c, single precision, ``firmware/build/pos_stdin``) against
:class:`labkit.control.position.PositionController` on the same count sequences: both structures,
saturation (conditional integration), the dead band, the derivative's first period."""

from __future__ import annotations

import subprocess

import numpy as np
import pytest

from labkit.control.position import PositionController
from labkit.hardware.hil import build_dir


class FirmwarePos:
    def __init__(self):
        path = build_dir() / "pos_stdin"
        if not path.is_file():
            pytest.fail(f"{path} is missing: run `make firmware` (make test does it first).")
        self.p = subprocess.Popen([str(path)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, bufsize=1)

    def send(self, line: str) -> None:
        self.p.stdin.write(line + "\n")

    def step(self, sp: int, c: int, ts: float) -> tuple[float, float, int, float]:
        self.send(f"step {int(sp)} {int(c)} {ts!r}")
        u, integral, inside, w = self.p.stdout.readline().split()
        return float(u), float(integral), int(inside), float(w)

    def close(self):
        self.p.stdin.close()
        self.p.wait(timeout=10)


def _counts(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Setpoints (a far target, then near ones) and a wandering count, with stretches inside +/-2 counts."""
    rng = np.random.default_rng(seed)
    sp = np.where(np.arange(n) < n // 3, 2000, np.where(np.arange(n) < 2 * n // 3, 90, -45)).astype(int)
    c = np.cumsum(rng.integers(-3, 4, n))
    c[n // 2: n // 2 + 20] = 90 + rng.integers(-2, 3, 20)      # near the target: in and out of the band
    return sp, c


def _run(ctrl: PositionController, fw_init: str, seed: int = 5, n: int = 300, Ts: float = 0.05):
    sp, c = _counts(n, seed)
    fw = FirmwarePos()
    fw.send(fw_init)
    host, dev = [], []
    try:
        for k in range(n):
            u = ctrl(int(c[k]), float(sp[k]), Ts)
            host.append((u, ctrl.integral, int(ctrl.inside), ctrl.speed_setpoint))
            dev.append(fw.step(sp[k], c[k], Ts))
    finally:
        fw.close()
    return np.array(host), np.array(dev)


@pytest.mark.parametrize("db", [0, 2])
def test_pid_on_the_angle_matches(db):
    ctrl = PositionController("pid", 2.3, 0.9, 0.157, deadband=db)
    host, dev = _run(ctrl, f"pid 2.3 0.9 0.157 {db}")
    np.testing.assert_array_equal(dev[:, 2], host[:, 2])                     # inside the band: the same samples
    np.testing.assert_allclose(dev[:, :2], host[:, :2], rtol=3e-5, atol=3e-5 * (1 + np.abs(host[:, :2]).max()))
    assert np.mean(np.abs(host[:, 0]) >= 12) > 0.2                           # saturated: anti-windup matters
    if db:
        assert host[:, 2].sum() >= 5 and np.all(host[host[:, 2] == 1, 0] == 0)


@pytest.mark.parametrize("mode", ["none", "conditional", "back-calculation"])
def test_cascade_matches(mode):
    ctrl = PositionController("cascade", 2.5, speed_Kc=0.55, speed_Ti=0.157, w_max=15.0, deadband=1,
                              anti_windup=mode, velocity_feedforward=0.8)
    fw_mode = {"none": "none", "conditional": "conditional", "back-calculation": "backcalc"}[mode]
    host, dev = _run(ctrl, f"cascade 2.5 15 1 0.55 0.157 {fw_mode} 0.8")
    np.testing.assert_array_equal(dev[:, 2], host[:, 2])
    np.testing.assert_allclose(dev[:, 3], host[:, 3], rtol=1e-5, atol=1e-4)      # the speed setpoint
    np.testing.assert_allclose(dev[:, :2], host[:, :2], rtol=3e-5, atol=3e-5 * (1 + np.abs(host[:, :2]).max()))
    assert np.any(np.abs(host[:, 3]) == 15.0)                                    # the speed limit acted


def test_the_comparison_tells_a_wrong_gain():
    """A host controller with another derivative time gives other outputs (the comparison can fail)."""
    host, dev = _run(PositionController("pid", 2.3, 0.9, 0.2), "pid 2.3 0.9 0.157 0")
    assert not np.allclose(dev[:, 0], host[:, 0], rtol=1e-3)
