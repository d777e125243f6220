"""Issue 20, B5: Fig. 6's zoom insets: the title is not crossed by the axes frame and does not
collide with the inset's offset label (measured on the rendered text bounding boxes)."""
import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg

from wipcas.plots import figures


def _columns(scale):
    t = np.arange(0, 20.0001, 0.01)
    e = np.exp(-t)
    c = {"t": t, "x_e": -0.05 * e + scale * np.sin(3 * t), "y_e": 0.02 * e * np.sin(t),
         "phi_e": 0.13 * e + scale * np.cos(2 * t)}
    return c


def _boxes(fig):
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    r = canvas.get_renderer()
    out = []
    for ax in fig.axes:
        for ins in ax.child_axes:
            from matplotlib.text import Text
            titles = [a for a in ins.get_children() if isinstance(a, Text)
                      and a.get_text().startswith("zoom")]
            assert len(titles) == 1, [a.get_text() for a in ins.get_children() if isinstance(a, Text)]
            off = ins.yaxis.get_offset_text()
            off_box = off.get_window_extent(r) if off.get_text() else None
            out.append((ax.get_window_extent(r), titles[0].get_window_extent(r), off_box,
                        titles[0].get_text()))
    return out


@pytest.mark.parametrize("scale", [1e-6, 3e-4])
def test_fig6_inset_title_clear_of_the_frame_and_the_offset_label(scale):
    info = {"scenario": "s", "variant": "corrected", "outcome": "completed", "message": "completed"}
    fig = figures._fig_errors(_columns(scale), info)
    boxes = _boxes(fig)
    assert len(boxes) == 2                                      # both panels have their inset
    for parent, title, off, text in boxes:
        assert text.startswith("zoom, t >= ")
        # the parent's frame is its axes rectangle: the title must not straddle its top edge
        assert not (title.y0 < parent.y1 < title.y1), (title, parent)
        assert parent.x0 <= title.x0 and title.x1 <= parent.x1
        if scale == 1e-6:
            assert off is not None                              # the "1e-6" label is drawn
        if off is not None:
            assert not title.overlaps(off), (title, off)
