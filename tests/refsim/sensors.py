"""What a real bench measures: an incremental encoder, the firmware's speed, a current ADC."""

from __future__ import annotations

import math

import numpy as np


def encoder_counts(theta: np.ndarray, cpr: int, offset: float = 0.0, edge_step: int = 1) -> np.ndarray:
    """Counts a quadrature encoder reports for the shaft angle ``theta`` [rad].

    ``floor((theta + offset) cpr / 2 pi)`` edges have passed (``offset`` [rad]: where the shaft
    sat between two edges at power-up); a firmware that registers only every ``edge_step``-th
    edge and scales back reports ``edge_step floor(edges / edge_step)``. The counter starts at 0.
    """
    edges = np.floor((np.asarray(theta) + offset) * cpr / (2 * math.pi)).astype(np.int64)
    if edge_step > 1:
        edges = edge_step * np.floor_divide(edges, edge_step)
    return edges - edges[0]


def firmware_speed(counts: np.ndarray, cpr: int, ts: float) -> np.ndarray:
    """Speed [rad/s] as the firmware computes it: counts gained during the last sample period,
    ``2 pi (c[k] - c[k-1]) / (cpr ts)``; 0 for the first sample."""
    c = np.asarray(counts, dtype=np.int64)
    w = np.zeros(c.size)
    w[1:] = np.diff(c) * (2 * math.pi / (cpr * ts))
    return w


def current_adc(i: np.ndarray, noise: float, lsb: float, rng: np.random.Generator) -> np.ndarray:
    """Sensed current [A]: the true current plus white noise ``noise`` [A], rounded to ``lsb`` [A]."""
    return np.round((np.asarray(i) + rng.normal(0.0, noise, np.size(i))) / lsb) * lsb
