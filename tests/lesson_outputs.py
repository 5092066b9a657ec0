"""What a lesson's outputs may not show: error text fails nbval and the browser tests alike.

A cell can fail without raising: ``labkit([...])`` printing ``labkit survey: error: ...`` on
stderr, a warning, a traceback printed by hand. A student sees it as an error (a pink block),
so the tests read the outputs as the student sees them:

* an **error output** (an exception; :class:`labkit.errors.CommandFailed` when a
  ``labkit([...])`` command exited with a code other than 0);
* **any line on stderr**, unless the lesson expects it (:data:`EXPECTED`);
* ``error:``, a traceback or "Error displaying widget" anywhere in the shown text
  (stdout, a result, an HTML table), unless expected;
* a printed line longer than :data:`labkit.lessons.printing.WIDTH` characters: the page breaks it
  inside a word ("1.\n62", "d\nelay"); lessons print long text with ``say``.

:func:`problems` is the rule; the nbval hook below applies it to every executed notebook cell
(the project's ``conftest.py`` installs it), ``tests/browser`` to the page's outputs, and
``tests/test_grading.py`` to the lessons run with the solutions typed in.
"""

from __future__ import annotations

import re
from typing import Iterable

import pytest

#: Text that is an error wherever a lesson shows it.
ERROR_TEXT = re.compile(r"\berror:|Traceback \(most recent call last\)|Error displaying widget"
                        r"|\bCommandFailed\b|exited with code [1-9]", re.IGNORECASE)

#: Lines a lesson shows on purpose on stderr (or text that would otherwise read as an error),
#: per notebook file name: each a regular expression a whole line must match. Say why.
EXPECTED: dict[str, list[str]] = {
    # `labkit survey --json` keeps stdout for the JSON and reports on stderr the example file's two
    # invalid answers (planted, the lesson explains them) and where the chart went (said above the cell)
    "08-instructor.ipynb": [r"labkit survey: chart saved to '[^']+-distribution\.png'",
                            r"labkit survey: row \d+, '[^']+': .*; left out"],
}


#: Printed lines that may be longer than WIDTH (what a command prints verbatim), per notebook.
LONG_LINES: dict[str, list[str]] = {
    # lesson 08 shows the instructor's commands' output as a terminal or a script gets it: one
    # JSON object on one line, one line per file written or answer left out
    "08-instructor.ipynb": [r'\{"questions": \[.*\]\}', r"labkit survey: row \d+, .*",
                            r"wrote \S+ \(\d+ samples\) and its answer key \S+ \(keep the key from students\)"],
}


def _expected(notebook: str, table=EXPECTED) -> list[re.Pattern]:
    return [re.compile(p) for p in table.get(notebook, [])]


def problems(notebook: str, outputs: Iterable[tuple[str, str]]) -> list[str]:
    """What in ``outputs`` reads as an error, one string each (empty: the cell is clean).

    Parameters
    ----------
    notebook : str
        The lesson's file name (``08-instructor.ipynb``): selects its :data:`EXPECTED` lines.
    outputs : iterable of (kind, text)
        ``kind`` is ``"error"`` (an exception's output), ``"stderr"`` (a stderr stream, or how
        a page shows an error) or anything else for text the student reads.
    """
    from labkit.lessons.printing import WIDTH

    allowed, long_ok = _expected(notebook), _expected(notebook, LONG_LINES)
    found = []
    for kind, text in outputs:
        if kind == "error":
            found.append(f"an exception: {text.strip()[-300:]}")
            continue
        for raw in text.splitlines():
            line = raw.strip()
            if kind in ("stdout", "stderr") and len(raw.rstrip()) > WIDTH \
                    and not any(p.fullmatch(line) for p in long_ok):
                found.append(f"a printed line of {len(raw.rstrip())} characters (> {WIDTH}) breaks inside "
                             f"words in the page (print it with labkit.lessons.printing.say): {line[:80]}")
            if not line or any(p.fullmatch(line) for p in allowed):
                continue
            if kind == "stderr":
                found.append(f"stderr: {line[:300]}")
            elif ERROR_TEXT.search(line):
                found.append(f"error text: {line[:300]}")
    return found


_TAG = re.compile(r"<[^>]+>")


def nbval_outputs(outs) -> list[tuple[str, str]]:
    """nbval's collected outputs of one cell as ``(kind, text)`` pairs for :func:`problems`."""
    pairs = []
    for out in outs:
        kind = out.get("output_type")
        if kind == "stream":
            pairs.append(("stderr" if out.get("name") == "stderr" else "stdout", out.get("text", "")))
        elif kind == "error":
            pairs.append(("error", f"{out.get('ename')}: {out.get('evalue')}"))
        elif kind in ("display_data", "execute_result"):
            data = out.get("data", {})
            if "text/html" in data:
                pairs.append(("html", _TAG.sub(" ", str(data["text/html"]))))
            elif "text/plain" in data and "application/vnd.jupyter.widget-view+json" not in data:
                pairs.append(("text", str(data["text/plain"])))
    return pairs


@pytest.hookimpl(wrapper=True)
def pytest_runtest_call(item):
    """After nbval ran a notebook cell (it fails on exceptions only): fail on error text too."""
    result = yield
    outs = getattr(item, "test_outputs", None)
    if outs is not None and hasattr(item, "raise_cell_error") and item.path.suffix == ".ipynb":
        found = problems(item.path.name, nbval_outputs(outs))
        if found:
            item.raise_cell_error("the cell shows error text (rules: tests/lesson_outputs.py)",
                                  "\n".join(found))
    return result
