"""Measurement files: the loader returns checked data and rejects each bad file with one clear message."""

import io
import math

import numpy as np
import pandas as pd
import pytest

from labkit import lab_motor, simulate
from labkit.errors import DataFileError
from labkit.measurement.files import check_measurement, derive_speed, load_measurement, write_measurement


def _text(rows=20, header="t,u,omega", cell=lambda i: f"{i * 0.01:.2f},1.0,{0.5 * i:.3f}", meta=""):
    return meta + header + "\n" + "\n".join(cell(i) for i in range(rows)) + "\n"


def load_text(text):
    return load_measurement(io.StringIO(text))


@pytest.fixture(scope="module")
def step_run():
    t = np.round(np.arange(0, 3, 0.01), 6)
    return simulate(lab_motor(), np.where(t < 1, 2.0, 10.0), t)


def test_round_trip_keeps_columns_values_and_metadata(tmp_path, step_run):
    path = tmp_path / "run.csv"
    write_measurement(step_run[["t", "u", "omega", "counts"]], path,
                      {"sample_time": 0.01, "counts_per_rev": 360, "v_supply": 12, "operator": "ana"},
                      comment="a step test")
    df = load_measurement(path)
    assert list(df.columns) == ["t", "u", "omega", "theta", "counts"]
    np.testing.assert_allclose(df.omega, step_run.omega, rtol=1e-5, atol=1e-6)
    assert df.attrs["sample_time"] == 0.01
    assert df.attrs["counts_per_rev"] == 360
    assert df.attrs["v_supply"] == 12.0
    assert df.attrs["operator"] == "ana"
    assert df.attrs["input"] == "u"
    assert df.attrs["omega_source"] == "measured"
    # theta comes from the counts when only counts are recorded
    np.testing.assert_allclose(df.theta, step_run.counts * 2 * math.pi / 360)
    assert df.counts.dtype == np.int64


def test_speed_is_derived_from_angle_with_a_zero_phase_filter(tmp_path, step_run):
    path = tmp_path / "angle.csv"
    write_measurement(step_run[["t", "u", "theta"]], path, {"sample_time": 0.01}, float_format="%.9g")
    df = load_measurement(path)
    assert "Savitzky-Golay" in df.attrs["omega_source"]
    steady = df.t > 1.6
    # zero phase: no lag, so in the smooth parts the derived speed matches the true one closely
    np.testing.assert_allclose(df.omega[steady], step_run.omega[steady], rtol=2e-3, atol=2e-3)
    # and a lagging (one-sided) difference would be visibly late during the rise
    rise = (df.t > 1.02) & (df.t < 1.2)
    lag_err = np.abs(np.diff(step_run.theta) / 0.01 - step_run.omega[1:])[rise[1:].to_numpy()].max()
    zero_phase_err = np.abs(df.omega - step_run.omega)[rise].max()
    assert zero_phase_err < 0.5 * lag_err


def test_derived_speed_of_a_known_ramp_is_exact():
    t = np.arange(200) * 0.01
    theta = 3.0 * t + 0.5 * 2.0 * t ** 2      # omega = 3 + 2 t (a quadratic: savgol order 2 is exact)
    np.testing.assert_allclose(derive_speed(t, theta), 3 + 2 * t, atol=1e-9)


def test_header_units_in_brackets_are_accepted_when_right():
    df = load_text(_text(header="t [s],u [V],omega [rad/s]"))
    assert list(df.columns[:3]) == ["t", "u", "omega"]


def test_torque_input_is_accepted():
    df = load_text(_text(header="t,torque,omega", cell=lambda i: f"{i * 0.01:.2f},0.05,{0.1 * i:.3f}"))
    assert df.attrs["input"] == "torque"


def test_dataframe_in_memory_is_checked_the_same_way():
    df = pd.DataFrame({"t": np.arange(20) * 0.01, "u": 1.0, "omega": 0.0})
    out = check_measurement(df)
    assert out.attrs["sample_time"] == pytest.approx(0.01)
    bad = df.copy()
    bad.loc[4, "omega"] = np.nan
    with pytest.raises(DataFileError, match=r"row 4, column 'omega' is nan"):
        check_measurement(bad)


@pytest.mark.parametrize("text, message", [
    ("", r"the file is empty"),
    ("# sample_time: 0.01\n# only comments\n", r"no header row"),
    ("t,u,omega\n", r"header but no data rows"),
    (_text(rows=5), r"only 5 samples"),
    (_text(header="time,u,omega"), r"no time column 't'"),
    (_text(header="t,volts,omega"), r"no input column .* add 'u' \[V\]"),
    (_text(header="t,u,torque", cell=lambda i: f"{i * 0.01:.2f},1,0.1"), r"both 'u' and 'torque'"),
    (_text(header="t,u,speed"), r"no output column .* 'omega' \[rad/s\]"),
    (_text(cell=lambda i: f"{i * 0.01:.2f},1.0,{'fast' if i == 7 else 1}"), r"line 9, column 'omega': 'fast' is not a number"),
    (_text(cell=lambda i: f"{i * 0.01:.2f},{'1,5' if i == 3 else 1},1"), r"line 5 has 4 cells but the header names 3"),
    (_text(cell=lambda i: f"{i * 0.01:.2f},,1" if i == 2 else f"{i * 0.01:.2f},1,1"), r"line 4, column 'u' is empty"),
    (_text(cell=lambda i: f"{i * 0.01:.2f},1,{'nan' if i == 6 else 1}"), r"line 8, column 'omega' is 'nan'"),
    (_text(cell=lambda i: f"{min(i, 9) * 0.01:.2f},1,1"), r"time is repeated at lines 11 and 12"),
    (_text(cell=lambda i: f"{(i if i != 4 else 1) * 0.01:.2f},1,1"), r"time goes backwards at lines 5 and 6"),
    (_text(cell=lambda i: f"{i * 10},1,1"), r"looks like milliseconds.*divide t by 1000"),
    (_text(cell=lambda i: f"{i * 0.01:.2f},1,{150 + i}"), r"omega reaches 169.*rpm"),
    (_text(cell=lambda i: f"{i * 0.01:.2f},1,{1200 + i}"), r"deg/s"),
    (_text(cell=lambda i: f"{i * 0.01:.2f},200,1"), r"u reaches 200 .*PWM duty"),
    (_text(header="t,u,omega,i", cell=lambda i: f"{i * 0.01:.2f},1,1,{300 + i}"), r"i reaches 319 .*mA"),
    (_text(header="t,u,omega [rpm]"), r"column 'omega' is in \[rpm\].*2\*pi/60"),
    (_text(header="t,u,omega,omega"), r"column 'omega' appears twice"),
    ("t;u;omega\n" + "\n".join(f"{i * 0.01};1;1" for i in range(20)), r"separated by semicolons"),
    (_text(meta="# sample_time: 0.05\n"), r"header says sample_time 0.05 s but the time column advances by 0.01"),
    (_text(meta="# counts_per_rev: lots\n"), r"metadata 'counts_per_rev' must be a positive number"),
])
def test_each_bad_file_gets_one_clear_message(text, message):
    with pytest.raises(DataFileError, match=message):
        load_text(text)


def test_angle_in_degrees_is_caught():
    t = np.arange(50) * 0.01
    rows = "\n".join(f"{a:.2f},6,5.0,{math.degrees(5.0 * a):.5f}" for a in t)
    with pytest.raises(DataFileError, match="theta .* looks like degrees"):
        load_text("t,u,omega,theta\n" + rows)


def test_missing_file_and_folder_say_what_to_check(tmp_path):
    with pytest.raises(DataFileError, match="does not exist; check the path"):
        load_measurement(tmp_path / "nope.csv")
    with pytest.raises(DataFileError, match="is a folder"):
        load_measurement(tmp_path)


def test_a_long_file_is_read_at_once_and_a_bad_cell_still_named_by_its_line():
    n = 5000
    rows = [f"{k * 0.001:.3f},{(k // 500) % 3 - 1},{0.5 * math.sin(k / 300):.6f}" for k in range(n)]
    fast = load_text("t,u,omega\n" + "\n".join(rows))
    slow = load_text("t,u,omega\n" + "\n".join(rows[:1999]))         # below the fast path's size
    assert len(fast) == n and fast["omega"].iloc[1998] == slow["omega"].iloc[1998]
    assert fast.attrs["sample_time"] == pytest.approx(0.001)
    rows[3210] = "3.210,1,oops"
    with pytest.raises(DataFileError, match=r"line 3212, column 'omega': 'oops' is not a number"):
        load_text("t,u,omega\n" + "\n".join(rows))


def test_linear_axis_columns_and_units():
    t = np.arange(40) * 0.001
    text = "# axis: linear\nt,force [N],x [m]\n" + "\n".join(f"{a:.3f},{5 * math.sin(40 * a):.4f},{a * a:.6f}" for a in t)
    df = load_text(text)
    assert df.attrs["axis"] == "linear" and df.attrs["input"] == "torque"
    assert list(df.columns) == ["t", "torque", "omega", "theta"]
    with pytest.raises(DataFileError, match=r"column 'torque' is in \[N m\] but labkit expects \[N\]"):
        load_text("# axis: linear\nt,torque [N m],theta\n" + "\n".join(f"{a:.3f},1,{a:.4f}" for a in t))
    with pytest.raises(DataFileError, match="metadata 'axis' must be 'rotary' or 'linear'"):
        load_text("# axis: diagonal\nt,torque,theta\n" + "\n".join(f"{a:.3f},1,{a:.4f}" for a in t))


def test_a_large_file_read_in_one_pass_is_the_same_as_read_line_by_line(tmp_path, monkeypatch):
    """Over 2 MB an ASCII file is parsed from its bytes (issue 20: memory that does not grow with a list of
    lines); the result, and the line a mistake is named at, are those of the general reader."""
    from labkit.measurement import files

    rng = np.random.default_rng(20)
    n = 130_000
    t = np.arange(n) * 1e-3
    lines = ["# sample_time: 0.001", "t,u,omega"] + [f"{a:.3f},{u:g},{w:.5f}" for a, u, w in
                                                     zip(t, np.where(t < 1, 2.0, 10.0), rng.normal(5, 0.1, n))]
    lines.insert(5000, "# a comment among the rows")
    path = tmp_path / "big.csv"
    path.write_text("\n".join(lines) + "\n")
    assert path.stat().st_size > files._LARGE_FILE
    fast = files.load_measurement(path)
    monkeypatch.setattr(files, "_LARGE_FILE", 1 << 40)
    slow = files.load_measurement(path)
    pd.testing.assert_frame_equal(fast, slow)
    assert fast.attrs == slow.attrs
    lines[-1] = "0.500,10,8.5"                                 # time goes back on the last line
    for body in (lines, [ln for ln in lines if not ln.startswith("# a")]):   # with and without a comment row
        path.write_text("\n".join(body) + "\n")
        msgs = []
        for limit in (1 << 40, 2 * 1024 * 1024):
            monkeypatch.setattr(files, "_LARGE_FILE", limit)
            with pytest.raises(DataFileError) as err:
                files.load_measurement(path)
            msgs.append(str(err.value))
        assert msgs[0] == msgs[1] and f"lines {len(body) - 1} and {len(body)}" in msgs[0]


@pytest.mark.parametrize("line", ["# omega_source: foo", "# omega_source: derived from nothing",
                                  "# effective_counts_per_rev: -3", "# effective_counts_per_rev: abc",
                                  "# savgol_window: -1", "# speed_sensor: derived", "# lattice_q: 7"])
def test_what_labkit_works_out_itself_is_never_taken_from_a_header(line):
    """Issue 20: a header key labkit writes for itself and read back as trusted gave tracebacks in diagnose
    and tune (``# effective_counts_per_rev: -3``, ``# omega_source: foo``); they are worked out again."""
    t = np.arange(300) * 0.01
    rows = "".join(f"{a:.2f},{2.0 if a < 1 else 10.0},{0.1 * k % 3:.3f}\n" for k, a in enumerate(t))
    plain = load_measurement(io.StringIO("# sample_time: 0.01\nt,u,omega\n" + rows))
    df = load_measurement(io.StringIO(f"# sample_time: 0.01\n{line}\nt,u,omega\n" + rows))
    key = line[2:].split(":")[0]
    assert df.attrs.get(key) == plain.attrs.get(key)
    assert df.attrs["omega_source"] == "measured" and df.attrs.get("effective_counts_per_rev") is None
    pd.testing.assert_frame_equal(df, plain)
