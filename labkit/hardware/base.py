"""What both motors (simulated and serial) share: iteration, recording as samples arrive, safe closing.

:class:`MotorBase` implements the parts of :class:`labkit.hardware.interface.Motor` that
do not depend on the device; leaving a ``with`` block sets 0 V however it ends.
"""

from __future__ import annotations

from typing import Iterator

from labkit.errors import DeviceError
from labkit.hardware.interface import DEFAULT_SAMPLE_TIME, Sample
from labkit.hardware.recorder import Recorder
from labkit.hardware.validate import check_number


class MotorBase:
    """Behaviour both motors share: iteration, recording, safe closing.

    Subclasses implement ``read``, ``latest``, ``set_voltage``, ``stop``,
    ``run_pi``, ``set_setpoint``, ``_close`` and ``metadata``.
    """

    sample_time: float = DEFAULT_SAMPLE_TIME
    counts_per_rev: int = 360
    v_supply: float = 12.0
    source: str = "?"
    lost_samples: int = 0

    def __init__(self) -> None:
        self._recorder = None
        self.last_recorder = None   #: the most recently closed Recorder (its ``rows``, ``path``)
        self._closed = False
        self._owned: list = []     # things to close after the motor (e.g. the simulated Arduino)

    def attach(self, resource) -> None:
        """Close ``resource`` (anything with ``close()``) when this motor closes, after setting 0 V."""
        self._owned.append(resource)

    # --- recording -------------------------------------------------
    def record_to(self, path, **metadata):
        """Write every following sample to the CSV file ``path`` as it arrives (flushed per line).

        Extra keyword arguments become ``# key: value`` metadata lines (after the
        device's own: sample time, counts per rev, supply, source, firmware).
        Returns the :class:`labkit.hardware.recorder.Recorder`. A previous recording is closed.
        """
        self._check_open()
        rec = Recorder(path, {**self.metadata, **metadata})
        old, self._recorder = self._recorder, rec
        if old is not None:
            old.close()
        return rec

    def stop_recording(self, complete: bool = False, through=None) -> None:
        """Close the CSV file (samples keep coming, but are no longer written).

        ``complete``: the run ended normally; the file gets its ``# status: complete`` line.
        ``through``: the run's last sample; rows recorded after it are taken off (see ``Recorder.finish``).
        """
        rec, self._recorder = self._recorder, None
        if rec is not None:
            rec.finish(through) if complete else rec.close()
            self.last_recorder = rec

    @property
    def recorder(self):
        """The active :class:`~labkit.hardware.recorder.Recorder`, or ``None``."""
        return self._recorder

    def _record(self, sample: Sample) -> None:
        rec = self._recorder
        if rec is not None:
            rec.write(sample)

    # --- iteration -------------------------------------------------
    def samples(self, duration: float, *, timeout: float | None = None) -> Iterator[Sample]:
        """Yield the samples of the next ``duration`` seconds [s] (``round(duration / Ts)`` samples).

        The count follows the device clock, so a lost line does not lengthen the run.
        """
        duration = check_number("duration", duration, "s", positive=True)
        n = max(1, round(duration / self.sample_time))
        first = self.read(timeout)
        yield first
        t_last = first.t + (n - 1) * self.sample_time - 0.5 * self.sample_time
        if n == 1:
            return
        while True:
            s = self.read(timeout)
            yield s
            if s.t >= t_last:
                return

    # --- lifetime --------------------------------------------------
    @property
    def closed(self) -> bool:
        return self._closed

    def _check_open(self) -> None:
        if self._closed:
            raise DeviceError(
                f"this motor ({self.source}) is closed; open it again with labkit.hardware.connect.open_motor(...)."
            )

    def close(self) -> None:
        """Set 0 V, stop the stream and release the device. Safe to call twice."""
        if self._closed:
            return
        try:
            self._close()
        finally:
            self._closed = True
            self.stop_recording()
            while self._owned:
                self._owned.pop().close()

    def _close(self) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def __enter__(self):
        return self

    def __exit__(self, exc_type, *exc) -> None:
        if exc_type is None and self._recorder is not None:
            self.stop_recording(complete=True)  # the with block ended normally: a complete recording
        self.close()

    def __repr__(self) -> str:
        state = "closed" if self._closed else "open"
        return f"<{type(self).__name__} {self.source} Ts={self.sample_time:g} s {state}>"
