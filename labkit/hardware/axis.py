"""The axis experiments on a motor: a position move, and stepped-sine and chirp frequency sweeps.

Like :mod:`labkit.hardware.runs`: every sample is written to the recording as it arrives, a
latched board fault stops the run with :class:`~labkit.errors.DeviceFault`, and the motor is at
0 V however the run ends (done, an exception, Ctrl-C; a silent host trips the board's watchdog).

* :func:`run_move`: the on-board position loop (``POS``) on a step or a motion profile; a
  profile is streamed as one setpoint per sample (the loop itself runs on the board).
* :func:`run_sweep`: one sine per frequency (``SINE``, the board sets the voltage at every sample),
  around an operating voltage; the samples carry the frequency as their ``setpoint``, so the
  recording says which segment each sample belongs to (:func:`labkit.fitting.lockin.sweep_response`).
* :func:`run_chirp`: one linear chirp.
"""

from __future__ import annotations

import math

import numpy as np

from labkit.errors import ParameterError
from labkit.hardware.runs import _run, samples_frame
from labkit.hardware.validate import check_number, check_position, check_position_controller, check_sine

#: Lowest frequency of the default sweep [Hz] (the issue's 0.1 Hz: well below the motor's corner,
#: 1 / (2 pi tau) ~ 1 Hz, so the sweep shows the static gain).
F_MIN = 0.1


def sweep_frequencies(sample_time: float, *, f_min: float = F_MIN, f_max: float | None = None,
                      n: int = 14) -> np.ndarray:
    """``n`` log-spaced frequencies [Hz] from ``f_min`` to ``f_max`` (default 0.9 of the Nyquist limit
    ``1 / (2 Ts)``: at the limit itself a sine sampled at its zero crossings carries nothing)."""
    Ts = check_number("sample_time", sample_time, "s", positive=True)
    nyq = 0.5 / Ts
    f_max = 0.9 * nyq if f_max is None else check_number("f_max", f_max, "Hz", positive=True)
    f_min = check_number("f_min", f_min, "Hz", positive=True)
    if not f_min < f_max <= nyq:
        raise ParameterError(f"need 0 < f_min < f_max <= {nyq:g} Hz (Nyquist at Ts = {Ts:g} s), "
                             f"got f_min = {f_min:g}, f_max = {f_max:g}.")
    if isinstance(n, bool) or not isinstance(n, int) or n < 2:
        raise ParameterError(f"n must be a whole number of frequencies >= 2, got {n!r}.")
    return np.geomspace(f_min, f_max, n)


def segment_seconds(f: float, *, periods: float = 3.0, min_seconds: float = 3.0, settle: float = 0.6) -> float:
    """How long one stepped-sine segment lasts [s]: ``settle`` (the transient, dropped by the analysis)
    plus ``periods`` periods, and at least ``min_seconds`` of them."""
    return settle + max(periods / f, min_seconds)


def run_sweep(motor, frequencies, *, offset: float, amplitude: float, periods: float = 3.0,
              min_seconds: float = 3.0, settle: float = 0.6, record=None, progress=None, **metadata):
    """A stepped-sine sweep: ``offset + amplitude sin(2 pi f t)`` [V] at each frequency in turn.

    Parameters
    ----------
    motor : Motor
    frequencies : array of float
        [Hz], each within the Nyquist limit of the motor's sample time.
    offset, amplitude : float
        Operating voltage and sine amplitude [V] (within the supply together).
    periods, min_seconds, settle : float
        Segment length (:func:`segment_seconds`).
    record : path, optional
        CSV of every sample as it arrives; the ``setpoint`` column holds the frequency [Hz].
    progress : callable(done, total, label), optional
        Called before each frequency (:class:`labkit.progress.Progress`).

    Returns
    -------
    pandas.DataFrame
        ``t, seq, u, omega, counts, i, setpoint, fault`` and ``f`` [Hz] (= setpoint).
    """
    freqs = [float(f) for f in np.atleast_1d(np.asarray(frequencies, dtype=float))]
    if not freqs:
        raise ParameterError("frequencies is empty; give at least one [Hz] (sweep_frequencies(Ts) makes a grid).")
    for f in freqs:
        check_sine(offset, amplitude, f, motor.sample_time, motor.v_supply)
    lengths = [segment_seconds(f, periods=periods, min_seconds=min_seconds, settle=settle) for f in freqs]
    total = float(sum(lengths))
    events = []
    t = 0.0
    for k, (f, seconds) in enumerate(zip(freqs, lengths)):
        if k:
            def step(k=k, f=f):
                if progress is not None:
                    progress(k, len(freqs), f"{f:.3g} Hz")
                motor.run_sine(offset, amplitude, f)
            events.append((t, step))
        t += seconds

    def start():
        motor.drain()
        if record is not None:
            motor.record_to(record, experiment="stepped-sine sweep", offset=offset, amplitude=amplitude,
                            frequencies=" ".join(f"{f:.6g}" for f in freqs), setpoint_unit="Hz", **metadata)
        if progress is not None:
            progress(0, len(freqs), f"{freqs[0]:.3g} Hz")
        motor.run_sine(offset, amplitude, freqs[0])

    samples = _run(motor, start, total, events, None, record)
    if progress is not None:
        progress(len(freqs), len(freqs))
    df = samples_frame(samples)
    df["f"] = df["setpoint"]
    return df


def run_chirp(motor, f_start: float, f_end: float, duration: float, *, offset: float, amplitude: float,
              record=None, **metadata):
    """One linear chirp from ``f_start`` to ``f_end`` [Hz] over ``duration`` [s] around ``offset`` [V].
    Returns the samples as :func:`run_sweep` does (``f``: the instantaneous frequency)."""
    off, amp, f0, f1, dur = check_sine(offset, amplitude, f_start, motor.sample_time, motor.v_supply,
                                       f_end, duration)

    def start():
        motor.drain()
        if record is not None:
            motor.record_to(record, experiment=f"chirp {f0:g} -> {f1:g} Hz in {dur:g} s", offset=off,
                            amplitude=amp, setpoint_unit="Hz", **metadata)
        motor.run_sine(off, amp, f0, f_end=f1, duration=dur)

    df = samples_frame(_run(motor, start, dur, [], None, record))
    df["f"] = df["setpoint"]
    return df


def run_move(motor, controller, *, target: int | None = None, profile=None, duration: float,
             record=None, on_sample=None, **metadata) -> list:
    """The on-board position loop on a step to ``target`` [counts] or along ``profile``, for ``duration`` [s].

    The count is zeroed on connecting, so targets are counts from where the shaft stood then. A
    ``profile`` (:mod:`labkit.control.profiles`, angles [rad] from its own ``start``) is sent as one
    ``POS`` per sample, rounded to whole counts, the setpoint of the time of the next sample. The
    loop starts on the first setpoint with no integral. Samples carry the setpoint [counts].
    """
    controller = check_position_controller(controller)
    duration = check_number("duration", duration, "s", positive=True)
    if (target is None) == (profile is None):
        raise ParameterError("give either target=<counts> (a step) or profile=<move> (labkit.control.profiles).")
    cpr = motor.counts_per_rev
    Ts = motor.sample_time
    if profile is not None:
        if not callable(profile):
            raise ParameterError(f"profile must be a move from labkit.control.profiles, got {profile!r}.")

        def counts_at(t):
            return check_position(int(round(float(np.asarray(profile(t))) * cpr / (2 * math.pi))))
        first = counts_at(0.0)
        what = f"move {getattr(profile, 'kind', 'profile')} to {counts_at(1e9)} counts"
    else:
        first = check_position(target)
        what = f"step to {first} counts"
    state = {"t0": None, "last": first}

    def start():
        motor.drain()
        if record is not None:
            motor.record_to(record, experiment=f"position {what}", controller=controller.describe(),
                            setpoint_unit="counts", **metadata)
        motor.run_position(controller, first)

    def follow(sample):           # in the thread that reads the samples: the profile on time
        if state["t0"] is None:
            state["t0"] = sample.t
        want = counts_at(sample.t - state["t0"] + Ts)
        if want != state["last"]:
            motor.set_position(want)
            state["last"] = want

    return _run(motor, start, duration, [], on_sample, record, act=follow if profile is not None else None)

