"""The reference "true motor" simulator (tests/refsim) is right: analytic solutions, sticking,
energy balance, each effect's physics, the sensors, the linear axis, determinism of the corpus.

The discovery corpus is only independent evidence if its simulator is trustworthy; these tests
check it against closed-form physics, not against labkit.
"""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import expm

from refsim.corpus import Spec, build, build_one, main_specs, small_specs, ci_specs
from refsim.effects import TrueEffects, draw_effects
from refsim.excitation import make_excitation
from refsim.layouts import LAYOUTS
from refsim.linear import Axis, simulate_axis, step_exact
from refsim.motor import MOTORS, Disturbance, simulate
from refsim.sensors import encoder_counts, firmware_speed

M6 = MOTORS["gm6v100"]


def _step(motor, eff, v, t_end=1.0, n=2001, t_on=0.0):
    t = np.linspace(0, t_end, n)
    return t, simulate(motor, eff, np.array([t_on]), np.array([v]), t)


def test_output_shaft_conversion():
    m = M6
    assert m.Kt == pytest.approx(m.eta * m.N * m.kt)
    assert m.Ke == pytest.approx(m.N * m.ke)
    assert m.J == pytest.approx(m.N ** 2 * m.j_rotor + m.j_load)


@pytest.mark.parametrize("name", list(MOTORS))
def test_linear_motor_matches_the_exact_solution(name):
    """No Coulomb friction: the state follows x' = A x + B v exactly (matrix exponential)."""
    m = replace(MOTORS[name], tc=0.0)
    v = 0.6 * m.v_supply
    t, tr = _step(m, TrueEffects(), v, t_end=4 * m.tau_mech, n=401)
    A = np.array([[-m.R / m.L, -m.Ke / m.L], [m.Kt / m.J, -m.b / m.J]])
    Bv = np.array([v / m.L, 0.0])
    xss = -np.linalg.solve(A, Bv)
    exact = np.array([xss - expm(A * tk) @ xss for tk in t])
    assert np.allclose(tr.i, exact[:, 0], rtol=0, atol=1e-5 * np.max(np.abs(exact[:, 0])))
    assert np.allclose(tr.omega, exact[:, 1], rtol=0, atol=1e-5 * np.max(np.abs(exact[:, 1])))
    # theta is the integral of omega
    assert tr.theta[-1] == pytest.approx(np.trapezoid(tr.omega, t), rel=1e-4)


def test_first_order_step_time_constant_and_steady_speed():
    """L -> 0: omega = w_ss (1 - exp(-t/tau)), tau = J R / (R B + Kt Ke), w_ss = Kt v / (R B + Kt Ke)."""
    m = replace(M6, tc=0.0, L=1e-7)
    v = 4.0
    t, tr = _step(m, TrueEffects(), v, t_end=5 * m.tau_mech)
    tau = m.J * m.R / (m.R * m.b + m.Kt * m.Ke)
    w_ss = m.Kt * v / (m.R * m.b + m.Kt * m.Ke)
    assert np.max(np.abs(tr.omega - w_ss * (1 - np.exp(-t / tau)))) < 2e-4 * w_ss
    # 63 % at t = tau
    assert np.interp(tau, t, tr.omega) == pytest.approx(w_ss * (1 - math.exp(-1)), rel=1e-3)


def test_steady_speed_with_coulomb_friction():
    m = M6
    v = 3.0
    t, tr = _step(m, TrueEffects(), v, t_end=16 * m.tau_mech)
    assert tr.omega[-1] == pytest.approx(m.steady_speed(v), rel=1e-5)


def test_sticks_below_breakaway_and_moves_above():
    """Coulomb friction tc: a drive torque Kt v / R below tc leaves the shaft exactly at rest."""
    m = M6
    v_break = m.tc * m.R / m.Kt
    t, below = _step(m, TrueEffects(), 0.97 * v_break)
    assert np.all(below.omega == 0.0) and np.all(below.theta == 0.0)
    t, above = _step(m, TrueEffects(), 1.05 * v_break, t_end=2.0)
    assert above.omega[-1] > 0.01 and above.theta[-1] > 0.0


def test_stiction_breakaway_hysteresis():
    """Static friction Ts > Tc: at rest it needs Ts; once sliding it keeps going at Tc < torque < Ts."""
    m = M6
    ts = 2.5 * m.tc
    eff = TrueEffects(ts=ts, names=("stiction",))
    v_mid = 1.8 * m.tc * m.R / m.Kt          # torque between Tc and Ts
    t, tr = _step(m, eff, v_mid)
    assert np.all(tr.omega == 0.0)           # cannot break away
    t, tr0 = _step(m, TrueEffects(), v_mid)
    assert tr0.omega[-1] > 0.05              # without stiction it turns
    # break away with a large voltage, then drop to v_mid: it keeps turning
    t = np.linspace(0, 2.0, 2001)
    tr = simulate(m, eff, np.array([0.0, 0.5]), np.array([3.0 * m.tc * m.R / m.Kt, v_mid]), t)
    assert tr.omega[-1] == pytest.approx(m.steady_speed(v_mid), rel=1e-3)


def test_reversal_through_zero_does_not_stick_when_torque_exceeds_friction():
    m = M6
    t = np.linspace(0, 2.0, 2001)
    tr = simulate(m, TrueEffects(), np.array([0.0, 1.0]), np.array([4.0, -4.0]), t)
    assert tr.omega[-1] == pytest.approx(m.steady_speed(-4.0), rel=1e-4)
    # the zero crossing is passed, not held: at most one sample at exactly 0 after the reversal
    assert np.sum(tr.omega[t > 1.0] == 0.0) <= 1


def test_energy_balance():
    """Electric energy in = copper loss + magnetic + kinetic energy + friction + gearbox loss."""
    m = M6
    rng = np.random.default_rng(3)
    tc_, u = make_excitation(m.v_supply, 0.01, 6.0, rng)
    t = np.linspace(0, 6.0, 120001)
    tr = simulate(m, TrueEffects(), tc_, u, t)
    v = u[np.clip(np.searchsorted(tc_, t, side="right") - 1, 0, None)]
    e_in = np.trapezoid(v * tr.i, t)
    e_cu = np.trapezoid(m.R * tr.i ** 2, t)
    e_l = 0.5 * m.L * tr.i[-1] ** 2
    e_k = 0.5 * m.J * tr.omega[-1] ** 2
    e_fr = np.trapezoid(m.b * tr.omega ** 2 + m.tc * np.abs(tr.omega), t)
    e_gear = np.trapezoid((m.Ke - m.Kt) * tr.i * tr.omega, t)   # (1 - eta) of the converted power
    assert e_in > 1.0
    assert e_cu + e_l + e_k + e_fr + e_gear == pytest.approx(e_in, rel=2e-3)


def test_lsoda_and_radau_agree():
    m = MOTORS["dd12v"]
    rng = np.random.default_rng(5)
    t, u = make_excitation(m.v_supply, 0.01, 6.0, rng)
    eff = draw_effects(("stiction",), m, 0.01, rng, 6.0)
    d = Disturbance.draw(m.dist, rng)
    a = simulate(m, eff, t, u, t, d, method="LSODA")
    b = simulate(m, eff, t, u, t, d, method="Radau")
    assert np.max(np.abs(a.omega - b.omega)) < 1e-3 * np.max(np.abs(b.omega))


def test_deadzone_and_saturation_and_delay():
    m = replace(M6, tc=0.0)
    d = 0.8
    t, tr = _step(m, TrueEffects(deadzone=d, names=("deadzone",)), 0.9 * d)
    assert np.all(tr.omega == 0.0)
    t, tr = _step(m, TrueEffects(deadzone=d, names=("deadzone",)), 3.0, t_end=2.0)
    t, ref = _step(m, TrueEffects(), 3.0 - d, t_end=2.0)
    assert np.allclose(tr.omega, ref.omega, atol=1e-6)
    t, sat = _step(m, TrueEffects(vmax=2.5, names=("voltage_saturation",)), 5.0, t_end=2.0)
    t, ref = _step(m, TrueEffects(), 2.5, t_end=2.0)
    assert np.allclose(sat.omega, ref.omega, atol=1e-6)
    t, late = _step(m, TrueEffects(delay=0.05, names=("delay",)), 3.0, t_end=1.0, n=1001)
    t, now = _step(m, TrueEffects(), 3.0, t_end=1.0, n=1001)
    assert np.all(late.omega[t < 0.05] == 0.0)
    assert np.allclose(late.omega[50:], now.omega[:-50], atol=1e-5)


def test_current_limit_holds_the_current():
    m = M6
    imax = 0.4
    t, tr = _step(m, TrueEffects(imax=imax, names=("current_limit",)), 6.0, t_end=1.5)
    t, free = _step(m, TrueEffects(), 6.0, t_end=1.5)
    assert np.max(np.abs(tr.i)) <= imax * (1 + 1e-9)
    assert np.max(free.i) > 3 * imax
    # it sits at the limit while accelerating, then leaves it and reaches the same steady speed
    assert np.mean(np.isclose(tr.i, imax)) > 0.05
    assert tr.omega[-1] == pytest.approx(free.omega[-1], rel=1e-3)


def test_load_torque_back_drives_at_rest():
    m = replace(M6, b=M6.b)
    load = 2.0 * m.tc
    t, tr = _step(m, TrueEffects(load=load, names=("load_torque",)), 0.0, t_end=3.0)
    # 0 V: the short-circuited motor brakes with Kt Ke / R
    w = -(load - m.tc) / (m.b + m.Kt * m.Ke / m.R)
    assert tr.omega[-1] == pytest.approx(w, rel=1e-4)


def test_asymmetric_friction_steady_speeds():
    m = M6
    e = TrueEffects(tc_pos=1.5 * m.tc, tc_neg=0.5 * m.tc, names=("asymmetric_friction",))
    c = m.b + m.Kt * m.Ke / m.R
    t, fw = _step(m, e, 3.0, t_end=2.0)
    t, bw = _step(m, e, -3.0, t_end=2.0)
    assert fw.omega[-1] == pytest.approx((m.Kt * 3.0 / m.R - 1.5 * m.tc) / c, rel=1e-4)
    assert bw.omega[-1] == pytest.approx((-m.Kt * 3.0 / m.R + 0.5 * m.tc) / c, rel=1e-4)


def test_position_ripple_frequency():
    """An angle-periodic torque with k lobes per turn makes the speed oscillate at k w / 2 pi."""
    m = M6
    e = TrueEffects(ripple_amp=m.tc, ripple_order=2, names=("position_ripple",))
    t, tr = _step(m, e, 4.0, t_end=4.0, n=8001)
    keep = t > 1.0
    w = tr.omega[keep] - np.mean(tr.omega[keep])
    f = np.fft.rfftfreq(w.size, t[1] - t[0])
    peak = f[np.argmax(np.abs(np.fft.rfft(w)))]
    assert peak == pytest.approx(2 * np.mean(tr.omega[keep]) / (2 * math.pi), rel=0.03)
    assert np.std(w) > 0.05


def test_thermal_drift_temperature_obeys_its_ode():
    """dT(t) = (1/Cth) int exp(-(t-s)/(Rth Cth)) R(T) i^2 ds, with the returned i and T."""
    m = M6
    # a load torque makes the current (and the heating) large
    e = TrueEffects(rth=20.0, cth=0.5, load=0.1, names=("thermal_drift", "load_torque"))
    t, tr = _step(m, e, 6.0, t_end=20.0, n=20001)
    assert tr.temp[-1] > 20.0
    r = m.R * (1 + 0.00393 * tr.temp)
    p = r * tr.i ** 2
    kern = np.exp(-(t[-1] - t) / (20.0 * 0.5))
    assert tr.temp[-1] == pytest.approx(np.trapezoid(kern * p, t) / 0.5, rel=2e-3)
    # the hot winding: higher resistance shows as a lower stall-free current at the same speed
    t, cold = _step(m, TrueEffects(load=0.1), 6.0, t_end=20.0, n=20001)
    assert tr.omega[-1] != pytest.approx(cold.omega[-1], rel=1e-3)


def test_encoder_counts_as_a_real_encoder():
    cpr = 100
    step = 2 * math.pi / cpr
    theta = np.array([0.0, 0.999 * step, 1.001 * step, 5.5 * step, -0.5 * step])
    assert list(encoder_counts(theta, cpr)) == [0, 0, 1, 5, -1]
    assert list(encoder_counts(theta, cpr, edge_step=4)) == [0, 0, 0, 4, -4]
    w = firmware_speed(np.array([0, 3, 3, 10]), cpr, 0.01)
    assert np.allclose(w, [0, 3 * step / 0.01, 0, 7 * step / 0.01])


def test_firmware_speed_is_the_mean_speed_over_the_period():
    m = M6
    t, tr = _step(m, TrueEffects(), 4.0, t_end=2.0, n=201)
    c = encoder_counts(tr.theta, m.cpr)
    w = firmware_speed(c, m.cpr, t[1] - t[0])
    mean = np.diff(tr.theta) / (t[1] - t[0])
    q = 2 * math.pi / (m.cpr * (t[1] - t[0]))
    assert np.all(np.abs(w[1:] - mean) <= q + 1e-9)


def test_linear_axis_exact_step_matches_solve_ivp():
    """The exact piecewise solution of the axis equals an event-driven solve_ivp reference."""
    ax = Axis()
    rng = np.random.default_rng(2)
    forces = np.concatenate([rng.uniform(-60, 60, 40), np.full(5, 15.0), np.full(5, -18.0)])
    h = 0.02
    q = v = 0.0
    qs = []
    for f in forces:
        q, v = step_exact(q, v, f, h, ax)
        qs.append((q, v))
    # solve_ivp: slide with fixed sign until v = 0, then stick or reverse
    y = np.array([0.0, 0.0])
    s = 0
    ref = []
    for f in forces:
        t0, t1 = 0.0, h
        while t0 < t1 - 1e-15:
            if s == 0:
                s = 1 if f > ax.fc_pos else (-1 if f < -ax.fc_neg else 0)
                if s == 0:
                    break
            fc = ax.fc_pos if s > 0 else ax.fc_neg

            def rhs(t, yy, f=f, s=s, fc=fc):
                return [yy[1], (f - ax.Fv * yy[1] - s * fc) / ax.M]

            def stop(t, yy, s=s):
                return yy[1]
            stop.terminal, stop.direction = True, -s
            sol = solve_ivp(rhs, (t0, t1), y, events=stop, rtol=1e-11, atol=1e-13)
            y = sol.y[:, -1].copy()
            t0 = sol.t[-1]
            if sol.status == 1:
                y[1] = 0.0
                s = 0
        ref.append(tuple(y))
    assert np.allclose(np.array(qs), np.array(ref), atol=1e-9)


def test_linear_axis_run_tracks_and_has_asymmetric_force():
    ax = Axis()
    run = simulate_axis(ax, 0.001, 8.0, np.random.default_rng(1))
    assert np.max(np.abs(run["position"] - run["q"])) <= ax.dq
    # force balance of the data: M a + Fv v + Fc(sgn v) = F + w, checked with the true states
    v = run["v"]
    assert np.max(np.abs(v)) > 0.05
    moving = np.abs(v) > 0.02
    assert np.mean(run["force"][moving & (v > 0)]) != pytest.approx(-np.mean(run["force"][moving & (v < 0)]),
                                                                     rel=0.05)


def test_corpus_composition():
    from refsim.corpus import GEARED, HELD_OUT_SEED, WITH_CURRENT, spec_class
    from refsim.effects import KINDS, OUTSIDE

    specs = main_specs()
    assert len({s.name for s in specs}) == len(specs)
    single = [s for s in specs if len(s.physics) <= 1 and s.axis == "rotary" and not s.declare_j
              or spec_class(s) == "gear_efficiency"]
    classes = {spec_class(s) for s in single}
    assert classes == set(KINDS) | {"none"}
    for cls in classes:
        mine = [s for s in single if spec_class(s) == cls]
        layouts = set(LAYOUTS) - {"angle_current", "counts_current"}
        if cls == "gear_efficiency":
            layouts = set(WITH_CURRENT.values())
            assert all(s.declare_j for s in mine)
        assert {s.layout for s in mine} == layouts, cls
        assert {s.motor for s in mine} == (set(GEARED) if cls == "gear_efficiency" else set(MOTORS)), cls
        for lay in layouts:
            tss = {s.ts for s in mine if s.layout == lay}
            assert {0.01, 0.05} <= tss and len(tss) >= 3
    # scored names: the Stribeck friction as stiction, the outside kinds as no catalogue effect
    assert {s.effects for s in specs if spec_class(s) == "stribeck"} == {("stiction",)}
    assert {s.effects for s in specs if spec_class(s) in OUTSIDE} == {()}
    fixed_none = [s for s in specs if s.declare_j and not s.physics]
    assert len(fixed_none) == 3 and {s.motor for s in fixed_none} == {"dd12v"}    # eta = 1: no effect
    assert {s.ts for s in specs} == {0.001, 0.01, 0.02, 0.05}
    assert any(not s.declare_cpr for s in specs)
    assert all(s.declare_cpr for s in specs if s.layout == "counts" or "encoder_quantization" in s.effects)
    small = small_specs()
    assert 36 <= len(small) <= 42
    assert {k for s in small for k in s.physics} == set(KINDS)
    assert {s.layout for s in small} >= set(LAYOUTS) - {"angle_current"}
    ci = ci_specs()
    assert set(ci) <= set(small)
    assert {k for s in ci for k in s.physics} == set(KINDS) - {OUTSIDE[1]}
    # the held-out corpus: the same files, every seed another
    held = main_specs(HELD_OUT_SEED)
    assert [s.name for s in held] == [s.name for s in specs]
    assert not {s.seed for s in held} & {s.seed for s in specs}


def test_build_is_deterministic_and_loadable(tmp_path):
    from labkit.measurement.files import load_measurement

    spec = Spec("delay__speed_current__10ms__dd12v", ("delay",), "dd12v", "speed_current", 0.01, False)
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir()
    b.mkdir()
    ea = build_one(spec, a)
    build_one(spec, b)
    fa, fb = (a / "delay__speed_current__10ms__dd12v.csv"), (b / "delay__speed_current__10ms__dd12v.csv")
    assert fa.read_bytes() == fb.read_bytes()
    df = load_measurement(fa)
    header = next(ln for ln in fa.read_text().splitlines() if not ln.startswith("#"))
    assert header.split(",") == ["t", "u", "omega", "i"]
    assert {"t", "u", "omega", "i"} <= set(df.columns)  # (the loader adds the angle, by integration)
    assert df.attrs["sample_time"] == 0.01 and df.attrs["ra"] == MOTORS["dd12v"].R
    assert "counts_per_rev" not in fa.read_text().split("t,u,")[0]
    entry = ea["delay__speed_current__10ms__dd12v.csv"]
    assert entry["effects"] == ["delay"] and entry["effect_params"]["delay"]["delay"] > 0.02
    # the speed lies on the lattice of the encoder: multiples of 2 pi / (cpr Ts)
    q = 2 * math.pi / (MOTORS["dd12v"].cpr * 0.01)
    k = df["omega"].to_numpy() / q
    assert np.max(np.abs(k - np.round(k))) < 1e-6
    # a counts file declares its resolution, and the loader's angle is the true angle
    spec = Spec("none__counts__50ms__gm6v100", (), "gm6v100", "counts", 0.05, True)
    build_one(spec, a)
    df = load_measurement(a / "none__counts__50ms__gm6v100.csv")
    assert df.attrs["counts_per_rev"] == MOTORS["gm6v100"].cpr
    assert np.abs(df["theta"]).max() > 10.0


def test_build_writes_truth_json(tmp_path):
    specs = [s for s in ci_specs() if s.axis == "linear"]
    truth = build(tmp_path, specs)
    on_disk = json.loads((tmp_path / "truth.json").read_text())
    assert on_disk == json.loads(json.dumps(truth))
    (name, e), = on_disk.items()
    assert e["axis"] == "linear" and e["mass"] == Axis().M and e["effects"] == ["asymmetric_friction"]
    head = (tmp_path / name).read_text().split("\n")[:6]
    assert "# axis: linear" in head and "t,torque,theta" in head


def test_scoring_reads_the_chain_else_the_verdict_and_the_mass_from_the_last_step():
    from refsim.score import effect_set, fitted_mass

    chain = {"verdict": "delay", "chain": [{"effect": "delay", "params": {"M": 30.0}},
                                           {"effect": "stiction", "params": {"M": 35.0}}],
             "baseline": {"params": {"M": 20.0}}}
    assert effect_set(chain) == {"delay", "stiction"}
    assert effect_set({"verdict": "deadzone"}) == {"deadzone"}
    assert effect_set({"verdict": "none", "chain": []}) == set() == effect_set({"verdict": None})
    assert fitted_mass(chain) == 35.0                       # the last step of the chain
    assert fitted_mass({"chain": [], "baseline": {"params": {"J": 2.0}}}) == 2.0
    assert fitted_mass({"baseline": {"params": {}}}) is None


# ----------------------------------------------------------------------------- issue 17: the new physics

def _steady(motor, eff, v, t_end, n=2001):
    t, tr = _step(motor, eff, v, t_end=t_end, n=n)
    return tr


def test_backlash_gap_crossing_time_and_plastic_impact():
    """From one end of the gap the motor side alone (J_m = N^2 J_rotor) crosses it as the closed form
    says; at the far end it meets the resting load and the speed drops to J_m/J of its value."""
    from refsim.backlash import gap_crossing_time, simulate_backlash

    m = replace(M6, L=1e-7)
    g = math.radians(3.0)
    eff = TrueEffects(backlash=g, backlash_start=-g / 2, names=("backlash",))
    v = 3.0
    t_hit = gap_crossing_time(m, v, g)
    t = np.linspace(0, 3 * t_hit, 30001)
    tr = simulate_backlash(m, eff, np.array([0.0]), np.array([v]), t)
    moved = np.nonzero(tr.theta_load > 1e-12)[0][0]
    assert t[moved - 1] <= t_hit * (1 + 1e-3) and t[moved] >= t_hit * (1 - 1e-3)
    assert np.all(tr.omega_load[:moved - 1] == 0.0)
    jm, j = m.N ** 2 * m.j_rotor, m.J
    k = int(np.searchsorted(t, t_hit))
    before, after = tr.omega[k - 2], tr.omega[k + 1]
    assert after == pytest.approx(jm / j * before, rel=0.01)
    assert tr.omega_load[k + 1] == pytest.approx(after, rel=1e-6)
    # the motor side leads the load by exactly half the gap on each side
    assert (tr.theta - tr.theta_load)[-1] == pytest.approx(g / 2, rel=1e-6)


def test_backlash_after_a_reversal_the_motor_side_trails_and_a_tiny_gap_is_the_rigid_motor():
    from refsim.backlash import simulate_backlash

    m = M6
    g = math.radians(3.0)
    t = np.linspace(0, 2.0, 2001)
    cmd_t, cmd_u = np.array([0.0, 1.0]), np.array([4.0, -4.0])
    tr = simulate_backlash(m, TrueEffects(backlash=g, names=("backlash",)), cmd_t, cmd_u, t)
    gap = tr.theta - tr.theta_load
    assert gap[t.searchsorted(0.9)] == pytest.approx(g / 2, rel=1e-6)
    assert gap[-1] == pytest.approx(-g / 2, rel=1e-6)
    assert np.all(np.abs(gap) <= g / 2 * (1 + 1e-9))
    rigid = simulate(m, TrueEffects(), cmd_t, cmd_u, t)
    # the encoder's angle is ahead of the rigid motor's by the gap crossed (plus the impact's loss)
    assert tr.omega[-1] == pytest.approx(rigid.omega[-1], rel=1e-4)
    tiny = simulate_backlash(m, TrueEffects(backlash=1e-6, names=("backlash",)), cmd_t, cmd_u, t)
    assert np.max(np.abs(tiny.omega - rigid.omega)) < 2e-3 * np.max(np.abs(rigid.omega))
    assert np.max(np.abs(tiny.theta - rigid.theta)) < 1e-4


def test_quadratic_drag_steady_speed():
    """Kt v / R - Tc - b_tot w - c w^2 = 0 (b_tot = b + Kt Ke / R)."""
    m = M6
    c = 2e-4
    v = 5.0
    tr = _steady(m, TrueEffects(drag_c=c, names=("quadratic_drag",)), v, t_end=2.0)
    btot = m.b + m.Kt * m.Ke / m.R
    a = m.Kt * v / m.R - m.tc
    w = (-btot + math.sqrt(btot ** 2 + 4 * c * a)) / (2 * c)
    assert tr.omega[-1] == pytest.approx(w, rel=1e-5)
    tr = _steady(m, TrueEffects(drag_c=c, names=("quadratic_drag",)), -v, t_end=2.0)
    assert tr.omega[-1] == pytest.approx(-w, rel=1e-5)


@pytest.mark.parametrize("v", [4.5, -3.0])
def test_supply_sag_steady_state(v):
    """u_eff = d (V - R_s |i|), d = u / V: with i and w of one sign the steady state solves
    (R + d R_s) i + Ke w = d V and Kt i = b w + Tc sgn w (linear)."""
    m = M6
    rs = 1.5
    tr = _steady(m, TrueEffects(sag_rs=rs, names=("supply_sag",)), v, t_end=1.5)
    d, s = v / m.v_supply, math.copysign(1.0, v)
    A = np.array([[m.R + abs(d) * rs, m.Ke], [m.Kt, -m.b]])
    i, w = np.linalg.solve(A, [d * m.v_supply, s * m.tc])
    assert tr.i[-1] == pytest.approx(i, rel=1e-5)
    assert tr.omega[-1] == pytest.approx(w, rel=1e-5)
    assert abs(tr.omega[-1]) < abs(m.steady_speed(v))


def test_gear_efficiency_current_and_back_emf():
    """Kt = eta N kt moves the shaft, Ke = N ke sets the back-EMF: at steady speed
    i = (b w + Tc) / Kt and v = R i + Ke w."""
    m = replace(M6, eta=0.6)
    v = 4.0
    tr = _steady(m, TrueEffects(), v, t_end=1.5)
    w, i = tr.omega[-1], tr.i[-1]
    assert i == pytest.approx((m.b * w + m.tc) / (0.6 * m.N * m.kt), rel=1e-5)
    assert v == pytest.approx(m.R * i + m.N * m.ke * w, rel=1e-6)


def test_stribeck_sticks_below_breakaway_and_slides_on_its_curve():
    """Ts at rest; sliding, Tc + (Ts - Tc) exp(-(w/ws)^2): the steady speed is the curve's root."""
    from scipy.optimize import brentq

    m = M6
    ts, ws = 2.5 * m.tc, 1.0
    eff = TrueEffects(ts=ts, stribeck_ws=ws, names=("stribeck",))
    v_mid = 1.8 * m.tc * m.R / m.Kt
    tr = _steady(m, eff, v_mid, t_end=1.0)
    assert np.all(tr.omega == 0.0)
    btot = m.b + m.Kt * m.Ke / m.R
    v = (m.tc + btot * 3 * ws) * m.R / m.Kt          # about 3 ws on the curve's flat end
    t = np.linspace(0, 2.0, 2001)
    tr = simulate(m, eff, np.array([0.0, 0.5]), np.array([3.0, v]), t)

    def net(w):
        return m.Kt * v / m.R - (m.tc + (ts - m.tc) * math.exp(-(w / ws) ** 2)) - btot * w

    assert tr.omega[-1] == pytest.approx(brentq(net, 2 * ws, 10 * ws), rel=1e-5)
    # slower, on the falling part of the curve, it is slower than with Coulomb friction alone
    tr0 = simulate(m, TrueEffects(ts=ts, names=("stiction",)), np.array([0.0, 0.5]), np.array([3.0, v]), t)
    assert tr.omega[-1] < tr0.omega[-1]


def test_clutched_pump_acts_only_while_engaged():
    """outside_a: identical to the plain run before the clutch engages; engaged, the steady speed has the
    pump's viscous torque; released, the plain steady speed again."""
    m = M6
    btot = m.b + m.Kt * m.Ke / m.R
    eff = TrueEffects(clutch_b=0.8 * btot, clutch_on=1.0, clutch_off=2.0, names=("outside_a",))
    v = 4.0
    t = np.linspace(0, 3.0, 3001)
    tr = simulate(m, eff, np.array([0.0]), np.array([v]), t)
    plain = simulate(m, TrueEffects(), np.array([0.0]), np.array([v]), t)
    before = t < 1.0
    assert np.max(np.abs(tr.omega[before] - plain.omega[before])) < 1e-9
    w_on = (m.Kt * v / m.R - m.tc) / (btot + 0.8 * btot)
    assert tr.omega[t.searchsorted(1.99)] == pytest.approx(w_on, rel=1e-4)
    assert tr.omega[-1] == pytest.approx(plain.omega[-1], rel=1e-4)


@pytest.mark.parametrize("name", list(MOTORS))
def test_eddy_brake_steady_speed_and_no_catalogue_law_of_speed_absorbs_it(name):
    """outside_b: the steady speed solves Kt v/R - Tc - b_tot w - 2 T_pk x/(1 + x^2) = 0 (x = w/w_c); and
    the best fit of its torque by the catalogue's laws of speed (Coulomb, viscous, a fan's drag) over
    the speeds of a run leaves a torque that moves the speed several speed quanta (10 ms)."""
    from scipy.optimize import brentq, lsq_linear

    from refsim.effects import smooth_torque

    m = MOTORS[name]
    eff = draw_effects(("outside_b",), m, 0.01, np.random.default_rng(4), 20.0)
    btot = m.b + m.Kt * m.Ke / m.R
    v = 0.7 * m.v_supply
    tr = _steady(m, eff, v, t_end=30 * m.tau_mech)
    def eddy(w):                                        # written here, not taken from refsim
        x = w / eff.eddy_wc
        return 2 * eff.eddy_tpk * x / (1 + x * x)

    w = brentq(lambda w: m.Kt * v / m.R - m.tc - btot * w - eddy(w), 0.0, 100.0)
    assert tr.omega[-1] == pytest.approx(w, rel=1e-4)
    grid = np.linspace(0.05, m.steady_speed(0.85 * m.v_supply), 400)
    law = np.array([smooth_torque(eff, 0.0, x) for x in grid])
    assert np.allclose(law, -eddy(grid))
    X = np.c_[-np.ones_like(grid), -grid, -grid ** 2]        # Coulomb, viscous, fan (all >= 0)
    fit = lsq_linear(X, law, bounds=([-np.inf, -np.inf, 0.0], np.inf))
    left = np.sqrt(np.mean((law - X @ fit.x) ** 2)) / btot     # as a steady-speed error [rad/s]
    q = 2 * math.pi / (m.cpr * 0.01)
    assert left > 3 * q / math.sqrt(12), (left, q)


def test_where_truth_names_the_region_the_model_must_fail():
    from refsim.effects import where_truth

    rng = np.random.default_rng(1)
    a = draw_effects(("outside_a",), M6, 0.01, rng, 20.0)
    (w,) = where_truth(a)
    assert w == {"pattern": "time", "from": a.clutch_on, "to": a.clutch_off}
    assert 0.15 * 20 <= a.clutch_on < a.clutch_off <= 0.68 * 20
    b = draw_effects(("outside_b",), M6, 0.01, rng, 20.0)
    assert {x["pattern"] for x in where_truth(b)} == {"speed", "speed_squared"}
    assert where_truth(draw_effects(("backlash",), M6, 0.01, rng, 20.0)) == []


NEW_KINDS = ("backlash", "quadratic_drag", "supply_sag", "gear_efficiency", "stribeck", "outside_a", "outside_b")


@pytest.mark.parametrize("kind", NEW_KINDS)
def test_one_short_file_of_each_new_kind_and_its_truth(tmp_path, kind):
    """A short run (8 s at 50 ms) of each new kind: the file loads, the truth entry names the scored set,
    the region where the model must fail, the parameters, and the effect shows above the rounding."""
    from labkit.measurement.files import load_measurement
    from refsim.corpus import GEARED, WITH_CURRENT, class_spec

    motor = GEARED[0] if kind == "gear_efficiency" else "dd12v"
    layout = WITH_CURRENT["counts"] if kind == "gear_efficiency" else "speed"
    spec = class_spec(kind, layout, 0.05, motor, True, declare_j=kind == "gear_efficiency", duration=8.0)
    (name, e), = build_one(spec, tmp_path).items()
    text = (tmp_path / name).read_text()
    head = [ln for ln in text.splitlines() if ln.startswith("#")]
    df = load_measurement(tmp_path / name)
    assert len(df) == e["samples"] == 160
    assert f"# supply_voltage: {MOTORS[motor].v_supply}" in head
    assert e["kind"] == kind and e["outside"] == kind.startswith("outside")
    assert e["effects"] == ({"stribeck": ["stiction"]}.get(kind, [] if e["outside"] else [kind]))
    assert set(e["effect_params"]) == {kind}
    assert e["effect_over_noise"] > 2.0, e
    if kind == "gear_efficiency":
        assert "i" in df.columns and "# fixed: J" in head
        assert e["fixed"] == ["J"] and e["j_declared"] == pytest.approx(e["motor_params"]["J"], rel=0.02)
        assert e["motor_params"]["Kt"] == pytest.approx(e["effect_params"][kind]["eta"] * e["motor_params"]["Ke"])
    else:
        assert not any(ln.startswith("# J:") or ln.startswith("# fixed:") for ln in head)
    if kind == "outside_a":
        (w,) = e["where"]
        p = e["effect_params"][kind]
        assert (w["pattern"], w["from"], w["to"]) == ("time", p["clutch_on"], p["clutch_off"])
        assert 0 < w["from"] < w["to"] < 8.0
    elif kind == "outside_b":
        assert {w["pattern"] for w in e["where"]} == {"speed", "speed_squared"}
    else:
        assert e["where"] == []


def test_a_piece_whose_event_root_scipy_cannot_bracket_is_redone(monkeypatch):
    """scipy's event search raises ValueError when its interpolant and the step's end disagree in sign:
    the piece is redone with Radau, and the run equals the one that never failed (within the tolerance)."""
    import refsim.motor as rm

    real, calls = rm.solve_ivp, []

    def flaky(*args, **kw):
        calls.append(kw["method"])
        if len(calls) == 1:
            raise ValueError("f(a) and f(b) must have different signs")
        return real(*args, **kw)

    t = np.linspace(0, 1.0, 1001)
    ref = simulate(M6, TrueEffects(), np.array([0.0]), np.array([4.0]), t)
    monkeypatch.setattr(rm, "solve_ivp", flaky)
    tr = simulate(M6, TrueEffects(), np.array([0.0]), np.array([4.0]), t)
    assert calls[:2] == ["LSODA", "Radau"]
    assert np.allclose(tr.omega, ref.omega, rtol=0, atol=1e-5 * np.max(ref.omega))


def test_a_run_resumed_from_its_state_is_the_run_in_one_go():
    """simulate(t_start=, state=) goes on exactly where a trajectory ended (the closed loop steps so),
    through sticking and breakaway: a stiction motor under a square wave, in one go and in 50 ms steps."""
    eff = TrueEffects(ts=2.5 * M6.tc)
    ts = 0.05
    t = ts * np.arange(41)
    u = np.where((t // 0.5) % 2 == 0, 1.2, -1.2)
    whole = simulate(M6, eff, t, u, t)
    state, omega = None, [0.0]
    for k in range(1, t.size):
        tr = simulate(M6, eff, t[k - 1:k], u[k - 1:k], t[k:k + 1], t_start=float(t[k - 1]), state=state)
        state = tr.final_state
        omega.append(float(tr.omega[-1]))
    assert whole.events >= 4                       # it does break away and stick, each way
    assert np.max(np.abs(np.array(omega) - whole.omega)) < 1e-4 * np.max(np.abs(whole.omega))


def test_the_closed_loop_tracks_its_setpoints_on_the_counts():
    """The PI on the counts (refsim.closedloop) closes the loop: at the end of each hold the true speed
    is at its setpoint within a few counts per sample; the recorded command stays within the supply."""
    from refsim.closedloop import run_pi

    rng = np.random.default_rng(3)
    run = run_pi(M6, TrueEffects(), 0.05, 20.0, rng)
    q = 2 * math.pi / (M6.cpr * 0.05)              # one count per sample [rad/s]
    ends = np.flatnonzero(np.diff(run["setpoint"]) != 0)
    assert ends.size >= 5
    err = np.abs(run["omega_true"][ends] - run["setpoint"][ends])
    assert np.median(err) < 3 * q, (err / q).round(1)
    assert np.max(np.abs(run["u"])) <= M6.v_supply


def test_blind_specs_build_closed_loop_files(tmp_path):
    from refsim.corpus import blind_specs

    specs = blind_specs()
    assert {s.layout for s in specs} == {"counts_closedloop", "angle"}
    spec = next(s for s in specs if s.layout == "counts_closedloop" and s.effects == ("stiction",))
    spec = replace(spec, duration=4.0)
    (name, entry), = build_one(spec, tmp_path).items()
    head = (tmp_path / name).read_text().splitlines()
    assert entry["closed_loop"] and entry["effects"] == ["stiction"] and entry["samples"] == 80
    assert [ln for ln in head if not ln.startswith("#")][0] == "t,u,counts"
