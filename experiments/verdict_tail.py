"""Why a design's Monte-Carlo tail sits where it does: the drawn parameters that move its
per-draw RMSE, and what the error is made of on draws across its distribution.

::

    python -m experiments.verdict_tail --verdict reports/verdict_cal --design pdc \\
        --belief self-calibrated

Reads one Monte-Carlo file of a ``rehabtwin tune verdict`` folder (``mc/<design>_<seed>_
<belief>.json``: the selected gains, the per-draw second-lap RMSE) and, for the self-calibrated
belief, the folder's ``calibration.json``.  Prints (Markdown):

1. **Drivers**: the least-squares fit of the worse joint's RMSE (deg) on the standardized drawn
   parameters (deg per standard deviation of the draws, and R²), and each parameter's range
   among the draws at or above the p99.
2. **Anatomy**: the draws at the 10th, 50th, 95th and 99th percentile and the worst, run again
   (the same spec, gains and belief: their RMSE is checked against the file's), each joint's
   second-lap error split by frequency (:func:`band_rms`): the RMS below ``--split`` Hz (the
   tracking lag, friction at the reversals) and at or above it (oscillation of the loop), and
   the frequency of the largest component above the split, and the share of the error's energy
   within :data:`REVERSAL_WINDOW_S` of the joint's velocity reversals (:func:`near_reversals`:
   friction and dead zone act there) against the share of the time those windows cover.

Nothing is written; the exit code is 0, or 2 on bad input (a missing folder, file or belief).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from experiments.assemble import assemble
from experiments.self_calibration import calibrate_specs
from experiments.tuning.coupled import DESIGNS
from experiments.verdict_runs import (
    believing,
    calibration_beliefs,
    controller_builder,
    preset_specs,
)

#: The drawn parameters of the robustness preset (``experiments/sweeps/robustness.toml``).
DRAWN: tuple[str, ...] = (
    "payload.mass",
    "friction.coulomb",
    "friction.viscous",
    "driver.deadzone",
    "motor.motor_constant",
    "motor.resistance",
    "encoder.noise_counts",
    "timing.delay",
    "timing.jitter",
)
#: Half-width (s) of the windows around the reference's velocity reversals (:func:`near_reversals`).
REVERSAL_WINDOW_S: float = 0.25
#: The percentiles whose draws are dissected (and the worst draw).
ANATOMY_PERCENTILES: tuple[int, ...] = (10, 50, 95, 99)


def band_rms(e: ArrayLike, Ts: float, split_hz: float) -> tuple[float, float, float, float]:
    """RMS of a sampled signal ``e`` (its unit), whole and split at ``split_hz`` (Hz), by
    Parseval's theorem on its discrete Fourier transform: ``(rms, rms below, rms at or above,
    frequency of the largest component at or above the split (Hz), NaN if none)``.

    The mean counts as below the split; ``rms² = below² + above²`` holds exactly.  A component
    that does not complete whole periods in the record leaks into the neighbouring bins (no
    window: the split is of the signal's energy, not an estimate of a spectrum).
    """
    x = np.asarray(e, dtype=float).ravel()
    n = x.size
    if n < 2 or not Ts > 0 or not split_hz > 0:
        raise ValueError("need at least 2 samples, Ts > 0 and split_hz > 0")
    X = np.fft.rfft(x)
    f = np.fft.rfftfreq(n, Ts)
    w = np.full(f.size, 2.0)  # one-sided: every bin but DC (and Nyquist, n even) counts twice
    w[0] = 1.0
    if n % 2 == 0:
        w[-1] = 1.0
    p = w * np.abs(X) ** 2 / n**2  # each bin's share of mean(x²)
    lo, hi = f < split_hz, f >= split_hz
    peak = float(f[hi][np.argmax(p[hi])]) if hi.any() else float("nan")
    return float(np.sqrt(p.sum())), float(np.sqrt(p[lo].sum())), float(np.sqrt(p[hi].sum())), peak


def near_reversals(
    e: ArrayLike, ref: ArrayLike, Ts: float, half_window: float
) -> tuple[float, float]:
    """Where a tracking error's energy lies in time: ``(share of sum(e²) within half_window s
    of the reference's velocity reversals, share of the samples those windows cover)``; a
    reversal is a sign change of the reference's first difference (``ref`` and ``e`` sampled
    alike, every ``Ts`` s)."""
    ea, ra = np.asarray(e, dtype=float).ravel(), np.asarray(ref, dtype=float).ravel()
    if ea.shape != ra.shape or ea.size < 3 or not Ts > 0 or not half_window >= 0:
        raise ValueError("e and ref of one shape (>= 3 samples), Ts > 0, half_window >= 0")
    v = np.diff(ra)
    flips = np.flatnonzero(np.sign(v[1:]) * np.sign(v[:-1]) < 0) + 1  # sample of each reversal
    k = np.arange(ea.size)
    near = np.zeros(ea.size, dtype=bool)
    for i in flips:
        near |= np.abs(k - i) * Ts <= half_window + 1e-12
    total = float(ea @ ea)
    share = float(ea[near] @ ea[near]) / total if total > 0 else 0.0
    return share, float(near.mean())


def drivers(X: ArrayLike, r: ArrayLike) -> tuple[NDArray[np.float64], float]:
    """Least-squares coefficients of ``r`` on the standardized columns of ``X`` (per standard
    deviation; a constant column gets 0) and the fit's R²."""
    Xa, ra = np.asarray(X, dtype=float), np.asarray(r, dtype=float)
    sd = Xa.std(axis=0)
    Z = np.where(sd > 0, (Xa - Xa.mean(axis=0)) / np.where(sd > 0, sd, 1.0), 0.0)
    A = np.c_[np.ones(len(ra)), Z]
    coef, *_ = np.linalg.lstsq(A, ra, rcond=None)
    resid = ra - A @ coef
    r2 = 1.0 - float(resid @ resid) / float(((ra - ra.mean()) ** 2).sum())
    return coef[1:], r2


def _drawn(spec: Any) -> list[float]:
    return [float(spec.twin[k.split(".")[0]][k.split(".")[1]]) for k in DRAWN]


def mc_file(folder: Path, design: str, belief: str) -> Path:
    hits = sorted((folder / "mc").glob(f"{design}_[0-9]*_{belief.replace(' ', '-')}.json"))
    if len(hits) != 1:
        names = sorted(p.name for p in (folder / "mc").glob("*.json"))
        raise ValueError(
            f"{folder / 'mc'}: {len(hits)} Monte-Carlo files of {design!r} {belief!r}; "
            f"the folder has {names}"
        )
    return hits[0]


def report(folder: Path, design: str, belief: str, split_hz: float = 1.0) -> str:
    """The Markdown of the module docstring for ``design`` under ``belief`` in the verdict
    folder ``folder``."""
    doc = json.loads(mc_file(folder, design, belief).read_text(encoding="utf-8"))
    key = doc["key"]
    r = np.max(np.asarray(doc["rmse"], dtype=float), axis=1)
    specs = preset_specs(int(key["of"]))[: int(key["n"])]
    X = np.array([_drawn(s) for s in specs])
    coef, r2 = drivers(X, r)
    p99 = float(np.percentile(r, 99))
    top = r >= p99
    lines = [
        f"`{design}` (seed {key['seed']}), {belief}, {len(r)} draws: p50 "
        f"{np.percentile(r, 50):.3f}, p99 {p99:.3f} deg; linear fit R² {r2:.2f}",
        "",
        "| drawn parameter | deg per SD | range at or above p99 | range drawn |",
        "|---|---|---|---|",
    ]
    for i in np.argsort(-np.abs(coef)):
        lines.append(
            f"| `{DRAWN[i]}` | {coef[i]:+.4f} | {X[top, i].min():.4g} – {X[top, i].max():.4g} | "
            f"{X[:, i].min():.4g} – {X[:, i].max():.4g} |"
        )
    order = np.argsort(r, kind="stable")
    picks = [(f"p{q}", int(order[round(q / 100 * (len(r) - 1))])) for q in ANATOMY_PERCENTILES]
    picks.append(("worst", int(order[-1])))
    picked = [specs[i] for _, i in picks]
    cal = None
    if belief == "self-calibrated":  # the folder's calibrations read, never written
        cal, _ = calibration_beliefs(picked, None, also=[folder / "calibration.json"])
    told = dict(zip((i for _, i in picks), believing(picked, belief, cal), strict=True))
    x = np.asarray(key["x"], dtype=float)
    lines += [
        "",
        f"| draw | payload (kg) | Coulomb (N·m) | dead zone (counts) | joint | RMSE (deg) | "
        f"below {split_hz:g} Hz | at or above | its largest component (Hz) | energy within "
        f"{REVERSAL_WINDOW_S:g} s of a reversal (of the time) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for label, i in picks:
        s = told[i].replace(controller=DESIGNS[design].controller)
        calibrate_specs([s])
        rec = assemble([s], nthread=1, controller=controller_builder(design, x, 1, s.Ts)).run()
        t = np.asarray(rec.t)
        q = np.asarray(rec["q_meas"]).reshape(len(t), -1)
        qr = np.asarray(rec["q_ref"]).reshape(len(t), -1)
        sel = t >= s.duration / 2.0
        err = np.degrees(q[sel] - qr[sel])
        again = float(np.sqrt(np.mean(err**2, axis=0)).max())
        if not np.isclose(again, r[i], rtol=1e-9, atol=1e-12):
            raise RuntimeError(f"draw {i}: re-run RMSE {again} is not the file's {r[i]}")
        tw = s.twin
        for j, joint in enumerate(rec.joint_names):
            rms, lo, hi, peak = band_rms(err[:, j], s.Ts, split_hz)
            share, cover = near_reversals(err[:, j], qr[sel][:, j], s.Ts, REVERSAL_WINDOW_S)
            lines.append(
                f"| {label} (#{i}) | {tw['payload']['mass']:.2f} | {tw['friction']['coulomb']:.3f} "
                f"| {tw['driver']['deadzone']:.1f} | {joint} | {rms:.3f} | {lo:.3f} | {hi:.3f} | "
                f"{peak:.2f} | {share:.0%} ({cover:.0%}) |"
            )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    """Print the report (module docstring)."""
    ap = argparse.ArgumentParser(prog="python -m experiments.verdict_tail", description=__doc__)
    ap.add_argument("--verdict", required=True, help="a rehabtwin tune verdict --out folder")
    ap.add_argument("--design", required=True, help="a design of that folder, e.g. pdc")
    ap.add_argument(
        "--belief",
        default="self-calibrated",
        choices=("told", "not told", "self-calibrated"),
        help="the belief its Monte-Carlo file ran (default self-calibrated)",
    )
    ap.add_argument("--split", type=float, default=1.0, help="frequency split, Hz (default 1)")
    args = ap.parse_args(argv)
    folder = Path(args.verdict)
    if not (folder / "mc").is_dir():
        print(f"error: --verdict {folder}: no mc/ folder (a tune verdict --out)", file=sys.stderr)
        return 2
    if not args.split > 0:
        print(f"error: --split must be > 0 Hz, got {args.split}", file=sys.stderr)
        return 2
    try:
        text = report(folder, args.design, args.belief, args.split)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    sys.stdout.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
