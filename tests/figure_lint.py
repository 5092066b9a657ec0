"""What a lesson's figures may not do (issue 18): text under 9 pt, text or markers cut off at an
edge, several curves without a legend, a legend lying on the data.

:func:`figure_problems` checks one matplotlib figure as drawn (Agg renderer); :data:`KERNEL_CHECK`
is code the browser tests and ``tests/test_grading.py`` run in a lesson's kernel, which lints every
figure the lesson made and leaves the list in ``__labkit_figure_problems``.
"""

from __future__ import annotations

import numpy as np

#: the smallest font a lesson figure may use [pt]
MIN_FONT_PT = 9.0
#: share of a curve's points a legend may cover before it "lies on the data"
MAX_COVERED = 0.02


def _data_lines(ax):
    """The curves of ``ax`` (not reference lines: axhline/axvline, short helper lines, error bars' caps)."""
    from matplotlib.container import ErrorbarContainer

    parts = {id(a) for c in ax.containers if isinstance(c, ErrorbarContainer)
             for a in c.get_children()}
    out = []
    for ln in ax.get_lines():
        if id(ln) in parts:
            continue
        x, y = (np.asarray(v, dtype=float) for v in ln.get_data(orig=False))
        if not ln.get_visible() or x.size < 3:
            continue
        out.append(ln)
    return out


def _labelled(ln) -> bool:
    return bool(ln.get_label()) and not ln.get_label().startswith("_")


def _legend_texts(fig, ax) -> set[str]:
    """Texts of every legend that can name the curves of ``ax`` (its own, its twins', the figure's)."""
    texts = set()
    siblings = [a for a in fig.axes if a is ax or a.bbox.bounds == ax.bbox.bounds]
    for a in siblings:
        leg = a.get_legend()
        if leg is not None and leg.get_visible():
            texts |= {t.get_text() for t in leg.get_texts()}
    for leg in fig.legends:
        texts |= {t.get_text() for t in leg.get_texts()}
    return texts


def figure_problems(fig, name: str = "figure") -> list[str]:
    """Problems of one figure as the student sees it (each a sentence naming the element)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    canvas = fig.canvas                  # a lesson's pyplot-free figure has no renderer of its own
    try:
        agg = FigureCanvasAgg(fig)
        agg.draw()
        return _problems(fig, agg.get_renderer(), name)
    finally:
        fig.set_canvas(canvas)


def _problems(fig, renderer, name: str) -> list[str]:
    from matplotlib.text import Text

    W, H = fig.bbox.width, fig.bbox.height
    found = []
    # tick labels: matplotlib keeps Text objects for ticks outside the view (not drawn, stale
    # positions); constrained layout keeps the drawn ones inside, so only their size is checked
    tick_labels = {id(lb) for ax in fig.axes for axis in (ax.xaxis, ax.yaxis)
                   for tick in axis.get_major_ticks() + axis.get_minor_ticks() for lb in (tick.label1, tick.label2)}
    for t in fig.findobj(Text):
        if not t.get_visible() or not t.get_text().strip():
            continue
        text = t.get_text().strip().replace("\n", " ")[:60]
        if t.get_fontsize() < MIN_FONT_PT - 1e-6:
            found.append(f"{name}: text {text!r} is {t.get_fontsize():.1f} pt (< {MIN_FONT_PT:g} pt)")
        if id(t) in tick_labels:
            continue
        bb = t.get_window_extent(renderer)
        if bb.x0 < -1 or bb.y0 < -1 or bb.x1 > W + 1 or bb.y1 > H + 1:
            found.append(f"{name}: text {text!r} is cut off at the figure's edge")
    for ax in fig.axes:
        if not ax.get_visible():
            continue
        lines = _data_lines(ax)
        twins = [a for a in fig.axes if a is not ax and a.bbox.bounds == ax.bbox.bounds]
        curves = lines + [ln for a in twins for ln in _data_lines(a)]
        named = _legend_texts(fig, ax)
        if len(curves) >= 2:
            unnamed = [ln for ln in lines if not (_labelled(ln) and ln.get_label() in named)]
            if unnamed:
                found.append(f"{name}: axes {ax.get_title() or ax.get_ylabel()!r} has {len(curves)} curves, "
                             f"{len(unnamed)} not named in a legend")
        box = ax.bbox
        for ln in lines:
            if ln.get_marker() in (None, "None", "", " ") or not ln.get_clip_on():
                continue
            r = ln.get_markersize() * fig.dpi / 72.0 / 2.0
            xy = ln.get_transform().transform(np.column_stack(ln.get_data(orig=False)))
            inside = (xy[:, 0] >= box.x0 - 0.5) & (xy[:, 0] <= box.x1 + 0.5) & \
                     (xy[:, 1] >= box.y0 - 0.5) & (xy[:, 1] <= box.y1 + 0.5)
            edge = inside & ((xy[:, 0] < box.x0 + r - 0.5) | (xy[:, 0] > box.x1 - r + 0.5) |
                             (xy[:, 1] < box.y0 + r - 0.5) | (xy[:, 1] > box.y1 - r + 0.5))
            if edge.any():
                found.append(f"{name}: {int(edge.sum())} marker(s) of {ln.get_label()!r} cut by the axes edge")
        leg = ax.get_legend()
        if leg is not None and leg.get_visible():
            lb = leg.get_window_extent(renderer)
            for ln in lines:
                xy = ln.get_transform().transform(np.column_stack(ln.get_data(orig=False)))
                ok = np.isfinite(xy).all(axis=1)
                under = ok & (xy[:, 0] > lb.x0) & (xy[:, 0] < lb.x1) & (xy[:, 1] > lb.y0) & (xy[:, 1] < lb.y1)
                if ok.sum() and under.sum() / ok.sum() > MAX_COVERED and lb.overlaps(box):
                    found.append(f"{name}: the legend of {ax.get_title() or ax.get_ylabel()!r} covers "
                                 f"{100 * under.sum() / ok.sum():.0f} % of {ln.get_label()!r}")
    return found


#: Run in a lesson's kernel: lint every live Figure (pyplot-free lesson figures are found by the
#: garbage collector), the list goes to ``__labkit_figure_problems``. Needs this folder on sys.path.
KERNEL_CHECK = """
def __labkit_lint():
    import gc
    from matplotlib.figure import Figure
    from figure_lint import figure_problems
    found = []
    for k, fig in enumerate(o for o in gc.get_objects() if isinstance(o, Figure)):
        title = fig._suptitle.get_text() if fig._suptitle is not None else ""
        axes_titles = [a.get_title() for a in fig.axes if a.get_title()]
        found += figure_problems(fig, f"figure {title or (axes_titles[0] if axes_titles else k)!r}")
    return found
__labkit_figure_problems = __labkit_lint()
"""
