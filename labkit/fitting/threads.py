"""One BLAS thread for the fits' small linear algebra (:func:`one_blas_thread`).

A fit's least squares (``scipy.optimize.least_squares``, ``trf``) takes an SVD of its Jacobian,
a few thousand rows by a few columns, at every iteration. OpenBLAS splits that over every core by
default, and on a busy 2-core machine (two searches at once, a notebook beside a test run) its
threads wait for each other: measured here, one 6,600 x 8 SVD took 61 ms with the default
threads and 0.9 ms with one (``benchmarks/bench_speed.py``). The fits run with one BLAS thread;
the rest of the program keeps its setting.

`threadpoolctl <https://github.com/joblib/threadpoolctl>`_ does this for every BLAS a NumPy or
SciPy build may load (OpenBLAS under its scipy-openblas names, MKL, BLIS, FlexiBLAS): by hand it
would be each library's own ``*_set_num_threads`` symbol, found by name in the loaded libraries.
"""

from __future__ import annotations

import contextlib
import functools


@functools.lru_cache(maxsize=1)
def _controller():
    from threadpoolctl import ThreadpoolController

    return ThreadpoolController()


@contextlib.contextmanager
def one_blas_thread():
    """Within the block, the BLAS libraries NumPy and SciPy use run on one thread."""
    with _controller().limit(limits=1, user_api="blas"):
        yield
