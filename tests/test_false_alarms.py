"""No false alarm: fault-free runs of every patient profile x controller (pdc, pid) x stiff /
compliant mode x 3 seeds with the default supervisor never trip (short runs: the start
transient, where the tremor and the compliant mode's yield tripped it, and 1.5 s of the lap).

The README's table is the same function over 7 s runs (``python -m experiments.false_alarms``).
"""

from __future__ import annotations

import pytest

from experiments.false_alarms import (
    PATIENTS,
    false_alarm_rows,
    false_alarm_specs,
    false_alarm_table,
)
from experiments.spec import RunSpec


def test_no_trip_over_fault_free_runs_of_every_profile_controller_and_mode() -> None:
    cases = false_alarm_specs(duration=1.5, seeds=(0, 1, 2))
    assert len(cases) == len(PATIENTS) * 2 * 2 * 3 and len(PATIENTS) == 7
    rows = false_alarm_rows(cases)
    bad = [r for r in rows if r["status"] != "ok" or r["tripped"]]
    assert not bad, false_alarm_table(rows)
    # every check was armed and under its threshold throughout
    assert all(max(r["worst"].values()) < 1.0 for r in rows)


def test_the_old_speed_window_trips_on_a_tremor() -> None:
    """A fault-free tremor run through the 20 ms speed window of before trips ``speed``, and the
    same run through today's filter does not: the test above guards the filter, not an idle
    supervisor.  The tremor is twice the profile's excitation (0.2): the Arm26 arm's muscles
    move the handle less than the first arm's did, so at 0.1 neither window trips in 1.5 s."""

    def run(supervisor: dict) -> dict:
        patient = {"profile": "tremor", "tremor_amplitude": 0.2}
        twin = {"payload": {"mass": 1.5}, "patient": patient}
        spec = RunSpec(controller="pdc", duration=1.5, seed=0, supervisor=supervisor, twin=twin)
        (row,) = false_alarm_rows([({"case": "tremor"}, spec)])
        return row

    old = run({"speed_filter": 0.02})
    assert old["tripped"] and old["reason"] == "speed"
    assert not run({})["tripped"]


@pytest.mark.parametrize("bad", ['{"own_encoder_counts": -1}', "{x", '{"nope": 1}'])
def test_bad_supervisor_settings_are_one_line_exit_2(
    bad: str, capsys: pytest.CaptureFixture[str]
) -> None:
    from experiments.false_alarms import main

    assert main(["--supervisor", bad]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: --supervisor:") and "\n" not in err
