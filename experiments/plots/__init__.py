"""The project's figures, one package in one style (the article's manner), split by family.

Style
-----
* One colour per joint (:data:`JOINT_COLORS`), per plant level (:data:`LEVEL_COLORS`: the TS
  model, the bench twin, the coupled twin) and per controller (:func:`controller_color`), the same
  in every figure; the reference is always a thin black dashed line (:data:`REFERENCE_STYLE`).
* Units on every axis label (deg, mm, s, PWM counts, A, °C); ranges fitted to the data.
* Every figure's caption names controller, plant, payload, Ts and the scoring window, taken from
  the record's metadata (:func:`run_caption`); the scoring window is shaded on time axes.
* Every function saves a PNG atomically (:func:`experiments.reports.save_png`) and returns the
  :class:`matplotlib.figure.Figure`.  Figures are built without ``pyplot`` (no global state, no
  figure to close); Matplotlib is imported inside the functions, so importing this package is
  cheap.

Modules
-------
:mod:`~experiments.plots.style`
    Colours, fonts, axis labels with units, the figure factory and atomic save, panel helpers.
:mod:`~experiments.plots.records`
    What a figure reads from a run record: plant level, scoring window, caption, joint series.
:mod:`~experiments.plots.tracking`
    :func:`plot_tracking` (Figs 15-26: position vs reference, error, PWM per joint),
    :func:`plot_levels` (the three plant levels overlaid), :func:`plot_coupled_vs_decoupled`
    (joint errors and handle path of the three levels on one page).
:mod:`~experiments.plots.sweeps`
    :func:`plot_sweep` and :func:`plot_heatmap` (metrics over swept parameters).
:mod:`~experiments.plots.identification`
    :func:`plot_learning_data` (Fig. 12), :func:`plot_memberships` and :func:`plot_surfaces`
    (the ANFIS/TS model in the article's units, cf. Table 4 and Fig. 14),
    :func:`plot_calibration_fit` (the bench twin against its record).
:mod:`~experiments.plots.tuning`
    :func:`plot_convergence` (GWO best cost per iteration).

The figures of one experiment (readings, deferred validation, Monte-Carlo distributions,
patient, faults) live beside that experiment, which holds their data, and draw with this
package's figure factory, atomic save and rc context (:func:`new_figure`, :func:`save_figure`,
:func:`plot_style`, importable from here).  Every public name is importable from
``experiments.plots``.
"""

from __future__ import annotations

from experiments.plots.identification import (
    plot_calibration_fit,
    plot_learning_data,
    plot_memberships,
    plot_surfaces,
)
from experiments.plots.records import (
    join_joint_records,
    level_joints,
    record_level,
    run_caption,
    scoring_window,
)
from experiments.plots.style import (
    CONTROLLER_COLORS,
    DPI,
    JOINT_COLORS,
    JOINT_LABELS,
    LEVEL_COLORS,
    LEVEL_LABELS,
    LEVEL_SHORT,
    LEVELS,
    MEASURED_STYLE,
    RC,
    REFERENCE_STYLE,
    WINDOW_STYLE,
    axis_label,
    controller_color,
    new_figure,
    plot_style,
    save_figure,
)
from experiments.plots.sweeps import plot_heatmap, plot_sweep
from experiments.plots.tracking import (
    plot_coupled_vs_decoupled,
    plot_levels,
    plot_tracking,
    tracking_figure,
)
from experiments.plots.tuning import plot_convergence

__all__ = [
    "CONTROLLER_COLORS",
    "DPI",
    "JOINT_COLORS",
    "JOINT_LABELS",
    "LEVELS",
    "LEVEL_COLORS",
    "LEVEL_LABELS",
    "LEVEL_SHORT",
    "MEASURED_STYLE",
    "RC",
    "REFERENCE_STYLE",
    "WINDOW_STYLE",
    "axis_label",
    "controller_color",
    "join_joint_records",
    "level_joints",
    "new_figure",
    "plot_calibration_fit",
    "plot_convergence",
    "plot_coupled_vs_decoupled",
    "plot_heatmap",
    "plot_learning_data",
    "plot_levels",
    "plot_memberships",
    "plot_style",
    "plot_surfaces",
    "plot_sweep",
    "plot_tracking",
    "record_level",
    "run_caption",
    "save_figure",
    "scoring_window",
    "tracking_figure",
]
