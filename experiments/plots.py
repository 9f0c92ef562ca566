"""The project's one plotting module: every figure in one style (the article's manner).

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
  figure to close); Matplotlib is imported inside the functions, so importing this module is cheap.

Figures
-------
:func:`plot_tracking` (Figs 15-26: position vs reference, error, PWM per joint),
:func:`plot_levels` (the three plant levels overlaid), :func:`plot_coupled_vs_decoupled` (joint
errors and handle path of the three levels on one page), :func:`plot_sweep` and
:func:`plot_heatmap` (metrics over swept parameters), :func:`plot_memberships` and
:func:`plot_surfaces` (the ANFIS/TS model in the article's units, cf. Table 4 and Fig. 14),
:func:`plot_convergence` (GWO best cost per iteration), :func:`plot_learning_data` (Fig. 12).
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Iterable, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from experiments.reports import save_png
from twin.kinematics import DEFAULT_GEOMETRY, Geometry, forward
from twin.record import RunRecord
from twin.units import rad_to_deg

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from identification.data_io import IOData
    from identification.ts_model import TSModel

__all__ = [
    "JOINT_COLORS",
    "JOINT_LABELS",
    "LEVELS",
    "LEVEL_COLORS",
    "LEVEL_LABELS",
    "MEASURED_STYLE",
    "RC",
    "REFERENCE_STYLE",
    "axis_label",
    "controller_color",
    "join_joint_records",
    "plot_calibration_fit",
    "plot_convergence",
    "plot_coupled_vs_decoupled",
    "plot_heatmap",
    "plot_learning_data",
    "plot_levels",
    "plot_memberships",
    "plot_surfaces",
    "plot_sweep",
    "plot_tracking",
    "record_level",
    "run_caption",
    "scoring_window",
    "tracking_figure",
]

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
#: Fixed colours of the registered controllers; other names get one of :data:`_SPARE_COLORS`.
CONTROLLER_COLORS: dict[str, str] = {
    "pid": "#4477aa",
    "pdc": "#ee6677",
    "pdc-article": "#228833",
    "pdc-ff": "#aa3377",
}
_SPARE_COLORS: tuple[str, ...] = ("#ccbb44", "#66ccee", "#997700", "#bb5566", "#004488", "#777777")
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
    return _SPARE_COLORS[zlib.crc32(name.encode()) % len(_SPARE_COLORS)]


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
def _style():
    import matplotlib

    with matplotlib.rc_context(RC):
        yield


def _figure(figsize: tuple[float, float]) -> Figure:
    from matplotlib.figure import Figure

    return Figure(figsize=figsize, layout="constrained")


def _save(fig: Figure, path: str | Path) -> Figure:
    save_png(fig, Path(path), dpi=DPI)
    return fig


# ----------------------------------------------------------------------------- record meta
def _spec(meta: Mapping[str, Any]) -> Mapping[str, Any]:
    spec = meta.get("spec")
    return spec if isinstance(spec, Mapping) else {}


def record_level(record: RunRecord) -> str | None:
    """Plant level of a record (``"ts"``, ``"bench"``, ``"coupled"``), or ``None`` if unknown.

    From the run spec (``meta["spec"]["plant"]``) when present, else from the plant class and
    scene the loop recorded (``TSPlant``; ``MujocoPlant`` with scene ``"bench"`` / ``"coupled"``).
    """
    meta = record.meta
    plant = _spec(meta).get("plant")
    if plant in LEVELS:
        return str(plant)
    if meta.get("plant") in LEVELS:
        return str(meta["plant"])
    if meta.get("plant") == "TSPlant":
        return "ts"
    scene = meta.get("scene")
    if scene in ("bench", "coupled"):
        return str(scene)
    return None


def _controller_name(meta: Mapping[str, Any]) -> str | None:
    name = _spec(meta).get("controller")
    if name is None and isinstance(meta.get("job"), Mapping):
        name = meta["job"].get("controller")
    return str(name) if name is not None else meta.get("controller")


def _payload_kg(meta: Mapping[str, Any]) -> float | None:
    for cfg in (
        _spec(meta).get("twin"),
        meta.get("plant_config"),
        meta.get("job", {}).get("twin_config") if isinstance(meta.get("job"), Mapping) else None,
    ):
        if isinstance(cfg, Mapping) and isinstance(cfg.get("payload"), Mapping):
            mass = cfg["payload"].get("mass")
            if mass is not None:
                return float(mass)
    return None


def _Ts(meta: Mapping[str, Any]) -> float | None:
    ts = _spec(meta).get("Ts", meta.get("Ts"))
    return float(ts) if ts is not None else None


def scoring_window(record: RunRecord) -> tuple[float, float | None] | None:
    """The scoring window ``(start, stop)`` in s of a record (``stop`` None = to the end).

    From ``meta["score_window_s"]`` (the resolved window a run spec writes), else
    ``meta["spec"]["score_start"/"score_stop"]``, else ``meta["score_start"/"score_stop"]``;
    ``None`` when the record does not say.
    """
    resolved = record.meta.get("score_window_s")
    if isinstance(resolved, Sequence) and len(resolved) == 2 and resolved[0] is not None:
        return float(resolved[0]), (float(resolved[1]) if resolved[1] is not None else None)
    for src in (_spec(record.meta), record.meta):
        if src.get("score_start") is not None:
            stop = src.get("score_stop")
            return float(src["score_start"]), (float(stop) if stop is not None else None)
    return None


def _window_text(window: tuple[float, float | None] | None, end: float | None = None) -> str:
    if window is None:
        return ""
    start, stop = window
    if stop is None and end is None:
        return f"scored from {start:.3g} s to the end"
    return f"scored {start:.3g}–{stop if stop is not None else end:.3g} s"


def run_caption(
    record: RunRecord,
    *,
    window: tuple[float, float | None] | None = None,
    level: bool = True,
    controller: bool = True,
) -> str:
    """One-line caption of a run from its metadata: controller, plant, payload, Ts, window.

    Absent keys are left out.  ``window`` overrides :func:`scoring_window`.
    """
    meta = record.meta
    parts = []
    name = _controller_name(meta)
    if controller and name:
        parts.append(f"controller {name}")
    lvl = record_level(record)
    if level and lvl:
        parts.append(LEVEL_LABELS[lvl])
    mass = _payload_kg(meta)
    if mass is not None and lvl != "ts":
        parts.append(f"payload {mass:g} kg")
    ts = _Ts(meta)
    if ts is not None:
        parts.append(f"Ts = {ts:g} s")
    win = window if window is not None else scoring_window(record)
    end = float(record.t[-1] + (ts or 0.0)) if len(record.t) else None
    if win is not None:
        parts.append(_window_text(win, end))
    if meta.get("failed"):
        parts.append(f"ABORTED at t = {end:.3g} s" if end is not None else "ABORTED")
    return " · ".join(parts)


def _shade_window(ax: Axes, window: tuple[float, float | None] | None, t: NDArray) -> None:
    if window is None or not len(t):
        return
    start, stop = window
    ax.axvspan(start, t[-1] if stop is None else stop, **WINDOW_STYLE)


def _in_window(t: NDArray, window: tuple[float, float | None] | None) -> NDArray[np.bool_]:
    if window is None:
        return np.ones(t.shape, dtype=bool)
    start, stop = window
    sel = t >= start
    if stop is not None:
        sel &= t < stop
    return sel


def _rms(x: NDArray) -> float:
    x = np.asarray(x, dtype=float)
    return float(np.sqrt(np.mean(x * x))) if x.size else float("nan")


def _joint_label(name: str) -> str:
    return JOINT_LABELS.get(name, name)


def _joint_color(name: str, j: int) -> str:
    if name in JOINT_COLORS:
        return JOINT_COLORS[name]
    return _SPARE_COLORS[j % len(_SPARE_COLORS)]


# ------------------------------------------------------------------------------ joint series
class _JointSeries:
    """One joint of one run: time (s), reference and measured angle (deg), PWM (counts)."""

    def __init__(self, t: NDArray, ref: NDArray, meas: NDArray, pwm: NDArray | None) -> None:
        self.t, self.ref, self.meas, self.pwm = t, ref, meas, pwm

    @property
    def err(self) -> NDArray:
        return self.ref - self.meas


def _series(record: RunRecord, j: int) -> _JointSeries:
    if "q_meas" not in record or "q_ref" not in record:
        raise ValueError(
            f"record needs channels 'q_ref' and 'q_meas' to plot tracking; it has "
            f"{sorted(record.channels)}"
        )
    q_ref, q_meas = np.asarray(record["q_ref"]), np.asarray(record["q_meas"])
    if q_meas.ndim != 2:
        raise ValueError(
            f"q_meas has shape {q_meas.shape}; plot one twin at a time (split a batched record "
            "with twin.batch.split_record)"
        )
    pwm = np.asarray(record["pwm"])[:, j] if "pwm" in record else None
    return _JointSeries(record.t, rad_to_deg(q_ref[:, j]), rad_to_deg(q_meas[:, j]), pwm)


def _single_joint_name(record: RunRecord, fallback: str) -> str:
    spec_joint = _spec(record.meta).get("joint")
    if spec_joint is not None:
        return str(spec_joint)
    if record.meta.get("joint") is not None:
        return str(record.meta["joint"])
    if len(record.joint_names) == 1 and record.joint_names[0] in JOINT_LABELS:
        return record.joint_names[0]
    return fallback


def _level_joints(value: Any, joint_names: Sequence[str]) -> dict[str, tuple[RunRecord, int]]:
    """Normalise one level's value to ``{joint name: (record, column)}``.

    A level is a two-joint record (coupled twin), or one single-joint record per joint (the
    decoupled levels): a mapping joint -> record, or a sequence in ``joint_names`` order.
    """
    if isinstance(value, RunRecord):
        if len(value.joint_names) == 1 and len(joint_names) > 1:
            name = _single_joint_name(value, joint_names[0])
            return {name: (value, 0)}
        return {n: (value, j) for j, n in enumerate(value.joint_names)}
    if isinstance(value, Mapping):
        return {str(n): (rec, 0) for n, rec in value.items()}
    if isinstance(value, Iterable):
        recs = list(value)
        positional = [joint_names[k] if k < len(joint_names) else f"j{k}" for k in range(len(recs))]
        names = [_single_joint_name(r, p) for r, p in zip(recs, positional, strict=True)]
        if len(set(names)) < len(names):  # records that all call their joint "q1": by position
            names = positional
        return {n: (r, 0) for n, r in zip(names, recs, strict=True)}
    raise TypeError(f"a plant level must be a RunRecord, a list or a dict of them, got {value!r}")


def join_joint_records(records: Mapping[str, RunRecord]) -> RunRecord:
    """Join single-joint records (one per joint, same time base) into one multi-joint record.

    Parameters
    ----------
    records : mapping of joint name to RunRecord
        Each a single-joint run (a decoupled plant level), keyed by the joint it tracked.

    Returns
    -------
    RunRecord
        Per-joint channels stacked in the mapping's order; ``meta`` of the first record with
        ``joint_names`` replaced.
    """
    names = list(records)
    recs = [records[n] for n in names]
    if not recs:
        raise ValueError("no records to join")
    t = recs[0].t
    for n, r in zip(names, recs, strict=True):
        if len(r.joint_names) not in (0, 1):
            raise ValueError(f"record for joint {n!r} has joints {r.joint_names}; need one")
        if r.t.shape != t.shape or not np.allclose(r.t, t):
            raise ValueError(f"record for joint {n!r} is on another time base than {names[0]!r}")
    common = set.intersection(*(set(r.channels) for r in recs))
    channels = {}
    for ch in sorted(common):
        arrs = [np.asarray(r[ch]) for r in recs]
        if all(a.ndim == 2 and a.shape[1] == 1 for a in arrs):
            channels[ch] = np.concatenate(arrs, axis=1)
    meta = dict(recs[0].meta)
    meta["joint_names"] = names
    return RunRecord(t=t.copy(), channels=channels, meta=meta)


def _levels_in_order(records_by_level: Mapping[str, Any]) -> list[str]:
    unknown = [k for k in records_by_level if k not in LEVELS]
    if unknown:
        raise ValueError(f"unknown plant level(s) {unknown}; valid levels: {list(LEVELS)}")
    if not records_by_level:
        raise ValueError(f"no plant levels given; valid levels: {list(LEVELS)}")
    return [lvl for lvl in LEVELS if lvl in records_by_level]


def _first_record(value: Any) -> RunRecord:
    if isinstance(value, RunRecord):
        return value
    if isinstance(value, Mapping):
        return next(iter(value.values()))
    return next(iter(value))


# --------------------------------------------------------------------------------- tracking
def plot_tracking(
    record: RunRecord,
    path: str | Path,
    *,
    title: str | None = None,
    window: tuple[float, float | None] | None = None,
) -> Figure:
    """Tracking of one run in the manner of the article's Figs 15-26, saved as PNG.

    One column per joint: angle vs its reference (deg), error (deg), PWM command (counts) over
    time (s); each joint has its own colour in every panel (:data:`JOINT_COLORS`).  A run with a
    handle (the coupled twin) gets a last column with the handle path vs the reference (mm), and
    with a patient at the handle the interaction force on the hand (N) under it.

    Parameters
    ----------
    record : RunRecord
        Needs ``q_ref`` and ``q_meas``; ``pwm``, ``handle_xy`` and ``handle_ref_xy`` if present.
    path : str or Path
        PNG to write (atomically).
    title : str, optional
        First caption line; the second is :func:`run_caption`.
    window : (start, stop), optional
        Scoring window (s), shaded; default from the record's metadata.
    """
    names = list(record.joint_names) or ["q1"]
    window = window if window is not None else scoring_window(record)
    has_xy = "handle_xy" in record and "handle_ref_xy" in record
    ncols = len(names) + (1 if has_xy else 0)
    with _style():
        fig = _figure((3.6 * ncols + 0.4, 7.2))
        grid = fig.add_gridspec(3, ncols)
        legend: list[tuple[str, dict[str, Any]]] = [("reference", REFERENCE_STYLE)]
        for j, name in enumerate(names):
            s = _series(record, j)
            color = _joint_color(name, j)
            lab = _joint_label(name)
            sel = _in_window(s.t, window)
            ax = fig.add_subplot(grid[0, j])
            _shade_window(ax, window, s.t)
            ax.plot(s.t, s.ref, **REFERENCE_STYLE, label=f"{lab} reference")
            ax.plot(s.t, s.meas, color=color, **MEASURED_STYLE, label=f"{lab} measured")
            ax.set_ylabel(f"{lab} angle (deg)")
            ax.set_title(f"{lab}: position vs reference")
            legend.append((f"{lab} measured", {"color": color, **MEASURED_STYLE}))
            ax = fig.add_subplot(grid[1, j])
            _shade_window(ax, window, s.t)
            ax.axhline(0.0, color="0.5", lw=0.6)
            ax.plot(s.t, s.err, color=color, **MEASURED_STYLE, label=f"{lab} error")
            ax.set_ylabel(f"{lab} error (deg)")
            ax.set_title(
                _rms_title(f"{lab}: error (reference − measured)", [(lab, _rms(s.err[sel]))], "deg")
            )
            ax = fig.add_subplot(grid[2, j])
            _shade_window(ax, window, s.t)
            if s.pwm is not None:
                ax.step(s.t, s.pwm, where="post", color=color, lw=1.0, label=f"{lab} PWM")
            ax.set_ylabel(f"{lab} command (PWM counts)")
            ax.set_xlabel("time (s)")
            ax.set_title(f"{lab}: controller output")
        force = "interaction_force" in record
        if has_xy:
            ax = fig.add_subplot(grid[:2, -1] if force else grid[:, -1])
            _handle_axes(ax)
            ax.plot(*(record["handle_ref_xy"].T * 1e3), **REFERENCE_STYLE, label="reference")
            xy = np.asarray(record["handle_xy"]) * 1e3
            ax.plot(
                xy[:, 0], xy[:, 1], color=LEVEL_COLORS["coupled"], **MEASURED_STYLE, label="handle"
            )
            ax.plot(*xy[0], "o", color=LEVEL_COLORS["coupled"], ms=4, label="start")
            sel = _in_window(record.t, window)
            e = np.linalg.norm(xy - np.asarray(record["handle_ref_xy"]) * 1e3, axis=1)
            ax.set_title(
                _rms_title(
                    "handle path (whole run, start ●)", [("|p − p_ref|", _rms(e[sel]))], "mm"
                )
            )
            legend.append(("handle", {"color": LEVEL_COLORS["coupled"], **MEASURED_STYLE}))
        if has_xy and force:  # a patient at the handle: what the hand felt
            ax = fig.add_subplot(grid[2, -1])
            _shade_window(ax, window, record.t)
            F = np.asarray(record["interaction_force"])
            mag = np.linalg.norm(F, axis=1)
            ax.plot(record.t, mag, color="#d6336c", **MEASURED_STYLE, label="|F|")
            ax.plot(record.t, F[:, 0], color="#d6336c", lw=0.7, ls="--", label="Fx")
            ax.plot(record.t, F[:, 1], color="#d6336c", lw=0.7, ls=":", label="Fy")
            ax.set_ylabel("force on the hand (N)")
            ax.set_xlabel("time (s)")
            sel = _in_window(record.t, window)
            ax.set_title(
                _rms_title("interaction force |F| (--- x, ··· y)", [("|F|", _rms(mag[sel]))], "N")
            )
        fig.suptitle(_two_lines(title, run_caption(record, window=window)))
        _fig_legend(fig, legend, window)
        return _save(fig, path)


def tracking_figure(record: RunRecord, path: Path, *, title: str = "") -> None:
    """The tracking figure of a record (:func:`plot_tracking`) written to ``path``, closed."""
    import matplotlib.pyplot as plt

    plt.close(plot_tracking(record, path, title=title or None))


def _fig_legend(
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


def _rms_title(head: str, items: Sequence[tuple[str, float]], unit: str) -> str:
    """Panel title with the scored RMS of each line on a second line."""
    if not items:
        return head
    body = ", ".join(f"{name} {v:.3g}" for name, v in items)
    return f"{head}\nRMS (scored): {body} {unit}"


def _two_lines(title: str | None, caption: str) -> str:
    return f"{title}\n{caption}" if title else caption


def _handle_axes(ax: Axes) -> None:
    ax.set_aspect("equal", adjustable="box")
    ax.margins(0.05)
    ax.set_xlabel("handle x (mm)")
    ax.set_ylabel("handle y (mm)")


# ------------------------------------------------------------------------------ plant levels
def _level_legend(levels: Sequence[str]) -> list[tuple[str, dict[str, Any]]]:
    return [("reference", REFERENCE_STYLE)] + [
        (LEVEL_LABELS[lvl], {"color": LEVEL_COLORS[lvl], **MEASURED_STYLE}) for lvl in levels
    ]


def _levels_caption(records_by_level: Mapping[str, Any], window) -> str:
    first = _first_record(records_by_level[_levels_in_order(records_by_level)[0]])
    parts = []
    name = _controller_name(first.meta)
    if name:
        parts.append(f"controller {name}")
    parts.append(" / ".join(LEVEL_LABELS[lvl] for lvl in _levels_in_order(records_by_level)))
    if "coupled" in records_by_level:
        mass = _payload_kg(_first_record(records_by_level["coupled"]).meta)
        if mass is not None:
            parts.append(f"payload {mass:g} kg (coupled)")
    ts = _Ts(first.meta)
    if ts is not None:
        parts.append(f"Ts = {ts:g} s")
    if window is not None:
        parts.append(_window_text(window, float(first.t[-1] + (ts or 0.0))))
    return " · ".join(parts)


def _collect_levels(records_by_level: Mapping[str, Any], joint_names: Sequence[str] | None):
    levels = _levels_in_order(records_by_level)
    if joint_names is None:
        joint_names = ["q1", "q12"]
        if "coupled" in records_by_level and isinstance(records_by_level["coupled"], RunRecord):
            joint_names = list(records_by_level["coupled"].joint_names) or joint_names
    per_level = {lvl: _level_joints(records_by_level[lvl], joint_names) for lvl in levels}
    window = None
    for lvl in levels:
        for rec, _ in per_level[lvl].values():
            window = window or scoring_window(rec)
    return levels, list(joint_names), per_level, window


def plot_levels(
    records_by_level: Mapping[str, Any],
    path: str | Path,
    *,
    title: str | None = None,
    window: tuple[float, float | None] | None = None,
    joint_names: Sequence[str] | None = None,
) -> Figure:
    """The plant levels overlaid per joint: position, error and PWM (article Figs 15-26), PNG.

    Parameters
    ----------
    records_by_level : mapping
        ``{"ts" | "bench" | "coupled": level}``; a level is a two-joint RunRecord (the coupled
        twin) or its single-joint records, one per joint (a list in ``joint_names`` order, or a
        mapping joint -> record; a single-joint record's joint is read from
        ``meta["spec"]["joint"]`` when the list is shorter).
    path : str or Path
        PNG to write.
    title : str, optional
        First caption line.
    window : (start, stop), optional
        Scoring window (s); default from the records' metadata.
    joint_names : sequence of str, optional
        Joints (columns); default those of the coupled record, else ``("q1", "q12")``.
    """
    levels, names, per_level, win = _collect_levels(records_by_level, joint_names)
    window = window if window is not None else win
    with _style():
        fig = _figure((4.2 * len(names) + 0.4, 7.6))
        grid = fig.add_gridspec(3, len(names))
        for j, name in enumerate(names):
            lab = _joint_label(name)
            axes = [fig.add_subplot(grid[r, j]) for r in range(3)]
            ref_done = False
            rms_items = []
            for lvl in levels:
                if name not in per_level[lvl]:
                    continue
                rec, col = per_level[lvl][name]
                s = _series(rec, col)
                color = LEVEL_COLORS[lvl]
                sel = _in_window(s.t, window)
                rms_items.append((LEVEL_SHORT[lvl], _rms(s.err[sel])))
                if not ref_done:
                    for ax in axes:
                        _shade_window(ax, window, s.t)
                    axes[0].plot(s.t, s.ref, **REFERENCE_STYLE, label="reference")
                    axes[1].axhline(0.0, color="0.5", lw=0.6)
                    ref_done = True
                axes[0].plot(s.t, s.meas, color=color, **MEASURED_STYLE, label=LEVEL_LABELS[lvl])
                axes[1].plot(s.t, s.err, color=color, **MEASURED_STYLE, label=LEVEL_LABELS[lvl])
                if s.pwm is not None:
                    axes[2].step(
                        s.t, s.pwm, where="post", color=color, lw=1.0, label=LEVEL_LABELS[lvl]
                    )
            axes[0].set_ylabel(f"{lab} angle (deg)")
            axes[0].set_title(f"{lab}: position vs reference")
            axes[1].set_ylabel(f"{lab} error (deg)")
            axes[1].set_title(_rms_title(f"{lab}: error (reference − measured)", rms_items, "deg"))
            axes[2].set_ylabel(f"{lab} command (PWM counts)")
            axes[2].set_title(f"{lab}: controller output")
            axes[2].set_xlabel("time (s)")
        fig.suptitle(_two_lines(title, _levels_caption(records_by_level, window)))
        _fig_legend(fig, _level_legend(levels), window)
        return _save(fig, path)


def _level_handle_xy(
    rec: RunRecord | None, parts: dict[str, tuple[RunRecord, int]], geometry: Geometry
) -> tuple[NDArray | None, str]:
    """Handle path (m) of a level: the measured handle, else FK of the measured joint angles."""
    if rec is not None and "handle_xy" in rec:
        xy = np.asarray(rec["handle_xy"])
        if xy.ndim == 2:
            return xy, "measured handle"
    if "q1" in parts and "q12" in parts:
        (r1, c1), (r2, c2) = parts["q1"], parts["q12"]
        n = min(len(r1.t), len(r2.t))
        q1 = np.asarray(r1["q_meas"])[:n, c1]
        q12 = np.asarray(r2["q_meas"])[:n, c2]
        return forward(q1, q12, geometry), "FK of joint angles"
    return None, ""


def plot_coupled_vs_decoupled(
    records_by_level: Mapping[str, Any],
    path: str | Path,
    *,
    title: str | None = None,
    window: tuple[float, float | None] | None = None,
    geometry: Geometry = DEFAULT_GEOMETRY,
) -> Figure:
    """Coupled vs decoupled on one page: joint errors of the levels and their handle paths, PNG.

    Left: the error of each joint (deg) over time for every level, with each level's RMS over the
    scoring window in the legend.  Right: the handle path (mm) of every level against the
    reference (the coupled twin's measured handle; the decoupled levels' handle through forward
    kinematics, :func:`twin.kinematics.forward`, of their measured joint angles), scored window
    only, and the handle error (mm) over time below.

    Parameters are those of :func:`plot_levels`; ``geometry`` are the link lengths of the FK.
    """
    levels, names, per_level, win = _collect_levels(records_by_level, None)
    window = window if window is not None else win
    with _style():
        fig = _figure((11.5, 8.2))
        grid = fig.add_gridspec(len(names) + 1, 2, width_ratios=(1.6, 1.0))
        for j, name in enumerate(names):
            lab = _joint_label(name)
            ax = fig.add_subplot(grid[j, 0])
            ref_done = False
            rms_items = []
            for lvl in levels:
                if name not in per_level[lvl]:
                    continue
                rec, col = per_level[lvl][name]
                s = _series(rec, col)
                sel = _in_window(s.t, window)
                rms_items.append((LEVEL_SHORT[lvl], _rms(s.err[sel])))
                if not ref_done:
                    _shade_window(ax, window, s.t)
                    ax.axhline(0.0, color="0.5", lw=0.6)
                    ref_done = True
                ax.plot(
                    s.t, s.err, color=LEVEL_COLORS[lvl], **MEASURED_STYLE, label=LEVEL_LABELS[lvl]
                )
            ax.set_ylabel(f"{lab} error (deg)")
            ax.set_title(_rms_title(f"{lab}: joint error (reference − measured)", rms_items, "deg"))
        ax_xy = fig.add_subplot(grid[:, 1])
        ax_e = fig.add_subplot(grid[len(names), 0])
        _handle_axes(ax_xy)
        ref_xy = None
        for lvl in levels:
            value = records_by_level[lvl]
            rec = value if isinstance(value, RunRecord) else None
            if rec is not None and "handle_ref_xy" in rec and ref_xy is None:
                ref_xy, ref_t = np.asarray(rec["handle_ref_xy"]), rec.t
        if ref_xy is None:  # decoupled only: the reference handle through FK of the references
            parts = per_level[levels[0]]
            if "q1" in parts and "q12" in parts:
                (r1, c1), (r2, c2) = parts["q1"], parts["q12"]
                ref_xy = forward(
                    np.asarray(r1["q_ref"])[:, c1], np.asarray(r2["q_ref"])[:, c2], geometry
                )
                ref_t = r1.t
        if ref_xy is not None:
            ax_xy.plot(*(ref_xy.T * 1e3), **REFERENCE_STYLE, label="reference")
            ax_e.axhline(0.0, color="0.5", lw=0.6)
            _shade_window(ax_e, window, ref_t)
        handle_rms = []
        hows = []
        for lvl in levels:
            value = records_by_level[lvl]
            rec = value if isinstance(value, RunRecord) and len(value.joint_names) > 1 else None
            xy, how = _level_handle_xy(rec, per_level[lvl], geometry)
            if xy is None:
                continue
            hows.append(f"{LEVEL_SHORT[lvl]}: {how}")
            t = (rec if rec is not None else per_level[lvl][names[0]][0]).t[: len(xy)]
            sel = _in_window(t, window)
            color = LEVEL_COLORS[lvl]
            ax_xy.plot(
                *(xy[sel].T * 1e3),
                color=color,
                **MEASURED_STYLE,
                label=f"{LEVEL_LABELS[lvl]} ({how})",
            )
            if ref_xy is not None:
                n = min(len(xy), len(ref_xy))
                e = np.linalg.norm(xy[:n] - ref_xy[:n], axis=1) * 1e3
                ax_e.plot(t[:n], e, color=color, **MEASURED_STYLE, label=LEVEL_LABELS[lvl])
                handle_rms.append((LEVEL_SHORT[lvl], _rms(e[sel[:n]])))
        head = "handle path (scored window)" if window else "handle path"
        groups: dict[str, list[str]] = {}
        for item in hows:
            lvl_name, how = item.split(": ", 1)
            groups.setdefault(how, []).append(lvl_name)
        how_txt = "; ".join(f"{' and '.join(v)}: {k}" for k, v in groups.items())
        ax_xy.set_title(head + "\n" + how_txt, fontsize=8)
        ax_e.set_xlabel("time (s)")
        ax_e.set_ylabel("handle error (mm)")
        ax_e.set_title(_rms_title("handle error |p − p_ref|", handle_rms, "mm"))
        fig.suptitle(
            _two_lines(title or "Coupled vs decoupled", _levels_caption(records_by_level, window))
        )
        _fig_legend(fig, _level_legend(levels), window)
        return _save(fig, path)


# --------------------------------------------------------------------------------- sweeps
def _lookup(row: Mapping[str, Any], key: str) -> Any:
    """Value of ``key`` in a results row: ``row["case"][key]``, else a dotted path in the row."""
    case = row.get("case")
    if isinstance(case, Mapping) and key in case:
        return case[key]
    if key in row:
        return row[key]
    node: Any = row
    for part in key.split("."):
        if isinstance(node, Mapping) and part in node:
            node = node[part]
        else:
            return None
    return node


def _number(v: Any) -> float | None:
    if isinstance(v, bool) or v is None:
        return None
    try:
        x = float(v)
    except (TypeError, ValueError):
        return None
    return x if math.isfinite(x) else None


def _row_ok(row: Mapping[str, Any]) -> bool:
    return row.get("status", "ok") == "ok"


def plot_sweep(
    rows: Sequence[Mapping[str, Any]],
    *,
    x: str,
    y: str,
    group: str = "controller",
    path: str | Path,
    title: str | None = None,
    xlabel: str | None = None,
    ylabel: str | None = None,
    logy: bool = False,
) -> Figure:
    """A metric against a swept parameter, one line per ``group`` value (controller), PNG.

    Parameters
    ----------
    rows : sequence of dict
        Result rows (``results.jsonl`` of a sweep: ``{"status", "case": {...}, "metrics": {...}}``)
        or flat dicts; ``x``, ``y`` and ``group`` are looked up in ``row["case"]`` first, then as
        dotted paths through the row (``"metrics.handle_error_mm.rms_mm"``).
    x, y, group : str
        Swept parameter, metric and the key whose values get one line each.
    path : str or Path
        PNG to write.
    title : str, optional
        First caption line.
    xlabel, ylabel : str, optional
        Axis labels (default :func:`axis_label` of ``x`` and ``y``, with units).
    logy : bool
        Logarithmic metric axis.

    Rows whose status is not ``"ok"`` (a failed run, or ``"invalid"``: a physics-validity bound
    violated) carry no metric to plot: they are marked as crosses on the x axis and counted in
    the legend, never drawn as a value.  A scored run that exceeded a safety limit
    (``row["safety"]["violations"]``) is ringed in red, the limits named in the legend.
    """
    if not rows:
        raise ValueError("no rows to plot")
    groups: dict[str, list[tuple[float, float]]] = {}
    bad: dict[str, list[tuple[float, str]]] = {}
    flagged: list[tuple[float, float]] = []
    flag_names: set[str] = set()
    for row in rows:
        xv = _number(_lookup(row, x))
        if xv is None:
            raise ValueError(f"row has no numeric {x!r}: {dict(row.get('case', row))}")
        g = str(_lookup(row, group))
        yv = _number(_lookup(row, y)) if _row_ok(row) else None
        if yv is None:
            bad.setdefault(g, []).append((xv, str(row.get("status", "no value"))))
        else:
            groups.setdefault(g, []).append((xv, yv))
            names = _violations(row)
            if names:
                flagged.append((xv, yv))
                flag_names.update(names)
    if not groups:
        raise ValueError(f"no row has a numeric {y!r} with status 'ok'")
    _refuse_repeated_x(rows, x, group)
    with _style():
        fig = _figure((6.4, 4.2))
        ax = fig.add_subplot()
        for g in sorted(set(groups) | set(bad)):
            color = _group_color(group, g)
            pts = sorted(groups.get(g, []))
            if pts:
                xs, ys = np.array(pts).T
                ax.plot(xs, ys, "o-", color=color, lw=1.5, ms=4, label=f"{group} {g}")
            if g in bad:
                xs = [p[0] for p in bad[g]]
                statuses = sorted({p[1] for p in bad[g]})
                ax.plot(
                    xs,
                    np.zeros(len(xs)),
                    "x",
                    color=color,
                    ms=8,
                    mew=2,
                    clip_on=False,
                    transform=ax.get_xaxis_transform(),
                    label=f"{group} {g}: {len(xs)} {'/'.join(statuses)} (no metric)",
                )
        if flagged:
            fx, fy = np.array(flagged).T
            ax.plot(fx, fy, "o", ms=11, mfc="none", mec="#cc0000", mew=1.4, zorder=4,
                    label=f"safety limit exceeded: {', '.join(sorted(flag_names))}")  # fmt: skip
        if logy:
            ax.set_yscale("log")
        ax.margins(x=0.04)
        ax.set_xlabel(xlabel or axis_label(x))
        ax.set_ylabel(ylabel or axis_label(y))
        ax.legend(loc="best")
        fig.suptitle(_two_lines(title, _rows_caption(rows, exclude=(x, group))))
        return _save(fig, path)


def _violations(row: Mapping[str, Any]) -> list[str]:
    """Names of the safety limits a result row's run exceeded (``row["safety"]["violations"]``)."""
    safety = row.get("safety")
    if not isinstance(safety, Mapping):
        return []
    return [
        str(v.get("name", "?")) for v in safety.get("violations") or [] if isinstance(v, Mapping)
    ]


def _group_color(group: str, value: str) -> str:
    """A plant level keeps its level colour; anything else is coloured as a controller name."""
    if group.split(".")[-1] == "plant" and value in LEVEL_COLORS:
        return LEVEL_COLORS[value]
    return controller_color(value)


def _refuse_repeated_x(rows: Sequence[Mapping[str, Any]], x: str, group: str) -> None:
    """A line per group needs one row per x: name the other varying parameters otherwise."""
    seen: dict[tuple[str, float], Mapping[str, Any]] = {}
    for row in rows:
        key = (str(_lookup(row, group)), _number(_lookup(row, x)))
        if key in seen:
            a, b = seen[key].get("case", {}), row.get("case", {})
            varying = sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k))
            raise ValueError(
                f"several rows at {x} = {key[1]:g} for {group} {key[0]!r}: the rows also vary "
                f"{varying or 'something outside case'}; filter them to one value, or plot the "
                "two parameters with plot_heatmap"
            )
        seen[key] = row


def _rows_caption(rows: Sequence[Mapping[str, Any]], exclude: Iterable[str]) -> str:
    """Caption of a sweep: Ts, duration and scoring window when every row's spec agrees."""
    specs = [r.get("spec") for r in rows if isinstance(r.get("spec"), Mapping)]
    parts = []
    for key, fmt in (("plant", "{}"), ("Ts", "Ts = {:g} s"), ("duration", "duration {:.3g} s")):
        if key in exclude:
            continue
        vals = {s.get(key) for s in specs}
        if len(vals) == 1 and None not in vals:
            v = vals.pop()
            parts.append(LEVEL_LABELS.get(v, fmt.format(v)) if key == "plant" else fmt.format(v))
    wins = {
        tuple(r["window_s"])
        if isinstance(r.get("window_s"), Sequence) and len(r["window_s"]) == 2
        else (r["spec"].get("score_start"), r["spec"].get("score_stop"))
        for r in rows
        if isinstance(r.get("spec"), Mapping) or r.get("window_s") is not None
    }
    if len(wins) == 1:
        start, stop = wins.pop()
        if start is not None:
            parts.append(_window_text((float(start), stop)))
    parts.append(f"{len(rows)} cases")
    return " · ".join(parts)


def plot_heatmap(
    rows: Sequence[Mapping[str, Any]],
    *,
    x: str,
    y: str,
    z: str,
    path: str | Path,
    title: str | None = None,
    zlabel: str | None = None,
    cmap: str = "viridis",
) -> Figure:
    """A metric ``z`` over a two-parameter grid ``(x, y)`` as a heat map with values, PNG.

    Cells with no ``"ok"`` row (failed or invalid runs) are drawn hatched grey and labelled by
    status; a grid point with several rows (e.g. two controllers) is refused, so filter first.
    Keys are looked up as in :func:`plot_sweep`.
    """
    if not rows:
        raise ValueError("no rows to plot")
    cells: dict[tuple[float, float], tuple[float | None, str]] = {}
    for row in rows:
        xv, yv = _number(_lookup(row, x)), _number(_lookup(row, y))
        if xv is None or yv is None:
            raise ValueError(f"row has no numeric {x!r} and {y!r}: {dict(row.get('case', row))}")
        if (xv, yv) in cells:
            raise ValueError(
                f"several rows at {x}={xv:g}, {y}={yv:g}; filter the rows to one per grid point "
                "(one controller, one plant)"
            )
        zv = _number(_lookup(row, z)) if _row_ok(row) else None
        cells[(xv, yv)] = (zv, str(row.get("status", "no value")))
    xs = sorted({k[0] for k in cells})
    ys = sorted({k[1] for k in cells})
    Z = np.full((len(ys), len(xs)), np.nan)
    for (xv, yv), (zv, _) in cells.items():
        if zv is not None:
            Z[ys.index(yv), xs.index(xv)] = zv
    if not np.isfinite(Z).any():
        raise ValueError(f"no row has a numeric {z!r} with status 'ok'")
    with _style():
        fig = _figure((1.1 * len(xs) + 3.2, 0.7 * len(ys) + 2.4))
        ax = fig.add_subplot()
        ax.grid(False)
        masked = np.ma.masked_invalid(Z)
        im = ax.imshow(
            masked, origin="lower", aspect="auto", cmap=cmap, vmin=np.nanmin(Z), vmax=np.nanmax(Z)
        )
        ax.set_facecolor("0.85")
        mid = 0.5 * (np.nanmin(Z) + np.nanmax(Z))
        for (xv, yv), (zv, status) in cells.items():
            i, k = ys.index(yv), xs.index(xv)
            if zv is None:
                ax.text(k, i, status, ha="center", va="center", fontsize=7, color="0.2")
                ax.add_patch(_hatch(k, i))
            else:
                ax.text(
                    k,
                    i,
                    f"{zv:.3g}",
                    ha="center",
                    va="center",
                    fontsize=7,
                    color="white" if zv < mid else "black",
                )
        ax.set_xticks(range(len(xs)), [f"{v:g}" for v in xs])
        ax.set_yticks(range(len(ys)), [f"{v:g}" for v in ys])
        ax.set_xlabel(axis_label(x))
        ax.set_ylabel(axis_label(y))
        fig.colorbar(im, ax=ax, label=zlabel or axis_label(z))
        fig.suptitle(_two_lines(title, _rows_caption(rows, exclude=(x, y))))
        return _save(fig, path)


def _hatch(k: int, i: int):
    from matplotlib.patches import Rectangle

    return Rectangle((k - 0.5, i - 0.5), 1, 1, fill=False, hatch="//", edgecolor="0.55", lw=0)


# --------------------------------------------------------------------------- ANFIS / TS model
def _regressor_label(name: str, model: TSModel) -> tuple[str, str]:
    """Article-style symbol and unit of a model input: ``theta_km1`` -> ``("θ(k−1)", "deg")``."""
    from identification.ts_model import parse_regressor

    parsed = parse_regressor(name)
    if parsed is None:
        return name, "–"
    sig, lag = parsed
    k = "k" if lag == 0 else f"k−{lag}"
    if sig == model.output_signal:
        return f"θ({k})", "deg"
    if sig == model.input_signal:
        return f"u({k})", "PWM counts"
    return f"{sig}({k})", "–"


def _output_label(model: TSModel) -> str:
    return "θ(k+1) (deg)" if model.output_name in ("theta_kp1", "y") else f"{model.output_name}"


def _model_regressors(model: TSModel, data: Any) -> NDArray[np.float64]:
    """Regressor matrix ``(N, n_inputs)`` (model units) of ``data``: an IOData or an array."""
    if isinstance(data, np.ndarray) or isinstance(data, list | tuple):
        X = np.asarray(data, dtype=float)
        if X.ndim != 2 or X.shape[1] != model.n_inputs:
            raise ValueError(
                f"data must be (N, {model.n_inputs}) regressors in {model.input_names}, "
                f"got shape {X.shape}"
            )
        return X
    y_deg, u = np.asarray(data.y_deg, dtype=float), np.asarray(data.u, dtype=float)
    regs = model.regressors()
    lag = max(lg for _, lg in regs)
    n = y_deg.size - 1  # the last sample has no theta(k+1)
    cols = []
    for sig, lg in regs:
        src = y_deg if sig == model.output_signal else u
        cols.append(src[lag - lg : n - lg])
    return np.stack(cols, axis=1)


def _model_targets(model: TSModel, data: Any) -> NDArray[np.float64] | None:
    if isinstance(data, np.ndarray) or isinstance(data, list | tuple):
        return None
    lag = max(lg for _, lg in model.regressors())
    return np.asarray(data.y_deg, dtype=float)[lag + 1 :]


def plot_memberships(
    model: TSModel,
    path: str | Path,
    *,
    data: Any = None,
    title: str | None = None,
) -> Figure:
    """Membership functions of every input of a TS/ANFIS model (cf. Table 4, Fig. 13), PNG.

    Inputs are labelled in the article's symbols and units (θ(k), θ(k−1) in deg, u(k) in PWM
    counts).  The x range is the data's range when ``data`` (an IOData or a regressor array) is
    given, else each input's centres ± 2.5 sigma; the data's histogram is drawn faintly behind.
    """
    X = _model_regressors(model, data) if data is not None else None
    n_mf = model.n_mf
    names = model.mf_names
    assert n_mf is not None and names is not None
    with _style():
        fig = _figure((3.6 * model.n_inputs + 0.4, 3.3))
        axes = [fig.add_subplot(1, model.n_inputs, i + 1) for i in range(model.n_inputs)]
        for i, name in enumerate(model.input_names):
            ax = axes[i]
            c, s = model.centers[i, : n_mf[i]], model.sigmas[i, : n_mf[i]]
            if X is not None:
                lo, hi = float(X[:, i].min()), float(X[:, i].max())
                ax.hist(
                    X[:, i],
                    bins=40,
                    range=(lo, hi),
                    density=True,
                    color="0.88",
                    weights=None,
                    zorder=0,
                )
                _rescale_hist(ax)
            else:
                lo, hi = float((c - 2.5 * s).min()), float((c + 2.5 * s).max())
            xs = np.linspace(lo, hi, 400)
            for j in range(n_mf[i]):
                mu = np.exp(-0.5 * ((xs - c[j]) / s[j]) ** 2)
                ax.plot(
                    xs,
                    mu,
                    color=_SPARE_COLORS[j] if j >= 3 else _MF_COLORS[j],
                    lw=1.5,
                    label=f"{names[i][j]}: c = {c[j]:.4g}, σ = {s[j]:.4g}",
                )
            sym, unit = _regressor_label(name, model)
            ax.set_xlabel(f"{sym} ({unit})")
            ax.set_xlim(lo, hi)
            ax.set_ylim(0.0, 1.05)
            ax.set_title(f"input {sym}")
            ax.legend(loc="lower center", fontsize=7)
        for ax in axes:
            ax.set_ylabel("membership degree μ (–)")
        cap = f"{model.name or 'TS model'}: {model.n_rules} rules, Gaussian MFs"
        if X is not None:
            cap += f", range of {len(X)} data samples (histogram)"
        fig.suptitle(_two_lines(title, cap))
        return _save(fig, path)


_MF_COLORS = ("#0072b2", "#009e73", "#d55e00")


def _rescale_hist(ax: Axes) -> None:
    """Scale the histogram bars to a peak of 0.9 so they sit behind memberships in [0, 1]."""
    bars = ax.patches
    peak = max((b.get_height() for b in bars), default=0.0)
    for b in bars:
        b.set_height(0.9 * b.get_height() / peak if peak > 0 else 0.0)


def _surface_pairs(model: TSModel) -> list[tuple[int, int]]:
    syms = [_regressor_label(n, model)[0] for n in model.input_names]
    if model.n_inputs == 2:
        return [(0, 1)]
    out = []
    th = [i for i, s in enumerate(syms) if s.startswith("θ")]
    us = [i for i, s in enumerate(syms) if s.startswith("u")]
    if len(th) >= 2:
        out.append((th[0], th[1]))
    if th and us:
        out.append((th[0], us[0]))
    return out or [(0, 1)]


def _tied_inputs(model: TSModel, a: int, b: int) -> dict[int, int]:
    """Held inputs that are another lag of a varied input's signal: tie them to it (at rest).

    On the (θ(k), u(k)) surface, θ(k−1) is set equal to θ(k) (the joint at rest one sample
    before), the slice the learning data lie near; a fixed θ(k−1) would ask the model for
    one-sample jumps of a hundred degrees no data contain.
    """
    from identification.ts_model import parse_regressor

    parsed = [parse_regressor(n) for n in model.input_names]
    out = {}
    for i, p in enumerate(parsed):
        if i in (a, b) or p is None:
            continue
        for src in (a, b):
            q = parsed[src]
            if q is not None and q[0] == p[0]:
                out[i] = src
                break
    return out


def plot_surfaces(
    model: TSModel,
    data: Any,
    path: str | Path,
    *,
    title: str | None = None,
    margin: float = 0.1,
    n_grid: int = 41,
) -> Figure:
    """Input-output surfaces of a TS/ANFIS model over its data's range (cf. Fig. 14), PNG.

    Each panel varies two inputs over the range the data cover and holds the others at the
    data's median (MATLAB's ``surfview`` holds them at mid-range), except a held lag of a varied
    signal, which follows it (θ(k−1) = θ(k) on the (θ(k), u(k)) surface: at rest).  The data
    points (model input, measured θ(k+1)) are drawn on the surface.  The z-axis is fitted to
    the data: the range of the measured outputs and of the model on the data, widened by
    ``margin`` of that span each way; the surface is clipped there (extrapolation to grid
    corners no data reach, such as θ(k) = +130° with θ(k−1) = −130°, would otherwise set the
    scale).

    Parameters
    ----------
    model : TSModel
        A NARX model in the article's units (θ in deg, u in PWM counts).
    data : IOData or ndarray
        The learning data (an :class:`identification.data_io.IOData`) or an ``(N, n_inputs)``
        regressor array in ``model.input_names`` order.
    path : str or Path
        PNG to write.
    margin : float
        Fraction of the data's output span added above and below.
    n_grid : int
        Grid points per input.
    """
    X = _model_regressors(model, data)
    y = _model_targets(model, data)
    pred = model.predict(X)
    span_src = pred if y is None else np.concatenate([pred, y])
    zlo, zhi = float(span_src.min()), float(span_src.max())
    pad = margin * max(zhi - zlo, 1e-9)
    zlo, zhi = zlo - pad, zhi + pad
    held = np.median(X, axis=0)
    pairs = _surface_pairs(model)
    with _style():
        import mpl_toolkits.mplot3d  # noqa: F401  (registers the 3-D projection)

        fig = _figure((5.4 * len(pairs) + 0.3, 4.9))
        for k, (a, b) in enumerate(pairs):
            ga = np.linspace(X[:, a].min(), X[:, a].max(), n_grid)
            gb = np.linspace(X[:, b].min(), X[:, b].max(), n_grid)
            A, B = np.meshgrid(ga, gb)
            G = np.tile(held, (A.size, 1))
            G[:, a], G[:, b] = A.ravel(), B.ravel()
            tied = _tied_inputs(model, a, b)
            for i, src in tied.items():
                G[:, i] = G[:, src]
            Z = model.predict(G).reshape(A.shape)
            Zc = np.where((Z >= zlo) & (Z <= zhi), Z, np.nan)
            ax = fig.add_subplot(1, len(pairs), k + 1, projection="3d")
            ax.plot_surface(
                A,
                B,
                Zc,
                cmap="viridis",
                vmin=zlo,
                vmax=zhi,
                lw=0,
                alpha=0.85,
                antialiased=True,
                rcount=n_grid,
                ccount=n_grid,
            )
            if y is not None:
                ax.scatter(
                    X[:, a],
                    X[:, b],
                    y,
                    s=2,
                    c="black",
                    alpha=0.35,
                    depthshade=False,
                    label="data θ(k+1)",
                )
                ax.legend(loc="upper left")
            sa, ua = _regressor_label(model.input_names[a], model)
            sb, ub = _regressor_label(model.input_names[b], model)
            ax.set_xlabel(f"{sa} ({ua})")
            ax.set_ylabel(f"{sb} ({ub})")
            ax.set_zlabel(_output_label(model))
            ax.set_xlim(ga[0], ga[-1])
            ax.set_ylim(gb[0], gb[-1])
            ax.set_zlim(zlo, zhi)
            others = []
            for i in range(model.n_inputs):
                if i in (a, b):
                    continue
                si, ui = _regressor_label(model.input_names[i], model)
                if i in tied:
                    others.append(
                        f"{si} = {_regressor_label(model.input_names[tied[i]], model)[0]}, at rest"
                    )
                else:
                    others.append(f"{si} = {held[i]:.3g} {ui}, data median")
            ax.set_title(
                f"{_output_label(model).split(' ')[0]} over {sa}, {sb}"
                + (f"\n({'; '.join(others)})" if others else "")
            )
        cap = (
            f"{model.name or 'TS model'} surfaces (cf. Fig. 14) over the range of {len(X)} data "
            f"samples; z fitted to the data, surface clipped outside"
        )
        fig.suptitle(_two_lines(title, cap))
        return _save(fig, path)


def plot_learning_data(data: IOData, path: str | Path, *, title: str | None = None) -> Figure:
    """Input and output learning data of an identification run (cf. Fig. 12), PNG."""
    with _style():
        fig = _figure((8.4, 4.6))
        ax0 = fig.add_subplot(2, 1, 1)
        ax1 = fig.add_subplot(2, 1, 2, sharex=ax0)
        ax0.step(data.t, data.u, where="post", color=_MF_COLORS[0], lw=0.9)
        ax0.set_ylabel("u (PWM counts)")
        ax0.set_title("input: PWM staircase")
        ax1.plot(data.t, data.y_deg, color=_MF_COLORS[2], lw=1.0)
        ax1.set_ylabel("θ (deg)")
        ax1.set_xlabel("time (s)")
        ax1.set_title("output: joint angle")
        dt = float(np.median(np.diff(data.t)))
        cap = f"{data.name or 'identification data'}: {len(data.t)} samples at Ts = {dt:.3g} s"
        fig.suptitle(_two_lines(title or "Input and output learning data (cf. Fig. 12)", cap))
        return _save(fig, path)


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
    with _style():
        fig = _figure((6.6, 4.2))
        ax = fig.add_subplot()
        for k, r in enumerate(rows):
            h = np.asarray(r["history"], dtype=float)
            ax.plot(
                np.arange(1, h.size + 1),
                h,
                marker="." if h.size < 20 else None,
                lw=1.4,
                color=_SPARE_COLORS[k % len(_SPARE_COLORS)] if k >= 4 else _GWO_COLORS[k],
                label=f"test {r['test']}: {r['iterations']} it × {r['agents']} agents",
            )
        ax.set_xscale("log")
        ax.set_xlabel("iteration (–)")
        ax.set_ylabel("best cost: RMSE (deg)")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(loc="best")
        fig.suptitle(title)
        return _save(fig, path)


_GWO_COLORS = ("#4477aa", "#ee6677", "#228833", "#ccbb44")


def plot_calibration_fit(
    data: IOData,
    y_fit_deg: NDArray[np.float64],
    path: str | Path,
    *,
    fit_percent: float,
    Ts: float,
    title: str | None = None,
) -> Figure:
    """Calibration of the bench twin: the record's PWM input and its angle vs the fitted twin, PNG.

    Parameters
    ----------
    data : IOData
        The record (u in PWM counts, angle in deg through ``data.y_deg``).
    y_fit_deg : ndarray
        The calibrated twin's free-run angle (deg), one per sample.
    fit_percent : float
        NRMSE fit (%) of the calibrated twin, for the legend.
    Ts : float
        Sampling period (s) the calibration used.
    """
    t = np.arange(len(data.u)) * Ts
    with _style():
        fig = _figure((8.4, 4.6))
        ax0 = fig.add_subplot(2, 1, 1)
        ax1 = fig.add_subplot(2, 1, 2, sharex=ax0)
        ax0.step(t, data.u, where="post", color=_MF_COLORS[0], lw=0.9)
        ax0.set_ylabel("u (PWM counts)")
        ax0.set_title("input: PWM")
        ax1.plot(t, data.y_deg, **REFERENCE_STYLE, label="record")
        ax1.plot(
            t,
            y_fit_deg,
            color=LEVEL_COLORS["bench"],
            **MEASURED_STYLE,
            label=f"calibrated bench twin (fit {fit_percent:.1f} %)",
        )
        ax1.set_ylabel("θ (deg)")
        ax1.set_xlabel("time (s)")
        ax1.set_title("output: joint angle")
        ax1.legend(loc="best")
        fig.suptitle(
            _two_lines(
                title or "Calibration of the bench twin",
                f"{data.name or 'record'}: {len(data.u)} samples at Ts = {Ts:.4g} s",
            )
        )
        return _save(fig, path)
