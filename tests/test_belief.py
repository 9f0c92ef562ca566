"""Truth and belief: ``controller_twin`` changes the controller and nothing else; sweeps tell the
controller the grid values and not the draws (unless said otherwise), and say which."""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest

from experiments.assemble import assemble
from experiments.running import run_spec
from experiments.spec import RunSpec, SpecError, canonical_json
from experiments.sweep_def import SweepDefinition
from twin.constants import ARTICLE_TS_ASSUMED_S as TS

NOMINAL_DZ = 6.0  # counts: the twin the shipped compensations are stated for


def _shipped(name: str) -> dict:
    from importlib import resources

    path = resources.files("controllers") / "data" / f"tuned_{name}.json"
    return json.loads(path.read_text())["params"]


def test_a_spec_without_controller_twin_keeps_its_hash():
    """The hash of a spec of the old fields is SHA-256 of their canonical JSON (hand-built), of
    the controller's shipped gain file's digest (tests/test_spec_data_hash.py) and of what
    produced the result (issue 24): ``"\\0model " + model_fingerprint()`` (the coupled plant
    compiles MJCF) and ``"\\0code " + code_fingerprint()`` -- a result is keyed by the model
    files and code too, so a spec without ``controller_twin`` keeps the hash of those inputs
    (the fingerprints are checked on their own in tests/test_provenance.py)."""
    spec = RunSpec(controller="pid", duration=2.0)
    old = {
        "plant": "coupled",
        "twin": json.loads(canonical_json(spec.to_dict()["twin"])),
        "reference": spec.to_dict()["reference"],
        "controller": "pid",
        "controller_params": {},
        "Ts": spec.Ts,
        "duration": 2.0,
        "score_start": None,
        "score_stop": None,
        "joint": None,
        "seed": 0,
        "limits": None,
    }
    from importlib import resources

    gains = (resources.files("controllers") / "data" / "tuned_pid.json").read_bytes()
    digest = hashlib.sha256(
        b"tuned_pid.json\0" + hashlib.sha256(gains).hexdigest().encode() + b"\0"
    ).hexdigest()
    from experiments.provenance import code_fingerprint, model_fingerprint

    text = canonical_json(old) + "\0data " + digest
    text += "\0model " + model_fingerprint() + "\0code " + code_fingerprint()
    expected = hashlib.sha256(text.encode()).hexdigest()[:16]
    assert "controller_twin" not in spec.to_dict() and spec.hash == expected
    told = spec.replace(controller_twin={"driver": {"deadzone": 3.0}})
    assert told.hash != spec.hash and RunSpec.from_json(told.to_json()) == told


@pytest.mark.parametrize("name,key", [("pid", "deadzone"), ("pdc", "deadzone")])
def test_controller_twin_changes_the_controller_and_nothing_else(name, key):
    truth = {"driver": {"deadzone": 0.0}, "payload": {"mass": 1.0}}
    told = {"driver": {"deadzone": 9.0}, "payload": {"mass": 1.0}}
    honest = RunSpec(controller=name, duration=1.0, twin=truth)
    fooled = honest.replace(controller_twin=told)
    a, b = assemble(honest), assemble(fooled)
    # the plant, the reference and the stages are the truth's
    assert a.plant.config.to_dict() == b.plant.config.to_dict() == honest.twin_config().to_dict()
    np.testing.assert_array_equal(a.q_ref, b.q_ref)
    assert [(type(st), dict(st.meta())) for st in a.stages] == [
        (type(st), dict(st.meta())) for st in b.stages
    ]  # the sensing of the TRUE twin (its encoder, driver, timing)
    # the controller's dead-zone compensation: shipped value x told dead zone / 6 counts
    shipped = np.asarray(_shipped(name)["deadzone"], dtype=float)
    np.testing.assert_array_equal(a.controller.deadzone, shipped * 0.0)
    np.testing.assert_allclose(b.controller.deadzone, shipped * 9.0 / NOMINAL_DZ, rtol=1e-15)
    # and it is the controller a spec whose truth is the told twin gets
    c = assemble(RunSpec(controller=name, duration=1.0, twin=told)).controller
    for attr in vars(c):
        x, y = getattr(c, attr), getattr(b.controller, attr)
        if isinstance(x, np.ndarray):
            np.testing.assert_array_equal(x, y, err_msg=attr)
    # the records differ only through the controller (same twin in the record's meta)
    ra, rb = run_spec(honest), run_spec(fooled)
    assert ra.record.meta["plant_config"] == rb.record.meta["plant_config"]
    assert not np.array_equal(ra.record["pwm"], rb.record["pwm"])


def test_controller_twin_is_validated_and_refused_on_the_ts_model():
    with pytest.raises(SpecError, match="controller_twin"):
        RunSpec(controller_twin={"driver": {"deadzone": -1.0}})
    with pytest.raises(SpecError, match="controller_twin"):
        RunSpec(plant="ts", joint="q1", controller_twin={})


def test_sweep_grid_values_are_known_draws_unknown_and_each_case_says_which():
    base = RunSpec().twin_config().to_dict()
    d = SweepDefinition(
        grid={"driver.deadzone": [0.0, 12.0], "payload.mass": [0.0, 2.0]},
        unknown=["driver.deadzone"],
        controllers=["pid"],
        Ts=TS,
        duration=1.0,
    )
    for case, spec in d.cases():
        assert case["unknown"] == "driver.deadzone"
        told = spec.told_config()
        assert told.driver.deadzone == base["driver"]["deadzone"]  # not told: the base twin's
        assert told.payload.mass == case["payload.mass"]  # told
        assert spec.twin_config().driver.deadzone == case["driver.deadzone"]  # the truth
    known = SweepDefinition(grid={"driver.deadzone": [0.0, 12.0]}, Ts=TS, duration=1.0)
    assert all(c["unknown"] == "none" and s.controller_twin is None for c, s in known.cases())
    mc = SweepDefinition(
        mc=2,
        seed=1,
        draws={"friction.coulomb": "uniform:0.4,0.8", "payload.mass": "uniform:0,2"},
        known=["payload.mass"],
        Ts=TS,
        duration=1.0,
    )
    for case, spec in mc.cases():
        assert case["unknown"] == "friction.coulomb"
        assert spec.told_config().friction.coulomb == base["friction"]["coulomb"]
        assert spec.told_config().payload.mass == case["payload.mass"]
    with pytest.raises(SpecError, match="not a grid dimension"):
        SweepDefinition(grid={"payload.mass": [0.0]}, unknown=["driver.deadzone"])
    with pytest.raises(SpecError, match="only twin parameters"):
        SweepDefinition(grid={"Ts": [0.02]}, unknown=["Ts"])


def test_the_viewer_is_handed_loops_built_by_the_assembly():
    """``rehabtwin view``'s live factories build the loop of the live spec (payload, ellipse,
    Ts, duration) through the one assembly; the viewer (twin) builds none."""
    import ast
    from pathlib import Path

    from experiments.cmd_view import controller_factories, live_spec

    settings = {"a": 0.1, "b": 0.05, "xc": 0.0, "yc": 0.3, "omega": 1.0, "payload": 0.7,
                "duration": 1.0, "Ts": TS, "controller": "pid"}  # fmt: skip
    loop = controller_factories()["pid"](settings)
    spec = live_spec("pid", settings)
    assert loop.plant.config.payload.mass == 0.7 and loop.Ts == TS and loop.n == round(1.0 / TS)
    np.testing.assert_array_equal(loop.q_ref, assemble(spec).q_ref)
    shipped = np.asarray(_shipped("pid")["deadzone"], dtype=float)  # told the nominal twin
    np.testing.assert_allclose(loop.controller.deadzone, shipped, rtol=1e-15)
    viewer = Path(__file__).resolve().parents[1] / "twin" / "visual" / "viewer"  # a package
    names = {
        n.func.id if isinstance(n.func, ast.Name) else getattr(n.func, "attr", "")
        for module in sorted(viewer.glob("*.py"))
        for n in ast.walk(ast.parse(module.read_text()))
        if isinstance(n, ast.Call)
    }
    assert not names & {"ClosedLoop", "run_closed_loop", "make_controller", "assemble"}


def test_sweep_rows_and_summary_say_what_the_controller_was_not_told(tmp_path):
    import csv

    from experiments.cli import main

    out = tmp_path / "sw"
    argv = ["sweep", "--out", str(out), "--grid", "driver.deadzone=0,12", "--unknown",
            "driver.deadzone", "--grid", "payload.mass=0", "--duration", "0.5", "--Ts", str(TS),
            "--no-progress", "--backend", "batch"]  # fmt: skip
    assert main(argv) == 0
    rows = [json.loads(line) for line in (out / "results.jsonl").read_text().splitlines()]
    assert {r["case"]["unknown"] for r in rows} == {"driver.deadzone"}
    for r in rows:  # told the base twin's dead zone (6 counts), driven on the swept one
        assert r["spec"]["controller_twin"]["driver"]["deadzone"] == NOMINAL_DZ
        assert r["spec"]["twin"]["driver"]["deadzone"] == r["case"]["driver.deadzone"]
    table = list(csv.DictReader((out / "summary.csv").open()))
    assert [t["unknown"] for t in table] == ["driver.deadzone"] * 2
    assert json.loads((out / "sweep.json").read_text())["unknown"] == ["driver.deadzone"]
