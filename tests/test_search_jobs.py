"""The search's fits in worker processes (``diagnose(jobs=...)``, ``--jobs``) decide exactly as in one."""

from __future__ import annotations

import pytest

from labkit.discovery import search
from labkit.discovery.mystery import make_mystery
from labkit.errors import ParameterError
from labkit.measurement.data import Data


def _summary(d):
    return (d.verdict, [(c.effect, c.rmse, c.delta_bic) for c in d.chain],
            [(c.effect, c.rmse) for c in d.candidates], d.baseline.rmse)


_TASK = search._fit_task


def _counted(j):
    """search._fit_task, noting the process it ran in (a file per process in $LABKIT_TEST_PIDS)."""
    import os
    from pathlib import Path

    (Path(os.environ["LABKIT_TEST_PIDS"]) / str(os.getpid())).touch()
    return _TASK(j)


def test_two_processes_give_the_same_diagnosis_as_one(monkeypatch, tmp_path):
    """Same chain, candidates and numbers to the last bit; and the workers did fit (counted in them)."""
    df, _ = make_mystery("asymmetric_friction,delay", 3, n_samples=800)
    data = Data.from_frame(df)
    names = ["asymmetric_friction", "delay", "deadzone", "load_torque"]
    one = search.diagnose(data, candidates=names, max_effects=2, jobs=1)
    monkeypatch.setenv("LABKIT_TEST_PIDS", str(tmp_path))
    monkeypatch.setattr(search, "_fit_task", _counted)
    monkeypatch.setattr(search.os, "sched_getaffinity", lambda _: {0, 1}, raising=False)
    two = search.diagnose(data, candidates=names, max_effects=2, jobs=2)
    assert _summary(two) == _summary(one)
    assert [c.effect for c in one.chain] == ["asymmetric_friction", "delay"]
    import os
    pids = {int(p.name) for p in tmp_path.iterdir()}
    assert len(pids) >= 2 and os.getpid() not in pids     # the fits ran in forked workers (two a round)


def test_the_number_of_processes(monkeypatch):
    monkeypatch.setattr(search.os, "sched_getaffinity", lambda _: {0, 1}, raising=False)
    monkeypatch.delenv("LABKIT_JOBS", raising=False)
    assert search.search_jobs(None, ["stiction"]) == 1                  # default: one
    monkeypatch.setenv("LABKIT_JOBS", "4")
    assert search.search_jobs(None, ["stiction"]) == 2                  # at most the CPUs
    monkeypatch.setenv("LABKIT_JOBS", "auto")
    assert search.search_jobs(None, ["stiction"]) == 2
    assert search.search_jobs(2, ["stiction", "my_own_fan"]) == 1     # a user's effect stays in this process
    monkeypatch.setenv("LABKIT_JOBS", "two")
    with pytest.raises(ParameterError, match="LABKIT_JOBS='two'"):
        search.search_jobs(None, ["stiction"])
    for bad in (0, -1, 1.5, True):
        with pytest.raises(ParameterError, match="jobs"):
            search.search_jobs(bad, ["stiction"])


def test_cli_jobs_is_checked(capsys):
    from labkit.cli import main

    assert main(["diagnose", "no-such-file.csv", "--jobs", "0"]) == 2
    assert "--jobs '0': give a whole number of processes from 1 to 64" in capsys.readouterr().err


def test_a_fits_least_squares_runs_on_one_blas_thread(monkeypatch):
    """labkit.fitting.threads: inside the fit's least squares, every BLAS library runs one thread."""
    from threadpoolctl import threadpool_info, threadpool_limits

    from labkit.fitting import output_error

    seen = []
    real = output_error.least_squares

    def spy(*a, **kw):
        seen.append({i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"})
        return real(*a, **kw)

    monkeypatch.setattr(output_error, "least_squares", spy)
    df, _ = make_mystery("none", 1, n_samples=400)
    with threadpool_limits(2, user_api="blas"):   # the tests' conftest sets 1: give the fit 2 to lower
        output_error.fit_model(Data.from_frame(df))
        assert {i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"} == {2}   # set back after
    assert seen and all(s == {1} for s in seen), seen
