"""Check cells: the verdict and its reason."""

from labkit.lessons.checks import CheckResult, check_close


def test_right_answer(capsys):
    r = check_close("J", 0.51, 0.5, unit="kg m^2", why="because.")
    assert r and isinstance(r, CheckResult)
    assert capsys.readouterr().out.startswith("✓ J = 0.51 kg m^2 is right")


def test_wrong_answer_says_direction_and_factor(capsys):
    r = check_close("J", 2.0, 0.5, hint="Radius, not diameter.")
    assert not r
    out = " ".join(capsys.readouterr().out.split())       # the line is wrapped at spaces (100 characters)
    assert "too high" in out and "factor 4" in out and "Radius, not diameter." in out


def test_units_factor_is_spotted(capsys):
    assert not check_close("J", 0.5e-4, 0.5, unit="kg m^2")
    assert "10^4" in capsys.readouterr().out


def test_placeholder_and_garbage_do_not_raise(capsys):
    assert not check_close("tau", ..., 0.15, unit="s")
    assert "no answer yet" in capsys.readouterr().out
    assert not check_close("tau", "fast", 0.15)
    assert "'fast' is not a number" in capsys.readouterr().out
    assert not check_close("tau", float("inf"), 0.15)


def test_garbage_gets_a_clear_request_with_its_unit(capsys):
    check_close("tau", "fast", 0.15, unit="s")
    out = capsys.readouterr().out
    assert "Enter a number (in s), without quotes." in out and "number s." not in out


def test_a_cell_waits_for_its_answers_and_says_what_to_do_first(capsys):
    from labkit.lessons.checks import WAITING, answered

    assert answered("Exercise 2", "the 63.2 % time", tau=0.15, K=1.9) is True
    assert capsys.readouterr().out == ""
    assert answered("Exercises 1 and 2", "labkit's table", K=..., K_percent=None, tau=0.15) is False
    out = capsys.readouterr().out
    assert out.startswith(f"{WAITING} Answer Exercises 1 and 2 first (set K, K_percent)")
    assert "then run this cell again to see labkit's table." in " ".join(out.split())
    assert all(len(line) <= 100 for line in out.splitlines())
