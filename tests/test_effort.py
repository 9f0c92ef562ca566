"""Effort metrics (twin.effort) against closed forms: a sine's total variation 4·A·f per second,
its 2·f sign reversals per second, a known ripple frequency and amplitude recovered."""

from __future__ import annotations

import numpy as np
import pytest

from twin.effort import effort_metrics, reversal_rate, ripple, total_variation_rate


def _sine(A: float, f: float, Ts: float, periods: int, phase: float = 0.3) -> np.ndarray:
    t = np.arange(round(periods / f / Ts)) * Ts
    return A * np.sin(2 * np.pi * f * t + phase)


def test_sine_total_variation_is_4Af() -> None:
    Ts, A, f = 1e-3, 37.0, 2.5
    u = _sine(A, f, Ts, periods=20)
    assert total_variation_rate(u, Ts)[0] == pytest.approx(4 * A * f, rel=2e-3)


def test_sine_reverses_sign_2f_per_second() -> None:
    Ts, f = 1e-3, 3.0
    u = _sine(10.0, f, Ts, periods=30)
    assert reversal_rate(u, Ts)[0] == pytest.approx(2 * f, rel=0.02)
    assert reversal_rate(np.zeros(100), Ts)[0] == 0.0  # zeros are no reversals


def test_ripple_frequency_and_amplitude_recovered() -> None:
    Ts = 0.02
    t = np.arange(1000) * Ts  # 20 s
    slow = 0.5 * np.sin(2 * np.pi * 0.159 * t)  # the ellipse's fundamental: not ripple
    e = slow + 0.1 * np.sin(2 * np.pi * 5.0 * t)
    f, a = ripple(e, Ts)
    assert f[0] == pytest.approx(5.0, abs=0.05)
    assert a[0] == pytest.approx(0.1, rel=0.05)


def test_effort_metrics_of_a_record() -> None:
    class Rec(dict):
        Ts = 0.01
        joint_names = ("q1", "q12")

    n = 1000
    t = np.arange(n) * 0.01
    r = Rec(
        pwm=np.column_stack([20 * np.sin(2 * np.pi * t), 10 * np.sin(4 * np.pi * t)]),
        q_ref=np.zeros((n, 2)),
        q_meas=np.radians(
            np.column_stack([0.2 * np.sin(2 * np.pi * 7 * t), 0.1 * np.sin(2 * np.pi * 3 * t)])
        ),
    )
    m = effort_metrics(r, np.ones(n, bool))
    assert m["pwm_tv_counts_per_s"]["q1"] == pytest.approx(80.0, rel=0.01)
    assert m["pwm_tv_counts_per_s"]["q12"] == pytest.approx(80.0, rel=0.01)
    assert m["error_ripple_hz"]["q1"] == pytest.approx(7.0, abs=0.11)
    assert m["error_ripple_hz"]["q12"] == pytest.approx(3.0, abs=0.11)


def test_effort_of_a_verdicts_selected_gains_is_the_registry_controllers(tmp_path) -> None:
    """``--verdict``: the shipped ``pid``'s vector written as a GWO run file a verdict selected
    drives the main job exactly as the registry's ``pid`` (the same RMSE and effort)."""
    import json
    from pathlib import Path

    from experiments.effort_table import effort_rows, effort_rows_selected
    from experiments.tuning.coupled import PID_SPACE

    shipped = json.loads(Path("controllers/data/tuned_pid.json").read_text())
    p = shipped["params"]
    x = [p[k][j] for j in range(2) for k in ("kp", "ki", "kd", "kv", "kc")] + [p["deadzone"][0]]
    assert len(x) == PID_SPACE.dim
    run = tmp_path / "pid_7.json"
    run.write_text(json.dumps({"key": {"Ts": shipped["Ts"]}, "result": {"x": x}}))
    seeds = {"selected": {"pid": 7}, "runs": {"pid": {"7": {"file": str(run)}}}}
    (tmp_path / "seeds.json").write_text(json.dumps(seeds))
    got = effort_rows_selected(tmp_path)["pid (7)"]
    want = effort_rows(("pid",))["pid"]
    assert got["joint_rmse_deg"] == want["joint_rmse_deg"]
    assert got["effort"] == want["effort"]
    x[0] *= 0.5  # the run file's vector is the one driven: another vector, another run
    run.write_text(json.dumps({"key": {"Ts": shipped["Ts"]}, "result": {"x": x}}))
    other = effort_rows_selected(tmp_path)["pid (7)"]
    assert other["joint_rmse_deg"]["q1"] != want["joint_rmse_deg"]["q1"]
