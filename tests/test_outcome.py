"""The one-line summary names a trip (check, time, state) and the exit status tells a run that
exceeded its own limits (3) or was stopped before any fault (4) from a plain success (0)."""

from __future__ import annotations

import re

import pytest

from experiments.cli import main
from experiments.outcome import EXIT_LIMITS, EXIT_OK, EXIT_STOPPED, safety_outcome
from experiments.running import run_spec
from experiments.spec import RunSpec


def _result(**kw):
    res = run_spec(RunSpec(controller="pid", duration=0.4, twin={"payload": {"mass": 1.5}}, **kw))
    assert res.status == "ok", res.reason
    return res


def test_a_clean_run_exits_0_and_says_so() -> None:
    text, code = safety_outcome(_result(supervisor={}))
    assert code == EXIT_OK
    assert "supervisor: armed, no trip" in text
    assert "safety flags over the run: none (in the window: none)" in text


def test_a_limit_exceeded_before_the_scoring_window_exits_3() -> None:
    """A 1 mm/s speed limit is passed in the start transient, before the window: the windowed
    safety block may not see it, the whole-run check does."""
    res = _result(limits={"handle_speed_max": 0.001})
    text, code = safety_outcome(res)
    assert code == EXIT_LIMITS
    assert re.search(r"safety flags over the run: [^(]*robot_driven_speed", text)


def test_a_trip_without_a_fault_exits_4_naming_check_time_and_state() -> None:
    res = _result(supervisor={"following_error_max": 1e-4})
    text, code = safety_outcome(res)
    trip = res.metrics["supervisor"]["trip_time_s"]
    assert code == EXIT_STOPPED
    # cause-aware (the default): the cause named with the state
    needle = f"supervisor: tripped following_error at {trip:.3f} s (stopped, no fault injected"
    assert f"{needle}, cause motion)" in text


def test_a_trip_after_the_fault_within_limits_exits_0() -> None:
    res = _result(faults=[{"kind": "overrun", "start": 0.2}], supervisor={})
    text, code = safety_outcome(res)
    pattern = r"tripped watchdog at 0\.2\d\d s \(stopped, \d+ ms after the fault, cause timing\)"
    assert re.search(pattern, text)
    assert code == EXIT_OK, text


@pytest.mark.parametrize(
    ("supervisor", "rc", "needle"),
    [
        ('{"following_error_max": 0.0001}', EXIT_STOPPED, "tripped following_error at 0.0"),
        ("{}", EXIT_OK, "supervisor: armed, no trip"),
    ],
)
def test_ellipse_prints_the_trip_and_exits_with_its_code(tmp_path, capsys, supervisor, rc, needle):
    argv = ["ellipse", "--out", str(tmp_path / "r"), "--duration", "0.4", "--controller", "pid"]
    assert main([*argv, "--supervisor", supervisor]) == rc
    assert needle in capsys.readouterr().out
