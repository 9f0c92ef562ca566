"""Identification figures in the article's units: the learning data (Fig. 12), the TS/ANFIS
model's membership functions (Table 4) and surfaces (Fig. 14), and the bench twin's
calibration fit."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from experiments.plots.style import (
    LEVEL_COLORS,
    MEASURED_STYLE,
    REFERENCE_STYLE,
    SPARE_COLORS,
    new_figure,
    plot_style,
    save_figure,
    two_lines,
)
from identification.ts_model import parse_regressor

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from identification.data_io import IOData
    from identification.ts_model import TSModel


# --------------------------------------------------------------------------- ANFIS / TS model
def _regressor_label(name: str, model: TSModel) -> tuple[str, str]:
    """Article-style symbol and unit of a model input: ``theta_km1`` -> ``("θ(k−1)", "deg")``."""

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
    with plot_style():
        fig = new_figure((3.6 * model.n_inputs + 0.4, 3.3))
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
                    color=SPARE_COLORS[j] if j >= 3 else _MF_COLORS[j],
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
        fig.suptitle(two_lines(title, cap))
        return save_figure(fig, path)


_MF_COLORS = ("#0072b2", "#009e73", "#d55e00")


def _rescale_hist(ax: Axes) -> None:
    """Scale the histogram bars to a peak of 0.9 so they sit behind memberships in [0, 1]."""
    from matplotlib.patches import Rectangle

    bars = [b for b in ax.patches if isinstance(b, Rectangle)]  # the histogram's bars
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
    with plot_style():
        import mpl_toolkits.mplot3d  # noqa: F401  (registers the 3-D projection)

        fig = new_figure((5.4 * len(pairs) + 0.3, 4.9))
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
        fig.suptitle(two_lines(title, cap))
        return save_figure(fig, path)


def plot_learning_data(data: IOData, path: str | Path, *, title: str | None = None) -> Figure:
    """Input and output learning data of an identification run (cf. Fig. 12), PNG."""
    with plot_style():
        fig = new_figure((8.4, 4.6))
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
        fig.suptitle(two_lines(title or "Input and output learning data (cf. Fig. 12)", cap))
        return save_figure(fig, path)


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
    with plot_style():
        fig = new_figure((8.4, 4.6))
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
            two_lines(
                title or "Calibration of the bench twin",
                f"{data.name or 'record'}: {len(data.u)} samples at Ts = {Ts:.4g} s",
            )
        )
        return save_figure(fig, path)
