"""Tuning figures: the GWO convergence (best cost per iteration) of every setting."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from experiments.plots.style import SPARE_COLORS, new_figure, plot_style, save_figure

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure


# ------------------------------------------------------------------------------------- GWO
def plot_convergence(rows: Sequence[Mapping[str, Any]], path: str | Path, *, title: str) -> Figure:
    """GWO convergence (best cost per iteration) of every setting, PNG.

    Parameters
    ----------
    rows : sequence of dict
        One per setting: ``history`` (best cost per iteration, RMSE in deg), ``test``,
        ``iterations``, ``agents``.
    path : str or Path
        PNG to write.
    title : str
        Caption (tuning experiment, plant, Ts).
    """
    with plot_style():
        fig = new_figure((6.6, 4.2))
        ax = fig.add_subplot()
        for k, r in enumerate(rows):
            h = np.asarray(r["history"], dtype=float)
            ax.plot(
                np.arange(1, h.size + 1),
                h,
                marker="." if h.size < 20 else None,
                lw=1.4,
                color=SPARE_COLORS[k % len(SPARE_COLORS)] if k >= 4 else _GWO_COLORS[k],
                label=f"test {r['test']}: {r['iterations']} it × {r['agents']} agents",
            )
        ax.set_xscale("log")
        ax.set_xlabel("iteration (–)")
        ax.set_ylabel("best cost: RMSE (deg)")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(loc="best")
        fig.suptitle(title)
        return save_figure(fig, path)


_GWO_COLORS = ("#4477aa", "#ee6677", "#228833", "#ccbb44")
