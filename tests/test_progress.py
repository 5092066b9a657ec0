"""labkit.progress: silent for quick work, a bar / one-line counter for slow work (fake clock, no sleeps)."""

import io

import ipywidgets as W

from labkit.progress import DELAY_S, Progress


class FakeClock:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


def _terminal():
    clock, out = FakeClock(), io.StringIO()
    return Progress("grading", clock=clock, stream=out, notebook=False), clock, out


def test_quick_work_prints_nothing():
    p, clock, out = _terminal()
    for k in range(5):
        p(k, 5, f"student {k}")
        clock.t += 0.3              # 1.5 s in all: below the 2 s delay
    p(5, 5)
    assert out.getvalue() == ""


def test_slow_work_shows_one_updating_line_ended_by_a_newline():
    p, clock, out = _terminal()
    p(0, 4, "s01")
    clock.t += DELAY_S + 0.5
    p(1, 4, "s02")
    clock.t += 1.0
    p(2, 4, "s03")
    clock.t += 1.0
    p(4, 4, "s04")
    text = out.getvalue()
    assert text.count("\n") == 1 and text.endswith("\n")      # one line, rewritten with \r
    frames = text.rstrip("\n").split("\r")[1:]
    assert len(frames) == 3
    assert frames[0].rstrip() == "grading: s02  1/4 [#####...............]  25 %  2 s"
    assert frames[1].rstrip() == "grading: s03  2/4 [##########..........]  50 %  4 s"
    assert frames[-1].rstrip().endswith("100 %  4 s")


def test_counter_without_total_and_close_ends_the_line():
    p, clock, out = _terminal()
    p(0, None, "simulations")
    clock.t += 3.0
    p(57, None, "simulations")
    assert out.getvalue() == "\rgrading: simulations  57  3 s"
    p.close()
    assert out.getvalue().endswith("\n")


def test_terminal_redraws_are_throttled_but_the_last_one_is_drawn():
    p, clock, out = _terminal()
    p(0, 1000)
    clock.t += 2.5
    for k in range(1, 1000):
        p(k, 1000)
        clock.t += 0.001            # 1000 calls within one second
    p(1000, 1000)
    frames = out.getvalue().split("\r")[1:]
    assert 5 <= len(frames) <= 15
    assert "100 %" in frames[-1]


def test_a_new_run_restarts_the_clock():
    p, clock, out = _terminal()
    p(0, 2)
    clock.t += 5
    p(2, 2)
    assert out.getvalue().endswith("\n")
    before = out.getvalue()
    p(0, 2)                          # a second run: quiet again for its first 2 s
    clock.t += 1
    p(2, 2)
    assert out.getvalue() == before


def test_notebook_shows_an_int_progress_bar_with_label():
    clock, shown = FakeClock(), []
    p = Progress("diagnosis", clock=clock, notebook=True, display=shown.append)
    p(0, 10, "deadzone")
    assert shown == []
    clock.t += 2.1
    p(3, 10, "stiction")
    assert len(shown) == 1
    box = shown[0]
    bar, label = box.children
    assert isinstance(bar, W.IntProgress) and (bar.value, bar.max) == (3, 10)
    assert label.value == "diagnosis: stiction  3/10  2 s"
    clock.t += 1
    p(10, 10, "done")
    assert len(shown) == 1 and bar.value == 10 and bar.bar_style == "success"
