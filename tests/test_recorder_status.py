"""Recordings say how they ended: ``# status: running`` in the header, ``# status: complete`` last
when the run ended normally; the loader warns about one without it; an existing file is never
written into (a replacing recording takes its place when closed)."""

import warnings

import pytest

from labkit.cli import main
from labkit.errors import DataFileError
from labkit.hardware.connect import open_motor
from labkit.hardware.runs import run_step
from labkit.hardware.recorder import Recorder
from labkit.measurement.files import load_measurement


def _load_quietly(path):
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        df = load_measurement(path)
    return df, [str(x.message) for x in w]


def test_a_normal_run_ends_with_status_complete(tmp_path):
    out = tmp_path / "step.csv"
    with open_motor("sim") as m:
        run_step(m, 2.0, 10.0, at=0.5, duration=1.0, record=out)
    lines = out.read_text().splitlines()
    assert "# status: running" in lines[:12] and lines[-1] == "# status: complete"
    df, warned = _load_quietly(out)
    assert warned == [] and len(df) == 20


def test_a_with_block_that_ends_normally_is_complete_one_that_raises_is_not(tmp_path):
    good, bad = tmp_path / "good.csv", tmp_path / "bad.csv"
    with open_motor("sim", record=good) as m:
        m.set_voltage(5.0)
        [m.read() for _ in range(12)]
    with pytest.raises(ZeroDivisionError):
        with open_motor("sim", record=bad) as m:
            m.set_voltage(5.0)
            [m.read() for _ in range(12)]
            raise ZeroDivisionError("a bug in the cell")
    assert good.read_text().splitlines()[-1] == "# status: complete"
    assert "# status: complete" not in bad.read_text()
    _, warned = _load_quietly(bad)
    assert len(warned) == 1 and "no final '# status: complete' line: the run was cut short" in warned[0]


def test_recorder_never_writes_into_an_existing_file(tmp_path):
    old = tmp_path / "r.csv"
    old.write_text("old run\n")
    with pytest.raises(DataFileError, match="already exists; pass --force"):
        Recorder(old, replace=False)
    rec = Recorder(old, {"sample_time": 0.05})
    assert old.read_text() == "old run\n"          # untouched while the new run records
    tmp = [p for p in tmp_path.iterdir() if p.name.startswith(".r.csv.recording-")]
    assert len(tmp) == 1 and "# status: running" in tmp[0].read_text()
    rec.finish()
    assert old.read_text().splitlines()[-1] == "# status: complete"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.csv"]


def test_cli_step_refuses_an_existing_recording_without_force(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["step", "--port", "sim", "--out", "s.csv", "--duration", "1.5"]) == 0
    first = (tmp_path / "s.csv").read_text()
    assert first.splitlines()[-1] == "# status: complete"
    capsys.readouterr()
    assert main(["step", "--port", "sim", "--out", "s.csv", "--duration", "1.5"]) == 2
    assert "'s.csv' already exists; pass --force" in capsys.readouterr().err
    assert (tmp_path / "s.csv").read_text() == first


def test_a_complete_recording_reads_as_complete(tmp_path):
    """The header says "running" while the run goes on; the loader reports how the file ends."""
    from labkit.instructor.grading_lessons import _fast_measurement

    rows = "".join(f"{0.05 * k:.2f},1,{0.5 * k}\n" for k in range(12))
    path = tmp_path / "run.csv"
    path.write_text(f"# sample_time: 0.05\n# status: running\nt,u,omega\n{rows}# status: complete\n")
    assert load_measurement(path).attrs["status"] == "complete"
    assert _fast_measurement(path).attrs["status"] == "complete"
    cut = tmp_path / "cut.csv"
    cut.write_text(f"# sample_time: 0.05\n# status: running\nt,u,omega\n{rows}")
    with pytest.warns(UserWarning, match="cut short"):
        assert load_measurement(cut).attrs["status"] == "running"


def test_a_row_recorded_after_the_runs_last_sample_is_taken_off(tmp_path):
    """The device's reading thread records as samples arrive; the run ends in another thread. A sample
    that arrived while the run was ending (seq 12 after the run's last, seq 11) is not in the file."""
    from labkit.hardware.interface import Sample

    rec = Recorder(tmp_path / "r.csv", {"sample_time": 0.05})
    samples = [Sample(t=0.05 * k, seq=k, counts=k, omega=1.0, u=2.0, i=0.1, setpoint=0.0, fault=0) for k in range(13)]
    for s in samples:
        rec.write(s)
    rec.finish(through=samples[11])
    df = load_measurement(tmp_path / "r.csv")
    assert list(df["counts"]) == list(range(12)) and rec.rows == 12
    assert (tmp_path / "r.csv").read_text().splitlines()[-1] == "# status: complete"
    rec2 = Recorder(tmp_path / "s.csv", {"sample_time": 0.05})   # the last row is the run's: nothing taken off
    for s in samples:
        rec2.write(s)
    rec2.finish(through=samples[12])
    assert list(load_measurement(tmp_path / "s.csv")["counts"]) == list(range(13))
