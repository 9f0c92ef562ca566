"""``compare --patient NAME``: the coupled twin with the arm vs the same twin without it (its
reference); the bench and TS rows patient-free and labelled so (docs/patient.md)."""

from __future__ import annotations

import json

import numpy as np

from experiments.cli import main
from twin.record import RunRecord


def test_compare_with_a_patient_adds_the_coupled_twin_with_the_arm(tmp_path):
    out = tmp_path / "cmp"
    argv = ["compare", "--out", str(out), "--controller", "pid", "--duration", "1.0"]
    assert main([*argv, "--patient", "resist"]) == 0
    rows = [json.loads(x) for x in (out / "results.jsonl").read_text().splitlines()]
    cases = sorted(
        (r["case"]["plant"], r["case"]["joint"] or "", r["case"]["patient"]) for r in rows
    )
    assert cases == [
        ("bench", "q1", "none"),
        ("bench", "q12", "none"),
        ("coupled", "", "none"),
        ("coupled", "", "resist"),
        ("ts", "q1", "none"),
        ("ts", "q12", "none"),
    ]
    for r in rows:
        rec = RunRecord.load(out / r["record"])
        armed = r["case"]["patient"] == "resist"
        assert ("interaction_force" in rec) == armed, r["case"]
        if r["case"]["plant"] != "ts":
            assert (r["spec"]["twin"]["patient"]["profile"] == "resist") == armed
        if armed:  # the peak force in the table: max |F| over the scoring window of the record
            t0, t1 = r["window_s"]
            sel = (rec.t >= t0 - 1e-12) & (rec.t <= t1 + 1e-12)
            peak = np.linalg.norm(rec["interaction_force"][sel], axis=-1).max()
            line = next(
                x
                for x in json.loads((out / "compare.json").read_text())["rows"]
                if x.get("patient") == "resist"
            )
            assert abs(line["peak_force_n"] - peak) <= 1e-9 * peak
    table = (out / "compare.md").read_text()
    assert "| pid | ts | none (TS model: no twin, no arm) |" in table
    assert "| pid | bench | none (bench: no handle) |" in table
    assert "| pid | coupled | none (reference) |" in table
    assert "| pid | coupled | resist |" in table
    assert "tracking_pid_coupled_resist.png" in {p.name for p in (out / "figures").iterdir()}
    # the reference row is the comparison without a patient: the same coupled spec
    ref = tmp_path / "ref"
    assert main(["compare", "--out", str(ref), "--controller", "pid", "--duration", "1.0"]) == 0
    plain = [json.loads(x) for x in (ref / "results.jsonl").read_text().splitlines()]
    assert "| patient |" not in (ref / "compare.md").read_text()
    key = {r["case"]["plant"] + (r["case"]["joint"] or ""): r["hash"] for r in plain}
    for r in rows:
        if r["case"]["patient"] == "none":
            assert r["hash"] == key[r["case"]["plant"] + (r["case"]["joint"] or "")]


def test_compare_benches_carry_the_payload() -> None:
    """coupled − bench is the cross-coupling alone: each bench gets the coupled twin's payload."""
    from experiments.cmd_compare import compare_specs

    cases = compare_specs(
        controllers=("pid",),
        twin={"payload": {"mass": 1.5}},
        reference={"kind": "ellipse"},
        Ts=0.02,
        duration=1.0,
    )
    plants = {c["plant"]: s for c, s in cases}
    assert plants["bench"].twin["payload"]["mass"] == 1.5
    assert plants["coupled"].twin["payload"]["mass"] == 1.5
