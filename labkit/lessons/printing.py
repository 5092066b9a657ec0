"""Printing long lesson text so that it wraps between words.

JupyterLab wraps a long printed line wherever the output area ends, in the
middle of a word. :func:`say` wraps it first, at spaces, to :data:`WIDTH`
characters (narrower than the output area of a 1366 px wide screen with the file
browser open), and indents the continuation lines under the first word.
"""

from __future__ import annotations

import textwrap

#: characters per printed line.
WIDTH = 100


def wrap(text: str, *, width: int = WIDTH, bullet: str = "", hang: int | None = None) -> str:
    """``text`` wrapped at spaces to ``width`` characters, each paragraph (line of ``text``) on its own.

    Parameters
    ----------
    text : str
        Text; its own line breaks are kept.
    width : int
        Characters per line.
    bullet : str
        Put before the first line ("• "); the continuation lines are indented by its length.
    hang : int, optional
        Indentation of continuation lines (default: the length of ``bullet``), added to the
        paragraph's own leading spaces (an indented line of a report stays indented when wrapped).
    """
    indent = " " * (len(bullet) if hang is None else hang)
    out = []
    for k, para in enumerate(text.splitlines() or [""]):
        first = bullet if k == 0 else indent
        own = " " * (len(para) - len(para.lstrip(" ")))
        out.append(textwrap.fill(para, width=width, initial_indent=first, subsequent_indent=indent + own,
                                 break_long_words=False, break_on_hyphens=False) or first.rstrip())
    return "\n".join(out)


def say(text: str, *, width: int = WIDTH, bullet: str = "", hang: int | None = None) -> None:
    """Print :func:`wrap` of ``text``."""
    print(wrap(text, width=width, bullet=bullet, hang=hang))
