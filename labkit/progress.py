"""Progress of long work: a small bar in a notebook, a one-line counter on a terminal.

Anything a student or instructor waits for more than about two seconds (a
diagnosis, the effect explorer's first fit, grading a class) takes a
``progress`` callback and calls it as it goes::

    progress = Progress("diagnosis")
    for k, name in enumerate(names):
        progress(k, len(names), name)       # (done, total, label)
        ...
    progress(len(names), len(names))        # done: the bar fills, the line ends

Nothing is shown for work that finishes within :data:`DELAY_S`: quick calls
stay silent, so the same code can report on every call. ``total=None`` means
"not known in advance": a counter without a bar.

In a notebook (an IPython kernel) the display is an ``ipywidgets.IntProgress``
with a label beside it (shown with ``display``: pass one to put it in a widget of
your own, since output from a widget's callback has no cell to go to); elsewhere it is one line on ``stderr`` rewritten in place
with ``\\r`` (``label  12/40 [#####......] 30 %  4 s``), ended by a newline when
the work is done. The clock is injectable, so tests need no sleeps.
"""

from __future__ import annotations

import html
import sys
import time
from typing import Callable, TextIO

from labkit.live import _in_kernel

#: seconds of work before anything is shown.
DELAY_S = 2.0
#: smallest interval between two terminal redraws [s] (the notebook widget is cheap to update).
REDRAW_S = 0.1
#: width of the terminal bar [characters].
BAR_WIDTH = 20


class Progress:
    """A callback ``progress(done, total, label)`` that shows progress once work is slow.

    Parameters
    ----------
    title : str
        What is being done ("diagnosis", "fitting base + delay"); shown before the label.
    delay : float
        Seconds [s] from the first call before anything is shown (default :data:`DELAY_S`).
    clock : callable() -> float
        Monotonic time [s]; default :func:`time.monotonic`. Tests pass a fake one.
    stream : file-like, optional
        Where the terminal line goes (default ``sys.stderr``, looked up at each write).
    notebook : bool, optional
        Force the notebook widget (True) or the terminal line (False); default:
        the widget when running inside an IPython kernel.
    display : callable(widget), optional
        Shows the notebook widget (default :func:`IPython.display.display`).

    Notes
    -----
    The first call starts the clock; calling with ``done >= total`` (or
    :meth:`close`) ends the display: the bar is left full, the terminal line gets
    its newline. A later call starts a new run of work (the clock restarts).
    """

    def __init__(self, title: str = "", *, delay: float = DELAY_S, clock: Callable[[], float] = time.monotonic,
                 stream: TextIO | None = None, notebook: bool | None = None,
                 display: Callable | None = None) -> None:
        self.title = title
        self.delay = float(delay)
        self.clock = clock
        self._stream = stream
        self.notebook = _in_kernel() if notebook is None else bool(notebook)
        self._display = display
        self._start: float | None = None
        self._last_draw = -float("inf")
        self.shown = False
        self.widget = None          # (IntProgress, Label) box once shown in a notebook
        self._bar = self._label = None
        self._line_len = 0

    # -- the callback -------------------------------------------------------------------
    def __call__(self, done: int, total: int | None = None, label: str = "") -> None:
        now = self.clock()
        if self._start is None:
            self._start = now
        finished = total is not None and done >= total
        elapsed = now - self._start
        if not self.shown and elapsed < self.delay:
            if finished:
                self._reset()
            return
        if self.notebook:
            self._draw_widget(done, total, label, elapsed)
        elif finished or now - self._last_draw >= REDRAW_S or not self.shown:
            self._draw_line(done, total, label, elapsed, end="\n" if finished else "")
            self._last_draw = now
        self.shown = True
        if finished:
            self._reset()

    def close(self) -> None:
        """End the display (work stopped early, or its total was not known)."""
        if self.shown and not self.notebook and self._line_len:
            self._write("\n")
        self._reset()

    def __enter__(self) -> "Progress":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- text -------------------------------------------------------------------------
    def text(self, done: int, total: int | None, label: str, elapsed: float) -> str:
        """The status text: ``title: label  done/total  12 s`` (no bar)."""
        head = ": ".join(s for s in (self.title, label) if s)
        count = f"{done}/{total}" if total is not None else f"{done}"
        return f"{head}  {count}  {elapsed:.0f} s" if head else f"{count}  {elapsed:.0f} s"

    def line(self, done: int, total: int | None, label: str, elapsed: float) -> str:
        """The terminal line: the status text with a bar and a percentage when the total is known."""
        text = self.text(done, total, label, elapsed)
        if not total:
            return text
        frac = min(max(done / total, 0.0), 1.0)
        filled = round(frac * BAR_WIDTH)
        bar = "#" * filled + "." * (BAR_WIDTH - filled)
        head, _, tail = text.rpartition("  ")
        return f"{head} [{bar}] {100 * frac:3.0f} %  {tail}"

    # -- output ------------------------------------------------------------------------
    def _draw_line(self, done, total, label, elapsed, end: str) -> None:
        s = self.line(done, total, label, elapsed)
        pad = " " * max(0, self._line_len - len(s))     # wipe what a longer previous line left
        self._write("\r" + s + pad + end)
        self._line_len = 0 if end else len(s)

    def _write(self, s: str) -> None:
        stream = self._stream if self._stream is not None else sys.stderr
        stream.write(s)
        stream.flush()

    def _draw_widget(self, done, total, label, elapsed) -> None:
        import ipywidgets as W

        if self.widget is None:
            self._bar = W.IntProgress(min=0, max=1, value=0, layout=W.Layout(width="180px"))
            self._label = W.HTML()          # wraps at spaces in a narrow column (a Label would cut it)
            self.widget = W.HBox([self._bar, self._label], layout=W.Layout(flex_flow="row wrap"))
            show = self._display
            if show is None:
                from IPython.display import display as show
            show(self.widget)
        if total:
            self._bar.max = int(total)
            self._bar.value = int(min(done, total))
            self._bar.bar_style = "success" if done >= total else ""
        else:
            self._bar.max, self._bar.value = 1, 0
        self._label.value = html.escape(self.text(done, total, label, elapsed))

    def _reset(self) -> None:
        self._start = None
        self._last_draw = -float("inf")
        self.shown = False
        self.widget = None
        self._line_len = 0



def command_progress(title: str, terminal: Callable[[], Callable]) -> Callable:
    """The progress callback of a ``labkit`` command: the notebook bar when it runs in a kernel.

    A command called from a notebook cell (:func:`labkit.cli.command`) shows a :class:`Progress`
    bar titled ``title``, not text on stderr (which a notebook shows as a pink, error-looking
    block); run from a terminal it keeps its own stderr line, ``terminal()``.
    """
    return Progress(title) if _in_kernel() else terminal()
