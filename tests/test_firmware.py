"""The firmware's portable C core, tested on the host (built by ``make firmware``).

Runs ``firmware/build/test_units`` (parser, line assembly, PI, watchdog and
fault state machine), the parser fuzzer, and compares the firmware's PI
(``firmware/labkit_motor/src/lk_pi.c``, single precision as on the AVR) with
:class:`labkit.control.controller.PID` on the same error sequences.
"""

from __future__ import annotations

import re
import shutil
import subprocess

import numpy as np
import pytest

from labkit.control.controller import PID
from labkit.hardware.hil import build_dir

BUILD = build_dir()


def _need(name: str):
    path = BUILD / name
    if not path.is_file():
        pytest.fail(f"{path} is missing: run `make firmware` (make test does it first).")
    return path


def _run(args, **kw) -> subprocess.CompletedProcess:
    return subprocess.run([str(a) for a in args], capture_output=True, text=True, timeout=120, **kw)


def test_host_unit_tests_pass():
    r = _run([_need("test_units")])
    assert r.returncode == 0, f"firmware unit tests failed:\n{r.stdout}\n{r.stderr}"
    m = re.search(r"(\d+) checks, 0 failed", r.stdout)
    assert m and int(m.group(1)) >= 250, r.stdout


def test_parser_fuzzer_100k_lines():
    r = _run([_need("fuzz_parser"), 200000, 20240])
    assert r.returncode == 0, f"fuzzer found a problem:\n{r.stdout}\n{r.stderr}"
    m = re.search(r"fuzz_parser: (\d+) lines .*?: (\d+) OK, (\d+) blank, ERR 1: (\d+), ERR 2: (\d+), "
                  r"ERR 3: (\d+), ERR 4: (\d+), ERR 5: (\d+)", r.stdout)
    assert m, r.stdout
    lines, ok, blank, *errs = map(int, m.groups())
    assert lines >= 100_000
    # the mix must exercise every reply kind, valid lines too (they change the state bad lines must not)
    assert ok > 1000 and all(e > 100 for e in errs), r.stdout
    assert ok + blank + sum(errs) == lines


def test_sketch_fits_the_uno():
    elf = _need("labkit_motor.elf")
    _need("labkit_motor.hex")
    _need("labkit_motor_l6207.hex")
    size = shutil.which("avr-size")
    if size is None:   # part of binutils-avr, which `make firmware` needs to build the sketch
        pytest.fail("avr-size is not on PATH: install binutils-avr (scripts/system-deps.sh, make system-deps).")
    r = _run([size, "-A", elf])
    sections = {m.group(1): int(m.group(2)) for m in re.finditer(r"^\.(\w+)\s+(\d+)", r.stdout, re.M)}
    flash = sections.get("text", 0) + sections.get("data", 0)
    ram = sections.get("data", 0) + sections.get("bss", 0)
    assert flash <= 32256, f"{flash} bytes of flash: more than the Uno has beside its bootloader"
    # leave at least 700 of the 2048 bytes of RAM for the stack (ISRs, formatting buffers)
    assert ram <= 2048 - 700, f"{ram} bytes of static RAM leave too little stack"


# --- the firmware's PI against labkit.control.controller.PID -------------------------------------

class FirmwarePI:
    """firmware/build/pi_stdin: lk_pi.c driven over a pipe."""

    def __init__(self):
        self.p = subprocess.Popen([str(_need("pi_stdin"))], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                  text=True, bufsize=1)

    def send(self, line: str) -> None:
        self.p.stdin.write(line + "\n")

    def step(self, sp: float, y: float, ts: float) -> tuple[float, ...]:
        self.send(f"step {float(sp)!r} {float(y)!r} {float(ts)!r}")
        return tuple(float(v) for v in self.p.stdout.readline().split())

    def close(self):
        self.p.stdin.close()
        self.p.wait(timeout=10)


FW_MODE = {"none": "none", "conditional": "conditional", "back-calculation": "backcalc"}


def _measurements(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """A setpoint and speed sequence [rad/s] with long saturated stretches (sp far above y)."""
    rng = np.random.default_rng(seed)
    sp = np.where(np.arange(n) < n // 3, 30.0, np.where(np.arange(n) < 2 * n // 3, 8.0, -25.0))
    y = np.clip(np.cumsum(rng.normal(0, 0.8, n)), -22, 22)
    return sp, y


def _compare(mode: str, Kc=0.6, Ti=0.15, Tt=None, Ts=0.05, n=240, seed=3):
    sp, y = _measurements(n, seed)
    pid = PID(Kc, Ti, setpoint=sp[0], sample_time=None, output_limits=(-12, 12), anti_windup=mode, Tt=Tt)
    fw = FirmwarePI()
    fw.send(f"init {Kc!r} {Ti!r} {FW_MODE[mode]} {Tt or 0!r} -12 12")
    host, dev = [], []
    try:
        for k in range(n):
            if k == n // 2:  # retune mid-run: both keep the integral
                pid.tunings = (Kc * 1.5, Ti * 2, 0.0)
                fw.send(f"gains {Kc * 1.5!r} {Ti * 2!r} {FW_MODE[mode]} {Tt or 0!r}")
            pid.setpoint = float(sp[k])
            u = pid(float(y[k]), dt=Ts)
            P, I_used, _ = pid.components
            host.append((u, P, I_used, pid.u_unsat, pid.integral))
            dev.append(fw.step(sp[k], y[k], Ts))
    finally:
        fw.close()
    return np.array(host), np.array(dev)


@pytest.mark.parametrize("mode", ["none", "conditional", "back-calculation"])
def test_firmware_pi_matches_labkit_pid(mode):
    host, dev = _compare(mode)
    # single precision on the board: agree to ~1e-5 relative
    np.testing.assert_allclose(dev, host, rtol=2e-5, atol=2e-5 * (1 + np.abs(host).max()))
    # the sequence saturates, so the anti-windup mode matters (the comparison can tell modes apart)
    assert np.mean(np.abs(host[:, 0]) >= 12) > 0.2


def test_anti_windup_modes_differ_on_the_board():
    u = {mode: _compare(mode)[1][:, 0] for mode in FW_MODE}
    assert not np.allclose(u["none"], u["conditional"])
    assert not np.allclose(u["conditional"], u["back-calculation"])


def test_firmware_pi_backcalc_tracking_time_and_bumpless():
    Kc, Ti, Tt, Ts = 0.8, 0.2, 0.05, 0.02
    sp, y = _measurements(150, seed=11)
    pid = PID(Kc, Ti, setpoint=sp[0], sample_time=None, anti_windup="back-calculation", Tt=Tt, auto_mode=False)
    fw = FirmwarePI()
    fw.send(f"init {Kc!r} {Ti!r} backcalc {Tt!r} -12 12")
    try:
        # manual at 5 V, then automatic: both start from the present voltage
        assert pid(float(y[0])) is None
        pid.set_auto_mode(True, last_output=5.0)
        fw.send(f"bumpless 5.0 {float(sp[0] - y[0])!r}")
        first_host = pid(float(y[0]), dt=Ts)
        first_dev = fw.step(sp[0], y[0], Ts)[0]
        assert first_host == pytest.approx(5.0) and first_dev == pytest.approx(5.0, abs=1e-5)
        for k in range(1, 150):
            pid.setpoint = float(sp[k])
            u = pid(float(y[k]), dt=Ts)
            assert fw.step(sp[k], y[k], Ts)[0] == pytest.approx(u, rel=2e-5, abs=1e-4)
    finally:
        fw.close()
