"""Lesson text is wrapped between words, never inside one."""

from labkit.discovery.rule import RULE
from labkit.lessons.printing import WIDTH, wrap


def test_long_rule_wraps_at_spaces_within_the_width():
    text = wrap(RULE)
    lines = text.splitlines()
    assert len(lines) > 1 and all(len(line) <= WIDTH for line in lines)
    assert " ".join(line.strip() for line in lines) == " ".join(RULE.split())   # no word cut or lost


def test_bullet_hangs_continuation_lines_and_keeps_line_breaks():
    text = wrap("alpha " * 30 + "\nsecond paragraph", width=40, bullet="• ")
    lines = text.splitlines()
    assert lines[0].startswith("• alpha") and all(line.startswith("  ") for line in lines[1:])
    assert lines[-1] == "  second paragraph"
    assert all(len(line) <= 40 for line in lines)
