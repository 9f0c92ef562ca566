"""Effort a patient feels: how much and how fast the command moves, and the error's ripple.

Pure functions of sampled signals (PWM counts, errors in deg, ticks ``Ts`` s apart), and
:func:`effort_metrics`, the same over a run record's window (per joint):

* ``pwm_tv_counts_per_s``: total variation of the duty in effect, ``Σ |u(k) − u(k−1)|`` over the
  window divided by its duration (counts/s).  A sine ``A sin(2π f t)`` sampled finely over whole
  periods has ``4 A f`` (:func:`total_variation_rate`);
* ``pwm_reversals_per_s``: sign reversals of the duty (``u(k) u(k') < 0`` for consecutive
  non-zero samples; zeros are skipped) per second — the motor's torque changing direction; a sine
  has ``2 f``;
* ``error_ripple_hz`` and ``error_ripple_deg``: the frequency and amplitude of the largest peak
  of the tracking error's spectrum at or above :data:`RIPPLE_MIN_HZ` (Hann-windowed periodogram,
  mean removed; amplitude = the peak's sine amplitude, window gain corrected) — the ripple, not
  the reference's slow harmonics (the article's ellipse is 0.16 Hz).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "RIPPLE_MIN_HZ",
    "effort_metrics",
    "reversal_rate",
    "ripple",
    "total_variation_rate",
]

#: Lowest frequency (Hz) counted as ripple (above the ellipse's first harmonics, 0.16 Hz each).
RIPPLE_MIN_HZ = 1.0


def _cols(a: ArrayLike) -> NDArray[np.float64]:
    x = np.asarray(a, dtype=float)
    return x[:, None] if x.ndim == 1 else x.reshape(x.shape[0], -1)


def total_variation_rate(u: ArrayLike, Ts: float) -> NDArray[np.float64]:
    """``Σ_k |u(k) − u(k−1)|`` over the ``N`` samples divided by ``N · Ts`` (per column)."""
    x = _cols(u)
    if x.shape[0] < 2 or not Ts > 0:
        raise ValueError("need at least 2 samples and Ts > 0")
    return np.abs(np.diff(x, axis=0)).sum(axis=0) / (x.shape[0] * Ts)


def reversal_rate(u: ArrayLike, Ts: float) -> NDArray[np.float64]:
    """Sign reversals of ``u`` per second (zeros skipped), per column."""
    x = _cols(u)
    if x.shape[0] < 2 or not Ts > 0:
        raise ValueError("need at least 2 samples and Ts > 0")
    out = np.empty(x.shape[1])
    for j in range(x.shape[1]):
        s = np.sign(x[:, j])
        s = s[s != 0]
        out[j] = np.count_nonzero(s[1:] != s[:-1]) / (x.shape[0] * Ts)
    return out


def ripple(
    e: ArrayLike, Ts: float, f_min: float = RIPPLE_MIN_HZ
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Dominant ripple frequency (Hz) and amplitude (the error's unit) at ``f >= f_min``.

    Hann-windowed periodogram of each column (mean removed); NaN where no bin lies in
    ``[f_min, 1/(2 Ts)]``.
    """
    x = _cols(e)
    n = x.shape[0]
    if n < 4 or not Ts > 0:
        raise ValueError("need at least 4 samples and Ts > 0")
    w = np.hanning(n)
    X = np.fft.rfft((x - x.mean(axis=0)) * w[:, None], axis=0)
    f = np.fft.rfftfreq(n, Ts)
    amp = 2.0 * np.abs(X) / w.sum()  # a sine of amplitude A peaks at ~A
    band = f >= f_min
    freq = np.full(x.shape[1], np.nan)
    a = np.full(x.shape[1], np.nan)
    if band.any():
        k = np.argmax(amp[band], axis=0)
        freq = f[band][k]
        a = amp[band][k, np.arange(x.shape[1])]
    return freq, a


def effort_metrics(record: object, sel: NDArray[np.bool_]) -> dict[str, dict[str, float | None]]:
    """The effort metrics (module docstring) of a record over the ticks ``sel``, per joint.

    Needs the channels ``pwm``, ``q_ref`` and ``q_meas`` (rad) and the record's ``Ts`` and
    ``joint_names``.
    """
    Ts = float(record.Ts)  # type: ignore[attr-defined]
    names = tuple(record.joint_names)  # type: ignore[attr-defined]
    rec: Any = record
    u = _cols(rec["pwm"][sel])
    err = np.degrees(_cols(rec["q_meas"][sel]) - _cols(rec["q_ref"][sel]))
    if u.shape[0] < 4:
        return {}
    tv, rev = total_variation_rate(u, Ts), reversal_rate(u, Ts)
    f, a = ripple(err, Ts)

    def per_joint(v: NDArray[np.float64]) -> dict[str, float | None]:
        return {
            n: float(x) if np.isfinite(x) else None
            for n, x in zip(names, v[: len(names)], strict=False)
        }

    return {
        "pwm_tv_counts_per_s": per_joint(tv),
        "pwm_reversals_per_s": per_joint(rev),
        "error_ripple_hz": per_joint(f),
        "error_ripple_deg": per_joint(a),
    }
