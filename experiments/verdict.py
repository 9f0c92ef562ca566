"""The fair verdict's statistics (issue 26, item 4): percentiles of a Monte-Carlo metric and a
paired bootstrap interval on a design's percentile difference to a baseline.

Every design drives the SAME draws (twins of the robustness preset), so a design's values and the
baseline's are paired by draw: a bootstrap resample draws draw indices with replacement (one
index vector for both), and the statistic is the difference of the two percentiles on that
resample.  The interval is the percentile interval of the resampled differences.

A failed draw (the twin refused to run: MuJoCo warning, non-finite state) enters as ``+inf``:
the worst value, never dropped, so a design that fails more often cannot look better for it.
The percentile is numpy's default ("linear" interpolation between order statistics, the one the
robustness report quotes), written out here so that an infinite order statistic gives ``+inf``
instead of numpy's ``nan`` (``inf - inf``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "PERCENTILES",
    "DiffInterval",
    "paired_bootstrap",
    "percentile",
    "percentile_table",
]

#: The percentiles the verdict reports (per cent).
PERCENTILES: tuple[float, ...] = (50.0, 95.0, 99.0)


def percentile(values: ArrayLike, q: float, axis: int = -1) -> NDArray[np.float64] | float:
    """The ``q``-th percentile (0-100) along ``axis``, linear interpolation between order
    statistics (numpy's default method); ``+inf`` entries are the largest values and an
    interpolation that touches one gives ``+inf``.

    Parameters
    ----------
    values : array_like
        Values (e.g. RMSE in deg), ``nan`` refused.
    q : float
        Percentile in [0, 100].
    axis : int
        Axis of the samples.

    Returns
    -------
    float or ndarray
        Same unit as ``values``; a float for 1-D input.
    """
    if not 0.0 <= q <= 100.0:
        raise ValueError(f"percentile q must be in [0, 100], got {q}")
    x = np.sort(np.asarray(values, dtype=float), axis=axis)
    if np.isnan(x).any():
        raise ValueError("percentile of values with nan: a failed draw is +inf, not nan")
    x = np.moveaxis(x, axis, -1)
    n = x.shape[-1]
    if n == 0:
        raise ValueError("percentile of no values")
    h = (n - 1) * q / 100.0
    lo = math.floor(h)
    frac = h - lo
    a = x[..., lo]
    if frac == 0.0 or lo + 1 >= n:
        out = a
    else:
        b = x[..., lo + 1]
        with np.errstate(invalid="ignore"):
            out = np.where(np.isinf(b), np.inf, a + (b - a) * frac)
    return float(out) if np.ndim(out) == 0 else np.asarray(out, dtype=float)


@dataclass(frozen=True)
class DiffInterval:
    """A percentile difference (design − baseline) and its bootstrap interval (same unit as the
    values, e.g. deg).

    Attributes
    ----------
    q : float
        Percentile (per cent).
    estimate : float
        The difference on the draws themselves.
    low, high : float
        The percentile bootstrap interval.
    level : float
        Its confidence level (e.g. 0.95).
    resamples : int
        Bootstrap resamples.
    seed : int
        Seed of the resampling.
    n : int
        Paired draws.
    """

    q: float
    estimate: float
    low: float
    high: float
    level: float
    resamples: int
    seed: int
    n: int

    def excludes_zero(self) -> bool:
        """True when the whole interval is on one side of 0 (a difference the draws resolve)."""
        return self.low > 0.0 or self.high < 0.0

    def as_dict(self) -> dict[str, float | int]:
        """JSON-ready."""
        return {
            "q": self.q,
            "estimate": self.estimate,
            "low": self.low,
            "high": self.high,
            "level": self.level,
            "resamples": self.resamples,
            "seed": self.seed,
            "n": self.n,
        }


def paired_bootstrap(
    design: ArrayLike,
    baseline: ArrayLike,
    *,
    q: float = 99.0,
    resamples: int = 2000,
    level: float = 0.95,
    seed: int = 2026,
    chunk: int = 250,
) -> DiffInterval:
    """Percentile bootstrap interval of ``percentile(design, q) - percentile(baseline, q)``,
    paired by draw (one resample of draw indices for both).

    Parameters
    ----------
    design, baseline : array_like, shape (n,)
        The metric per draw (same draws, same order), ``+inf`` for a failed draw.
    q : float
        Percentile (per cent).
    resamples : int
        Bootstrap resamples (>= 100).
    level : float
        Confidence level of the interval, in (0, 1).
    seed : int
        Seed of ``numpy.random.default_rng`` (same seed, same interval).
    chunk : int
        Resamples drawn at a time (memory only; the result does not depend on it).
    """
    a = np.asarray(design, dtype=float)
    b = np.asarray(baseline, dtype=float)
    if a.ndim != 1 or a.shape != b.shape or a.size < 2:
        raise ValueError(
            f"paired samples need two 1-D arrays of one length >= 2, got {a.shape} and {b.shape}"
        )
    if resamples < 100:
        raise ValueError(f"resamples must be >= 100, got {resamples}")
    if not 0.0 < level < 1.0:
        raise ValueError(f"level must be in (0, 1), got {level}")
    n = a.size
    rng = np.random.default_rng(seed)
    diffs = np.empty(resamples)
    for start in range(0, resamples, chunk):
        m = min(chunk, resamples - start)
        idx = rng.integers(0, n, size=(m, n))
        da = np.asarray(percentile(a[idx], q, axis=1))
        db = np.asarray(percentile(b[idx], q, axis=1))
        with np.errstate(invalid="ignore"):
            diffs[start : start + m] = np.where(
                np.isinf(da) & np.isinf(db), np.nan, da - db
            )  # both infinite: undefined
    if np.isnan(diffs).any():
        lo = hi = math.nan
    else:
        tail = 100.0 * (1.0 - level) / 2.0
        lo = float(percentile(diffs, tail))
        hi = float(percentile(diffs, 100.0 - tail))
    pa, pb = float(percentile(a, q)), float(percentile(b, q))
    est = math.nan if (math.isinf(pa) and math.isinf(pb)) else pa - pb
    return DiffInterval(
        q=float(q),
        estimate=est,
        low=lo,
        high=hi,
        level=float(level),
        resamples=int(resamples),
        seed=int(seed),
        n=int(n),
    )


def percentile_table(
    values: Mapping[str, Mapping[str, Sequence[float]]],
    *,
    baseline: str = "pid",
    resamples: int = 2000,
    seed: int = 2026,
    q_diff: float = 99.0,
) -> tuple[str, dict[str, dict[str, dict[str, float | int]]]]:
    """Markdown table and JSON-ready numbers: per design × belief, p50 / p95 / p99 (deg), the
    failed draws, and the paired bootstrap interval of the ``q_diff`` percentile's difference to
    ``baseline`` on the same belief.

    Parameters
    ----------
    values : mapping design -> belief -> per-draw metric
        The metric (worse joint RMSE of the second lap, deg) per draw; every design of a belief
        on the same draws.
    baseline : str
        The design the differences are to.
    """
    rows = [
        "| design | belief | draws | failed | p50 (deg) | p95 (deg) | p99 (deg) | "
        f"p{q_diff:g} − `{baseline}` (deg) [95 % interval] |",
        "|---|---|---|---|---|---|---|---|",
    ]
    out: dict[str, dict[str, dict[str, float | int]]] = {}
    beliefs = list(dict.fromkeys(b for per in values.values() for b in per))
    for belief in beliefs:
        for design, per in values.items():
            if belief not in per:
                continue
            v = np.asarray(per[belief], dtype=float)
            ps = {f"p{q:g}": float(percentile(v, q)) for q in PERCENTILES}
            cell: dict[str, float | int] = {"n": int(v.size), "failed": int(np.isinf(v).sum())}
            cell |= ps
            diff = "—"
            base = values.get(baseline, {}).get(belief)
            if design != baseline and base is not None:
                if len(base) != v.size:
                    raise ValueError(
                        f"{design} and {baseline} ({belief}) are not on the same draws: "
                        f"{v.size} vs {len(base)}"
                    )
                d = paired_bootstrap(v, base, q=q_diff, resamples=resamples, seed=seed)
                cell |= {f"diff_{k}": x for k, x in d.as_dict().items()}
                diff = f"{d.estimate:+.4f} [{d.low:+.4f}, {d.high:+.4f}]"
            out.setdefault(design, {})[belief] = cell
            rows.append(
                f"| `{design}` | {belief} | {v.size} | {cell['failed']} | {ps['p50']:.4f} | "
                f"{ps['p95']:.4f} | {ps['p99']:.4f} | {diff} |"
            )
    return "\n".join(rows) + "\n", out
