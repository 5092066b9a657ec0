"""The effect explorer of lesson 07: tick a physical effect, the model is refitted and re-plotted.

Sized for a laptop screen (1366 x 768): the checkboxes stand in a column beside a
9 x 6 in figure (810 x 540 px as shown), so the boxes and the plots are seen together.
"""

from __future__ import annotations

import math

import ipywidgets as W
import numpy as np
from matplotlib.figure import Figure

from labkit.fitting.output_error import FitResult, fit_model
from labkit.fitting.simulator import Simulator
from labkit.measurement.data import as_data
from labkit.fitting.add_effect import fit_with_effect
from labkit.fitting.residuals import Comparison, autocorrelation
from labkit.live import LiveFigure
from labkit.motor.effects import CATALOGUE
from labkit.progress import Progress

#: figure size [in] of the explorer (shown at 90 dpi: 810 x 540 px).
FIGSIZE = (9.0, 6.0)


class _CountingSimulator(Simulator):
    """A :class:`~labkit.fitting.simulator.Simulator` that reports each simulation to ``on_run()``."""

    on_run = staticmethod(lambda: None)

    def run(self, model, before_sense=None):
        self.on_run()
        return super().run(model, before_sense=before_sense)


def effect_explorer(data, baseline: FitResult | None = None, *, effects=CATALOGUE, figsize=FIGSIZE,
                    progress=None) -> LiveFigure:
    """A checkbox per effect: ticking refits the model and updates overlay, residuals and RMSE bars.

    Parameters
    ----------
    data : path, DataFrame or :class:`labkit.measurement.data.Data`
        The measurement.
    baseline : FitResult, optional
        The fitted base model (default: fitted here, the explorer's first fit).
    effects : sequence of str
        The effects offered (default: the whole catalogue).
    figsize : (float, float)
        Figure size [in].
    progress : callable(done, total, label), optional
        Told about every simulation of a fit (``total`` unknown: ``None``), and
        ``(1, 1)`` when the fit is done. Default: a :class:`labkit.progress.Progress`,
        which shows a counter only if a fit takes more than about 2 s.

    Returns
    -------
    LiveFigure
        Ticked effects are added to the base model together and everything is
        refitted (base parameters and the effects'); fits are cached per set of
        effects, so unticking is instant. The bar chart keeps the RMSE of every
        model version tried so far. ``metrics``: ``model`` (name), ``rmse``
        [rad/s], ``fit_percent``, ``rmse_base`` [rad/s], ``rmse_change_%`` (against
        the base model). ``lf.fits`` is the cache, ``lf.history`` the RMSE per version.
    """
    data = as_data(data)
    status = W.Box()     # where the progress bar shows (a widget callback has no cell output of its own)
    report = Progress("fitting", display=lambda w: setattr(status, "children", (w,))) if progress is None \
        else progress
    sim = _CountingSimulator(data)
    state = {"runs": 0}

    def counted(label: str, fit):
        state["runs"] = 0
        status.children = ()     # the bar shows only while a fit runs (and only if it is slow)

        def tick():
            state["runs"] += 1
            report(state["runs"], None, f"{label}: simulations")

        sim.on_run = tick
        try:
            result = fit()
        finally:
            sim.on_run = _CountingSimulator.on_run
        report(1, 1, f"{label}: done")
        status.children = ()
        return result

    if baseline is None:
        baseline = counted("base model", lambda: fit_model(data, sim=sim))
    cache: dict[tuple, FitResult] = {(): baseline}
    history: dict[str, float] = {"base": baseline.rmse}

    def fitted(names: tuple) -> FitResult:
        if names not in cache:
            prev = fitted(names[:-1])
            label = "base" + "".join(f" + {n}" for n in names)
            cache[names] = counted(label, lambda: fit_with_effect(data, prev, names[-1], sim=sim))
        return cache[names]

    fig = Figure(figsize=figsize, layout="constrained")
    gs = fig.add_gridspec(3, 3)
    ax_over = fig.add_subplot(gs[0, :2])
    ax_bar = fig.add_subplot(gs[0, 2])
    ax_t, ax_w, ax_u = (fig.add_subplot(gs[1, j]) for j in range(3))
    ax_th, ax_a, ax_ac = (fig.add_subplot(gs[2, j]) for j in range(3))
    t, y = data.t, data.omega
    ax_over.plot(t, y, lw=0.6, color="0.55", label="measured")
    (l_model,) = ax_over.plot(t, baseline.prediction["omega"], lw=1.0, color="C0", label="model")
    (l_base,) = ax_over.plot(t, baseline.prediction["omega"], lw=0.8, ls=":", color="C3", label="base model")
    ax_over.set(xlabel="t [s]", ylabel="omega [rad/s]")

    def overlay_legend():
        # above the axes, not over the data: three entries in one row, as the panel's title
        ax_over.legend(loc="lower left", bbox_to_anchor=(0.0, 1.0), ncols=3, fontsize=9,
                       frameon=False, borderaxespad=0.2, handlelength=1.5, columnspacing=1.0)

    overlay_legend()
    comp = Comparison(t, data.u, y, baseline.prediction["omega"], data.theta)
    acc = comp.acceleration
    panels = {}
    for ax, x, label in ((ax_t, t, "t [s]"), (ax_w, y, "measured omega [rad/s]"), (ax_u, data.u, "u [V]"),
                         (ax_a, acc, "domega/dt [rad/s^2]")):
        (panels[label],) = ax.plot(x, baseline.residuals, ".", ms=1.2, alpha=0.5)
        ax.axhline(0, color="k", lw=0.5)
        ax.set(xlabel=label, ylabel="residual [rad/s]")
    if data.theta is not None:
        (l_th,) = ax_th.plot(np.mod(data.theta, 2 * math.pi), baseline.residuals, ".", ms=1.2, alpha=0.5)
        ax_th.set(xlabel="shaft angle mod 2 pi [rad]", ylabel="residual [rad/s]")
    else:
        l_th = None
        ax_th.text(0.5, 0.5, "no angle recorded", ha="center", transform=ax_th.transAxes)
    ax_th.axhline(0, color="k", lw=0.5)
    lags, r, bound = autocorrelation(baseline.residuals, 25)
    (l_ac,) = ax_ac.plot(lags, r, "o-", ms=3)
    ax_ac.axhspan(-bound, bound, color="C1", alpha=0.25, label="99 % band (white noise)")
    ax_ac.axhline(0, color="k", lw=0.5)
    # the band is named in the title, not in a legend (one lay over the autocorrelation)
    ax_ac.set(xlabel="lag [samples]", ylabel="autocorrelation", ylim=(-1.05, 1.05))
    ax_ac.set_title("shaded: 99 % band of white noise", fontsize=9)
    for ax in fig.axes:             # 9 pt at least: the figure is shown at 90 dpi
        ax.tick_params(labelsize=9)
        ax.xaxis.label.set_size(9)
        ax.yaxis.label.set_size(9)

    controls = {name: W.Checkbox(value=False, description=name, indent=False, layout=W.Layout(width="190px"))
                for name in effects}        # (ipywidgets' default 300 px would reach under the figure)

    def update(values: dict) -> dict:
        names = tuple(n for n in effects if values.get(n))
        fit = fitted(names)
        label = "base" + "".join(f" + {n}" for n in names)
        history[label] = fit.rmse
        e = fit.residuals
        l_model.set_ydata(fit.prediction["omega"])
        l_model.set_label(f"{label} (fit {fit.fit_percent:.1f} %)")
        overlay_legend()
        for line in panels.values():
            line.set_ydata(e)
        if l_th is not None:
            l_th.set_ydata(e)
        lim = 1.1 * max(float(np.max(np.abs(e))), 1e-6)
        for ax in (ax_t, ax_w, ax_u, ax_a, ax_th):
            ax.set_ylim(-lim, lim)
        _, rr, _ = autocorrelation(e, 25)
        l_ac.set_ydata(rr)
        _draw_bars(ax_bar, history, label)
        return {"model": label, "rmse": fit.rmse, "fit_percent": fit.fit_percent, "rmse_base": baseline.rmse,
                "rmse_change_%": 100.0 * (fit.rmse / baseline.rmse - 1.0)}

    lf = LiveFigure(controls, update, fig)
    # the boxes in a column beside the figure (not ten rows above it): both fit a laptop screen
    column = W.VBox([W.HTML("<b>add to the base model:</b>"), *controls.values(), status, lf.metrics_view],
                    layout=W.Layout(width="200px", min_width="200px"))
    lf.metrics_view.style.font_size = "11px"       # the numbers fit the narrow column
    lf.widget = W.HBox([column, lf.output])
    lf.fits = cache
    lf.history = history
    return lf


def _draw_bars(ax, history: dict, current: str) -> None:
    """Horizontal RMSE bars, one row per model version, each named on its own row (no overlap)."""
    ax.cla()
    labels = list(history)
    rows = np.arange(len(labels))
    values = [history[lb] for lb in labels]
    ax.barh(rows, values, color=["C0" if lb == current else "0.8" for lb in labels], height=0.7)
    for k, lb in enumerate(labels):
        name = lb if lb == "base" else " ".join("+" + n for n in lb.split(" + ")[1:])
        ax.text(0.02 * max(values), k, f"{name}  {history[lb]:.3g}", va="center", ha="left", fontsize=9)
    ax.set_yticks([])
    ax.set_ylim(len(labels) - 0.5, -0.5)          # oldest on top
    ax.set_xlim(0, 1.05 * max(values))
    ax.set(xlabel="RMSE [rad/s]")
    ax.set_title("RMSE per model version", fontsize=9)
    ax.tick_params(labelsize=9)
    ax.xaxis.label.set_size(9)
