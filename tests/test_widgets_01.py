"""The modelling widget, driven from Python: set a slider, check the figure and metrics."""

import numpy as np
import pytest

from labkit import lab_motor
from labkit.lessons.model_widgets import model_explorer


@pytest.fixture
def explorer():
    return model_explorer(lab_motor())


def _speed_line(ex):
    ax = ex.fig.axes[0]
    return ax.lines[1]  # [0] is the dashed reference


def test_initial_metrics_match_the_model(explorer):
    p = lab_motor()
    assert explorer.metrics["steady speed, Eqs. 1-5 [rad/s]"] == p.steady_speed(12.0)
    assert explorer.metrics["speed at end of run [rad/s]"] == pytest.approx(p.steady_speed(12.0), rel=1e-3)
    assert explorer.metrics["tau 63.2 % [s]"] == pytest.approx(p.tau_mechanical, rel=0.02)


def test_inertia_slider_changes_speed_of_response_not_final_speed(explorer):
    before = np.array(_speed_line(explorer).get_ydata())
    final_before = explorer.metrics["speed at end of run [rad/s]"]
    explorer.controls["J"].value = explorer.controls["J"].value / 3
    after = np.array(_speed_line(explorer).get_ydata())
    assert explorer.updates == 2
    assert explorer.metrics["tau 63.2 % [s]"] == pytest.approx(lab_motor().tau_mechanical / 3, rel=0.05)
    assert explorer.metrics["speed at end of run [rad/s]"] == pytest.approx(final_before, rel=1e-3)
    assert after[50] > before[50] * 1.5  # much faster rise


def test_coulomb_slider_moves_the_threshold_and_can_stall_the_motor(explorer):
    explorer.controls["U"].value = 1.0
    assert explorer.metrics["speed at end of run [rad/s]"] > 0
    explorer.controls["Tc"].value = 0.1  # threshold 0.1 * 7.1 / 0.51 = 1.39 V > 1 V
    assert explorer.metrics["threshold voltage [V]"] == pytest.approx(0.1 * 7.1 / 0.51, rel=1e-3)
    assert explorer.metrics["speed at end of run [rad/s]"] == 0.0
    assert np.all(np.array(_speed_line(explorer).get_ydata()) == 0.0)


def test_steady_state_curve_follows_ks(explorer):
    ss_line = explorer.fig.axes[1].lines[1]
    explorer.controls["Ks"].value = 0.3
    p = lab_motor().replace(Ks=0.3)
    assert ss_line.get_ydata()[-1] == pytest.approx(p.steady_speed(12.0), rel=1e-9)
