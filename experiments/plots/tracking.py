"""Tracking figures: one run against its reference (Figs 15-26), the plant levels overlaid,
and coupled vs decoupled on one page (joint errors and handle paths)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from experiments.plots.records import (
    controller_name,
    first_record,
    joint_series,
    level_joints,
    levels_in_order,
    meta_Ts,
    payload_kg,
    run_caption,
    scoring_window,
    window_text,
)
from experiments.plots.style import (
    LEVEL_COLORS,
    LEVEL_LABELS,
    LEVEL_SHORT,
    MEASURED_STYLE,
    REFERENCE_STYLE,
    figure_legend,
    handle_axes,
    in_window,
    joint_color,
    joint_label,
    new_figure,
    plot_style,
    rms,
    rms_title,
    save_figure,
    shade_window,
    two_lines,
)
from twin.kinematics import DEFAULT_GEOMETRY, Geometry, forward
from twin.record import RunRecord

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure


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
    with plot_style():
        fig = new_figure((3.6 * ncols + 0.4, 7.2))
        grid = fig.add_gridspec(3, ncols)
        legend: list[tuple[str, dict[str, Any]]] = [("reference", REFERENCE_STYLE)]
        for j, name in enumerate(names):
            s = joint_series(record, j)
            color = joint_color(name, j)
            lab = joint_label(name)
            sel = in_window(s.t, window)
            ax = fig.add_subplot(grid[0, j])
            shade_window(ax, window, s.t)
            ax.plot(s.t, s.ref, **REFERENCE_STYLE, label=f"{lab} reference")
            ax.plot(s.t, s.meas, color=color, **MEASURED_STYLE, label=f"{lab} measured")
            ax.set_ylabel(f"{lab} angle (deg)")
            ax.set_title(f"{lab}: position vs reference")
            legend.append((f"{lab} measured", {"color": color, **MEASURED_STYLE}))
            ax = fig.add_subplot(grid[1, j])
            shade_window(ax, window, s.t)
            ax.axhline(0.0, color="0.5", lw=0.6)
            ax.plot(s.t, s.err, color=color, **MEASURED_STYLE, label=f"{lab} error")
            ax.set_ylabel(f"{lab} error (deg)")
            ax.set_title(
                rms_title(f"{lab}: error (reference − measured)", [(lab, rms(s.err[sel]))], "deg")
            )
            ax = fig.add_subplot(grid[2, j])
            shade_window(ax, window, s.t)
            if s.pwm is not None:
                ax.step(s.t, s.pwm, where="post", color=color, lw=1.0, label=f"{lab} PWM")
            ax.set_ylabel(f"{lab} command (PWM counts)")
            ax.set_xlabel("time (s)")
            ax.set_title(f"{lab}: controller output")
        force = "interaction_force" in record
        if has_xy:
            ax = fig.add_subplot(grid[:2, -1] if force else grid[:, -1])
            handle_axes(ax)
            ax.plot(*(record["handle_ref_xy"].T * 1e3), **REFERENCE_STYLE, label="reference")
            xy = np.asarray(record["handle_xy"]) * 1e3
            ax.plot(
                xy[:, 0], xy[:, 1], color=LEVEL_COLORS["coupled"], **MEASURED_STYLE, label="handle"
            )
            ax.plot(*xy[0], "o", color=LEVEL_COLORS["coupled"], ms=4, label="start")
            sel = in_window(record.t, window)
            e = np.linalg.norm(xy - np.asarray(record["handle_ref_xy"]) * 1e3, axis=1)
            ax.set_title(
                rms_title("handle path (whole run, start ●)", [("|p − p_ref|", rms(e[sel]))], "mm")
            )
            legend.append(("handle", {"color": LEVEL_COLORS["coupled"], **MEASURED_STYLE}))
        if has_xy and force:  # a patient at the handle: what the hand felt
            ax = fig.add_subplot(grid[2, -1])
            shade_window(ax, window, record.t)
            F = np.asarray(record["interaction_force"])
            mag = np.linalg.norm(F, axis=1)
            ax.plot(record.t, mag, color="#d6336c", **MEASURED_STYLE, label="|F|")
            ax.plot(record.t, F[:, 0], color="#d6336c", lw=0.7, ls="--", label="Fx")
            ax.plot(record.t, F[:, 1], color="#d6336c", lw=0.7, ls=":", label="Fy")
            ax.set_ylabel("force on the hand (N)")
            ax.set_xlabel("time (s)")
            sel = in_window(record.t, window)
            ax.set_title(
                rms_title("interaction force |F| (--- x, ··· y)", [("|F|", rms(mag[sel]))], "N")
            )
        fig.suptitle(two_lines(title, run_caption(record, window=window)))
        figure_legend(fig, legend, window)
        return save_figure(fig, path)


def tracking_figure(record: RunRecord, path: Path, *, title: str = "") -> None:
    """The tracking figure of a record (:func:`plot_tracking`) written to ``path``, closed."""
    import matplotlib.pyplot as plt

    plt.close(plot_tracking(record, path, title=title or None))


# ------------------------------------------------------------------------------ plant levels
def _level_legend(levels: Sequence[str]) -> list[tuple[str, dict[str, Any]]]:
    return [("reference", REFERENCE_STYLE)] + [
        (LEVEL_LABELS[lvl], {"color": LEVEL_COLORS[lvl], **MEASURED_STYLE}) for lvl in levels
    ]


def _levels_caption(records_by_level: Mapping[str, Any], window) -> str:
    first = first_record(records_by_level[levels_in_order(records_by_level)[0]])
    parts = []
    name = controller_name(first.meta)
    if name:
        parts.append(f"controller {name}")
    parts.append(" / ".join(LEVEL_LABELS[lvl] for lvl in levels_in_order(records_by_level)))
    if "coupled" in records_by_level:
        mass = payload_kg(first_record(records_by_level["coupled"]).meta)
        if mass is not None:
            parts.append(f"payload {mass:g} kg (coupled)")
    ts = meta_Ts(first.meta)
    if ts is not None:
        parts.append(f"Ts = {ts:g} s")
    if window is not None:
        parts.append(window_text(window, float(first.t[-1] + (ts or 0.0))))
    return " · ".join(parts)


def _collect_levels(records_by_level: Mapping[str, Any], joint_names: Sequence[str] | None):
    levels = levels_in_order(records_by_level)
    if joint_names is None:
        joint_names = ["q1", "q12"]
        if "coupled" in records_by_level and isinstance(records_by_level["coupled"], RunRecord):
            joint_names = list(records_by_level["coupled"].joint_names) or joint_names
    per_level = {lvl: level_joints(records_by_level[lvl], joint_names) for lvl in levels}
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
    with plot_style():
        fig = new_figure((4.2 * len(names) + 0.4, 7.6))
        grid = fig.add_gridspec(3, len(names))
        for j, name in enumerate(names):
            lab = joint_label(name)
            axes = [fig.add_subplot(grid[r, j]) for r in range(3)]
            ref_done = False
            rms_items = []
            for lvl in levels:
                if name not in per_level[lvl]:
                    continue
                rec, col = per_level[lvl][name]
                s = joint_series(rec, col)
                color = LEVEL_COLORS[lvl]
                sel = in_window(s.t, window)
                rms_items.append((LEVEL_SHORT[lvl], rms(s.err[sel])))
                if not ref_done:
                    for ax in axes:
                        shade_window(ax, window, s.t)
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
            axes[1].set_title(rms_title(f"{lab}: error (reference − measured)", rms_items, "deg"))
            axes[2].set_ylabel(f"{lab} command (PWM counts)")
            axes[2].set_title(f"{lab}: controller output")
            axes[2].set_xlabel("time (s)")
        fig.suptitle(two_lines(title, _levels_caption(records_by_level, window)))
        figure_legend(fig, _level_legend(levels), window)
        return save_figure(fig, path)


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
    with plot_style():
        fig = new_figure((11.5, 8.2))
        grid = fig.add_gridspec(len(names) + 1, 2, width_ratios=(1.6, 1.0))
        for j, name in enumerate(names):
            _plot_joint_error(fig.add_subplot(grid[j, 0]), name, levels, per_level, window)
        ax_xy = fig.add_subplot(grid[:, 1])
        ax_e = fig.add_subplot(grid[len(names), 0])
        handle_axes(ax_xy)
        ref_xy, ref_t = _reference_handle(records_by_level, levels, per_level, geometry)
        if ref_xy is not None:
            ax_xy.plot(*(ref_xy.T * 1e3), **REFERENCE_STYLE, label="reference")
            ax_e.axhline(0.0, color="0.5", lw=0.6)
            shade_window(ax_e, window, ref_t)
        handle_rms, hows = _plot_level_handles(
            ax_xy, ax_e, records_by_level, levels, names, per_level, window, geometry, ref_xy
        )
        head = "handle path (scored window)" if window else "handle path"
        ax_xy.set_title(head + "\n" + _how_caption(hows), fontsize=8)
        ax_e.set_xlabel("time (s)")
        ax_e.set_ylabel("handle error (mm)")
        ax_e.set_title(rms_title("handle error |p − p_ref|", handle_rms, "mm"))
        fig.suptitle(
            two_lines(title or "Coupled vs decoupled", _levels_caption(records_by_level, window))
        )
        figure_legend(fig, _level_legend(levels), window)
        return save_figure(fig, path)


def _plot_joint_error(
    ax: Any,
    name: str,
    levels: Sequence[str],
    per_level: Mapping[str, Any],
    window: tuple[float, float | None] | None,
) -> None:
    """One joint's error (deg) over time for every level that has it, each level's RMS over the
    scoring window in the title."""
    lab = joint_label(name)
    ref_done = False
    rms_items = []
    for lvl in levels:
        if name not in per_level[lvl]:
            continue
        rec, col = per_level[lvl][name]
        s = joint_series(rec, col)
        sel = in_window(s.t, window)
        rms_items.append((LEVEL_SHORT[lvl], rms(s.err[sel])))
        if not ref_done:
            shade_window(ax, window, s.t)
            ax.axhline(0.0, color="0.5", lw=0.6)
            ref_done = True
        ax.plot(s.t, s.err, color=LEVEL_COLORS[lvl], **MEASURED_STYLE, label=LEVEL_LABELS[lvl])
    ax.set_ylabel(f"{lab} error (deg)")
    ax.set_title(rms_title(f"{lab}: joint error (reference − measured)", rms_items, "deg"))


def _reference_handle(
    records_by_level: Mapping[str, Any],
    levels: Sequence[str],
    per_level: Mapping[str, Any],
    geometry: Geometry,
) -> tuple[NDArray[np.float64] | None, Any]:
    """The reference handle path ``(n, 2)``, m, and its times, s: the first coupled record's,
    else (decoupled only) the joint references through forward kinematics; ``(None, None)``
    when neither is there."""
    ref_xy, ref_t = None, None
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
    return ref_xy, ref_t


def _plot_level_handles(
    ax_xy: Any,
    ax_e: Any,
    records_by_level: Mapping[str, Any],
    levels: Sequence[str],
    names: Sequence[str],
    per_level: Mapping[str, Any],
    window: tuple[float, float | None] | None,
    geometry: Geometry,
    ref_xy: NDArray[np.float64] | None,
) -> tuple[list[tuple[str, float]], list[str]]:
    """Each level's handle path (mm, scored window) and its error against the reference (mm).

    Returns
    -------
    handle_rms : list of (str, float)
        Each level's short name and handle RMS error over the window, mm.
    hows : list of str
        ``"<level>: <how its handle was found>"`` per level drawn.
    """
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
        sel = in_window(t, window)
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
            handle_rms.append((LEVEL_SHORT[lvl], rms(e[sel[:n]])))
    return handle_rms, hows


def _how_caption(hows: Sequence[str]) -> str:
    """How each level's handle was found, levels sharing a way grouped: ``"a and b: how"``."""
    groups: dict[str, list[str]] = {}
    for item in hows:
        lvl_name, how = item.split(": ", 1)
        groups.setdefault(how, []).append(lvl_name)
    return "; ".join(f"{' and '.join(v)}: {k}" for k, v in groups.items())
