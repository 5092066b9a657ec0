"""Widgets of the modelling lesson (notebook 01): parameters -> step and steady-state curves."""

from __future__ import annotations

import numpy as np

from labkit.measurement.experiments import tau_63
from labkit.lessons.sliders import lesson_slider
from labkit.live import LiveFigure, new_figure
from labkit.motor.params import MotorParams, lab_motor
from labkit.motor.sim import simulate_arrays


def model_explorer(params: MotorParams | None = None, duration: float = 1.5) -> LiveFigure:
    """Sliders for Ra, Ks, J, B, Tc and the step voltage; the 0 -> U step response
    (speed and current) and the steady-state speed-vs-voltage curve update live.

    The dashed curves are the starting parameters, for comparison.

    Metrics: speed at the end of the run and the steady speed [rad/s], [rpm], 63.2 % time constant of the simulated
    step [s], the formula ``tau_m = J Ra / (Ks^2 + B Ra)`` [s] and the threshold
    voltage ``Tc Ra / Ks`` [V] below which the shaft does not turn.
    """
    p0 = params or lab_motor()
    # lesson_slider: the grid passes through the lesson's value, so the browser keeps it (J would
    # otherwise snap from 5.88e-3 to 5.75e-3 when drawn and the explorer open on another motor)
    controls = {
        "U": lesson_slider(12.0, 0.0, 12.0, 0.1, description="U [V]"),
        "Ra": lesson_slider(p0.Ra, 1.0, 15.0, 0.1, description="Ra [ohm]"),
        "Ks": lesson_slider(p0.Ks, 0.1, 1.0, 0.01, description="Ks [V s/rad]"),
        "J": lesson_slider(p0.J, -4.5, -1.5, 0.02, log=True, description="J [kg m²]", readout_format=".2e"),
        "B": lesson_slider(max(p0.B, 1e-5), -5, -2, 0.05, log=True, description="B [N m s]",
                           readout_format=".2e"),
        "Tc": lesson_slider(p0.Tc, 0.0, 0.2, 0.002, description="Tc [N m]", readout_format=".3f"),
    }
    for w in controls.values():
        w.style = {"description_width": "90px"}
        w.continuous_update = True
    fig, (ax_t, ax_s) = new_figure(1, 2, figsize=(10, 4))
    ref = simulate_arrays(p0, 12.0, duration=duration)
    i_ref_max = float(np.max(ref["i"]))
    volts = np.linspace(0.0, 12.0, 49)
    ax_t.plot(ref["t"], ref["omega"], "--", color="0.6", label="start values")
    ax_s.plot(volts, [p0.steady_speed(v) for v in volts], "--", color="0.6", label="start values")
    (line_w,) = ax_t.plot([], [], lw=2, label="speed ω")
    ax_i = ax_t.twinx()
    (line_i,) = ax_i.plot([], [], color="tab:red", lw=1, label="current i")
    (line_ss,) = ax_s.plot([], [], lw=2, label="steady speed")
    (point,) = ax_s.plot([], [], "o", color="tab:orange", label="this step's final speed")
    ax_t.set(xlabel="t [s]", ylabel="ω [rad/s]", title="Step response (paper Fig. 2a)")
    ax_i.set_ylabel("i [A]", color="tab:red")
    ax_s.set(xlabel="U [V]", ylabel="steady ω [rad/s]", title="Steady state (paper Fig. 2b)")
    # one legend for both axes, drawn on the current's (upper) axes so no curve crosses it; centre
    # right is free: the speed has risen to the top, the current has decayed to the bottom
    ax_i.legend(handles=[*ax_t.lines, line_i], loc="center right", framealpha=1.0)
    ax_s.legend(loc="upper left")

    def update(v: dict) -> dict:
        p = p0.replace(Ra=v["Ra"], Ks=v["Ks"], J=v["J"], B=v["B"], Tc=v["Tc"])
        out = simulate_arrays(p, v["U"], duration=duration)
        line_w.set_data(out["t"], out["omega"])
        line_i.set_data(out["t"], out["i"])
        ss = np.array([p.steady_speed(x) for x in volts])
        line_ss.set_data(volts, ss)
        point.set_data([v["U"]], [out["omega"][-1]])
        top = max(1.0, float(np.max(out["omega"])), float(np.max(ref["omega"])))
        ax_t.set_xlim(0, duration)
        ax_t.set_ylim(0, 1.1 * top)
        # the current axis never shrinks below the start values' 12 V current (like the speed axis):
        # a lower U then shows a lower current instead of the same curve on a rescaled axis
        ax_i.set_ylim(min(0.0, float(np.min(out["i"]))), 1.1 * max(0.1, float(np.max(out["i"])), i_ref_max))
        ax_s.set_xlim(0, 12.5)   # the step's final-speed point at 12 V stays whole (not cut by the axes edge)
        ax_s.set_ylim(0, 1.1 * max(1.0, float(ss.max()), float(np.max(ref["omega"]))))
        moving = out["omega"][-1] > 0
        return {
            "speed at end of run [rad/s]": float(out["omega"][-1]),
            "steady speed, Eqs. 1-5 [rad/s]": p.steady_speed(v["U"]),
            "steady speed [rpm]": p.steady_speed(v["U"]) * 60 / (2 * np.pi),
            "tau 63.2 % [s]": tau_63(out["t"], out["omega"]) if moving else float("nan"),
            "tau_m formula [s]": p.tau_mechanical,
            "threshold voltage [V]": p.Tc * p.Ra / p.Ks,
        }

    return LiveFigure(controls, update, fig)
