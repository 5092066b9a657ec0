"""The effect explorer of lesson 07 (labkit.lessons.diagnose_widgets), driven from Python."""

import io

import numpy as np
import pytest

from labkit.discovery.mystery import make_mystery
from labkit.lessons.diagnose_widgets import effect_explorer
from labkit.progress import Progress


class Recorder:
    def __init__(self):
        self.calls = []

    def __call__(self, done, total=None, label=""):
        self.calls.append((done, total, label))


@pytest.fixture(scope="module")
def explorer():
    df, key = make_mystery("voltage_saturation", 36, n_samples=1500)
    progress = Recorder()
    return effect_explorer(df, progress=progress), key, progress


def test_first_fit_reports_progress_per_simulation_then_done(explorer):
    ex, _, progress = explorer
    first = [c for c in progress.calls if c[2].startswith("base model")]
    counts = [d for d, total, _ in first if total is None]
    assert len(counts) > 5 and counts == list(range(1, len(counts) + 1))   # one call per simulation
    assert first[-1] == (1, 1, "base model: done")


def test_ticking_the_right_effect_refits_and_updates_overlay_residuals_and_bars(explorer):
    ex, key, progress = explorer
    assert ex.metrics["model"] == "base" and ex.updates == 1
    line = ex.fig.axes[0].lines[1]
    before = np.array(line.get_ydata())
    ac_before = np.array(ex.fig.axes[-1].lines[0].get_ydata())
    ex.controls["voltage_saturation"].value = True
    assert ex.updates == 2
    assert ex.metrics["model"] == "base + voltage_saturation"
    assert progress.calls[-1] == (1, 1, "base + voltage_saturation: done")
    assert ex.metrics["rmse"] < 0.5 * ex.metrics["rmse_base"]
    assert ex.metrics["rmse_change_%"] < -50
    after = np.array(line.get_ydata())
    assert not np.allclose(before, after)
    # the residual panels show the new residuals, the bar chart has one bar per version
    fit = ex.fits[("voltage_saturation",)]
    np.testing.assert_allclose(ex.fig.axes[2].lines[0].get_ydata(), fit.residuals)
    assert not np.allclose(ex.fig.axes[-1].lines[0].get_ydata(), ac_before)
    bars = [p for p in ex.fig.axes[1].patches]
    assert len(bars) == 2 and bars[1].get_width() == pytest.approx(fit.rmse)
    # each version is named on its own row: no two labels share a row
    texts = ex.fig.axes[1].texts
    assert [t.get_text().split()[0] for t in texts] == ["base", "+voltage_saturation"]
    assert len({round(t.get_position()[1], 6) for t in texts}) == len(texts)
    assert fit.params["v_max"] == pytest.approx(key["params"]["v_max"], rel=0.05)


def test_ticking_a_wrong_effect_does_not_help_and_unticking_restores(explorer):
    ex, _, _ = explorer
    ex.controls["voltage_saturation"].value = False
    base_rmse = ex.metrics["rmse"]
    assert ex.metrics["model"] == "base"
    ex.controls["stiction"].value = True
    assert ex.metrics["rmse"] > 0.9 * base_rmse
    ex.controls["stiction"].value = False
    assert ex.metrics["rmse"] == base_rmse
    assert len(ex.fig.axes[1].patches) == 3   # base, +voltage_saturation, +stiction


def test_overlay_legend_is_above_the_data_and_boxes_stand_beside_the_figure(explorer):
    ex, _, _ = explorer
    ex.fig.canvas.draw()
    ax = ex.fig.axes[0]
    legend = ax.get_legend().get_window_extent()
    assert legend.y0 >= ax.get_window_extent().y1 - 1      # outside the data area, on top
    w, h = ex.fig.get_size_inches() * 90                   # shown at 90 dpi
    assert h <= 560 and w + 200 <= 1100                    # with the column: fits 1366 x 768
    column, output = ex.widget.children
    assert output is ex.output and all(cb in column.children for cb in ex.controls.values())


def test_default_progress_is_quiet_on_a_quick_terminal_fit():
    df, _ = make_mystery("delay", 37, n_samples=600)
    err = io.StringIO()
    ex = effect_explorer(df, progress=Progress("fitting", stream=err, notebook=False, clock=lambda: 0.0))
    assert ex.metrics["model"] == "base" and err.getvalue() == ""
