"""Matplotlib, set up once for writing figures to files.

Every figure gridmerge draws (training curves, benchmark plots, evaluation
scatters) goes through :func:`pyplot` and :func:`png_bytes`: the headless Agg
backend, and PNGs without a timestamp, so that the same data gives the same
bytes. matplotlib is imported when a figure is drawn, never at import time
(it costs a second of start-up to commands that draw nothing).
"""

from __future__ import annotations

import io


def pyplot():
    """``matplotlib.pyplot`` on the Agg backend (no display needed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def png_bytes(fig, *, dpi: int = 100) -> bytes:
    """The figure as PNG bytes, without the metadata that would change them run to run; closes it."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, metadata={"Software": None})
    pyplot().close(fig)
    return buf.getvalue()
