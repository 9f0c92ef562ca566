"""The hazard table is made from the campaign's rows: detection, reaction, worst residual, the
run that shows it, and the hazards no check covers."""

from __future__ import annotations

import math

from experiments.fault_campaign import COLUMNS, csv_text
from experiments.hazards import HAZARDS, hazard_table, read_rows


def _row(fault, ctrl, patient, t_f, *, det, by, F, v, travel, ok, pre=False):
    return {
        "fault": fault,
        "joint": "q1",
        "controller": ctrl,
        "t_fault_s": t_f,
        "detected": det,
        "latency_ms": 10.0 if det else math.nan,
        "stop_ms": 100.0,
        "travel_mm": travel,
        "peak_speed_mps": v,
        "peak_robot_speed_mps": v if by != "speed" else 0.0,
        "peak_force_N": F,
        "within_limits": ok,
        "patient": patient,
        "status": "ok",
        "stopped_before_fault": pre,
        "tripped_by": by,
        "trip_s": t_f + 0.01,
        "cause": {"current": "driver", "pwm_runaway": "driver", "speed": "patient"}.get(by, ""),
        "beyond": "" if ok else ("robot_speed" if v > 0.25 else "force"),
        "beyond_s": math.nan if ok else t_f + 0.005,
    }


def test_the_table_reads_the_rows(tmp_path) -> None:
    rows = [
        _row(
            "driver_stuck",
            "pid",
            "relaxed",
            1.0,
            det=True,
            by="current",
            F=20.0,
            v=0.2,
            travel=30.0,
            ok=True,
        ),
        _row(
            "driver_stuck",
            "pdc",
            "weak",
            2.0,
            det=True,
            by="pwm_runaway",
            F=25.0,
            v=0.6,
            travel=250.0,
            ok=False,
        ),
        _row(
            "patient_spasm",
            "pid",
            "relaxed",
            1.5,
            det=False,
            by="",
            F=90.0,
            v=0.4,
            travel=80.0,
            ok=False,
        ),
        _row(
            "patient_spasm",
            "pid",
            "tremor",
            1.5,
            det=False,
            by="speed",
            F=10.0,
            v=0.1,
            travel=5.0,
            ok=True,
            pre=True,
        ),
    ]
    assert set(rows[0]) == set(COLUMNS)
    (tmp_path / "faults.csv").write_text(csv_text(rows))
    back = read_rows(tmp_path / "faults.csv")
    text = hazard_table(back, supervisor={"reaction": "cause"})
    stuck = next(line for line in text.splitlines() if "driver_stuck" in line)
    assert HAZARDS["driver_stuck"][0] in stuck
    assert "current, pwm_runaway (2/2)" in stuck and "driver: category 0, windings shorted" in stuck
    assert (
        "25 / 0.60 / 0.60 / 250" in stuck
        and "1/2 ✗ (robot_speed: 1)" in stuck
        and "pdc, weak, fault at 2.000 s" in stuck
    )
    spasm = next(line for line in text.splitlines() if "patient_spasm" in line)
    assert "nothing (0/1); 1 stopped before the fault" in spasm and "none (not detected)" in spasm
    assert "pid, relaxed" in spasm
    assert "payload drop" in text.split("Hazards no check covers:")[1]
    # the category-0 driver-off setting reads as such; a campaign at the defaults (its JSON
    # names no reaction) is cause-aware
    assert "category 0, windings open" in hazard_table(back, supervisor={"reaction": "category"})
    assert hazard_table(back, supervisor={}) == text


def test_the_runs_beyond_a_limit_say_whether_a_reaction_could_have_helped(tmp_path) -> None:
    """A limit first exceeded at or before the trip (or never tripped) was beyond any
    reaction; one exceeded after the trip with a known reason gives it (WHY)."""
    from experiments.hazards import WHY

    kw = {"F": 20.0, "v": 0.1, "travel": 300.0, "ok": False}
    early = _row("supply_loss", "pid", "weak", 1.0, det=True, by="supply", **kw)
    early |= {"beyond": "workspace", "beyond_s": 1.01, "trip_s": 1.01}
    late = _row("supply_loss", "pid", "assist", 2.0, det=True, by="supply", **kw)
    late |= {"beyond": "workspace", "beyond_s": 2.3, "trip_s": 2.001}
    missed = _row(
        "payload_drop",
        "pid",
        "tremor",
        1.0,
        det=False,
        by="",
        F=14.0,
        v=0.3,
        travel=170.0,
        ok=False,
    )
    (tmp_path / "faults.csv").write_text(csv_text([early, late, missed]))
    text = hazard_table(read_rows(tmp_path / "faults.csv"), supervisor={"reaction": "cause"})
    loss = next(line for line in text.splitlines() if line.startswith("* **supply_loss"))
    assert "2 run(s), 1 beyond it before the trip" in loss
    assert WHY[("supply_loss", "workspace")] in loss and "pid, weak, fault at 1.000 s" in loss
    # a limit passed inside the tick that holds the trip (the probes resolve a tick): before
    ticked = hazard_table(
        read_rows(tmp_path / "faults.csv"), supervisor={"reaction": "cause"}, tick=0.3
    )
    assert "2 run(s), 2 beyond it before the trip" in ticked
    drop = next(line for line in text.splitlines() if line.startswith("* **payload_drop"))
    assert "1 run(s), 1 beyond it before the trip; exceeded before any reaction" in drop
    # every run within limits: said so
    ok = _row(
        "overrun",
        "pid",
        "relaxed",
        1.0,
        det=True,
        by="watchdog",
        F=5.0,
        v=0.1,
        travel=10.0,
        ok=True,
    )
    (tmp_path / "faults.csv").write_text(csv_text([ok]))
    text = hazard_table(read_rows(tmp_path / "faults.csv"), supervisor={"reaction": "cause"})
    assert "Every valid run within its limits." in text


def test_stop_strategy_tables_from_csvs_run_apart(tmp_path, capsys) -> None:
    """Strategies run apart (--out) give one table (--table-from): within limits per class of
    fault, the worst robot-driven and true peak speeds side by side."""
    from experiments.stop_strategies import csv_name, main

    assert csv_name("driver off (category 0)") == "driver_off_category_0.csv"
    rows = [
        _row(
            "supply_loss",
            "pid",
            "weak",
            1.0,
            det=True,
            by="supply",
            F=14.0,
            v=0.59,
            travel=270.0,
            ok=False,
        ),
        _row(
            "patient_spasm",
            "pid",
            "relaxed",
            1.0,
            det=True,
            by="force",
            F=70.0,
            v=0.9,
            travel=150.0,
            ok=True,
        ),
    ]
    rows[1]["peak_robot_speed_mps"] = 0.02
    (tmp_path / csv_name("cause-aware")).write_text(csv_text(rows))
    assert main(["--table-from", str(tmp_path)]) == 0
    line = capsys.readouterr().out.splitlines()[2]
    assert (
        line == "| cause-aware | 1/2 | 0/1 | 1/1 | 70 | 0.59 | 0.9 | 270 | 70 / 0.02 / 0.9 / 150 |"
    )
    assert main(["--table-from", str(tmp_path / "none")]) == 2


def test_stop_strategies_out_keeps_a_users_file(tmp_path, capsys) -> None:
    """``--out`` into a folder holding a user's file of a strategy's CSV name: exit 2 before any
    run, the file untouched."""
    from experiments import stop_strategies

    mine = tmp_path / "cause_aware.csv"
    mine.write_text("mine\n")
    argv = ["--n", "1", "--patients", "relaxed", "--strategy", "cause-aware", "--out"]
    assert stop_strategies.main([*argv, str(tmp_path)]) == 2
    assert mine.read_text() == "mine\n"
    assert "cause_aware.csv" in capsys.readouterr().err


def test_the_stop_strategies_are_distinct_supervisors() -> None:
    """Each strategy's settings give a supervisor of its own (over the defaults: a strategy
    missing its ``reaction`` would silently be the cause-aware default)."""
    from experiments.stop_strategies import STRATEGIES
    from twin.supervisor import SupervisorConfig

    configs = {n: SupervisorConfig.from_dict(s) for n, s in STRATEGIES.items()}
    assert len({repr(c.to_dict()) for c in configs.values()}) == len(STRATEGIES)
    assert configs["driver off (category 0)"].reaction == "category"
    assert configs["cause-aware"] == SupervisorConfig()  # the default
