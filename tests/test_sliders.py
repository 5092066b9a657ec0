"""Lesson sliders: the grid passes through the lesson's value; the browser's round-off is undone.

What the browser does to them is checked in tests/browser/ (J and B of notebook 01 must
open at the lesson's values); here the two mechanisms, from Python.
"""

import math

import pytest

from labkit.lessons.sliders import anchored_range, lesson_slider

J = 5.88e-3      # [kg m^2] lab_motor().J order of size, not on the 0.02 grid from -4.5


def test_grid_passes_through_the_value_and_covers_the_range():
    lo, hi = anchored_range(math.log10(J), -4.5, -1.5, 0.02)
    assert lo <= -4.5 and hi >= -1.5 and -4.5 - lo < 0.02 and hi + 1.5 < 0.02
    k = (math.log10(J) - lo) / 0.02
    assert abs(k - round(k)) < 1e-6          # the lesson's value is a grid point: nothing to snap to


def test_log_slider_keeps_the_exact_value_against_browser_roundoff():
    w = lesson_slider(J, -4.5, -1.5, 0.02, log=True)
    assert w.value == J
    w.value = 10 ** math.log10(J)            # what the browser sends back: 5.880000000000001e-3
    assert 10 ** math.log10(J) != J and w.value == J
    w.value = 10 ** (math.log10(J) - 0.02)   # one step down (a key press): a real change, kept
    assert w.value == pytest.approx(J * 10 ** -0.02, rel=1e-12) and w.value != J


def test_linear_slider_keeps_an_off_grid_lesson_value():
    tau = 0.17853741854186067                # [s] notebook 04's tau_cl, not a multiple of 0.001
    w = lesson_slider(tau, 0.02, 0.6, 0.001)
    assert w.value == tau and w.min <= 0.02 and w.max >= 0.6
    w.value = tau * (1 + 3e-16)
    assert w.value == tau
    w.value = tau + 0.003
    assert w.value == pytest.approx(tau + 0.003, abs=1e-12)


def test_range_ends_are_clean_numbers():
    w = lesson_slider(12.0, 0.0, 12.0, 0.1)  # 12 - 120 * 0.1 is -1.8e-15 in floating point
    assert (w.min, w.max, w.value) == (0.0, 12.0, 12.0)
