"""Survey statistics (paper Table 3) against hand-computed values, and the Fig. 8 chart."""

import json
import math
from pathlib import Path

import numpy as np
import pytest

from labkit.instructor import survey
from labkit.errors import DataFileError

ROOT = Path(__file__).resolve().parents[1]

# Hand-computed below, column by column.
SMALL = """# a comment line before the header
Q one,Q two,Q three,Q never answered
5,1,,
4,2,3,
4,,3,
5,2,x,
"""


def by_question(stats):
    return {s.question: s for s in stats}


def test_small_file_matches_hand_computed_statistics():
    data = survey.parse_survey(SMALL)
    s = by_question(survey.summarize(data))
    # Q one: 5 4 4 5 -> n 4, median (4+5)/2, mean 18/4, two modes 4 and 5 -> the lowest, 4
    q1 = s["Q one"]
    assert (q1.n, q1.median, q1.mean, q1.mode, q1.min, q1.max) == (4, 4.5, 4.5, 4, 4, 5)
    assert q1.modes == (4, 5)
    # Q two: 1 2 (blank) 2 -> n 3, median 2, mean 5/3, mode 2
    q2 = s["Q two"]
    assert (q2.n, q2.median, q2.mode, q2.min, q2.max) == (3, 2.0, 2, 1, 2)
    assert q2.mean == pytest.approx(5 / 3)
    # Q three: (blank) 3 3 x -> 'x' reported and left out; n 2
    q3 = s["Q three"]
    assert (q3.n, q3.median, q3.mean, q3.mode, q3.min, q3.max) == (2, 3.0, 3.0, 3, 3, 3)
    # never answered: n 0, every statistic None
    q4 = s["Q never answered"]
    assert q4.n == 0 and q4.median is None and q4.mean is None and q4.mode is None
    assert q4.min is None and q4.max is None
    # the bad cell is reported with its file row (comment = row 1, header = row 2, 'x' on row 6)
    assert len(data.problems) == 1
    p = data.problems[0]
    assert (p.row, p.question, p.value) == (6, "Q three", "x")
    assert "not a number" in p.reason


def test_mode_tie_rule_takes_the_lowest_of_three_tied_values():
    st = survey.question_stats("q", [2, 5, 3, 5, 2, 3, 1])
    assert st.modes == (2, 3, 5) and st.mode == 2
    st = survey.question_stats("q", [5, 5, 1])
    assert st.modes == (5,) and st.mode == 5


@pytest.mark.parametrize(
    "cell, accepted, reason",
    [("4.0", 4, None), (" 3 ", 3, None), ("6", None, "out of range"), ("0", None, "out of range"),
     ("3.5", None, "whole number"), ("n/a", None, "not a number"), ("-1", None, "out of range"),
     ("inf", None, "whole number"), ("", None, None), ("   ", None, None)],
)
def test_each_kind_of_cell(cell, accepted, reason):
    data = survey.parse_survey(f"Q,R\n{cell},1\n5,1\n")  # R keeps a blank row a respondent
    values = data.answers[:, 0]
    if accepted is not None:
        assert values[0] == accepted and not data.problems
    elif reason is None:  # blank: missing, not reported
        assert math.isnan(values[0]) and not data.problems
    else:
        assert math.isnan(values[0])
        assert len(data.problems) == 1 and reason in data.problems[0].reason
        assert data.problems[0].row == 2
    assert survey.summarize(data)[0].n == (2 if accepted is not None else 1)


def test_extra_cells_reported_and_blank_rows_skipped_and_semicolons():
    data = survey.parse_survey("A;B\n1;2;9\n\n;;\n3;4\n")
    assert data.answers.shape == (2, 2)
    assert [p.row for p in data.problems] == [2]
    assert "beyond the last question" in data.problems[0].reason
    assert data.rows == [2, 5]
    st = survey.summarize(data)
    assert [s.mean for s in st] == [2.0, 3.0]


def test_quoted_header_with_commas_and_bom(tmp_path):
    f = tmp_path / "s.csv"
    f.write_bytes('"Importance of x, y and z",Q2\n5,4\n'.encode("utf-8-sig"))
    data = survey.read_survey(f)
    assert data.questions == ["Importance of x, y and z", "Q2"]


@pytest.mark.parametrize(
    "text, words",
    [("", "no header"), ("# only a comment\n", "no header"), ("A,,C\n1,2,3\n", "column 2"),
     ("A,B,A\n1,2,3\n", "appears twice")],
)
def test_unusable_files_raise_one_clear_error(text, words):
    with pytest.raises(DataFileError, match=words):
        survey.parse_survey(text)


def test_missing_file_and_non_utf8(tmp_path):
    with pytest.raises(DataFileError, match="no survey file"):
        survey.read_survey(tmp_path / "nope.csv")
    f = tmp_path / "latin1.csv"
    f.write_bytes("Quest\xe3o\n5\n".encode("latin-1"))
    with pytest.raises(DataFileError, match="UTF-8"):
        survey.read_survey(f)


def test_json_shape_is_exactly_the_issue():
    data = survey.parse_survey(SMALL)
    doc = json.loads(survey.dumps(survey.summarize(data)))
    assert list(doc) == ["questions"]
    for q in doc["questions"]:
        assert list(q) == ["question", "n", "median", "mean", "mode", "min", "max"]
    assert doc["questions"][3] == {"question": "Q never answered", "n": 0, "median": None, "mean": None,
                                   "mode": None, "min": None, "max": None}


def test_chart_segments_are_the_shares_and_diverge_around_the_neutral_answer():
    text = "A,B\n1,5\n3,5\n4,5\n5,4\n"
    data = survey.parse_survey(text)
    fig = survey.plot_diverging(data)
    ax = fig.axes[0]
    bars = [p for p in ax.patches]
    assert len(bars) == 2 * 5  # 5 scale points x 2 questions
    # matplotlib adds bars value by value (1..5), question by question inside each value
    widths = np.array([b.get_width() for b in bars]).reshape(5, 2)
    lefts = np.array([b.get_x() for b in bars]).reshape(5, 2)
    # question A (first, at the top): one answer each of 1, 3, 4, 5 -> 25 % each
    assert np.allclose(widths[:, 0], [25, 0, 25, 25, 25])
    assert lefts[0, 0] == pytest.approx(-(25 + 0 + 12.5))  # 1s start left of the half neutral share
    assert lefts[3, 0] == pytest.approx(12.5)  # 4s start right of the other half
    # question B: three 5s and one 4
    assert np.allclose(widths[:, 1], [0, 0, 0, 25, 75])
    assert lefts[3, 1] == pytest.approx(0.0)


def test_shipped_example_is_the_documented_generator_output():
    shipped = (ROOT / "data" / "survey" / "example-survey.csv").read_text(encoding="utf-8")
    assert shipped == survey.example_survey_text()
    assert "GENERATED" in shipped.splitlines()[0]
    data = survey.parse_survey(shipped)
    assert data.questions == list(survey.PAPER_QUESTIONS)
    assert data.answers.shape == (67, 7)
    # the two planted typing mistakes are reported, blanks are not
    assert sorted(p.value for p in data.problems) == ["6", "x"]
    st = survey.summarize(data)
    # like the paper's text: medians at least "Important" (4) except question 4 ("Indifferent", 3)
    assert [s.median for s in st][3] == 3.0
    assert all(s.median >= 4 for k, s in enumerate(st) if k != 3)
    # n counts only valid answers
    assert [s.n for s in st] == list(np.isfinite(data.answers).sum(axis=0))


def test_analyse_saves_the_chart(tmp_path):
    f = tmp_path / "class.csv"
    f.write_text("A,B\n1,2\n3,4\n")
    rep = survey.analyse(f, tmp_path / "out")
    assert rep.figure_path == tmp_path / "out" / "class-distribution.png"
    assert rep.figure_path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
