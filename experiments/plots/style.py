"""The one style of every figure: colours, fonts, units on axis labels, the figure factory
and the atomic PNG save, and the small panel helpers the figure families share.

Colours are fixed per joint (:data:`JOINT_COLORS`), plant level (:data:`LEVEL_COLORS`) and
controller (:func:`controller_color`); the reference is a thin black dashed line
(:data:`REFERENCE_STYLE`).  Matplotlib is imported inside the functions.
"""

from __future__ import annotations

import zlib
from collections.abc import Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from experiments.reports import save_png

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

# ------------------------------------------------------------------------------------- style
#: Colour of each joint in every figure (Okabe-Ito blue and vermillion).
JOINT_COLORS: dict[str, str] = {"q1": "#0072b2", "q12": "#d55e00"}
#: How the joints are written on figures.
JOINT_LABELS: dict[str, str] = {"q1": "q₁", "q12": "q₁₂"}
#: The plant levels, coarse to fine.
LEVELS: tuple[str, ...] = ("ts", "bench", "coupled")
#: Colour of each plant level in every figure.
LEVEL_COLORS: dict[str, str] = {"ts": "#009e73", "bench": "#e69f00", "coupled": "#6a3d9a"}
#: How the plant levels are written on figures.
LEVEL_LABELS: dict[str, str] = {"ts": "TS model", "bench": "bench twin", "coupled": "coupled twin"}
LEVEL_SHORT: dict[str, str] = {"ts": "TS", "bench": "bench", "coupled": "coupled"}
#: Fixed colours of the registered controllers; other names get one of :data:`SPARE_COLORS`.
CONTROLLER_COLORS: dict[str, str] = {
    "pid": "#4477aa",
    "pdc": "#ee6677",
    "pdc-article": "#228833",
    "pdc-ff": "#aa3377",
}
SPARE_COLORS: tuple[str, ...] = ("#ccbb44", "#66ccee", "#997700", "#bb5566", "#004488", "#777777")
#: The reference (desired) signal: thin black dashes, drawn over the measured lines.
REFERENCE_STYLE: dict[str, Any] = {"color": "black", "ls": "--", "lw": 1.0, "zorder": 3}
#: A measured (plant) signal: solid, a little heavier than the reference.
MEASURED_STYLE: dict[str, Any] = {"ls": "-", "lw": 1.3}
#: Shade of the scoring window on time axes.
WINDOW_STYLE: dict[str, Any] = {"color": "0.92", "zorder": 0, "lw": 0}
#: One font / size set for every figure (Matplotlib rc keys).
RC: dict[str, Any] = {
    "font.family": "DejaVu Sans",
    "font.size": 9.0,
    "axes.titlesize": 9.5,
    "axes.labelsize": 9.0,
    "xtick.labelsize": 8.0,
    "ytick.labelsize": 8.0,
    "legend.fontsize": 7.5,
    "figure.titlesize": 10.0,
    "axes.grid": True,
    "grid.alpha": 0.35,
    "grid.linewidth": 0.6,
    "axes.xmargin": 0.0,
    "axes.ymargin": 0.06,
    "legend.framealpha": 0.85,
    "savefig.dpi": 120,
}
DPI = 120

#: Units of known quantities (last component of a dotted key, or the whole key).
_UNITS: dict[str, str] = {
    "payload.mass": "payload mass (kg)",
    "mass": "mass (kg)",
    "Ts": "Ts (s)",
    "duration": "duration (s)",
    "kp": "kp (PWM counts/rad)",
    "ki": "ki (PWM counts/(rad·s))",
    "kd": "kd (PWM counts/(rad/s))",
    "rms_mm": "handle RMS error (mm)",
    "max_mm": "handle max error (mm)",
    "peak_current_a": "peak current (A)",
    "max_abs_pwm": "max |PWM| (PWM counts)",
    "saturated_fraction": "PWM saturated (fraction of ticks)",
    "max_loop_gap_m": "max loop gap (m)",
    "final_temperature_c": "final winding temperature (°C)",
    "wall_s": "wall time (s)",
    "friction.coulomb": "Coulomb friction (N·m)",
    "friction.static": "static friction (N·m)",
    "friction.viscous": "viscous friction (N·m·s/rad)",
    "driver.deadzone": "driver dead zone (PWM counts)",
    "driver.supply_voltage": "supply voltage (V)",
    "driver.pwm_max": "PWM limit (PWM counts)",
    "motor.resistance": "winding resistance (Ω)",
    "motor.motor_constant": "motor constant (N·m/A)",
    "motor.gear_ratio": "gear ratio (–)",
    "motor.rotor_inertia": "rotor inertia (kg·m²)",
    "motor.ambient_temperature": "ambient temperature (°C)",
    "counterweight.mass": "counterweight mass (kg)",
    "counterweight.distance": "counterweight distance (m)",
    "tilt.angle": "plane tilt (rad)",
    "physics.timestep": "physics timestep (s)",
}
_SUFFIX_UNITS: tuple[tuple[str, str], ...] = (
    ("_mm", "mm"),
    ("_deg", "deg"),
    ("_kg", "kg"),
    ("_a", "A"),
    ("_c", "°C"),
    ("_s", "s"),
    ("_m", "m"),
    ("_v", "V"),
    ("_pwm", "PWM counts"),
    ("_pct", "%"),
)


def controller_color(name: str) -> str:
    """Colour of controller ``name``, the same in every figure and every session.

    Registered controllers have fixed colours (:data:`CONTROLLER_COLORS`); any other name maps
    to a spare colour through a CRC-32 of the name (stable, unlike Python's ``hash``).
    """
    name = str(name)
    if name in CONTROLLER_COLORS:
        return CONTROLLER_COLORS[name]
    return SPARE_COLORS[zlib.crc32(name.encode()) % len(SPARE_COLORS)]


def axis_label(key: str) -> str:
    """Axis label with its unit for a case parameter or metric path.

    ``"payload.mass"`` -> ``"payload mass (kg)"``; ``"metrics.handle_error_mm.rms_mm"`` ->
    ``"handle RMS error (mm)"``; ``"metrics.joint_rmse_deg.q1"`` -> ``"joint RMSE q₁ (deg)"``.
    A key whose unit cannot be inferred is labelled dimensionless, ``"(–)"``.
    """
    parts = [p for p in str(key).split(".") if p not in ("metrics", "case", "safety")]
    whole = ".".join(parts)
    if whole in _UNITS:
        return _UNITS[whole]
    if len(parts) >= 2 and parts[-1] in JOINT_LABELS:
        quantity, joint = parts[-2], JOINT_LABELS[parts[-1]]
        if quantity == "joint_rmse_deg":
            return f"joint RMSE {joint} (deg)"
        if quantity == "joint_max_error_deg":
            return f"joint max error {joint} (deg)"
        for suffix, unit in _SUFFIX_UNITS:
            if quantity.endswith(suffix):
                return f"{quantity[: -len(suffix)].replace('_', ' ')} {joint} ({unit})"
    last = parts[-1] if parts else str(key)
    if last in _UNITS:
        return _UNITS[last]
    for suffix, unit in _SUFFIX_UNITS:
        if last.endswith(suffix) and len(last) > len(suffix):
            return f"{last[: -len(suffix)].replace('_', ' ')} ({unit})"
    return f"{whole.replace('_', ' ')} (–)"


@contextmanager
def plot_style():
    """Context manager: Matplotlib's rc settings of every figure of the project (:data:`RC`)."""
    import matplotlib

    with matplotlib.rc_context(RC):
        yield


def new_figure(figsize: tuple[float, float]) -> Figure:
    """A new constrained-layout :class:`matplotlib.figure.Figure` of ``figsize`` (in), without
    ``pyplot``."""
    from matplotlib.figure import Figure

    return Figure(figsize=figsize, layout="constrained")


def save_figure(fig: Figure, path: str | Path) -> Figure:
    """Save ``fig`` as a PNG at :data:`DPI`, atomically (:func:`experiments.reports.save_png`);
    returns ``fig``."""
    save_png(fig, Path(path), dpi=DPI)
    return fig


# ---------------------------------------------------------------------------- panel helpers
def shade_window(ax: Axes, window: tuple[float, float | None] | None, t: NDArray) -> None:
    """Shade the scoring window ``(start, stop)`` in s on a time axis (``stop`` None: to
    ``t[-1]``)."""
    if window is None or not len(t):
        return
    start, stop = window
    ax.axvspan(start, t[-1] if stop is None else stop, **WINDOW_STYLE)


def in_window(t: NDArray, window: tuple[float, float | None] | None) -> NDArray[np.bool_]:
    """Mask of the times ``t`` (s) inside the scoring window (all of them for no window)."""
    if window is None:
        return np.ones(t.shape, dtype=bool)
    start, stop = window
    sel = t >= start
    if stop is not None:
        sel &= t < stop
    return sel


def rms(x: NDArray) -> float:
    """Root mean square of ``x`` (its unit); NaN for an empty array."""
    x = np.asarray(x, dtype=float)
    return float(np.sqrt(np.mean(x * x))) if x.size else float("nan")


def joint_label(name: str) -> str:
    """The axis label of joint ``name`` (:data:`JOINT_LABELS`, else the name)."""
    return JOINT_LABELS.get(name, name)


def joint_color(name: str, j: int) -> str:
    """The colour of joint ``name`` (:data:`JOINT_COLORS`), else spare colour ``j``."""
    if name in JOINT_COLORS:
        return JOINT_COLORS[name]
    return SPARE_COLORS[j % len(SPARE_COLORS)]


def figure_legend(
    fig: Figure, lines: Sequence[tuple[str, dict[str, Any]]], window: Any, ncol: int | None = None
) -> None:
    """One legend for the whole figure, under the caption: proxies for the given line styles."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    handles: list[Any] = [Line2D([], [], **style) for _, style in lines]
    labels = [label for label, _ in lines]
    if window is not None:
        handles.append(Patch(facecolor=WINDOW_STYLE["color"], edgecolor="0.7"))
        labels.append("scored window")
    fig.legend(
        handles,
        labels,
        loc="outside lower center",
        ncol=ncol or len(handles),
        frameon=False,
        fontsize=8,
    )


def rms_title(head: str, items: Sequence[tuple[str, float]], unit: str) -> str:
    """Panel title with the scored RMS of each line on a second line."""
    if not items:
        return head
    body = ", ".join(f"{name} {v:.3g}" for name, v in items)
    return f"{head}\nRMS (scored): {body} {unit}"


def two_lines(title: str | None, caption: str) -> str:
    """``title`` and ``caption`` on two lines (the caption alone without a title)."""
    return f"{title}\n{caption}" if title else caption


def handle_axes(ax: Axes) -> None:
    """Equal-aspect axes of the handle's path, labelled in mm."""
    ax.set_aspect("equal", adjustable="box")
    ax.margins(0.05)
    ax.set_xlabel("handle x (mm)")
    ax.set_ylabel("handle y (mm)")
