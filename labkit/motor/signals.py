"""Checked signal arrays (numpy only, no compiled kernel: importing it stays light)."""

from __future__ import annotations

import numpy as np

from labkit.errors import SignalError


def finite_array(name: str, x, unit: str) -> np.ndarray:
    """``x`` as a 1-D float array of finite values, or a :class:`SignalError` naming the first bad sample."""
    try:
        arr = np.asarray(x, dtype=float)
    except (TypeError, ValueError):
        raise SignalError(f"{name} must be numbers [{unit}], got {x!r:.80}.") from None
    if arr.ndim != 1:
        raise SignalError(f"{name} must be a 1-D array [{unit}], got shape {arr.shape!r}.")
    bad = np.flatnonzero(~np.isfinite(arr))
    if bad.size:
        raise SignalError(
            f"{name}[{bad[0]}] is {float(arr[bad[0]])!r}; every sample must be a finite number [{unit}]. "
            "Fill or drop the missing samples."
        )
    return arr
