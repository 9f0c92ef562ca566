"""The fair verdict's statistics (experiments/verdict.py): expected values from closed forms and
hand computation, never from the code."""

from __future__ import annotations

import math

import numpy as np
import pytest

from experiments.verdict import paired_bootstrap, percentile, percentile_table


def test_percentile_by_hand() -> None:
    # n = 5: h = 4 q / 100; p50 -> x[2] = 3; p95 -> h = 3.8 -> 4 + 0.8 (10 - 4) = 8.8
    x = [10.0, 1.0, 4.0, 3.0, 2.0]
    assert percentile(x, 50) == 3.0
    assert percentile(x, 95) == pytest.approx(8.8)
    assert percentile(x, 100) == 10.0
    # a failed draw (+inf) is the worst value: an interpolation touching it is +inf, not nan
    assert percentile([1.0, 2.0, math.inf], 99) == math.inf
    assert percentile([1.0, 2.0, math.inf], 50) == 2.0
    with pytest.raises(ValueError, match="nan"):
        percentile([1.0, math.nan], 50)


def test_paired_bootstrap_closed_form() -> None:
    # b ~ U(0, 1), design a = 2 b on the same draws: p99(a) - p99(b) = 2 (0.99) - 0.99 = 0.99.
    # Each resample's difference is p99 of the resampled b, whose standard deviation is
    # sqrt(p (1 - p) / n) / f(q) = sqrt(0.0099 / n) for the uniform density f = 1.
    n = 4000
    b = np.random.default_rng(1).uniform(0.0, 1.0, n)
    d = paired_bootstrap(2.0 * b, b, q=99.0, resamples=2000, seed=7)
    half = 1.959964 * math.sqrt(0.99 * 0.01 / n)
    assert d.low < 0.99 < d.high
    assert (d.high - d.low) / 2 == pytest.approx(half, rel=0.3)
    assert d.excludes_zero()
    # same seed, same interval; a shift of the design by c moves everything by c exactly
    again = paired_bootstrap(2.0 * b, b, q=99.0, resamples=2000, seed=7)
    assert (again.low, again.high) == (d.low, d.high)
    shifted = paired_bootstrap(b + 0.25, b, q=99.0, resamples=500, seed=3)
    assert shifted.estimate == pytest.approx(0.25)
    assert shifted.low == pytest.approx(0.25) and shifted.high == pytest.approx(0.25)


def test_table_refuses_unpaired_and_marks_failures() -> None:
    vals = {"pid": {"told": [0.1, 0.2, 0.3]}, "pdc": {"told": [0.1, 0.2, math.inf]}}
    md, data = percentile_table(vals, resamples=200)
    assert data["pdc"]["told"]["failed"] == 1 and data["pdc"]["told"]["p99"] == math.inf
    assert "`pdc` | told | 3 | 1 |" in md
    with pytest.raises(ValueError, match="same draws"):
        percentile_table({"pid": {"told": [0.1, 0.2]}, "pdc": {"told": [0.1, 0.2, 0.3]}})
