"""matplotlib without a display, imported only when a plot is asked for."""

from __future__ import annotations


def pyplot():
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt  # noqa: PLC0415

    return plt
