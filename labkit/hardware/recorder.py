"""Where a run's samples go: a CSV file written line by line, and a live plot.

The file is the course's measurement format (read by
``labkit.measurement.files.load_measurement``): leading ``# key: value`` metadata
lines, a header row, then one row per sample::

    # sample_time: 0.05
    # counts_per_rev: 360
    # supply: 12
    # source: serial /dev/ttyACM0
    # firmware: labkit-motor 1.1.0
    # status: running
    t,u,omega,counts,i,setpoint
    0.000,2.000,0,0,0.0000,0.0000
    ...
    # status: complete

Columns: ``t`` [s] from the first recorded sample, ``u`` applied voltage [V],
``omega`` output-shaft speed [rad/s], ``counts`` encoder count, ``i`` current [A],
``setpoint`` [rad/s]. Every row is flushed to the operating system as soon as
the sample arrives, so a crashed kernel or a pulled USB cable loses nothing
already received. The header says ``# status: running``; a run that ends normally
(:meth:`Recorder.finish`) gets a last line ``# status: complete``, so a file without it
is a run that was cut short (the loader warns).

The recorder never writes into an existing file: a new recording goes to a new file
(created exclusively). Replacing a file (``replace=True``) writes a new temporary file
beside it, which takes the old one's place when the recording is closed; until then the
old file is untouched (a killed process leaves the old file and the partial
``.NAME.recording-*.tmp`` beside it).
"""

from __future__ import annotations

import collections
import math
import os
import threading
import time
from pathlib import Path

from labkit import safefiles
from labkit.errors import DataFileError, ParameterError

#: Column order of a recorded run (the measurement format).
COLUMNS = ("t", "u", "omega", "counts", "i", "setpoint")


def _meta_value(v) -> str:
    text = f"{v:.9g}" if isinstance(v, float) else str(v)
    return " ".join(text.split())  # one line, no newlines


class Recorder:
    """Append samples to a CSV file as they arrive.

    Parameters
    ----------
    path : str or Path
        The CSV file (parent folders are created).
    metadata : dict, optional
        Written first as ``# key: value`` lines (keys and values on one line each).
    fsync : bool
        Also ask the OS to write each line to disk (survives a power cut, slower).
        Default False: each line is flushed to the OS, which survives a crash of Python.
    replace : bool
        An existing ``path`` is replaced when the recording closes (default True, so a
        notebook cell can be run again); False refuses it (``labkit step`` without ``--force``).
    """

    STATUS_RUNNING = "# status: running"
    STATUS_COMPLETE = "# status: complete"

    def __init__(self, path, metadata: dict | None = None, *, fsync: bool = False, replace: bool = True) -> None:
        self.path = Path(path)
        self.rows = 0
        self._ends = collections.deque(maxlen=256)   # (seq, file offset after its row) of the last rows
        self.t0: float | None = None
        self.complete = False
        self._fsync = fsync
        self._lock = threading.Lock()
        self._pending = None     # (temporary file, the file it replaces at close) when replacing
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            if self.path.is_dir() and not self.path.is_symlink():
                raise IsADirectoryError(21, "it is a folder")
            if os.path.lexists(self.path) and not replace:
                raise DataFileError(f"the recording {str(self.path)!r} already exists; pass --force "
                                    "(replace=True) to replace it, or choose another name.")
            try:   # a new file created exclusively, or a temporary one beside the (regular) file it replaces
                self._file, self._pending = safefiles.open_recording(self.path, force=replace, what="recording")
            except ParameterError as exc:
                raise DataFileError(str(exc)) from None
        except OSError as exc:
            raise DataFileError(
                f"cannot write the recording {str(self.path)!r}: {exc.strerror or exc}. "
                "Choose a folder you can write to, e.g. out='runs/step.csv'."
            ) from None
        lines = []
        for key, value in (metadata or {}).items():
            key = str(key).strip().replace(":", "_").replace("\n", " ")
            if key == "status":
                continue
            lines.append(f"# {key}: {_meta_value(value)}\n")
        lines.append(self.STATUS_RUNNING + "\n")
        lines.append(",".join(COLUMNS) + "\n")
        self._write("".join(lines))

    def _write(self, text: str) -> None:
        try:
            self._file.write(text)
            self._file.flush()
            if self._fsync:
                os.fsync(self._file.fileno())
        except OSError as exc:
            raise DataFileError(
                f"writing the recording {str(self.path)!r} failed: {exc.strerror or exc} (disk full? removed?)."
            ) from None

    def write(self, sample) -> None:
        """Append one :class:`~labkit.hardware.interface.Sample` as a row and flush it."""
        with self._lock:
            if self._file.closed:
                return
            if self.t0 is None:
                self.t0 = sample.t
            t = sample.t - self.t0
            omega = sample.omega if math.isfinite(sample.omega) else 0.0
            self._write(
                f"{t:.3f},{sample.u:.3f},{omega:.6g},{int(sample.counts)},{sample.i:.4f},{sample.setpoint:.4f}\n"
            )
            self.rows += 1
            self._ends.append((getattr(sample, "seq", None), self._file.tell()))

    @property
    def closed(self) -> bool:
        return self._file.closed

    def finish(self, through=None) -> None:
        """The run ended normally: write the ``# status: complete`` line and close the file.

        ``through``: the run's last sample. Rows the device sent after it (written as they arrived, while
        the run was ending: the reading thread is not the one that ends the run) are taken off the file
        first, so that it holds exactly the run."""
        with self._lock:
            seq = getattr(through, "seq", None)
            ends = [(s, end) for s, end in self._ends if s is not None]
            if not self._file.closed and seq is not None and ends and ends[-1][0] != seq:
                cut = next((k for k, (s, _) in enumerate(ends) if s == seq), None)
                if cut is not None:
                    self._file.truncate(ends[cut][1])
                    self._file.seek(ends[cut][1])
                    self.rows -= len(ends) - 1 - cut
            if not self._file.closed and not self.complete:
                self._write(self.STATUS_COMPLETE + "\n")
                self.complete = True
        self.close()

    def close(self) -> None:
        """Close the file (safe to call twice); a replacing recording takes the old file's place.

        Without :meth:`finish` first the file keeps ``# status: running`` and no
        ending line: a run that was cut short.
        """
        with self._lock:
            if self._file.closed:
                return
            self._file.close()
            pending, self._pending = self._pending, None
            safefiles.finish_recording(pending)

    def __enter__(self):
        return self

    def __exit__(self, exc_type, *exc) -> None:
        if exc_type is None:
            self.finish()
        else:
            self.close()

    def __repr__(self) -> str:
        return f"<Recorder {str(self.path)!r} rows={self.rows}{' closed' if self.closed else ''}>"


class RunPlot:
    """A live plot of a run: speed and setpoint on top, voltage below, redrawn every few samples.

    Feed it samples (``plot.add(sample)``) while the run goes; in Jupyter it
    redraws its :class:`ipywidgets.Output` every ``every`` samples, so the
    student watches the motor respond. Display the object (last expression of a
    cell, or ``display(plot)``) *before* the run starts.

    Parameters
    ----------
    title : str
        Figure title.
    every : int
        Redraw after this many new samples (default 5: 4 redraws per second at Ts = 50 ms).
    reference : DataFrame or dict, optional
        A curve to draw under the data (``t`` [s], ``omega`` [rad/s]), e.g. the simulation.
    setpoint : bool, optional
        Draw the setpoint [rad/s]: True, False (an open-loop run has none), or None (default):
        from the first sample whose setpoint is not 0.
    clock : callable() -> float
        Monotonic time [s] (default :func:`time.monotonic`; tests pass a fake one).

    Notes
    -----
    Redrawing costs time (tens of ms, more on a busy computer or in a notebook page), so after
    a redraw that took ``d`` seconds the next one waits at least ``2 d``: the plot takes at most a
    third of the time and keeps up with the samples (it skips redraws, never samples).
    """

    def __init__(self, title: str = "run", every: int = 5, reference=None, setpoint: bool | None = None,
                 clock=None) -> None:
        import ipywidgets as W

        from labkit.live import new_figure

        if not isinstance(every, int) or isinstance(every, bool) or every < 1:
            raise ParameterError(f"every must be a whole number of samples >= 1, got {every!r}.")
        self.every = every
        self.show_setpoint = setpoint
        self.clock = clock or time.monotonic
        self._next_draw = -math.inf       # [s] of self.clock: no redraw before
        self._since = 0                   # samples added since the last redraw
        self.fig, (self.ax_w, self.ax_u) = new_figure(2, 1, figsize=(8, 5), sharex=True)
        self.fig.suptitle(title)
        self.t: list[float] = []
        self.omega: list[float] = []
        self.u: list[float] = []
        self.sp: list[float] = []
        self.t0: float | None = None
        (self.line_w,) = self.ax_w.plot([], [], label="measured omega")
        (self.line_sp,) = self.ax_w.plot([], [], "--", label="setpoint")
        (self.line_u,) = self.ax_u.plot([], [], drawstyle="steps-post", label="u")
        if reference is not None:
            self.ax_w.plot(reference["t"], reference["omega"], ":", color="0.4", label="simulation")
        self.ax_w.set_ylabel("speed [rad/s]")
        self.ax_u.set_ylabel("voltage [V]")
        self.ax_u.set_xlabel("t [s]")
        self._legend()
        self.redraws = 0
        self.output = W.Output()

    def add(self, sample) -> None:
        """Append a sample; redraw when ``every`` new samples have come in."""
        if self.t0 is None:
            self.t0 = sample.t
        self.t.append(sample.t - self.t0)
        self.omega.append(sample.omega)
        self.u.append(sample.u)
        self.sp.append(sample.setpoint)
        self._since += 1
        if self._since >= self.every and self.clock() >= self._next_draw:
            self.redraw()

    def redraw(self) -> None:
        """Update the lines with all samples so far and show the figure."""
        from labkit.live import _in_kernel

        start = self.clock()
        self.line_w.set_data(self.t, self.omega)
        self.line_sp.set_data(self.t, self.sp)
        self.line_u.set_data(self.t, self.u)
        self._legend()
        for ax in (self.ax_w, self.ax_u):
            ax.relim()
            ax.autoscale_view()
        self.redraws += 1
        if _in_kernel():
            from IPython.display import display

            with self.output:
                self.output.clear_output(wait=True)
                display(self.fig)
        now = self.clock()
        self._next_draw = now + 2.0 * (now - start)
        self._since = 0

    @property
    def setpoint_shown(self) -> bool:
        """Whether the setpoint line is drawn (see ``setpoint``)."""
        if self.show_setpoint is not None:
            return bool(self.show_setpoint)
        return any(sp != 0 for sp in self.sp)

    def _legend(self) -> None:
        self.line_sp.set_visible(self.setpoint_shown)
        self.ax_w.legend(handles=[ln for ln in self.ax_w.lines if ln.get_visible()], loc="lower right")

    def _ipython_display_(self) -> None:
        from IPython.display import display

        display(self.output)
