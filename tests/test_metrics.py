"""Metrics over a window: closed-form values on synthetic records."""

from __future__ import annotations

import numpy as np
import pytest

from twin.errors import MetricsError
from twin.metrics import handle_error_mm, joint_max_error_deg, joint_rmse_deg, summary
from twin.record import RunRecord


def _record() -> RunRecord:
    n, Ts = 8, 0.5
    t = np.arange(n) * Ts
    err = np.where(t < 2.0, np.deg2rad(4.0), np.deg2rad(1.0))  # 4 deg, then 1 deg from t = 2 s
    q_ref = np.zeros((n, 1))
    ch = {
        "q_ref": q_ref,
        "q_meas": q_ref - err[:, None],
        "handle_xy": np.zeros((n, 2)),
        "handle_ref_xy": np.stack(
            [np.where(t < 2.0, 0.003, 0.0), np.where(t < 2.0, 0.004, 0.002)], axis=1
        ),
        "pwm": np.where(t < 2.0, 255.0, 10.0)[:, None],
        "saturated": (t < 1.0)[:, None],
        "current": np.where(t < 3.0, 2.0, -6.0)[:, None],
        "temperature": (30.0 + t)[:, None],
        "loop_gap": np.where(t == 1.5, 3e-6, 1e-7),
    }
    return RunRecord(t=t, channels=ch, meta={"Ts": Ts, "joint_names": ["q1"]})


def test_rmse_and_errors_per_window():
    rec = _record()
    assert joint_rmse_deg(rec)["q1"] == pytest.approx(np.sqrt((4 * 16 + 4 * 1) / 8))
    assert joint_rmse_deg(rec, start=2.0)["q1"] == pytest.approx(1.0)
    assert joint_rmse_deg(rec, stop=2.0)["q1"] == pytest.approx(4.0)
    assert joint_max_error_deg(rec, start=2.0)["q1"] == pytest.approx(1.0)
    assert handle_error_mm(rec, stop=2.0) == pytest.approx({"rms_mm": 5.0, "max_mm": 5.0})
    assert handle_error_mm(rec, start=2.0) == pytest.approx({"rms_mm": 2.0, "max_mm": 2.0})


def test_summary_takes_every_metric_from_the_window():
    rec = _record()
    s = summary(rec, start=2.0, stop=3.5)  # ticks 2.0, 2.5, 3.0
    assert s["duration_s"] == pytest.approx(1.5) and (s["start_s"], s["stop_s"]) == (2.0, 3.5)
    assert s["max_abs_pwm"] == 10.0 and s["saturated_fraction"] == 0.0
    assert s["peak_current_a"] == 6.0
    assert s["rms_current_a"] == [pytest.approx(np.sqrt((4 + 4 + 36) / 3))]
    assert s["max_temperature_c"] == pytest.approx(33.0)
    assert s["final_temperature_c"] == [pytest.approx(33.0)]
    assert s["max_loop_gap_m"] == pytest.approx(1e-7)
    whole = summary(rec)
    assert whole["saturated_fraction"] == pytest.approx(2 / 8)
    assert whole["max_loop_gap_m"] == pytest.approx(3e-6)
    assert whole["peak_current_a"] == 6.0 and whole["max_abs_pwm"] == 255.0
    with pytest.raises(MetricsError, match="holds no tick"):
        summary(rec, start=3.6, stop=3.9)
    with pytest.raises(MetricsError, match="finite"):
        summary(rec, start=float("nan"))
