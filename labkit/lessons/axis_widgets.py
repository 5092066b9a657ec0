"""Widgets and plots of lessons 09 (position control) and 10 (frequency response).

* :func:`position_widget` (09): IMC gains for the integrating plant from a chosen ``tau_cl``
  (the only knob), the structure (PID on the angle or the cascade) and the dead band; a 90 degree
  step re-simulated at every move, with its settling time to +/-1 count and overshoot.
* :func:`margins_widget` (10): the speed PI of lesson 04 for a chosen ``tau_cl`` times the measured
  plant; the loop's Bode plot, measured and modelled, and both sets of margins.
* :func:`bode_axes`, :func:`plot_bode`: a Bode plot with the measured points' 95 % intervals.

Each widget builder returns the :class:`labkit.live.LiveFigure`; set ``lf.controls[name].value``
and read ``lf.metrics`` or ``lf.lines`` to drive it from Python.
"""

from __future__ import annotations

import math

import ipywidgets as W
import numpy as np

from labkit.control import frequency as fr
from labkit.control.position import imc_position_tuning, simulate_position
from labkit.control.tuning import imc_tuning
from labkit.lessons.sliders import lesson_slider
from labkit.live import LiveFigure, new_figure
from labkit.motor.model import as_model
from labkit.motor.params import lab_motor


def _rescale(*axes) -> None:
    for ax in axes:
        ax.relim()
        ax.autoscale_view()


# --- lesson 09 ---------------------------------------------------------------------------
def position_widget(K: float, tau: float, td: float = 0.0, *, model=None, target_deg: float = 90.0,
                    duration: float = 4.0, tau_cl: float = 0.2, structure: str = "cascade",
                    sample_time: float = 0.05) -> LiveFigure:
    """A position step with IMC gains from the step-test model ``K`` [(rad/s)/V], ``tau``, ``td`` [s].

    Controls: ``tau_cl`` [s] (the only knob of the tuning), ``structure`` (``pid``: PID on the angle,
    ``cascade``: P position around the lesson-04 PI) and ``deadband`` [counts]. Metrics: the gains,
    settling time to +/-1 count [s], overshoot [counts], final error [counts], max |u| [V].
    """
    plant = as_model(lab_motor() if model is None else model)
    cpr = plant.params.counts_per_rev
    controls = {
        "tau_cl": lesson_slider(tau_cl, 0.03, 0.6, 0.01, readout_format=".2f", description="tau_cl [s]"),
        "structure": W.ToggleButtons(options=["pid", "cascade"], value=structure, description="structure"),
        "deadband": W.IntSlider(value=0, min=0, max=3, description="dead band"),
    }
    fig, (ax, axu) = new_figure(2, 1, figsize=(8, 5), sharex=True)
    lines = {
        "setpoint": ax.step([], [], where="post", color="k", lw=1, label="setpoint")[0],
        "counts": ax.step([], [], where="post", color="C0", label="encoder [counts]")[0],
        "u": axu.step([], [], where="post", color="C3", label="u")[0],
    }
    band = [ax.axhline(0, color="0.6", lw=0.6, ls=":"), ax.axhline(0, color="0.6", lw=0.6, ls=":")]
    ax.set_ylabel("angle [counts = deg]")
    ax.legend(loc="lower right", fontsize=9)
    axu.set(xlabel="t [s]", ylabel="u [V]")
    for a in (ax, axu):
        a.grid(alpha=0.3)
    target = target_deg * cpr / 360.0 * 2 * math.pi / cpr       # [rad]

    def update(v):
        g = imc_position_tuning(K, tau, td, tau_cl=float(v["tau_cl"]), sample_time=sample_time,
                                structure=v["structure"])
        res = simulate_position(plant, g.controller(deadband=int(v["deadband"])), target, duration,
                                sample_time=sample_time)
        m = res.metrics(tail=1.0)
        lines["setpoint"].set_data(res.t, res.setpoint_counts)
        lines["counts"].set_data(res.t, res.counts)
        lines["u"].set_data(res.t, res.u)
        goal = float(res.setpoint_counts[-1])
        band[0].set_ydata([goal - 1, goal - 1])
        band[1].set_ydata([goal + 1, goal + 1])
        ax.set_title(res.controller, fontsize=9)
        _rescale(ax, axu)
        out = {"Kp": g.Kp}
        if g.structure == "pid":
            out.update({"Ti [s]": g.Ti, "Td [s]": g.Td})
        else:
            out.update({"speed Kc [V/(rad/s)]": g.speed_Kc, "speed Ti [s]": g.speed_Ti})
        out.update({"settling time (+/-1 count) [s]": m["settling_time"], "overshoot [counts]": m["overshoot_counts"],
                    "final error [counts]": m["final_error"], "max |u| [V]": float(np.max(np.abs(res.u)))})
        last["run"] = res
        return out

    last: dict = {}
    lf = LiveFigure(controls, update, fig)
    lf.lines = lines
    lf.last = last          # lf.last["run"]: the PositionResult on screen
    return lf


def plot_response(ax, res, *, label: str, color=None) -> None:
    """Counts of a :class:`labkit.control.position.PositionResult` as a staircase."""
    ax.step(res.t, res.counts, where="post", label=label, color=color)


# --- lesson 10 ---------------------------------------------------------------------------
def bode_axes(figsize=(8, 6)):
    """A figure with gain [dB] and phase [deg] axes over a log frequency axis [Hz]."""
    fig, (ag, ap) = new_figure(2, 1, figsize=figsize, sharex=True)
    ag.set_xscale("log")
    ag.set_ylabel("gain [dB]")
    ap.set(xlabel="f [Hz]", ylabel="phase [deg]")
    for a in (ag, ap):
        a.grid(alpha=0.3, which="both")
    return fig, ag, ap


def plot_bode(ag, ap, f, H, *, label: str, gain_ci=None, phase_ci=None, style: str = "-", color=None,
              near: float = 0.0):
    """Add one response to a Bode plot: points with 95 % intervals when ``gain_ci``/``phase_ci`` are given."""
    g, ph = fr.gain_db(H), fr.phase_deg(H, near=near)
    if gain_ci is not None:
        line = ag.errorbar(f, g, yerr=gain_ci, fmt="o", ms=4, capsize=2, label=label, color=color)
        ap.errorbar(f, ph, yerr=phase_ci, fmt="o", ms=4, capsize=2, color=line[0].get_color(), label=label)
    else:
        (line,) = ag.plot(f, g, style, label=label, color=color)
        ap.plot(f, ph, style, color=line.get_color(), label=label)
    bode_legend(ag)


def bode_legend(ag) -> None:
    """One legend below both axes of a Bode plot, naming each response once (its gain and its phase
    curve carry the same label), outside the data."""
    fig = ag.figure
    for old in list(fig.legends):
        old.remove()
    handles, labels = ag.get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncols=2, fontsize=9)


def points_arrays(points) -> dict:
    """The arrays of a list of :class:`labkit.fitting.lockin.FrequencyPoint`: ``f``, ``H``, ``gain_ci``, ``phase_ci``."""
    return {"f": np.array([p.frequency for p in points]), "H": np.array([p.H for p in points]),
            "gain_ci": np.array([p.gain_ci_db for p in points]), "phase_ci": np.array([p.phase_ci_deg for p in points])}


def margins_widget(f, H, K: float, tau: float, *, sample_time: float = 0.05, model_tf=None,
                   tau_cl: float | None = None) -> LiveFigure:
    """The loop gain of the lesson-04 PI (IMC, Eq. 7) times the measured plant ``H`` at ``f`` [Hz].

    Controls: ``tau_cl`` [s]. With ``model_tf`` (a continuous voltage-to-speed model) the model's loop
    is drawn too. Metrics: gain and phase margins from the measured points and from the model.
    """
    f = np.asarray(f, dtype=float)
    H = np.asarray(H, dtype=complex)
    P_model = fr.sampled_speed_model(model_tf, sample_time) if model_tf is not None else None
    fd = np.geomspace(f.min(), f.max(), 400)
    Hd = fr.response(P_model, fd) if P_model is not None else None
    controls = {"tau_cl": lesson_slider(tau if tau_cl is None else tau_cl, 0.02, 0.6, 0.001,
                                        readout_format=".3f", description="tau_cl [s]")}
    fig, ag, ap = bode_axes()
    lines = {
        "meas_g": ag.plot([], [], "o", color="C0", label="measured plant x PI")[0],
        "meas_p": ap.plot([], [], "o", color="C0", label="measured plant x PI")[0],
        "model_g": ag.plot([], [], "-", color="C1", label="model x PI")[0],
        "model_p": ap.plot([], [], "-", color="C1", label="model x PI")[0],
    }
    ag.axhline(0, color="k", lw=0.8)
    ap.axhline(-180, color="k", lw=0.8)
    bode_legend(ag)

    def update(v):
        g = imc_tuning(K, tau, tau_cl=float(v["tau_cl"]))
        L = fr.pi_response(g.Kc, g.Ti, sample_time, f) * H
        meas = fr.margins_from_response(f, L)
        lines["meas_g"].set_data(f, fr.gain_db(L))
        lines["meas_p"].set_data(f, fr.phase_deg(L, near=-90.0))
        out = {"Kc [V/(rad/s)]": g.Kc, "Ti [s]": g.Ti, "gain margin (measured)": meas.gain_margin,
               "phase margin (measured) [deg]": meas.phase_margin}
        if Hd is not None:
            Lm = fr.pi_response(g.Kc, g.Ti, sample_time, fd) * Hd
            mod = fr.model_margins(fr.pi_tf(g.Kc, g.Ti, sample_time) * P_model)
            lines["model_g"].set_data(fd, fr.gain_db(Lm))
            lines["model_p"].set_data(fd, fr.phase_deg(Lm, near=-90.0))
            out.update({"gain margin (model)": mod.gain_margin, "phase margin (model) [deg]": mod.phase_margin})
        ag.set_title(f"loop gain: PI Kc = {g.Kc:.3g} V/(rad/s), Ti = {g.Ti:.3g} s", fontsize=9)
        _rescale(ag, ap)
        return out

    lf = LiveFigure(controls, update, fig)
    lf.lines = lines
    return lf
