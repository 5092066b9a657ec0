"""Live widgets: controls whose every change re-runs a function and redraws a figure.

One pattern for every lesson's widget, testable from Python without a browser::

    lf = LiveFigure({"J": FloatSlider(...)}, update, fig)
    lf.controls["J"].value = 2e-3     # -> update() runs, fig's lines change
    lf.metrics                        # numbers the last update computed

The figure is a plain :class:`matplotlib.figure.Figure` (not pyplot), shown in
an ``ipywidgets.Output`` so it redraws with any backend, including the inline one.
"""

from __future__ import annotations

from typing import Callable

import ipywidgets as W
from matplotlib.figure import Figure


class LiveFigure:
    """Controls, a figure and a metrics table that follow each other.

    Parameters
    ----------
    controls : dict of name -> ipywidgets.ValueWidget
        The inputs; ``update`` receives their ``.value`` by name.
    update : callable(values: dict) -> dict or None
        Re-simulates and updates the figure's artists in place; may return a
        dict of metrics (shown under the figure and kept in :attr:`metrics`).
    fig : matplotlib.figure.Figure
        The figure the update draws into.
    """

    def __init__(self, controls: dict, update: Callable[[dict], dict | None], fig: Figure) -> None:
        self.controls = dict(controls)
        self._update = update
        self.fig = fig
        self.metrics: dict = {}
        _register_png_formatter()
        self.output = W.Output()
        self.metrics_view = W.HTML()
        self.updates = 0
        for w in self.controls.values():
            w.observe(self._on_change, names="value")
        box = W.VBox(list(self.controls.values()), layout=W.Layout(min_width="320px"))
        self.widget = W.VBox([W.HBox([box, self.metrics_view]), self.output])
        self.refresh()

    @property
    def values(self) -> dict:
        return {k: w.value for k, w in self.controls.items()}

    def _on_change(self, _change) -> None:
        self.refresh()

    def refresh(self) -> None:
        """Run the update with the current control values and redraw."""
        from IPython.display import display

        result = self._update(self.values)
        self.metrics = dict(result or {})
        self.updates += 1
        self.metrics_view.value = self._metrics_html()
        self.fig.canvas.draw_idle()
        if _in_kernel():
            with self.output:
                self.output.clear_output(wait=True)
                display(self.fig)

    def _metrics_html(self) -> str:
        if not self.metrics:
            return ""
        rows = "".join(
            f"<tr><td style='padding-right:1em'>{k}</td><td>{v:.4g}</td></tr>"
            if isinstance(v, (int, float)) else f"<tr><td style='padding-right:1em'>{k}</td><td>{v}</td></tr>"
            for k, v in self.metrics.items()
        )
        return f"<table>{rows}</table>"

    def _ipython_display_(self) -> None:
        from IPython.display import display

        display(self.widget)


def _in_kernel() -> bool:
    try:
        from IPython import get_ipython
    except ImportError:  # pragma: no cover
        return False
    ip = get_ipython()
    return ip is not None and getattr(ip, "kernel", None) is not None


_FORMATTER_READY = False


def _register_png_formatter() -> None:
    """Let IPython show plain (pyplot-free) Figures as PNG, whatever the backend."""
    global _FORMATTER_READY
    if _FORMATTER_READY:
        return
    try:
        from IPython import get_ipython
        from IPython.core.pylabtools import print_figure
    except ImportError:  # pragma: no cover
        return
    ip = get_ipython()
    if ip is None:
        return
    ip.display_formatter.formatters["image/png"].for_type(Figure, lambda f: print_figure(f, "png", dpi=90))
    _FORMATTER_READY = True


def new_figure(nrows: int = 1, ncols: int = 1, figsize=(8, 4), **kw):
    """A pyplot-free figure and its axes (it is only shown when displayed)."""
    _register_png_formatter()
    fig = Figure(figsize=figsize, layout="constrained")
    axes = fig.subplots(nrows, ncols, **kw)
    return fig, axes
