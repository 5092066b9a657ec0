"""Live widgets of lessons 03-05 (built on :class:`labkit.live.LiveFigure`).

* :func:`sample_time_widget` (03): step test at a chosen sample time and encoder
  resolution; the staircase, the fitted FOPDT curve and the estimates.
* :func:`imc_widget` (04): IMC gains (Eq. 7) for a chosen ``tau_cl`` and ``Ts``;
  the closed-loop response and its metrics.
* :func:`windup_widget` (05): a saturating setpoint step with each anti-windup
  mode (Fig. 6a/6b); response, output, integral term and metrics.

Each builder returns the LiveFigure; set ``lf.controls[name].value`` and read
``lf.metrics`` or the figure's lines (``lf.lines``) to drive it from Python.
"""

from __future__ import annotations

import math

import ipywidgets as W
import numpy as np

from labkit.control.closedloop import simulate_closed_loop, steps
from labkit.control.controller import ANTI_WINDUP_MODES
from labkit.measurement.experiments import step_test
from labkit.fitting.fopdt import fit_fopdt, step_632
from labkit.lessons.sliders import lesson_slider
from labkit.live import LiveFigure, new_figure
from labkit.motor.model import as_model
from labkit.motor.params import lab_motor
from labkit.control.tuning import imc_tuning

SAMPLE_TIMES = (0.01, 0.02, 0.05, 0.1)   # [s]; 0.05 is the paper's
ENCODER_CPRS = (90, 180, 360, 720)      # [counts/rev]; 360 is the EMG30's


def _rescale(*axes) -> None:
    for ax in axes:
        ax.relim()
        ax.autoscale_view()


def windup_scenario(model=None) -> dict:
    """The lesson-05 scenario: a setpoint step the supply cannot follow at once.

    IMC tuning (Eq. 7) with ``tau_cl = tau / 2`` (a student asking for a loop twice
    as fast as the motor) from the model's own gain and time constant, and a
    step 0 -> 15 rad/s at 0.5 s: the PI asks for about 25 V, the supply gives 12 V.

    Returns
    -------
    dict
        ``model``, ``tuning`` (:class:`labkit.control.tuning.IMCTuning`), ``setpoint``
        (profile), ``points`` ((t [s], level [rad/s]) pairs), ``duration`` [s].
    """
    model = as_model(lab_motor() if model is None else model)
    p = model.params
    tuning = imc_tuning(p.static_gain, p.tau_mechanical, tau_cl=p.tau_mechanical / 2)
    points = ((0.0, 0.0), (0.5, 15.0))
    return {"model": model, "tuning": tuning, "setpoint": steps(*points), "points": points, "duration": 3.0}


# --- lesson 03 ---------------------------------------------------------------------------
def sample_time_widget(model=None, *, u0: float = 2.0, u1: float = 10.0) -> LiveFigure:
    """Step test (2 -> 10 V) with a chosen sample time and encoder resolution.

    Controls: ``Ts`` [s] and ``cpr`` [counts/rev]. Metrics: the least-squares
    ``K`` [(rad/s)/V], ``tau`` [s], ``td`` [s], the 63.2 % ``tau`` [s], the speed
    resolution ``2 pi / (cpr Ts)`` [rad/s] and the samples per time constant.
    """
    base = as_model(lab_motor() if model is None else model)
    controls = {
        "Ts": W.SelectionSlider(options=list(SAMPLE_TIMES), value=0.05, description="Ts [s]"),
        "cpr": W.SelectionSlider(options=list(ENCODER_CPRS), value=int(base.params.counts_per_rev),
                                 description="counts/rev"),
    }
    fig, ax = new_figure(1, 1, figsize=(8, 3.6))
    lines = {
        "true": ax.plot([], [], color="0.6", lw=1, label="true speed")[0],
        "measured": ax.step([], [], where="post", color="C0", label="encoder speed (counts per Ts)")[0],
        "fit": ax.plot([], [], color="C3", lw=2, label="least-squares FOPDT")[0],
    }
    ax.set_xlabel("t [s]")
    ax.set_ylabel("omega [rad/s]")
    ax.legend(loc="lower right", fontsize=9)
    ax.grid(alpha=0.3)

    def update(v):
        Ts, cpr = float(v["Ts"]), int(v["cpr"])
        m = base.with_params(counts_per_rev=cpr)
        df = step_test(m, u0, u1, at=1.0, duration=3.0, sample_time=Ts)
        fit = fit_fopdt(df["t"], df["u"], df["omega"])
        p632 = step_632(df["t"], df["u"], df["omega"])
        tt = np.linspace(0, 3.0, 601)
        lines["true"].set_data(df["t"], df["omega_true"])
        lines["measured"].set_data(df["t"], df["omega"])
        lines["fit"].set_data(tt, fit.response(tt))
        ax.set_title(f"Ts = {Ts * 1e3:.0f} ms, {cpr} counts/rev")
        _rescale(ax)
        return {"K [(rad/s)/V]": fit.K, "tau (least squares) [s]": fit.tau, "td [s]": fit.td,
                "tau (63.2 %) [s]": p632.tau, "speed resolution [rad/s]": 2 * math.pi / (cpr * Ts),
                "samples per tau": fit.tau / Ts}

    lf = LiveFigure(controls, update, fig)
    lf.lines = lines
    return lf


# --- lesson 04 ---------------------------------------------------------------------------
def imc_widget(K: float, tau: float, td: float = 0.0, *, model=None, setpoint=None,
               duration: float = 3.0, tau_cl: float | None = None) -> LiveFigure:
    """IMC tuning (Eq. 7) with live closed-loop response on the simulated motor.

    Parameters
    ----------
    K, tau, td : float
        The identified model: gain [(rad/s)/V], time constant [s], dead time [s].
    model : MotorModel or MotorParams, optional
        The plant simulated in the loop (default :func:`labkit.motor.params.lab_motor`).
    setpoint : profile, optional
        Default: 5 rad/s, then a step to 15 rad/s at 1 s.
    duration : float
        Run length [s].
    tau_cl : float, optional
        Initial closed-loop time constant [s] (default ``tau``).

    Controls ``tau_cl`` [s] and ``Ts`` [s]; metrics from
    :func:`labkit.control.closedloop.step_metrics` plus ``Kc`` and ``Ti``.
    """
    plant = as_model(lab_motor() if model is None else model)
    sp = steps((0.0, 5.0), (1.0, 15.0)) if setpoint is None else setpoint
    t0 = tau if tau_cl is None else tau_cl
    controls = {
        # not rounded, and on a grid through it: the first numbers are those of the lesson's tau_cl
        "tau_cl": lesson_slider(t0, 0.02, 0.6, 0.001, readout_format=".4f", description="tau_cl [s]"),
        "Ts": W.SelectionSlider(options=list(SAMPLE_TIMES), value=0.05, description="Ts [s]"),
    }
    fig, (ax, axu) = new_figure(2, 1, figsize=(8, 5), sharex=True)
    lines = {
        "setpoint": ax.step([], [], where="post", color="k", lw=1, label="setpoint")[0],
        "design": ax.plot([], [], color="C2", ls="--", label="design: first order, tau_cl")[0],
        "true": ax.plot([], [], color="C0", label="shaft speed")[0],
        "measured": ax.step([], [], where="post", color="C1", lw=0.8, label="encoder speed")[0],
        "u": axu.step([], [], where="post", color="C3", label="u (controller output)")[0],
    }
    ax.set_ylabel("omega [rad/s]")
    ax.legend(loc="lower right", fontsize=9)
    axu.set_ylabel("u [V]")
    axu.set_xlabel("t [s]")
    axu.axhline(12, color="0.7", lw=0.8)
    axu.axhline(-12, color="0.7", lw=0.8)
    for a in (ax, axu):
        a.grid(alpha=0.3)

    def update(v):
        g = imc_tuning(K, tau, td, tau_cl=float(v["tau_cl"]))
        Ts = float(v["Ts"])
        res = simulate_closed_loop(plant, g.pid(sample_time=Ts), sp, duration, sample_time=Ts)
        m = res.metrics()
        # the design response to the largest setpoint step
        k = int(np.argmax(np.abs(np.diff(res.setpoint)))) + 1 if np.ptp(res.setpoint) > 0 else 0
        ts, r1 = res.t[k], res.setpoint[k]
        y0 = float(np.interp(ts, res.t_fine, res.omega_fine))
        tt = res.t_fine[res.t_fine >= ts]
        lines["setpoint"].set_data(res.t, res.setpoint)
        lines["design"].set_data(tt, y0 + (r1 - y0) * g.closed_loop_step(tt - ts))
        lines["true"].set_data(res.t_fine, res.omega_fine)
        lines["measured"].set_data(res.t, res.y)
        lines["u"].set_data(res.t, res.u)
        ax.set_title(f"IMC: Kc = {g.Kc:.3g} V/(rad/s), Ti = {g.Ti:.3g} s, tau_cl = {g.tau_cl:.3g} s, Ts = {Ts * 1e3:.0f} ms")
        _rescale(ax, axu)
        out = {"Kc [V/(rad/s)]": g.Kc, "Ti [s]": g.Ti, "tau_cl (design) [s]": g.closed_loop_time_constant}
        out.update({"time constant (simulated) [s]": m["time_constant"], "overshoot [%]": m["overshoot"],
                    "rise time [s]": m["rise_time"], "settling time [s]": m["settling_time"], "IAE [rad]": m["IAE"],
                    "max |u| [V]": m["max_abs_u"], "time saturated [s]": m["time_saturated"]})
        lf_result["last"] = res
        return out

    lf_result: dict = {}
    lf = LiveFigure(controls, update, fig)
    lf.lines = lines
    lf.result = lf_result
    return lf


# --- lesson 05 ---------------------------------------------------------------------------
def windup_widget(scenario: dict | None = None, *, mode: str = "none") -> LiveFigure:
    """A saturating setpoint step with a chosen anti-windup mode (Fig. 6a / 6b and back-calculation).

    Parameters
    ----------
    scenario : dict, optional
        From :func:`windup_scenario` (default: that scenario on the lab motor).
    mode : str
        Initial anti-windup mode.

    Controls: ``mode`` (``none``, ``conditional``, ``back-calculation``), ``step``
    (setpoint after the step [rad/s]) and ``Tt_over_Ti`` (back-calculation
    tracking time as a fraction of Ti). The grey curves show ``none`` for
    comparison. Metrics from :func:`labkit.control.closedloop.step_metrics`.
    """
    sc = windup_scenario() if scenario is None else scenario
    g, model, duration = sc["tuning"], sc["model"], sc["duration"]
    (t_a, r_a), (t_b, r_b) = sc["points"][0], sc["points"][-1]
    controls = {
        "mode": W.ToggleButtons(options=list(ANTI_WINDUP_MODES), value=mode, description="anti-windup"),
        "step": lesson_slider(r_b, 2.0, 20.0, 0.5, description="step to [rad/s]"),
        "Tt_over_Ti": lesson_slider(1.0, 0.1, 3.0, 0.1, description="Tt / Ti"),
    }
    for w in controls.values():      # the default 80 px cut "step to [rad/s]" to "step to [r..."
        w.style.description_width = "initial"
    fig, (ax, axu, axi) = new_figure(3, 1, figsize=(8, 6.5), sharex=True)
    lines = {
        "setpoint": ax.step([], [], where="post", color="k", lw=1, label="setpoint")[0],
        "none": ax.plot([], [], color="0.7", label="speed, no anti-windup")[0],
        "true": ax.plot([], [], color="C0", lw=2, label="speed, this mode")[0],
        "u": axu.step([], [], where="post", color="C3", label="u (applied)")[0],
        "u_unsat": axu.step([], [], where="post", color="C3", ls=":", label="P + I + D (before the limit)")[0],
        "I_none": axi.step([], [], where="post", color="0.7", label="I, no anti-windup")[0],
        "I": axi.step([], [], where="post", color="C2", label="I, this mode")[0],
    }
    ax.set_ylabel("omega [rad/s]")
    axu.set_ylabel("u [V]")
    axi.set_ylabel("I term [V]")
    axi.set_xlabel("t [s]")
    # each legend where its curves are not, whatever the step: the speed has risen (lower right
    # empty), u has come down from its peak (upper right empty); the I term ends high or low
    # depending on the step, so matplotlib places it at each draw (60 points: cheap)
    for a, where in ((ax, "lower right"), (axu, "upper right"), (axi, "best")):
        a.grid(alpha=0.3)
        a.legend(loc=where, fontsize=9)
    axu.axhline(12, color="0.7", lw=0.8)

    def run(mode_name, r1, tt_ratio):
        pid = g.pid(anti_windup=mode_name, Tt=tt_ratio * g.Ti)
        return simulate_closed_loop(model, pid, steps((t_a, r_a), (t_b, r1)), duration)

    def update(v):
        r1, ratio = float(v["step"]), float(v["Tt_over_Ti"])
        res = run(v["mode"], r1, ratio)
        ref = run("none", r1, ratio)
        lines["setpoint"].set_data(res.t, res.setpoint)
        lines["none"].set_data(ref.t_fine, ref.omega_fine)
        lines["true"].set_data(res.t_fine, res.omega_fine)
        lines["u"].set_data(res.t, res.u)
        lines["u_unsat"].set_data(res.t, np.clip(res.u_unsat, -40, 40))
        lines["I_none"].set_data(ref.t, ref.I)
        lines["I"].set_data(res.t, res.I)
        ax.set_title(f"anti-windup: {v['mode']}  (Kc = {g.Kc:.3g} V/(rad/s), Ti = {g.Ti:.3g} s)")
        _rescale(ax, axu, axi)
        m, m0 = res.metrics(), ref.metrics()
        return {"overshoot [%]": m["overshoot"], "overshoot without anti-windup [%]": m0["overshoot"],
                "settling time [s]": m["settling_time"], "rise time [s]": m["rise_time"], "IAE [rad]": m["IAE"],
                "time saturated [s]": m["time_saturated"], "max |u| [V]": m["max_abs_u"]}

    lf = LiveFigure(controls, update, fig)
    lf.lines = lines
    return lf
