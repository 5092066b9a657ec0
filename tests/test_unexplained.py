"""What the model still cannot explain (labkit.discovery.unexplained): noise floors, the level, whether a
residual follows the input, where it fails, and the words. Synthetic residuals with known answers."""

import math

import numpy as np
import pytest

from labkit.discovery import rule
from labkit.discovery import unexplained as U
from labkit.measurement.data import Data
from labkit.measurement.sensors import derive_speed

N = 3000
TS = 0.01


def run(n=N, ts=TS):
    """A run of reversing steps: time [s], input [V] and a model speed [rad/s] that follows it."""
    t = np.arange(n) * ts
    u = 6.0 * np.sign(np.sin(2 * math.pi * t / 2.0) + 0.6 * np.sin(2 * math.pi * t / 0.7)) * (1 + 0.5 * np.sin(t))
    w = np.zeros(n)
    for k in range(1, n):               # a first-order lag of 0.1 s, stuck below 1 V
        drive = u[k] if abs(u[k]) > 1 else 0.0
        w[k] = w[k - 1] + ts / 0.1 * (2.0 * drive - w[k - 1])
    theta = np.cumsum(w) * ts
    return t, u, w, theta


def colored(rng, n, rho=0.9, rms=1.0):
    """An AR(1) disturbance of RMS ``rms``, independent of any input."""
    x = np.zeros(n)
    z = rng.standard_normal(n)
    for k in range(1, n):
        x[k] = rho * x[k - 1] + z[k]
    return rms * x / np.sqrt(np.mean(x ** 2))


def chan(e, sigma, name="speed"):
    return U.Channel(name, "rad/s", np.asarray(e, float), np.full(len(e), float(sigma)))


# ----------------------------------------------------------------------------- floors and level

def test_counts_per_sample_floor_is_two_roundings_where_the_shaft_moves():
    t, u, w, theta = run()
    q = 2 * math.pi / (360 * TS)
    omega = np.round(w / q) * q
    omega[:200] = 0.0
    model = w.copy()
    model[:200] = 0.0
    d = Data(t=t, u=u, omega=omega, speed_sensor="counts per sample", counts_per_rev=360, sample_time=TS)
    s = U.speed_floor(d, model)
    moving = (omega != 0) | (np.abs(model) > 0.5 * q)
    assert np.all(s[moving] == pytest.approx(q / math.sqrt(6)))
    assert np.all(s[~moving] == 0.0) and (~moving).sum() >= 200
    # the resolution the model assumes decides q: four times coarser, four times the floor
    assert U.speed_floor(d, model, 90)[moving] == pytest.approx(4 * s[moving])


def test_counts_per_sample_floor_is_what_rounding_really_leaves():
    # a shaft turning at irregular speeds: the firmware's speed minus the true mean speed per sample
    rng = np.random.default_rng(1)
    t = np.arange(N) * TS
    w = 8 + 3 * np.sin(t) + 0.5 * rng.standard_normal(N).cumsum() * 0.01
    theta = np.concatenate([[0.0], np.cumsum(w[1:]) * TS])
    cpr = 360
    counts = np.floor(theta * cpr / (2 * math.pi) + 0.37)
    omega = np.concatenate([[0.0], np.diff(counts)]) * 2 * math.pi / (cpr * TS)
    true = np.concatenate([[0.0], np.diff(theta)]) / TS
    d = Data(t=t, u=np.ones(N), omega=omega, speed_sensor="counts per sample", counts_per_rev=cpr, sample_time=TS)
    e = (omega - true)[1:]
    s = U.speed_floor(d, true)[1:]
    assert np.sqrt(np.mean(e ** 2)) == pytest.approx(np.sqrt(np.mean(s ** 2)), rel=0.05)


def test_derived_floor_is_the_angle_rounding_through_the_differentiator():
    t = np.arange(N) * TS
    theta = 10 * t + 2 * np.sin(1.3 * t)
    cpr = 1000
    step = 2 * math.pi / cpr
    measured = np.floor(theta / step) * step
    omega = derive_speed(t, measured)
    d = Data(t=t, u=np.ones(N), omega=omega, theta=measured, speed_sensor="derived", counts_per_rev=cpr,
             sample_time=TS)
    e = omega - derive_speed(t, theta)
    s = U.speed_floor(d, derive_speed(t, theta))
    assert np.ptp(s) == 0
    assert np.sqrt(np.mean(e[10:-10] ** 2)) == pytest.approx(s[0], rel=0.1)


def test_measured_speed_floor_is_its_noise():
    rng = np.random.default_rng(2)
    t, u, w, _ = run()
    d = Data(t=t, u=u, omega=w + rng.normal(0, 0.05, N), sample_time=TS)
    assert U.speed_floor(d, w) == pytest.approx(np.full(N, 0.05), rel=0.15)


def test_level_weighs_each_channel_against_its_own_floor():
    rng = np.random.default_rng(3)
    a = rng.standard_normal(N)
    a *= 2.0 / np.sqrt(np.mean(a ** 2))              # speed: twice its floor of 1 rad/s
    b = rng.standard_normal(N)
    b *= 0.01 / np.sqrt(np.mean(b ** 2))             # current: at its floor of 0.01 A
    speed, current = chan(a, 1.0), chan(b, 0.01, "current")
    assert speed.ratio == pytest.approx(2.0) and current.ratio == pytest.approx(1.0)
    assert U.level([speed, current]) == pytest.approx(math.sqrt((4 + 1) / 2))
    assert U.level([speed]) == pytest.approx(2.0)


# ----------------------------------------------------------------------------- does it follow the input?

def test_noise_and_a_disturbance_follow_no_function_of_the_input():
    rng = np.random.default_rng(4)
    t, u, w, theta = run()
    feats = U.model_features(t, u, w, theta)
    for e in (rng.standard_normal(N), colored(rng, N, rms=10.0)):
        deps = U.input_dependence(e, feats)
        assert deps and not any(rule.follows_input(d.log10_p, d.r2) for d in deps), deps[:2]
        assert max(d.r2 for d in deps) < 0.01


@pytest.mark.parametrize("family, make", [
    ("direction", lambda t, u, w, th: 0.5 * (w > 0.04 * np.max(np.abs(w)))),
    ("angle", lambda t, u, w, th: 0.5 * np.sin(2 * th)),
    ("time", lambda t, u, w, th: np.where((t > 9) & (t < 15), -0.08 * w, 0.0)),
    ("speed_squared", lambda t, u, w, th: 0.01 * w * np.abs(w)),
])
def test_a_residual_made_by_the_input_follows_its_family(family, make):
    rng = np.random.default_rng(5)
    t, u, w, theta = run()
    e = make(t, u, w, theta) + colored(rng, N, rms=0.3) + 0.1 * rng.standard_normal(N)
    deps = U.input_dependence(e, U.model_features(t, u, w, theta))
    followed = [d.family for d in deps if rule.follows_input(d.log10_p, d.r2)]
    assert family in followed[:3], deps[:4]


def test_bonferroni_counts_the_families_tested():
    rng = np.random.default_rng(6)
    t, u, w, theta = run()
    feats = U.model_features(t, u, w, theta)
    e = 0.05 * (w > 0) + rng.standard_normal(N)
    alone = U.input_dependence(e, {"direction": feats["direction"]})[0]
    among = next(d for d in U.input_dependence(e, feats) if d.family == "direction")
    assert alone.F == pytest.approx(among.F)
    assert among.log10_p == pytest.approx(min(0.0, alone.log10_p + math.log10(len(feats))))


def test_the_residuals_own_past_is_not_credited_to_the_input():
    # a slow random walk is predicted by its own past; features of a slow input are not needed for it
    rng = np.random.default_rng(7)
    t, u, w, theta = run()
    e = np.cumsum(rng.standard_normal(N)) * 0.1
    deps = U.input_dependence(e, U.model_features(t, u, w, theta))
    assert not any(rule.follows_input(d.log10_p, d.r2) for d in deps), deps[:2]


# ----------------------------------------------------------------------------- the verdict and where

def test_a_disturbance_far_above_the_floor_is_still_noise():
    rng = np.random.default_rng(8)
    t, u, w, theta = run()
    e = colored(rng, N, rms=10.0) + rng.standard_normal(N)
    c = U.check([chan(e, 1.0)], U.model_features(t, u, w, theta), t=t, u=u, omega=w, theta=theta)
    assert c.ratio > 5 and c.consistent and c.where == []
    assert "follows no function of the input" in c.words()


def test_a_brake_between_9_and_15_s_is_found_there():
    rng = np.random.default_rng(9)
    t, u, w, theta = run()
    brake = np.where((t > 9) & (t < 15), -1.5 * np.sign(w) * (np.abs(w) > 0.1), 0.0)
    e = brake + rng.standard_normal(N) * 0.3
    c = U.check([chan(e, 0.3)], U.model_features(t, u, w, theta), t=t, u=u, omega=w, theta=theta)
    assert not c.consistent and c.ratio > 2
    where = {x["pattern"]: x for x in c.where}
    assert where["time"]["from"] == pytest.approx(9.0, abs=0.3) and where["time"]["to"] == pytest.approx(15.0, abs=0.3)
    assert where["time"]["share"] > 0.9 and where["time"]["samples"] == pytest.approx(0.2, abs=0.02)
    assert c.words().startswith(f"the model still fails: the error is {c.ratio:.3g}x the noise")
    assert f"{100 * where['time']['share']:.0f} % of it between 9.0 s and 15.0 s" in c.words() or \
        "of it between 8." in c.words()


def test_a_level_at_the_floor_is_noise_even_if_it_follows_the_input():
    rng = np.random.default_rng(10)
    t, u, w, theta = run()
    e = 0.6 * (w > 0) + rng.standard_normal(N)
    c = U.check([chan(e, 1.0)], U.model_features(t, u, w, theta), t=t, u=u, omega=w, theta=theta)
    assert c.ratio < rule.NOISE_RATIO and c.consistent
    assert rule.follows_input(c.strongest("speed").log10_p, c.strongest("speed").r2)


def test_one_failing_channel_is_enough():
    rng = np.random.default_rng(11)
    t, u, w, theta = run()
    current_error = 0.05 * np.abs(w) * (np.abs(w) > 8) + 0.01 * rng.standard_normal(N)
    speed = chan(rng.standard_normal(N), 1.0)
    current = chan(current_error, 0.01, "current")
    c = U.check([speed, current], U.model_features(t, u, w, theta, current=u / 3), t=t, u=u, omega=w,
                theta=theta, current=u / 3)
    assert not c.consistent
    assert c.channels["speed"] == pytest.approx(1.0, rel=0.05) and c.channels["current"] > 5
    assert "current" in c.words() and "speed" in c.words()


def test_where_regions_and_shares():
    t, u, w, theta = run()
    excess = np.zeros(N)
    slow = np.abs(w) < 3.0
    excess[slow] = 4.0
    e = np.sqrt(excess + 1.0) * np.where(np.arange(N) % 2, 1.0, -1.0)       # no mean: the size varies
    out = {x["pattern"]: x for x in U.where(["speed", "reversal", "direction"], t, u, w, e, np.ones(N))}
    speed = out["speed"]
    assert speed["from"] == pytest.approx(0.0, abs=1e-9)
    assert speed["to"] <= 3.0 and speed["share"] == pytest.approx(1.0)
    assert speed["samples"] == pytest.approx(slow.mean(), rel=1e-3) and 0.03 < slow.mean() < 0.5
    rev = out["reversal"]
    assert rev["reversals"] >= 5 and 0 < rev["share"] <= 1
    assert set(out["direction"]) >= {"share", "forward_mean", "backward_mean"}
    # ranked by how telling: all of the excess in a range of speeds beats the rest
    assert U.where(["direction", "reversal", "speed"], t, u, w, e, np.ones(N))[0]["pattern"] == "speed"
    # nothing above the floor: nowhere
    assert U.where(["time"], t, u, w, np.ones(N) * 0.5, np.ones(N)) == []


def test_an_encoder_coarser_than_declared_is_not_the_noise():
    t, u, w, theta = run()
    q = 2 * math.pi / (360 * TS)
    theta_true = np.concatenate([[0.0], np.cumsum(w[1:]) * TS]) + 10.0
    counts = np.floor(theta_true / (4 * 2 * math.pi / 360)) * 4           # steps of 4 declared counts
    omega = np.concatenate([[0.0], np.diff(counts)]) * q
    d = Data(t=t, u=u, omega=omega, speed_sensor="counts per sample", counts_per_rev=360, sample_time=TS)

    class Fit:
        prediction = {"omega": np.concatenate([[0.0], np.diff(theta_true)]) / TS}
        residuals = omega - prediction["omega"]

    plain = U.check_residual(d, Fit)
    assert plain.ratio > 2.5 and plain.consistent          # rounding follows no function of the input
    told = U.check_residual(d, Fit, coarser=(90.0, -500.0))
    assert not told.consistent and told.where[0]["pattern"] == "resolution"
    assert told.where[0]["seen"] == 90 and told.where[0]["declared"] == 360 and told.where[0]["share"] > 0.8
    assert "coarser than the declared 360" in told.words()


def test_json_of_the_check():
    rng = np.random.default_rng(12)
    t, u, w, theta = run()
    e = 3.0 * (w > 0.04 * np.max(np.abs(w))) + rng.standard_normal(N)
    c = U.check([chan(e, 1.0)], U.model_features(t, u, w, theta), t=t, u=u, omega=w, theta=theta)
    j = c.to_json()
    assert set(j) == {"ratio", "where", "channels"} and j["ratio"] == pytest.approx(c.ratio)
    assert j["where"][0]["pattern"] == "direction" and 0.5 < j["where"][0]["share"] <= 1.0
    assert all(set(x) >= {"pattern", "share"} for x in j["where"])
    s = c.summary()
    # the strongest family by its test: the direction, or the speed's bins that also hold it
    assert s["consistent"] is False and s["channels"]["speed"]["follows"] in ("direction", "speed")
