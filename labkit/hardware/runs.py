"""The experiments run on a motor: the open-loop step test and the on-board PI through setpoint steps.

Each run records exactly its own samples (from the first one with its starting voltage
applied to the last; not the 0 V sample after it), stops on a latched board fault with
:class:`~labkit.errors.DeviceFault`, and leaves the motor at 0 V however it ends.
"""

from __future__ import annotations

import pandas as pd

from labkit.errors import DeviceFault, LabkitError, ParameterError
from labkit.hardware.interface import FAULTS
from labkit.hardware.validate import check_number, check_pi


def run_step(motor, v_from: float = 2.0, v_to: float = 10.0, *, at: float = 1.0, duration: float = 3.0,
             record=None, on_sample=None, **metadata) -> list:
    """The open-loop step test: ``v_from`` [V], then ``v_to`` [V] from ``at`` [s], for ``duration`` [s].

    ``record``: a CSV file that gets exactly the run's samples, starting with
    ``v_from`` already applied (extra keywords become metadata lines). The motor
    is left at 0 V. ``on_sample(sample)`` is called for every sample (e.g. a live
    plot). Returns the samples. A latched board fault stops the run with
    :class:`~labkit.errors.DeviceFault`.
    """
    v_from = check_number("v_from", v_from, "V")
    v_to = check_number("v_to", v_to, "V")
    duration = check_number("duration", duration, "s", positive=True)
    at = check_number("at", at, "s", non_negative=True)
    if at >= duration:
        raise ParameterError(f"the step time ({at!r} s) must come before the end of the run ({duration!r} s).")
    for v in (v_from, v_to):
        if abs(v) > motor.v_supply:
            raise ParameterError(f"{v!r} V is beyond the {motor.v_supply:g} V supply; the board would clamp it.")
    def start():
        motor.set_voltage(v_from)
        motor.drain()
        if record is not None:
            motor.record_to(record, experiment=f"step {v_from:g} V -> {v_to:g} V at {at:g} s", **metadata)

    return _run(motor, start, duration, [(at, lambda: motor.set_voltage(v_to))], on_sample, record)


def run_pi_steps(motor, kc: float, ti: float, setpoints, *, duration: float, anti_windup: str = "conditional",
                 tt: float | None = None, record=None, on_sample=None, **metadata) -> list:
    """A closed-loop run of the on-board PI through setpoint steps, then 0 V.

    Parameters
    ----------
    setpoints : float or list of (time [s], setpoint [rad/s])
        A constant setpoint from the start, or steps at the given times after the
        first sample. The PI is started at the first setpoint (bumpless: its
        integral starts at ``u_now - P``); a run that starts at rest with a first
        setpoint of 0 starts with a zero integral, as a simulation does.
    duration : float
        Length [s].
    record : path, optional
        CSV file for exactly the run's samples (extra keywords become metadata lines).
    """
    kc, ti, _, mode, tt = check_pi(kc, ti, 0.0, anti_windup, tt)
    if isinstance(setpoints, (int, float)) and not isinstance(setpoints, bool):
        setpoints = [(0.0, float(setpoints))]
    try:
        plan = sorted((check_number("setpoint time", t, "s", non_negative=True),
                       check_number("setpoint", w, "rad/s")) for t, w in setpoints)
    except (TypeError, ValueError):
        raise ParameterError(
            f"setpoints must be a speed [rad/s] or a list of (time [s], speed [rad/s]) pairs, got {setpoints!r}."
        ) from None
    if not plan:
        raise ParameterError("setpoints is empty; give at least one (time, speed) pair.")
    duration = check_number("duration", duration, "s", positive=True)
    def start():
        motor.drain()
        if record is not None:
            motor.record_to(record, experiment="on-board PI", kc=kc, ti=ti, anti_windup=mode,
                            tt=tt if tt else ti, setpoints=" ".join(f"{t:g}s:{w:g}" for t, w in plan), **metadata)
        motor.run_pi(kc, ti, plan[0][1], anti_windup=mode, tt=tt)

    events = [(t, lambda w=w: motor.set_setpoint(w)) for t, w in plan[1:]]
    return _run(motor, start, duration, events, on_sample, record)


def _run(motor, start, duration: float, events, on_sample, record, act=None) -> list:
    """``start()``, then the schedule; 0 V at the end and on any error (the error goes on).

    ``act(sample)``, when given, acts on the motor at each sample (a profile's next setpoint): it
    runs where the samples are read, on time, never after the run (unlike ``on_sample``).

    The samples the live plot (``on_sample``) has not taken yet when the run ends are given to
    it after the motor is at 0 V and the recording closed: a slow plot never lengthens a run.
    """
    def finish(last=None) -> None:
        if record is not None:
            # the file holds exactly the run: neither a sample the board sent while the run was ending nor
            # the 0 V sample after it
            motor.stop_recording(complete=True, through=last)
        motor.stop()

    try:
        start()
        out, late = _run_schedule(motor, duration, events, on_sample, finish, act)
    except BaseException:
        _stop_quietly(motor)
        raise
    for s in late:
        on_sample(s)
    return out


_END = object()


def _run_schedule(motor, duration: float, events, on_sample, finish=None, act=None) -> tuple[list, list]:
    """Read ``duration`` [s] of samples; run each ``(time [s], action)`` at the first sample at
    least ``time`` after the first one (half a period early counts); ``finish()`` right after the
    last sample (closing the recording, 0 V).

    The samples are read, and the actions run, in a thread of their own as the samples arrive,
    while this thread feeds them to ``on_sample``: a live plot that takes longer than a sample
    period to redraw (a busy computer, a notebook page) delays only itself, never a step or a
    setpoint change (issue 18: a setpoint planned for 0.5 s had come at 0.75 s, and at 1.05 s on
    a busy machine). Returns all the samples and those ``on_sample`` has not had yet.
    """
    import queue
    import threading

    out: list = []
    feed: queue.Queue = queue.Queue()
    stop, done = threading.Event(), threading.Event()

    def pump() -> None:
        try:
            nxt = 0
            t0 = None
            for s in motor.samples(duration):
                _check_fault(s)
                t0 = s.t if t0 is None else t0
                while nxt < len(events) and s.t - t0 >= events[nxt][0] - 0.5 * motor.sample_time:
                    events[nxt][1]()
                    nxt += 1
                if act is not None:
                    act(s)
                out.append(s)
                feed.put(s)
                if stop.is_set():
                    return
            if finish is not None:
                finish(out[-1] if out else None)
        except BaseException as exc:  # noqa: B036 - handed to the caller's thread and raised there
            feed.put(exc)
        finally:
            done.set()
            feed.put(_END)

    reader = threading.Thread(target=pump, name="labkit-run-schedule", daemon=True)
    reader.start()
    late: list = []
    try:
        while True:
            item = feed.get()
            if item is _END:
                break
            if isinstance(item, BaseException):
                raise item
            if done.is_set():           # the run is over: what is left waits until the motor is at 0 V
                late.append(item)
            elif on_sample is not None:
                on_sample(item)
    except BaseException:
        stop.set()                      # Ctrl-C or a failing plot: the reader ends with its next sample
        reader.join(timeout=max(1.0, 4 * motor.sample_time))
        raise
    reader.join()
    return out, (late if on_sample is not None else [])


def _stop_quietly(motor) -> None:
    """0 V while another error is on its way (which says more than a failing STOP would)."""
    if motor.closed:
        return
    try:
        motor.stop()
    except LabkitError:
        pass  # the link is gone; the board's watchdog sets 0 V


def _check_fault(sample) -> None:
    if sample.fault:
        raise DeviceFault(
            f"the board latched fault {sample.fault} at t = {sample.t:.2f} s ({FAULTS.get(sample.fault, '?')}); "
            "the motor is at 0 V. The samples so far are in the recording."
        )


def samples_frame(samples):
    """Samples as a DataFrame: ``t`` [s] from the first, ``seq``, ``u`` [V], ``omega`` [rad/s], ``counts``, ``i`` [A],
    ``setpoint`` [rad/s], ``fault``."""
    rows = [(s.t, s.seq, s.u, s.omega, s.counts, s.i, s.setpoint, s.fault) for s in samples]
    df = pd.DataFrame(rows, columns=["t", "seq", "u", "omega", "counts", "i", "setpoint", "fault"])
    if len(df):
        df["t"] = df["t"] - df["t"].iloc[0]
    return df
