"""Every lesson in a real JupyterLab in headless Chromium: Run All is clean, every widget follows the page.

For each notebook: open it, Run All, wait until every code cell has run and the
kernel is idle, then assert there is no traceback and no "Error displaying
widget". For each widget: its kernel-side value right after drawing must be the
lesson's value (a slider's JavaScript snapping it to its grid shows here and only
here); then it is changed through the page (keys, a drag, clicks) and the kernel's
value must equal what the page shows, and the figure and the numbers must change.

The notebooks run on a temporary copy (see conftest.py); the committed ones stay clean.
"""

from __future__ import annotations

import re
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.browser

ROOT = Path(__file__).resolve().parents[2]
NOTEBOOKS = sorted(p.name for p in (ROOT / "notebooks").glob("[0-9][0-9]-*.ipynb"))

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

    def __init__(self, page, lab, name: str) -> None:
        self.page, self.lab, self.name = page, lab, name
        self.kernel = None

    def open(self) -> None:
        # the app's own command (as a double click in the file browser): no page reload per lesson
        self.page.evaluate("name => window.jupyterapp.commands.execute('docmanager:open', {path: name})", self.name)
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
        self.kernel = self.lab.kernel_for(self.name)
        self.kernel.run(FIND_WIDGET)
        return time.monotonic() - t0

    def unrun(self) -> int:
        """Code cells without an execution count (not run)."""
        return self.page.locator(".jp-NotebookPanel .jp-CodeCell .jp-InputPrompt", has_text=re.compile(r"^\[ \]")).count()

    def problems(self) -> list[str]:
        """Tracebacks, error outputs and widgets that failed to display."""
        found = []
        for el in self.page.locator(".jp-NotebookPanel .jp-OutputArea-output"
                                    "[data-mime-type='application/vnd.jupyter.stderr']").all():
            text = el.inner_text()
            if "Traceback" in text or "Error" in text:
                found.append(text[-1500:])
        body = self.page.locator(".jp-NotebookPanel").inner_text()
        if "Error displaying widget" in body:
            found.append("Error displaying widget")
        return found

    def close(self) -> None:
        """Shut the kernel down and close the tab (saved: it is the temporary copy)."""
        if self.kernel is not None:
            self.kernel.close()
        for s in self.lab.api("sessions"):
            if s["path"].endswith(self.name):
                self.lab.delete(f"sessions/{s['id']}")
        self.page.evaluate("""async () => { const c = window.jupyterapp.commands;
                                            await c.execute('docmanager:save');
                                            await c.execute('application:close-all'); }""")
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


@pytest.mark.parametrize("name", NOTEBOOKS)
def test_lesson_runs_clean_and_its_widgets_follow_the_page(name, lab, page, shots_dir):
    lesson = Lesson(page, lab, name)
    lesson.open()
    try:
        seconds = lesson.run_all()
        print(f"{name}: Run All {seconds:.1f} s")
        assert lesson.problems() == []
        assert lesson.unrun() == 0, "Run All stopped before the last cell"
        if name in WIDGETS:
            WIDGETS[name](lesson)
    except BaseException:
        shot = shots_dir / f"{name.removesuffix('.ipynb')}-failure.png"
        page.screenshot(path=str(shot))
        print(f"\nfailure screenshot: {shot}", file=sys.stderr)
        raise
    finally:
        lesson.close()


def test_every_lesson_with_widgets_is_checked():
    """A new widget lesson must get its browser check (not silently skipped)."""
    with_widgets = [n for n in NOTEBOOKS if re.search(r"_widget\(|_explorer\(", (ROOT / "notebooks" / n).read_text())]
    assert sorted(with_widgets) == sorted(WIDGETS)
