"""Every lesson in a real JupyterLab in headless Chromium, as a student meets it.

For each notebook: open it, Run All with the exercises still ``...``, wait until every code
cell has run and the kernel is idle, then:

* **no error text** in any output (``tests/lesson_outputs.py``: an exception, a line on
  stderr the lesson does not expect, ``error:``, a traceback, "Error displaying widget", a
  ``labkit([...])`` command that failed, a printed line that the page breaks inside words);
* **no spoiler**: no result an exercise asks for is shown before its answer (:data:`SPOILERS`,
  each computed in the kernel and looked for in the page's text in the usual number formats);
  the cells that would show one say what to answer first;
* then the **answers are typed in** (each ``NAME = ...`` cell edited in the page, the solutions
  of ``tests/test_grading.py``), those cells and every cell that waited are run again: every
  check says ✓, nothing waits any more, the results now show, still no error text;
* **widgets**: each one's kernel-side value right after drawing is the lesson's value (a
  slider's JavaScript snapping it to its grid shows here and only here); then it is changed
  through the page (keys, a drag, clicks) and the kernel's value must equal what the page shows,
  and the figure and the numbers must change;
* **saved lessons reopen with their widgets**: the lesson is saved, then opened in a freshly
  loaded page (a reload: no widget model left in the browser), where its widgets must show;
* every figure the lesson made is checked (``tests/figure_lint.py``: fonts of 9 pt at least,
  nothing cut off, curves named, no legend on the data).

The notebooks run on a temporary copy (see conftest.py); the committed ones stay clean.
"""

from __future__ import annotations

import json
import re
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.browser

ROOT = Path(__file__).resolve().parents[2]
NOTEBOOKS = sorted(p.name for p in (ROOT / "notebooks").glob("[0-9][0-9]-*.ipynb"))
sys.path.insert(0, str(ROOT / "tests"))

from figure_lint import KERNEL_CHECK  # noqa: E402
from lesson_outputs import problems as output_problems  # noqa: E402
from test_grading import SOLUTIONS, STUDENT_WORK  # noqa: E402

#: What a student types for each ``NAME = ...`` of the lessons the grader does not grade.
UNGRADED = {
    "00-getting-started": {"counts_per_period": "10 * 0.05 / (2 * np.pi) * 360"},
    "01-modelling": {
        "omega_ss_12V": "(motor.Ks * 12 - motor.Ra * motor.Tc) / (motor.Ks**2 + motor.B * motor.Ra)",
        "tau_from_plot": "hand_crossing(step.t.to_numpy(), step.omega.to_numpy(), 0.632 * step.omega.iloc[-1])",
        "v_threshold": "motor.Tc * motor.Ra / motor.Ks",
    },
}
#: The answers typed into the page: the graded lessons' solutions, but lesson 06 keeps its kit, the
#: simulated Arduino (the grader's run switches PORT to the in-process simulator), and its gains are
#: read off labkit's printed K and tau: on the real-time board, a machine busy enough to delay the
#: 10 V command into its sample period moves a hand reading of the step by that period.
ANSWERS = {**UNGRADED, **{name: {k: v for k, v in sol.items() if k != "PORT"} for name, sol in SOLUTIONS.items()}}
ANSWERS["06-hardware-run"].update({"Kc": "1 / model.K", "Ti": "model.tau"})

#: Results the exercises ask for (kernel expressions, evaluated after Run All): none may be shown,
#: in any usual number format, before the student's answer.
SPOILERS = {
    "00-getting-started": ["10 * 0.05 / (2 * 3.141592653589793) * 360"],
    "01-modelling": ["float(step.omega.iloc[-1])", "tau_63(step.t, step.omega)", "motor.tau_mechanical",
                     "motor.Tc * motor.Ra / motor.Ks"],
    "02-inertia": ["disc(m=0.14, r=0.15)", "plate(0.15, 0.10, 0.05)",
                   "parallel_axis(plate(0.15, 0.10, 0.05), m=0.15, r_p=0.11)",
                   "estimate_inertia(tau, EMG30.Ra, EMG30.Ks, EMG30.B)",
                   "estimate_inertia(tau, EMG30.Ra, EMG30.Ks, EMG30.B) - load.J"],
    "03-step-test": ["levels.dy / levels.du", "levels.dy / levels.du * 12 / 22.6",
                     "step_632(step.t, step.u, step.omega).tau", "2 * np.pi / (360 * 0.05)", "ss_fit.u_threshold"],
    "04-imc-tuning": ["ref.Kc", "metrics['time_constant']"],
    "05-windup": ["g.Kc * 15", "100 * (1 - table.loc['conditional', 'overshoot'] / table.loc['none', 'overshoot'])"],
    "06-hardware-run": ["2 * np.pi / (360 * 0.05)", "gains.Kc", "float(run.u[run.t >= run.t.iloc[-1] - 1.0].mean())"],
    "07-model-vs-measurement": ["fit_percent(y, y_model)"],
    # Exercise 1's gains (the widget shows them), 2's settling and overshoot, 3's following error (and
    # v_max/Kp, close to it), 4's e_max, 5's cycle, 6's settling on the kit
    "09-position-control": ["ref.Kp", "ref.Ti", "ref.Td", "m_cas['settling_time']", "m_pid['overshoot_counts']",
                            "m_trap['max_following_error']", "v_over_kp", "bound", "measured.amplitude_counts",
                            "measured.period", "m_kit['settling_time']"],
    # Exercise 1's static gain, 2's delay (printed in ms), 3's gain change, 4's phase margin (also in the widget)
    "10-frequency-response": ["abs(meas['H'][0])", "fitted_delay", "fitted_delay * 1e3", "measured_change",
                              "m_meas.phase_margin"],
}
#: Text that gives an answer away as words (lesson 07's verdict is a name).
SPOILER_TEXT = {"07-model-vs-measurement": [r"verdict: \S+  chain: ", r"labkit diagnose (agree:|says ')"]}
#: Every time, number or name a lesson's text quotes from its data, checked against that data in the
#: lesson's own kernel after the answered run: (a quote of the notebook's text, code whose asserts
#: must hold there). Quoted constants of the kit (12 V, 360 counts, 50 ms) are the lessons' inputs.
CLAIMS = {
    "00-getting-started": [
        (r"one count more or less is $2\pi/(360 \cdot 0.05) \approx 0.35$ rad/s",
         "assert round(2 * 3.141592653589793 / (360 * 0.05), 2) == 0.35"),
    ],
    "01-modelling": [
        (r"about $L_a/R_a \approx 0.5$ ms", "assert round(motor.La / motor.Ra * 1e3, 1) == 0.5"),
        ("Apply 12 V to the motor at rest", "assert step.u.iloc[-1] == 12.0 and step.omega.iloc[0] == 0.0"),
    ],
    "02-inertia": [
        ("a 12-inch LP ($r_d$ = 0.15 m, $m_d$ = 0.14 kg) and two plates of 0.15 kg, 0.10 m × 0.05 m, whose "
         "centres sit 0.11 m from the axis",
         "d = paper_load().to_dict()\nparts = d['parts']\n"
         "assert [(p['m'], p.get('r'), p.get('a'), p.get('b'), p.get('r_p', 0.0)) for p in parts] == "
         "[(0.14, 0.15, None, None, 0.0), (0.15, None, 0.10, 0.05, 0.11), (0.15, None, 0.10, 0.05, 0.11)], parts"),
        ("the motor's own share is small (a few percent of $J$)", "assert 0.01 < J_m / J_est < 0.10, J_m / J_est"),
    ],
    "03-step-test": [
        ("step to 10 V at $t$ = 1 s, record 3 s",
         "assert (levels.u0, levels.u1) == (2.0, 10.0) and abs(levels.t_step - 1.0) <= 0.05\n"
         "assert abs(step.t.iloc[-1] - 3.0) <= 0.05"),
        ("the EMG30's no-load speed at 12 V, 216 rpm, datasheet", "assert round(PV_SPAN[1], 1) == 22.6\n"
         "assert abs(PV_SPAN[1] - 216 * 2 * np.pi / 60) < 1e-9"),
        (r"although $\tau$ is only about 150 ms", "assert abs(p.tau_mechanical - 0.150) < 0.015"),
        ("At 10 ms one count is 1.75 rad/s — 10 % of the final speed — and at 2 V (2.8 rad/s) the settled "
         "reading flips between 1 and 2 counts",
         "q = 2 * np.pi / (360 * 0.01)\nassert round(q, 2) == 1.75 and round(q / levels.y1, 2) in (0.09, 0.10, 0.11)\n"
         "assert round(levels.y0, 1) == 2.8, levels.y0\n"
         "import labkit.measurement.experiments as _e\n"
         "_d = _e.step_test(p, 2.0, 10.0, at=1.0, duration=3.0, sample_time=0.01)\n"
         "assert sorted(set(np.round(_d.omega[(_d.t > 0.5) & (_d.t <= 1.0)] / q).astype(int))) == [1, 2]"),
    ],
    "04-imc-tuning": [
        ("Setpoint: 5 rad/s, then 15 rad/s at $t$ = 1 s",
         "assert res.setpoint[0] == 5 and res.setpoint[-1] == 15\n"
         "assert float(res.t[np.argmax(res.setpoint == 15)]) == 1.0"),
        (r"$2 \cdot 0.05 / 2\pi \cdot 360 \approx 5.7$ counts per period, so the measurement can only be 5 or 6 "
         "counts: 1.75 or 2.09 rad/s",
         "assert round(2 * 0.05 / (2 * np.pi) * 360, 1) == 5.7\n"
         "assert [round(k * 2 * np.pi / (360 * 0.05), 2) for k in (5, 6)] == [1.75, 2.09]\n"
         "assert set(np.round(low.y[low.t > 1.0] / (2 * np.pi / (360 * 0.05))).astype(int)) <= {5, 6}"),
        (r"At $t$ = 2 s a brake torque of 0.1 N·m",
         "_before = dist.omega_fine[(dist.t_fine > 1.0) & (dist.t_fine < 2.0)]\n"
         "_after = dist.omega_fine[(dist.t_fine > 2.0) & (dist.t_fine < 2.5)]\n"
         "assert abs(_before - 10).max() < 0.5 and 10 - _after.min() > 1.0, (_before.min(), _after.min())"),
        (r"raises the voltage by about $0.1\,R_a/K_s \approx 1.4$ V",
         "assert round(0.1 * kit.Ra / kit.Ks, 1) == 1.4\n"
         "assert abs(dist.u[dist.t > 3.5].mean() - dist.u[dist.t < 2].mean() - 0.1 * kit.Ra / kit.Ks) < 0.1"),
    ],
    "05-windup": [
        ("the setpoint steps from 0 to 15 rad/s at $t$ = 0.5 s", "assert tuple(sc['points']) == ((0.0, 0.0), (0.5, 15.0))"),
        ("far above the ~8.4 V the motor needs at 15 rad/s",
         "assert round(float(runs['conditional'].u[-5:].mean()), 1) == 8.4, runs['conditional'].u[-5:]"),
        ("overshoots by about 10 % even then — the controller acts only every 50 ms and sees a speed half a "
         "period old. Windup roughly doubles that.",
         "import labkit.control.closedloop as _c\n"
         "_small = _c.simulate_closed_loop(sc['model'], g.pid(anti_windup='none'), _c.steps((0.0, 0.0), (0.5, 5.0)), "
         "sc['duration']).metrics()['overshoot']\n"
         "assert 7 <= _small <= 13, _small\n"
         "assert 1.5 <= table.loc['none', 'overshoot'] / _small <= 2.5, table.loc['none', 'overshoot'] / _small"),
    ],
    "06-hardware-run": [
        ("(tau ~ 157 ms)", "assert round(kit.tau_mechanical * 1e3) == 157"),
        ("then 10 V at $t$ = 1 s, 3 s in all",
         "from labkit.fitting.fopdt import find_step\n_w = find_step(step.t, step.u, step.omega)\n"
         "assert abs(_w.t_step - 1.0) <= 0.05 and abs(step.t.iloc[-1] - 2.95) <= 0.05, (_w.t_step, step.t.iloc[-1])"),
        ("asks for 10 rad/s at $t$ = 0.5 s", "assert abs(t_sp - 0.5) <= 0.05 + 1e-9, t_sp"),
        ("the two agree to about one encoder count", "assert rmse <= 2 * np.pi / (360 * 0.05), rmse"),
        ("the firmware's PWM has 0.03 V steps",
         "import re, pathlib\n_ino = (pathlib.Path(labkit.__file__).parents[1] / 'firmware/labkit_motor/labkit_motor.ino').read_text()\n"
         "assert round(12.0 / int(re.search(r'#define PWM_TOP (\\d+)', _ino).group(1)), 2) == 0.03"),
        ("Here the same PI runs on the host for 2 s", "assert timing['ticks'] == 40, timing"),
        (r"For a loop with $\tau$ ≈ 150 ms at $T_s$ = 50 ms", "assert abs(kit.tau_mechanical - 0.150) <= 0.01"),
    ],
    "07-model-vs-measurement": [
        (r"With $L_a/R_a \approx 0.5$ ms far below the sample time",
         "import labkit.motor.params as _p\nassert round(_p.EMG30.La / _p.EMG30.Ra * 1e3, 1) == 0.5\n"
         "assert df.attrs['sample_time'] * 1e3 > 10 * 0.5"),
        (r"$K_s$ is held near its datasheet value (±10 %)", "assert '+/-10 % prior' in ' '.join(base.notes)"),
        (r"the electrical damping $K_s^2/R_a \approx 0.037$ N m s/rad dwarfs it",
         "import labkit.motor.params as _p\nassert round(_p.EMG30.Ks ** 2 / _p.EMG30.Ra, 3) == 0.037\n"
         "assert base.params['B'] < 0.1 * _p.EMG30.Ks ** 2 / _p.EMG30.Ra"),
    ],
    "09-position-control": [
        (r"$$K_p = \frac{1}{K(\tau_{cl} + \theta)} \;[\text{V/rad}],\qquad T_d = \tau,\qquad \theta = t_d + T_s/2$$",
         "assert abs(ref.theta - (model.td + Ts / 2)) < 1e-12 and abs(ref.Td - model.tau) < 1e-12\n"
         "assert abs(ref.Kp * model.K * (tau_cl + ref.theta) - 1) < 1e-9"),
        (r"$T_i = 4(\tau_{cl} + \theta)$", "assert abs(ref.Ti - 4 * (tau_cl + ref.theta)) < 1e-9"),
        (r"Ask for $\tau_{cl}$ = 0.2 s at $T_s$ = 50 ms", "assert tau_cl == 0.2 and Ts == 0.05"),
        ("A 90° step (90 counts)", "assert all(r.setpoint_counts[-1] == 90 for r in runs.values())"),
        ("The PID's integral winds up while the error is large, so the PID overshoots; the cascade has no "
         "integral on the angle", "assert m_pid['overshoot_counts'] >= 2 and m_cas['overshoot_counts'] < m_pid['overshoot_counts']"),
        (r"Try a fast $\tau_{cl}$ = 0.05 s and a slow 0.5 s",
         "_w = __labkit_widget('tau_cl [s]')\nassert _w.min <= 0.05 and _w.max >= 0.5, (_w.min, _w.max)"),
        (r"A P position loop needs an error to make speed: about $v/K_p$",
         "assert abs(m_trap['max_following_error'] / v_over_kp - 1) < 0.15, (m_trap, v_over_kp)"),
        ("so a moving setpoint needs less error",
         "assert profile_runs['trapezoid', 0.5].metrics()['max_following_error'] < m_trap['max_following_error']"),
        (r"The paper's EMG30 has $T_c$ = 0.040 N·m, $R_a$ = 7.10 Ω, $K_s$ = 0.510 V·s/rad",
         "assert (round(kit.Tc, 3), round(kit.Ra, 2), round(kit.Ks, 3)) == (0.040, 7.10, 0.510)"),
        ("With the paper's friction (the breakaway torque equal to the Coulomb torque) the integral creeps the "
         "shaft to within a count of the target",
         "assert abs(pi_run.metrics()['final_error']) <= 1 < p_run.metrics()['final_error'] <= bound, (pi_run.counts[-1], bound)"),
        ("That is **hunting**", "assert hunt_cycle.cycling"),
        ("The loop settles — on the motor. The gap is outside the loop: the load sits up to half of it (1°) "
         "from the motor",
         "assert not motor_side.limit_cycle(tail=15).cycling and motor_side.counts[-1] == 90\n"
         "assert abs(motor_side.load[-1] - motor_side.theta[-1]) <= math.radians(1.0) + 1e-9"),
        ("2° of backlash and a load-side encoder), 30 s", "assert abs(cyc.t.iloc[-1] - 30.0) <= Ts + 1e-9, cyc.t.iloc[-1]"),
        ("**Why it cycles.**", "assert measured.cycling and measured.amplitude_counts >= 1"),
        ("friction holds it within the band",
         "assert not after.cycling and abs(90 - fixed.counts.iloc[-1]) <= 1, fixed.counts.iloc[-1]"),
        ("1 count = 360°/360 = **1°**", "assert CPR == 360"),
    ],
    "10-frequency-response": [
        ("Around 6 V (the shaft turns one way all the time, so Coulomb friction is a constant torque: the plant "
         "is linear here), ±3 V, at 14 frequencies from 0.1 Hz to 9 Hz",
         "assert len(points) == 14 and meas['f'][0] == 0.1 and abs(meas['f'][-1] - 9.0) < 1e-9\n"
         "assert abs(sweep.u.max() - 9.0) < 0.05 and abs(sweep.u.min() - 3.0) < 0.05, (sweep.u.min(), sweep.u.max())\n"
         "assert (sweep.omega[sweep.t > 1.0] > 0).all()"),
        ("Each segment lasts 3 periods and at least 3 s, after 0.6 s for the transient",
         "for _f, _seg in sweep.groupby('f'):\n"
         "    _d = _seg.t.iloc[-1] - _seg.t.iloc[0] + Ts\n"
         "    assert abs(_d - 0.6 - max(3 / _f, 3.0)) <= 1.01 / _f + Ts, (_f, _d)"),
        ("The sweep stops at 0.9 of that limit", "assert abs(meas['f'][-1] - 0.9 * 0.5 / Ts) < 1e-9"),
        (r"The kit's phase therefore falls by about $360\,f\,T_s$ degrees more than the continuous model's",
         "assert abs(fitted_delay - Ts) < 0.15 * Ts, fitted_delay"),
        ("here 0.2 → 6 Hz in 60 s", "assert abs(chirp['t'].iloc[-1] - chirp['t'].iloc[0] - 60.0) <= 0.1"),
        ("With ±3.5 V around 4 V the command dips to 0.5 V, into the deadzone, for part of every period",
         "_d = load_measurement(dz_files[1])\nassert abs(_d.u.min() - 0.5) < 0.05 and abs(_d.u.max() - 7.5) < 0.05"),
        ("dB (one Bode plot)", "assert np.max(np.abs(lin)) < 0.2, lin"),
        ("dB more than predicted", "assert predicted - dz[0] > 0.1, (predicted, dz)"),
        ("the shaft stops while the driver gives 0 V",
         "assert stopped['kit with a deadzone', 3.5] > 0.05 and stopped['kit with a deadzone', 1.0] < stopped['kit with a deadzone', 3.5]"),
        ("At higher frequencies the inertia carries the shaft through the deadband",
         "assert abs(dz[-1] - predicted) < abs(dz[0] - predicted), (dz, predicted)"),
        (r"A fast loop has less phase margin; the gain margin shrinks with $K_c$",
         "_m = [fr.margins_from_response(meas['f'], fr.pi_response(_g.Kc, _g.Ti, Ts, meas['f']) * meas['H'])\n"
         "      for _g in (imc_tuning(step_model.K, step_model.tau, tau_cl=t) for t in (0.05, 0.3))]\n"
         "assert _m[0].phase_margin < _m[1].phase_margin and _m[0].gain_margin < _m[1].gain_margin, _m"),
    ],
}
#: An output that says the cell waits for an answer (labkit.lessons.checks.answered, check_close, reveal).
WAITS = re.compile(r"⏳|no answer yet|first\.|no value yet", re.IGNORECASE)

#: defined in each kernel: the newest live widget with this description (they are not all named).
FIND_WIDGET = """
def __labkit_widget(description):
    from ipywidgets.widgets import widget as _w
    found = [w for w in list(_w._instances.values()) if getattr(w, "description", None) == description]
    assert found, f"no widget described {description!r}"
    return found[-1]
"""


# --------------------------------------------------------------------------- the page
class Lesson:
    """One notebook open in the page, with its kernel."""

    def __init__(self, page, course, name: str) -> None:
        self.page, self.lab, self.name = page, course.lab, name
        self.path = course.path(name)           # in the served folder
        self.kernel = None

    def open(self) -> None:
        # the app's own command (as a double click in the file browser): no page reload per lesson
        self.page.evaluate("path => window.jupyterapp.commands.execute('docmanager:open', {path})", self.path)
        self.page.locator(".jp-NotebookPanel .jp-Cell").first.wait_for()
        self.wait_idle(timeout=90)

    def wait_idle(self, timeout: float = 120) -> None:
        self.page.get_by_text(re.compile(r"\| Idle$")).first.wait_for(timeout=timeout * 1000)

    def run_all(self, timeout: float = 180) -> float:
        t0 = time.monotonic()
        self.page.get_by_role("menuitem", name="Run", exact=True).click()
        self.page.locator(".lm-Menu-itemLabel", has_text=re.compile(r"^Run All Cells$")).click()
        # Run All marks every cell [*] at once; done when none is left and the last cell is numbered,
        # or, as Run All stops at an error, when an error output is there (problems() tells)
        self.page.wait_for_function(
            """() => { const p = [...document.querySelectorAll('.jp-NotebookPanel .jp-CodeCell .jp-InputPrompt')]
                         .map(e => e.textContent.trim());
                       if (!p.length || p.some(t => t.includes('*'))) return false;
                       return /^\\[\\d+\\]/.test(p[p.length - 1]) || !!document.querySelector(
                         '.jp-NotebookPanel .jp-OutputArea-output[data-mime-type="application/vnd.jupyter.stderr"]'); }""",
            timeout=timeout * 1000, polling=250)
        self.wait_idle()
        self.kernel = self.lab.kernel_for(self.path)
        self.kernel.run(FIND_WIDGET)
        return time.monotonic() - t0

    def unrun(self) -> int:
        """Code cells without an execution count (not run)."""
        return self.page.locator(".jp-NotebookPanel .jp-CodeCell .jp-InputPrompt", has_text=re.compile(r"^\[ \]")).count()

    def outputs(self) -> list[tuple[str, str]]:
        """Every output as the page shows it: (kind, text), kind "stderr" for what the page shows as
        an error (a stderr stream, an exception), "stdout" for printed text, else what it shows."""
        shown = self.page.evaluate("""() => [...document.querySelectorAll(
            '.jp-NotebookPanel .jp-OutputArea-output')].map(e => [e.dataset.mimeType || '', e.innerText])""")
        kinds = {"application/vnd.jupyter.stderr": "stderr", "application/vnd.jupyter.stdout": "stdout"}
        return [(kinds.get(mime, mime or "text"), text) for mime, text in shown]

    def problems(self) -> list[str]:
        """Error text anywhere in the page's outputs (tests/lesson_outputs.py), widgets that failed to display."""
        found = output_problems(self.name, self.outputs())
        if "Error displaying widget" in self.page.locator(".jp-NotebookPanel").inner_text():
            found.append("Error displaying widget")
        return found

    def shown_text(self) -> str:
        return "\n".join(text for _, text in self.outputs())

    def code_cells(self) -> list[dict]:
        """Each code cell: its index among all cells, its source and its output text."""
        return self.page.evaluate("""() => window.jupyterapp.shell.currentWidget.content.widgets
            .map((c, i) => ({i, type: c.model.type, source: c.model.sharedModel.getSource(),
                             out: c.model.type === 'code' ? c.outputArea.node.innerText : ''}))
            .filter(c => c.type === 'code')""")

    def type_answers(self, answers: dict) -> list[int]:
        """Replace each ``NAME = ...`` in the page by the student's answer; the edited cells' indices."""
        edited = []
        for cell in self.code_cells():
            src = cell["source"]
            for name, expr in answers.items():
                src = re.sub(rf"^(\s*){re.escape(name)}\s*=\s*\.\.\.(?=\s|$)", rf"\g<1>{name} = {expr}", src, flags=re.M)
            if src != cell["source"]:
                self.page.evaluate("([i, src]) => window.jupyterapp.shell.currentWidget.content.widgets[i]"
                                   ".model.sharedModel.setSource(src)", [cell["i"], src])
                edited.append(cell["i"])
        left = [c["source"] for c in self.code_cells() if re.search(r"^\s*\w+\s*=\s*\.\.\.(?=\s|$)", c["source"], re.M)]
        assert not left, f"{self.name}: exercises without an answer in ANSWERS: {left!r}"
        return edited

    def run_cells(self, indices: list[int], timeout: float = 300) -> None:
        """Run these cells in order, each to its end (Run Selected Cell, as Shift+Enter without moving on),
        and wait until the page shows what they output: each has a new execution count, and as many
        outputs in the page as in its model, each printed one with its text (the run command and the
        kernel's idle come before the page renders a fast cell's output: read at once, the page shows
        the cell empty, and an empty cell neither waits nor says ✗)."""
        before = self.page.evaluate("""(idx) => idx.map(i => window.jupyterapp.shell.currentWidget.content
                                                      .widgets[i].model.executionCount)""", sorted(indices))
        self.page.evaluate("""async (idx) => { const nb = window.jupyterapp.shell.currentWidget.content;
                                for (const i of idx) { nb.activeCellIndex = i; nb.deselectAll();
                                                       await window.jupyterapp.commands.execute('notebook:run-cell'); } }""",
                           sorted(indices))
        self.wait_idle(timeout)
        self.page.wait_for_function(
            """([idx, before]) => idx.every((i, k) => {
                 const c = window.jupyterapp.shell.currentWidget.content.widgets[i], m = c.model;
                 if (m.executionCount === null || m.executionCount === before[k]) return false;
                 const shown = c.outputArea.node.querySelectorAll(':scope > .jp-OutputArea-child > .jp-OutputArea-output');
                 if (shown.length !== m.outputs.length) return false;
                 for (let j = 0; j < m.outputs.length; j++) {
                   const o = m.outputs.get(j).toJSON(), text = [].concat(o.text || []).join('');
                   if (text.trim() && !shown[j].innerText.trim()) return false;
                 }
                 return true; })""", arg=[sorted(indices), before], timeout=timeout * 1000, polling=250)

    def spoilers(self, values: list[float]) -> list[str]:
        """The forms of ``values`` (3 or more significant digits) that the page's outputs show."""
        text = self.shown_text()
        return [form for v in values for form in number_forms(v)
                if re.search(rf"(?<![\d.]){re.escape(form)}(?!\d)", text)]

    def figure_problems(self) -> list[str]:
        self.kernel.run(f"import sys; sys.path.insert(0, {str(ROOT / 'tests')!r})\n" + KERNEL_CHECK)
        return self.kernel.eval("__labkit_figure_problems")

    def close(self) -> None:
        """Save the lesson (it is the temporary copy) with its widgets' state, then shut its kernel
        down and close the tab (in this order: a kernel that is gone takes its widget models along)."""
        if self.kernel is not None:
            self.kernel.close()
        self.page.evaluate("async () => { await window.jupyterapp.commands.execute('docmanager:save'); }")
        for s in self.lab.api("sessions"):
            if s["path"] == self.path:
                self.lab.delete(f"sessions/{s['id']}")
        self.page.evaluate("""async () => { const w = window.jupyterapp.shell.currentWidget;
                                            if (w && w.context) { w.context.model.dirty = false; }
                                            await window.jupyterapp.commands.execute('application:close-all'); }""")
        self.page.locator(".jp-NotebookPanel").first.wait_for(state="detached")

    # -- widgets -------------------------------------------------------------------------
    def slider(self, description: str, within=None):
        return (within or self.page.locator(".jp-NotebookPanel")).locator(
            ".widget-slider", has=self.page.locator(f"label.widget-label:text-is('{description}')"))

    def cell_of(self, inner_selector: str, **kw):
        """The code cell whose output holds an element matching ``inner_selector``."""
        return self.page.locator(".jp-NotebookPanel .jp-CodeCell",
                                 has=self.page.locator(inner_selector, **kw)).last

    def slider_cell(self, description: str):
        return self.cell_of(".widget-slider", has=self.page.locator(f"label.widget-label:text-is('{description}')"))

    def kernel_value(self, description: str):
        return self.kernel.eval(f"__labkit_widget({description!r}).value")

    def figure_and_numbers(self, cell) -> tuple[str, str]:
        """The shown figure (its PNG data) and the widget's numbers (the metrics table)."""
        img = cell.locator(".jp-OutputArea-output img").last
        table = cell.locator("table").last
        return img.get_attribute("src"), (table.inner_text() if table.count() else "")

    def settle(self, check, timeout: float = 30.0):
        """Wait until ``check()`` is true (the kernel re-simulated and the page redrew)."""
        deadline = time.monotonic() + timeout
        while True:
            self.wait_idle()
            ok = check()
            if ok or time.monotonic() > deadline:
                return ok
            self.page.wait_for_timeout(200)


def number_forms(v: float) -> set[str]:
    """How a lesson may print ``v``: fixed and general formats with 3 or more significant digits."""
    forms = set()
    for spec in (".3g", ".4g", ".1f", ".2f", ".3f", ".4f", ".2e", ".3e"):
        text = format(v, spec)
        digits = text.split("e")[0].lstrip("-").replace(".", "").lstrip("0")
        if len(digits) >= 3 and "inf" not in text and "nan" not in text:
            forms.add(text)
    return forms


def slider_readout(lesson: Lesson, description: str) -> float:
    return float(lesson.slider(description).locator(".widget-readout").inner_text().strip())


def kernel_shown(lesson: Lesson, description: str) -> float:
    """The kernel's value formatted as the slider's readout (what the page must show)."""
    fmt = lesson.kernel.eval(f"getattr(__labkit_widget({description!r}), 'readout_format', '')")
    value = lesson.kernel_value(description)
    return float(format(value, fmt)) if isinstance(value, float) else float(value)


def change_slider(lesson: Lesson, description: str, keys: list[str] = (), drag_px: float = 0.0) -> None:
    """Move a slider through the page: keyboard presses on its handle, or a mouse drag of it."""
    handle = lesson.slider(description).locator(".noUi-handle")
    handle.scroll_into_view_if_needed()
    if drag_px:
        box = handle.bounding_box()
        x, y = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
        lesson.page.mouse.move(x, y)
        lesson.page.mouse.down()
        lesson.page.mouse.move(x + drag_px, y, steps=5)
        lesson.page.mouse.up()
    for key in keys:
        handle.focus()
        handle.press(key)


def assert_slider_follows(lesson: Lesson, description: str, **move) -> None:
    """Move the slider in the page; the kernel value must equal the readout and the figure must change."""
    cell = lesson.slider_cell(description)
    before_fig, before_num = lesson.figure_and_numbers(cell)
    before = lesson.kernel_value(description)
    change_slider(lesson, description, **move)
    ok = lesson.settle(lambda: lesson.kernel_value(description) != before
                       and kernel_shown(lesson, description) == slider_readout(lesson, description)
                       and lesson.figure_and_numbers(cell)[0] != before_fig)
    after_fig, after_num = lesson.figure_and_numbers(cell)
    assert lesson.kernel_value(description) != before, f"{description}: the kernel value did not change"
    assert kernel_shown(lesson, description) == slider_readout(lesson, description), \
        f"{description}: kernel {lesson.kernel_value(description)!r}, page {slider_readout(lesson, description)!r}"
    assert after_fig != before_fig, f"{description}: the figure did not change"
    assert after_num != before_num or not before_num, f"{description}: the numbers did not change"
    assert ok


def assert_starts_at(lesson: Lesson, expected: dict) -> None:
    """Each widget's kernel value, after the page drew it, is the lesson's value, and the page shows it."""
    for description, expr in expected.items():
        want = lesson.kernel.eval(expr) if isinstance(expr, str) else expr
        got = lesson.kernel_value(description)
        assert got == want, f"{description!r} opened at {got!r} in the kernel, the lesson's value is {want!r}"
        if lesson.slider(description).count():
            assert kernel_shown(lesson, description) == slider_readout(lesson, description)


def checkbox(lesson: Lesson, name: str):
    return lesson.page.locator(".jp-NotebookPanel .widget-checkbox", has=lesson.page.locator(f"span[title='{name}']"))


# --------------------------------------------------------------------------- per lesson
def widgets_01(lesson: Lesson) -> None:
    assert_starts_at(lesson, {"U [V]": 12.0, "Ra [ohm]": "motor.Ra", "Ks [V s/rad]": "motor.Ks",
                              "J [kg m²]": "motor.J", "B [N m s]": "motor.B", "Tc [N m]": "motor.Tc"})
    # the explorer's numbers are the lesson's motor: tau_m of the printed lesson, not of a snapped J
    assert lesson.kernel.eval("explorer.metrics['tau_m formula [s]'] == motor.tau_mechanical")
    assert_slider_follows(lesson, "U [V]", keys=["ArrowLeft"] * 3)
    assert_slider_follows(lesson, "Ra [ohm]", keys=["ArrowRight"] * 2)
    assert_slider_follows(lesson, "Ks [V s/rad]", keys=["ArrowLeft"])
    assert_slider_follows(lesson, "J [kg m²]", drag_px=-40)
    assert_slider_follows(lesson, "B [N m s]", keys=["ArrowRight"] * 2)
    assert_slider_follows(lesson, "Tc [N m]", keys=["ArrowRight"] * 3)


def widgets_03(lesson: Lesson) -> None:
    assert_starts_at(lesson, {"Ts [s]": 0.05, "counts/rev": "int(p.counts_per_rev)"})
    assert_slider_follows(lesson, "Ts [s]", keys=["ArrowRight"])
    assert_slider_follows(lesson, "counts/rev", keys=["ArrowLeft"])


def widgets_04(lesson: Lesson) -> None:
    assert_starts_at(lesson, {"tau_cl [s]": "model.tau", "Ts [s]": 0.05})
    # the widget's first numbers are those of the metrics cell above it
    cell = lesson.slider_cell("tau_cl [s]")
    shown = cell.locator("table").last.inner_text()
    for key in ("time_constant", "overshoot", "rise_time", "settling_time", "IAE"):
        assert format(lesson.kernel.eval(f"metrics[{key!r}]"), ".4g") in shown, (key, shown)
    assert_slider_follows(lesson, "tau_cl [s]", keys=["ArrowRight"] * 5)
    assert_slider_follows(lesson, "Ts [s]", keys=["ArrowLeft"])


def widgets_05(lesson: Lesson) -> None:
    assert_starts_at(lesson, {"anti-windup": "'none'", "step to [rad/s]": "float(sc['points'][-1][1])",
                              "Tt / Ti": 1.0})
    # the label is shown whole (it was cut to "step to [r...")
    label = lesson.slider("step to [rad/s]").locator("label.widget-label")
    assert label.evaluate("e => e.scrollWidth <= e.clientWidth"), "the slider label is cut off"
    toggles = lesson.page.locator(".jp-NotebookPanel .widget-toggle-buttons")
    cell = lesson.cell_of(".widget-toggle-buttons")
    for mode in ("conditional", "back-calculation"):
        before_fig, before_num = lesson.figure_and_numbers(cell)
        toggles.get_by_role("button", name=mode, exact=True).click()
        assert lesson.settle(lambda mode=mode: lesson.kernel_value("anti-windup") == mode)
        active = toggles.locator("button.mod-active").inner_text().strip()
        assert active == lesson.kernel_value("anti-windup") == mode
        assert lesson.settle(lambda before=before_fig: lesson.figure_and_numbers(cell)[0] != before)
        assert lesson.figure_and_numbers(cell)[1] != before_num
    assert_slider_follows(lesson, "Tt / Ti", keys=["ArrowRight"] * 2)   # acts in back-calculation mode
    assert_slider_follows(lesson, "step to [rad/s]", keys=["ArrowLeft"] * 4)


def widgets_07(lesson: Lesson) -> None:
    names = lesson.kernel.eval("list(CATALOGUE)")
    assert_starts_at(lesson, {n: False for n in names})
    cell = lesson.cell_of(".widget-checkbox")
    # the boxes stand beside the plots: all of them and the figure fit one 1366 x 768 screen
    img = cell.locator(".jp-OutputArea-output img").last
    img.scroll_into_view_if_needed()
    fig_box = img.bounding_box()
    assert fig_box["height"] <= 600 and fig_box["x"] + fig_box["width"] <= 1366, fig_box
    for name in names:
        cb = checkbox(lesson, name)
        b = cb.bounding_box()
        assert b["x"] + b["width"] <= fig_box["x"] and fig_box["y"] - 60 <= b["y"] <= fig_box["y"] + fig_box["height"]
    base_rmse = lesson.kernel.eval("base.rmse")
    for name in names:
        cb = checkbox(lesson, name)
        before_fig, before_num = lesson.figure_and_numbers(cell)
        cb.locator("input[type=checkbox]").click()
        want = f"base + {name}"
        assert lesson.settle(lambda name=name, want=want: lesson.kernel_value(name) is True
                             and want in lesson.figure_and_numbers(cell)[1]), name
        assert cb.locator("input").is_checked() and lesson.kernel_value(name) is True
        fig, num = lesson.figure_and_numbers(cell)
        assert fig != before_fig and num != before_num, name
        rmse = lesson.kernel.eval(f"explorer.fits[({name!r},)].rmse")
        assert format(rmse, ".4g") in num, (name, num)
        cb.locator("input[type=checkbox]").click()          # untick: back to the base model
        assert lesson.settle(lambda name=name: lesson.kernel_value(name) is False
                             and "base + " not in lesson.figure_and_numbers(cell)[1]), name
        assert format(base_rmse, ".4g") in lesson.figure_and_numbers(cell)[1]


def click_toggle(lesson: Lesson, description: str, option: str) -> None:
    """Click one button of the ToggleButtons ``description``; kernel, page and figure must follow."""
    cell = lesson.cell_of(".widget-toggle-buttons")
    toggles = lesson.page.locator(".jp-NotebookPanel .widget-toggle-buttons")
    before_fig, before_num = lesson.figure_and_numbers(cell)
    toggles.get_by_role("button", name=option, exact=True).click()
    assert lesson.settle(lambda: lesson.kernel_value(description) == option)
    assert toggles.locator("button.mod-active").inner_text().strip() == option
    assert lesson.settle(lambda: lesson.figure_and_numbers(cell)[0] != before_fig)
    assert lesson.figure_and_numbers(cell)[1] != before_num


def widgets_09(lesson: Lesson) -> None:
    assert_starts_at(lesson, {"tau_cl [s]": "tau_cl", "structure": "'cascade'", "dead band": 0})
    # the widget's first numbers are the cascade's IMC gains for the lesson's tau_cl
    shown = lesson.slider_cell("tau_cl [s]").locator("table").last.inner_text()
    kp = lesson.kernel.eval("imc_position_tuning(model, tau_cl=tau_cl, sample_time=Ts, structure='cascade').Kp")
    assert format(kp, ".4g") in shown, shown
    assert_slider_follows(lesson, "tau_cl [s]", keys=["ArrowLeft"] * 10)
    click_toggle(lesson, "structure", "pid")
    assert_slider_follows(lesson, "dead band", keys=["ArrowRight"])


def widgets_10(lesson: Lesson) -> None:
    assert_starts_at(lesson, {"tau_cl [s]": "step_model.tau"})
    shown = lesson.slider_cell("tau_cl [s]").locator("table").last.inner_text()
    assert format(lesson.kernel.eval("imc_tuning(step_model.K, step_model.tau).Kc"), ".4g") in shown, shown
    assert_slider_follows(lesson, "tau_cl [s]", keys=["ArrowLeft"] * 40)


WIDGETS = {"01-modelling.ipynb": widgets_01, "03-step-test.ipynb": widgets_03, "04-imc-tuning.ipynb": widgets_04,
           "05-windup.ipynb": widgets_05, "07-model-vs-measurement.ipynb": widgets_07,
           "09-position-control.ipynb": widgets_09, "10-frequency-response.ipynb": widgets_10}


def reopens_with_widgets(page, lab, path: str) -> None:
    """The saved lesson, opened in a freshly loaded page (no widget model left in the browser): its
    widgets show (saved in the notebook: deploy/lab/labkit.json), none says "Error displaying widget"."""
    plugin = lab.get("lab/api/settings/@jupyter-widgets/jupyterlab-manager:plugin")
    default = plugin["schema"]["properties"]["saveState"]["default"]      # the overrides change the defaults
    assert plugin["settings"].get("saveState", default) is True, \
        f"widget state is not saved: {plugin['settings']!r}, default {default!r} (run `make dev`: deploy/lab/labkit.json)"
    page.evaluate("path => window.jupyterapp.commands.execute('docmanager:open', {path})", path)
    panel = page.locator(".jp-NotebookPanel")
    panel.locator(".jp-Cell").first.wait_for()
    page.wait_for_function("""() => document.querySelectorAll('.jp-NotebookPanel .jupyter-widgets,'
                                + ' .jp-NotebookPanel .widget-checkbox').length > 0""", timeout=30_000)
    assert "Error displaying widget" not in panel.inner_text()
    assert panel.locator(".widget-slider, .widget-checkbox, .widget-toggle-buttons").count() > 0
    assert panel.locator(".jupyter-widgets img, .widget-output img").count() > 0, "the widget's figure is not shown"
    for s in lab.api("sessions"):
        if s["path"] == path:
            lab.delete(f"sessions/{s['id']}")
    # closed without saving (opening it can mark it changed: the widgets' state was read into it)
    page.evaluate("""async () => { const w = window.jupyterapp.shell.currentWidget; w.context.model.dirty = false;
                                   await window.jupyterapp.commands.execute('application:close-all'); }""")
    page.locator(".jp-NotebookPanel").first.wait_for(state="detached")


@pytest.mark.parametrize("name", NOTEBOOKS)
def test_lesson_runs_clean_waits_for_answers_and_its_widgets_follow_the_page(name, course, page, fresh_page, shots_dir):
    lesson = Lesson(page, course, name)
    lesson.open()
    stem = name.removesuffix(".ipynb")
    try:
        seconds = lesson.run_all()
        print(f"{name}: Run All {seconds:.1f} s")
        found = lesson.problems()
        assert found == [], "\n".join(found)
        assert lesson.unrun() == 0, "Run All stopped before the last cell"
        # before any answer: no result an exercise asks for, and the cells say what to do first
        values = [lesson.kernel.eval(f"float({expr})") for expr in SPOILERS.get(stem, [])]
        assert lesson.spoilers(values) == [], f"shown before the student's answer: {values!r}"
        for pattern in SPOILER_TEXT.get(stem, []):
            assert not re.search(pattern, lesson.shown_text()), f"{pattern!r} shown before the answer"
        waiting = [c["i"] for c in lesson.code_cells() if WAITS.search(c["out"])]
        assert bool(waiting) == (stem in ANSWERS), f"cells that wait for an answer: {waiting!r}"
        if stem in ANSWERS:
            # the student types the answers in and runs those cells and every one that waited
            lesson.kernel.run(STUDENT_WORK)          # the solutions' own helper functions, as a student's scratch cell
            edited = lesson.type_answers(ANSWERS[stem])
            lesson.run_cells(sorted(set(edited) | set(waiting)))
            found = lesson.problems()
            assert found == [], "\n".join(found)
            after = lesson.code_cells()
            assert [c["out"] for c in after if WAITS.search(c["out"])] == []
            crosses = [line for c in after for line in c["out"].splitlines() if line.startswith("✗")]
            assert crosses == [], "a check says the solution is wrong"
            if values:
                assert lesson.spoilers(values), "the answered lesson does not show its results (SPOILERS stale?)"
        text = " ".join(src for cell in json.loads((ROOT / "notebooks" / name).read_text())["cells"]
                        for src in ["".join(cell["source"])]).split()
        for quote, code in CLAIMS.get(stem, []):
            assert " ".join(quote.split()) in " ".join(text), f"{name} no longer says {quote!r}: update CLAIMS"
            lesson.kernel.run(code)
        assert lesson.figure_problems() == []
        if name in WIDGETS:
            WIDGETS[name](lesson)
    except BaseException:
        shot = shots_dir / f"{stem}-failure.png"
        page.screenshot(path=str(shot))
        print(f"\nfailure screenshot: {shot}", file=sys.stderr)
        raise
    finally:
        lesson.close()
    if name in WIDGETS:
        reopens_with_widgets(fresh_page, course.lab, lesson.path)


PLANTED = [
    # (cell source, what tests/lesson_outputs.py must report)
    ('import sys\nprint("labkit survey: error: survey chart \'x.png\' already exists; pass --force", file=sys.stderr)',
     "stderr: labkit survey: error:"),
    ('print("Traceback (most recent call last):\\n  File \\"x.py\\", line 1")', "error text: Traceback"),
    ('import warnings\nwarnings.warn("a warning nobody expects")', "stderr: "),
    # the page shows an exception as it shows stderr: a pink block
    ('from labkit.cli import command as labkit\nlabkit(["survey", "no-such-file.csv"])',
     "stderr: CommandFailed: `labkit survey no-such-file.csv` exited with code 2"),
]


def test_a_planted_failing_cell_fails_the_lesson(course, page):
    """Cells that show an error without raising, and a labkit command exiting with 2, are caught in the page."""
    cells = [{"cell_type": "code", "execution_count": None, "id": f"p{k}", "metadata": {}, "outputs": [],
              "source": src} for k, (src, _) in enumerate(PLANTED)]
    name = "zz-planted.ipynb"
    (course.notebooks / name).write_text(json.dumps({"cells": cells, "metadata": {"kernelspec": {
        "display_name": "Python 3", "language": "python", "name": "python3"}}, "nbformat": 4, "nbformat_minor": 5}))
    lesson = Lesson(page, course, name)
    lesson.open()
    try:
        lesson.run_all()
        found = lesson.problems()
        for _, expected in PLANTED:
            assert any(p.startswith(expected) for p in found), (expected, found)
    finally:
        lesson.close()
        (course.notebooks / name).unlink()


def test_make_lab_prints_the_address_with_its_token_last(lab):
    """scripts/lab.py (make lab) started this server: the last line it printed is the address to open."""
    assert lab.address == f"http://127.0.0.1:{lab.port}/lab?token={lab.token}", lab.printed
    assert any(".jupyterlab.log" in line for line in lab.printed[:-1])
    import urllib.request

    with urllib.request.urlopen(lab.address, timeout=10) as r:
        assert r.status == 200 and b"JupyterLab" in r.read()


def test_every_lesson_with_widgets_is_checked():
    """A new widget lesson must get its browser check (not silently skipped)."""
    with_widgets = [n for n in NOTEBOOKS if re.search(r"_widget\(|_explorer\(", (ROOT / "notebooks" / n).read_text())]
    assert sorted(with_widgets) == sorted(WIDGETS)
