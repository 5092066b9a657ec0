"""Sliders that open on the lesson's value, exactly, in a real browser.

A slider's JavaScript view (noUiSlider) snaps the value to its step grid,
``min + k * step`` (for a ``FloatLogSlider`` the grid is in the exponent), as
soon as it is drawn, and sends the snapped value back to the kernel. So a
``FloatLogSlider(value=5.88e-3, min=-4.5, step=0.02)`` becomes 5.75e-3
(``10 ** -2.24``) the moment the notebook shows it, and the explorer no longer
starts from the lesson's motor. Driving the widget from Python cannot see this.

:func:`lesson_slider` prevents it in two steps:

1. the grid passes through the lesson's value: ``min`` and ``max`` are moved
   outwards (by less than one step) to ``value -/+ k * step``, so there is
   nothing to snap to;
2. what the browser sends back still carries its round-off
   (``10 ** log10(5.88e-3)`` is 5.880000000000001e-3): a value within
   :data:`ROUNDOFF` (relative) of a grid point computed in Python is replaced by
   that grid point, so the kernel keeps the lesson's value bit for bit (and every
   other grid point the student lands on is the same number each time).
"""

from __future__ import annotations

import math

import ipywidgets as W
from traitlets import validate

#: relative distance [-] below which a value the browser sends is round-off of a grid point.
ROUNDOFF = 1e-9


def anchored_range(value: float, lo: float, hi: float, step: float) -> tuple[float, float]:
    """``(min, max)`` covering ``[lo, hi]`` whose step grid passes through ``value``.

    Parameters
    ----------
    value : float
        The point the grid must contain (the lesson's value; in the slider's own
        coordinate, i.e. the exponent for a log slider).
    lo, hi : float
        The range wanted; the returned one is at most one step wider on each side.
    step : float
        Grid step (> 0).
    """
    lo, hi = min(lo, value), max(hi, value)
    below = math.ceil((value - lo) / step - 1e-9)
    above = math.ceil((hi - value) / step - 1e-9)
    # 12 digits: 12 - 120 * 0.1 is -1.8e-15, shown as "-0.0"; the browser's round-off is then caught
    return float(f"{value - below * step:.12g}"), float(f"{value + above * step:.12g}")


class _OnGrid:
    """Mixin: the value sent by the browser is pulled onto the exact Python grid point."""

    _anchor: float = 0.0          # grid origin in the slider's coordinate (the exponent for a log slider)
    _anchor_value: float = 0.0    # the exact value at the origin

    def _coord(self, v: float) -> float:
        return v

    def _from_coord(self, x: float) -> float:
        return x

    def _snap(self, v: float) -> float:
        if self.step is None or not math.isfinite(v) or v <= 0 and isinstance(self, W.FloatLogSlider):
            return v
        k = round((self._coord(v) - self._anchor) / self.step)
        g = self._anchor_value if k == 0 else self._from_coord(self._anchor + k * self.step)
        return g if abs(v - g) <= ROUNDOFF * max(abs(g), 1e-300) else v


class LessonSlider(_OnGrid, W.FloatSlider):
    """A :class:`ipywidgets.FloatSlider` that keeps its grid points exact (see the module)."""

    @validate("value")
    def _validate_value(self, proposal):
        return super()._validate_value({"value": self._snap(float(proposal["value"])), "owner": self})


class LessonLogSlider(_OnGrid, W.FloatLogSlider):
    """A :class:`ipywidgets.FloatLogSlider` that keeps its grid points exact (see the module)."""

    def _coord(self, v: float) -> float:
        return math.log(v, self.base)

    def _from_coord(self, x: float) -> float:
        return self.base ** x

    @validate("value")
    def _validate_value(self, proposal):
        return super()._validate_value({"value": self._snap(float(proposal["value"])), "owner": self})


def lesson_slider(value: float, lo: float, hi: float, step: float, *, log: bool = False, base: float = 10.0,
                  **kw) -> W.FloatSlider:
    """A slider from about ``lo`` to ``hi`` that opens on ``value`` and keeps it in the browser.

    Parameters
    ----------
    value : float
        The lesson's value (in the quantity's own unit, also for ``log=True``).
    lo, hi : float
        Range of the value (``log=True``: of its exponent, as ``FloatLogSlider.min``/``max``).
    step : float
        Step of the value (``log=True``: of the exponent).
    log : bool
        A :class:`LessonLogSlider` (value ``base ** exponent``) instead of a linear one.
    **kw
        ``description``, ``readout_format``, ... passed to the widget.
    """
    value = float(value)
    if log:
        mn, mx = anchored_range(math.log(value, base), lo, hi, step)
        w = LessonLogSlider(base=base, min=mn, max=mx, step=step, **kw)
        w._anchor = math.log(value, base)
    else:
        mn, mx = anchored_range(value, lo, hi, step)
        w = LessonSlider(min=mn, max=mx, step=step, **kw)
        w._anchor = value
    w._anchor_value = value
    w.value = value
    return w
