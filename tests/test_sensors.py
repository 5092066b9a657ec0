"""The measurement path: every file layout and sample time compares like with like.

Clean data are made with labkit's own model (no hidden effect) and written in each
layout the issue names: a measured speed, a counts-per-sample speed without any
``counts_per_rev`` line (the resolution is inferred from the lattice), an angle only,
and counts only. The baseline fit must then reach the noise, and the candidates that
were falsely named before (``thermal_drift``, ``delay``) must not be.
"""

import io
import math

import numpy as np
import pandas as pd
import pytest

from labkit.measurement import sensors
from labkit.discovery.search import diagnose
from labkit.measurement.data import Data
from labkit.fitting.output_error import fit_model
from labkit.measurement.files import derive_speed, load_measurement
from labkit.discovery.mystery import excitation
from labkit.motor.model import MotorModel
from labkit.motor.params import EMG30
from labkit.motor.sim import simulate_arrays

LAYOUTS = ("speed", "lattice", "angle", "counts")


def _clean(sample_time, seed=5, duration=30.0, cpr=360, layout="speed"):
    """A run of the EMG30 base model in one file layout (DataFrame as load_measurement returns it)."""
    rng = np.random.default_rng(seed)
    t, u, _ = excitation(rng, duration, sample_time)
    out = simulate_arrays(MotorModel(EMG30), u, t)
    counts = np.floor(out["theta"] * cpr / (2 * math.pi) + 0.37).astype(np.int64)
    meta = {"sample_time": sample_time}
    if layout == "speed":
        cols = {"t": t, "u": u, "omega": out["omega"] + rng.normal(0, 0.03, t.size)}
    elif layout == "lattice":
        w = np.zeros(t.size)
        w[1:] = np.diff(counts) * 2 * math.pi / (cpr * sample_time)
        cols = {"t": t, "u": u, "omega": w}          # no counts_per_rev line: inferred
    elif layout == "angle":
        cols = {"t": t, "u": u, "theta": out["theta"] + rng.normal(0, 1e-4, t.size)}
    else:
        cols = {"t": t, "u": u, "counts": counts}
        meta["counts_per_rev"] = cpr
    head = "".join(f"# {k}: {v}\n" for k, v in meta.items())
    text = head + pd.DataFrame(cols).to_csv(index=False, float_format="%.8g", lineterminator="\n")
    return load_measurement(io.StringIO(text))


def test_lattice_gives_the_encoder_resolution_and_its_counts_without_the_metadata_line():
    df = _clean(0.01, layout="lattice", cpr=48)
    assert df.attrs["counts_per_rev"] == 48
    assert df.attrs["counts_per_rev_source"].startswith("inferred")
    assert "48 counts/rev" in df.attrs["counts_per_rev_source"]
    assert df.attrs["speed_sensor"] == "counts per sample"
    # the counts it implies are the encoder's, up to the unknown start count
    rng = np.random.default_rng(5)
    t, u, _ = excitation(rng, 30.0, 0.01)
    true = np.floor(simulate_arrays(MotorModel(EMG30), u, t)["theta"] * 48 / (2 * math.pi) + 0.37)
    assert np.array_equal(df["counts"].to_numpy() - df["counts"].iloc[0], true - true[0])
    assert df["theta"].to_numpy() == pytest.approx(df["counts"].to_numpy() * 2 * math.pi / 48)


@pytest.mark.parametrize("cpr, ts", [(360, 0.01), (100, 0.05), (2000, 0.001), (12, 0.02)])
def test_lattice_inference_finds_each_resolution(cpr, ts):
    rng = np.random.default_rng(cpr)
    k = rng.integers(-6, 7, 800)
    q = 2 * math.pi / (cpr * ts)
    lat = sensors.infer_lattice(np.round(k * q, 5), ts)
    assert lat is not None and lat.counts_per_rev == cpr


def test_a_noisy_or_smooth_speed_is_no_lattice():
    rng = np.random.default_rng(1)
    t = np.arange(3000) * 0.01
    smooth = 10 * np.sin(t)
    assert sensors.infer_lattice(smooth, 0.01) is None
    assert sensors.infer_lattice(smooth + rng.normal(0, 0.02, t.size), 0.01) is None
    df = _clean(0.01, layout="speed")
    assert df.attrs["speed_sensor"] == "measured"
    assert df.attrs["counts_per_rev_source"].startswith("absent")


def test_speed_only_file_gets_its_angle_by_integration():
    df = _clean(0.01, layout="speed")
    assert df.attrs["theta_source"].startswith("integrated")
    w = df["omega"].to_numpy()
    assert df["theta"].to_numpy()[-1] == pytest.approx(np.sum(0.5 * (w[1:] + w[:-1]) * 0.01), rel=1e-9)


@pytest.mark.parametrize("ts", (0.001, 0.01, 0.02, 0.05))
@pytest.mark.parametrize("layout", LAYOUTS)
def test_baseline_reaches_the_sensor_noise_in_every_layout_and_sample_time(layout, ts):
    duration = 12.0 if ts == 0.001 else 30.0
    data = Data.from_frame(_clean(ts, layout=layout, duration=duration))
    fit = fit_model(data)
    # the floor: the true model's angle through the data's own sensor, against the data
    rng = np.random.default_rng(5)
    t, u, _ = excitation(rng, duration, ts)
    theta = simulate_arrays(MotorModel(EMG30), u, t)["theta"]
    if layout == "speed":
        floor = 0.03                                  # the white noise added
    elif layout == "lattice":
        w = np.zeros(t.size)
        w[1:] = np.diff(theta) / ts                   # average speed over each sample
        floor = float(np.sqrt(np.mean((data.omega - w) ** 2)))
    else:
        floor = float(np.sqrt(np.mean((data.omega - derive_speed(t, theta)) ** 2)))
    assert fit.rmse < 1.25 * floor + 2e-3, (fit.rmse, floor)
    assert fit.speed_sensor == {"speed": "measured", "lattice": "counts per sample"}.get(layout, "derived")


@pytest.mark.parametrize("layout, ts", [("angle", 0.05), ("counts", 0.05), ("lattice", 0.05), ("speed", 0.02)])
def test_no_false_effect_at_slow_sampling(layout, ts):
    data = Data.from_frame(_clean(ts, layout=layout, seed=8))
    d = diagnose(data, candidates=["thermal_drift", "delay", "stiction"])
    assert d.verdict == "none", d.report()


def test_the_model_goes_through_the_data_sensor_path():
    """Without the path, a derived 50 ms speed cannot be matched: its filter smooths a 250 ms window."""
    data = Data.from_frame(_clean(0.05, layout="angle"))
    out = {"t": data.t, "theta": data.theta.copy(), "omega": np.zeros(data.n)}
    sensors.sense_like(data, out)
    assert out["omega"] == pytest.approx(data.omega)         # same angle in, same speed out
    lat = Data.from_frame(_clean(0.01, layout="lattice"))
    out = {"t": lat.t, "theta": lat.theta.copy(), "omega": np.zeros(lat.n)}
    sensors.sense_like(lat, out)
    assert out["omega"] == pytest.approx(lat.omega, rel=1e-6, abs=1e-9)
    # an encoder effect that already counts keeps its own counts-per-sample speed
    keep = {"t": lat.t, "theta": lat.theta.copy(), "omega": np.full(lat.n, 7.0)}
    sensors.sense_like(lat, keep, counts_effect=True)
    assert np.all(keep["omega"] == 7.0)


def test_a_long_run_is_decimated_with_a_note_and_the_full_rate_input_drives_the_fit():
    df = _clean(0.001, layout="speed", duration=60.0)            # 60,000 samples
    calls = []
    data = Data.from_frame(df, max_samples=2000, progress=lambda d, n, label: calls.append((d, n, label)))
    assert data.n == 2000 and data.sample_time == pytest.approx(0.03)
    assert data.input_t.size == 60000 and data.input_u.size == 60000
    assert any(n.startswith("decimated: 60000 samples") and "every 30th kept" in n for n in data.notes)
    assert calls and calls[-1][0] == calls[-1][1]
    fit = fit_model(data)
    assert any(n.startswith("decimated") for n in fit.notes)
    assert fit.rmse < 1.15 * 0.03                                   # the noise: nothing lost
    # the friction voltage Tc Ra / Ks, which speed data determine (labkit.fitting.output_error docstring)
    assert fit.params["Tc"] / fit.params["Ks"] == pytest.approx(EMG30.Tc / EMG30.Ks, rel=0.03)


def test_decimating_a_counts_per_sample_speed_keeps_it_the_firmware_speed():
    df = _clean(0.001, layout="lattice", duration=20.0, cpr=2000)
    data = Data.from_frame(df, max_samples=4000)
    q = 2 * math.pi / (2000 * data.sample_time)                     # the lattice of the new period
    assert np.allclose(data.omega / q, np.round(data.omega / q), atol=1e-6)
    fit = fit_model(data)
    assert fit.rmse < 0.6 * q


def test_a_derived_speed_counts_one_independent_error_per_differentiator_window():
    # the window of the differentiator at 1 ms, 10 ms, 50 ms; a measured speed: every sample
    for ts, w in ((0.001, 51), (0.01, 5), (0.05, 5)):
        assert sensors.independent_stride(Data.from_frame(_clean(ts, layout="counts", duration=3.0))) == w
    assert sensors.independent_stride(Data.from_frame(_clean(0.01, layout="speed", duration=3.0))) == 1
    # a counts-only file at 1 ms: each derived sample shares 50 of its 51 angle samples with the next, so the
    # fit's effective size is that of one residual per window (N/51 at most), not of all 12,000
    data = Data.from_frame(_clean(0.001, layout="counts", duration=12.0))
    fit = fit_model(data)
    from labkit.fitting.residuals import effective_samples

    assert fit.n_eff == pytest.approx(effective_samples(fit.residuals[::51]), rel=1e-12)
    assert 0.3 * data.n / 51 < fit.n_eff <= data.n / 51 + 1
    # a measured speed counts every sample
    speed = fit_model(Data.from_frame(_clean(0.01, layout="speed", duration=10.0)))
    assert speed.n_eff == pytest.approx(effective_samples(speed.residuals), rel=1e-12)


def _x1_decoded(declared=1440, step=4, ts=0.01, seed=6, duration=20.0):
    """Counts of an encoder decoded x1 (every 4th edge) and scaled back, while the file declares all edges."""
    rng = np.random.default_rng(seed)
    t, u, _ = excitation(rng, duration, ts)
    theta = simulate_arrays(MotorModel(EMG30), u, t)["theta"]
    counts = step * np.floor(theta * declared / (step * 2 * math.pi) + 0.3).astype(np.int64)
    text = f"# sample_time: {ts}\n# counts_per_rev: {declared}\n" + pd.DataFrame(
        {"t": t, "u": u, "counts": counts}).to_csv(index=False, float_format="%.8g", lineterminator="\n")
    return load_measurement(io.StringIO(text))


def test_an_encoder_coarser_than_declared_is_read_from_the_lattice():
    data = Data.from_frame(_x1_decoded())
    assert data.effective_counts_per_rev == 360 and "steps of 4 counts" in data.coarser_encoder
    d = diagnose(data, candidates=["encoder_quantization", "delay"], max_effects=1)
    assert d.verdict == "encoder_quantization" and [c.effect for c in d.chain] == ["encoder_quantization"]
    step = d.chain[0]
    moving = int(np.count_nonzero(np.diff(data.encoder_counts())))
    assert moving > 100
    from labkit.discovery import rule

    assert step.delta_bic == pytest.approx(rule.lattice_delta_bic(moving, 4.0, data.n))
    assert step.params["counts_per_rev"] == 360 and step.rmse == d.baseline.rmse   # no dynamics changed
    assert step.from_lattice and step.accepted
    assert d.to_json()["chain"][0]["effect"] == "encoder_quantization"
    assert "read from the data's lattice" in d.explanation and "reaches only" not in d.explanation
    # the same run decoded x4 as declared: nothing to read, and encoder_quantization is an ordinary candidate
    full = diagnose(Data.from_frame(_x1_decoded(step=1)), candidates=["encoder_quantization", "delay"],
                    max_effects=1)
    assert full.verdict == "none" and {c.effect for c in full.candidates} == {"encoder_quantization", "delay"}


def test_the_rounding_floor_of_a_counts_per_sample_speed():
    # counts per sample: two independent roundings of q each, q^2/6, over the samples whose speed is not 0
    lat = Data.from_frame(_clean(0.01, layout="lattice", duration=10.0))
    q = 2 * math.pi / (lat.counts_per_rev * 0.01)
    assert lat.sensor_floor() == pytest.approx(q / math.sqrt(6) * math.sqrt(np.mean(lat.omega != 0)), rel=1e-12)
    assert 0.3 * q < lat.sensor_floor() <= q / math.sqrt(6)
    # a measured (edge-timing) or derived speed: its noise is estimated, not known
    assert Data.from_frame(_clean(0.01, layout="speed", duration=3.0)).sensor_floor() == 0.0
    assert Data.from_frame(_clean(0.01, layout="angle", duration=3.0)).sensor_floor() == 0.0
