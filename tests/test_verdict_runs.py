"""The fair verdict's runs (experiments/verdict_runs.py): the Monte-Carlo driver against the
registry's own path, and the per-draw calibration cache against calibrating per run."""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path

import numpy as np

from experiments.assemble import assemble
from experiments.verdict_runs import believing, calibration_beliefs, mc_rmse, preset_specs

_KEYS = ("kp", "ki", "kd", "kv", "kc")


def _shipped_pid_x() -> list[float]:
    """The shipped pid's decision vector (experiments.tuning.coupled.PID_SPACE order)."""
    f = resources.files("controllers").joinpath("data", "tuned_pid.json")
    g = json.loads(f.read_text(encoding="utf-8"))["params"]
    return [g[k][0] for k in _KEYS] + [g[k][1] for k in _KEYS] + [g["deadzone"][0]]


def test_driver_matches_the_registry_and_calibration_cache(tmp_path: Path) -> None:
    specs = preset_specs(2)
    x = _shipped_pid_x()
    # not told: the registry's pid (its shipped file, its own compensation scaling) on draw 0,
    # second lap of the record, against the driver's batch of the design's vector
    rec = assemble(specs[0].replace(controller="pid")).run()
    sel = rec.t >= specs[0].duration / 2
    err = np.degrees(rec["q_meas"][sel] - rec["q_ref"][sel])
    expected = np.sqrt(np.mean(err**2, axis=0))
    got, failed = mc_rmse("pid", x, specs, chunk=2)
    assert not failed
    np.testing.assert_allclose(got[0], expected, rtol=1e-12)
    # self-calibrated: each draw calibrated once, cached, told to the design; the same numbers
    # as the run that calibrates itself (RunSpec.calibrate)
    cache = tmp_path / "calibration.json"
    cal, cpu = calibration_beliefs(specs, cache)
    assert cpu > 0 and cache.exists()
    again, cpu2 = calibration_beliefs(specs, cache)
    assert cpu2 == 0.0 and [c["belief"] for c in again] == [c["belief"] for c in cal]
    cached, _ = mc_rmse("pid", x, believing(specs, "self-calibrated", cal), chunk=2)
    per_run, _ = mc_rmse(
        "pid", x, [s.replace(controller_twin=None, calibrate=True) for s in specs], chunk=2
    )
    np.testing.assert_array_equal(cached, per_run)
    assert not np.array_equal(cached, got)  # the belief matters


def test_a_result_of_another_folder_is_reused_only_for_its_key(tmp_path: Path) -> None:
    from experiments.verdict_runs import _stored

    other = tmp_path / "other"
    (other / "mc").mkdir(parents=True)
    key = {"design": "pid", "seed": 1, "x": [1.0], "belief": "told", "n": 2, "of": 2}
    (other / "mc" / "pid_1_told.json").write_text(json.dumps({"key": key, "rmse": [[1, 2]]}))
    here = tmp_path / "here" / "mc" / "pid_1_told.json"
    assert _stored(here, key, [other]) == {"key": key, "rmse": [[1, 2]]}
    assert _stored(here, key | {"n": 3}, [other]) is None  # other draws: run again
    assert _stored(here, key, []) is None


def test_stored_calibrations_of_another_estimator_are_not_reused(monkeypatch) -> None:
    # the calibration cache's key carries the estimator's version, a self-calibrated result's
    # key the beliefs it was told: a result of the biased static fit is never read back
    import experiments.verdict_runs as vr

    spec = preset_specs(2)[0]
    now = vr._calibration_key(spec)
    monkeypatch.setattr(vr, "ESTIMATOR_VERSION", vr.ESTIMATOR_VERSION - 1)
    assert vr._calibration_key(spec) != now
    a = vr._mc_key("pid", 1, [1.0], "self-calibrated", 1, 2, [{"belief": {"c": 0.6}}])
    b = vr._mc_key("pid", 1, [1.0], "self-calibrated", 1, 2, [{"belief": {"c": 0.8}}])
    assert a != b and a["calibration"] != b["calibration"]
    assert "calibration" not in vr._mc_key("pid", 1, [1.0], "told", 1, 2)


def test_tuning_beliefs_one_per_verdict(tmp_path: Path) -> None:
    """Runs tuned not told are read (their own verdict, keyed apart); an unknown tuning belief
    and a mix of tuning beliefs in one verdict are refused, naming the runs."""
    import pytest

    import experiments.verdict_runs as vr
    from twin.errors import ConfigError

    def write(folder: Path, design: str, seed: int, belief: str | None) -> None:
        (folder / "runs").mkdir(parents=True, exist_ok=True)
        key = {} if belief is None else {"belief": belief}
        doc = {"key": key, "result": {"design": design, "seed": seed}}
        (folder / "runs" / f"{design}_{seed}.json").write_text(json.dumps(doc))

    write(tmp_path / "nt", "pid", 1, "nominal")
    write(tmp_path / "nt", "pdc", 1, "nominal")
    assert vr.tuning_belief(vr.load_runs([tmp_path / "nt"])) == "nominal"
    write(tmp_path / "told", "pdc-rules", 1, None)  # older run files: no belief = told
    assert vr.tuning_belief(vr.load_runs([tmp_path / "told"])) == "truth"
    with pytest.raises(
        ConfigError, match=r"'nominal': \['pdc 1', 'pid 1'\], 'truth': \['pdc-rules 1'\]"
    ):
        vr.tuning_belief(vr.load_runs([tmp_path / "nt", tmp_path / "told"]))
    write(tmp_path / "odd", "pid", 2, "calibrated")
    with pytest.raises(ConfigError, match=r"tuned told 'calibrated'; valid tuning beliefs"):
        vr.load_runs([tmp_path / "odd"])
    # its seeds' table says the held-out twins ran not told, as the gains were tuned
    runs = vr.load_runs([tmp_path / "nt"])
    for per in runs.values():
        per[1] |= {"cost": 0.1, "wall_s": 1.0}
    held = {n: {1: {"worst_deg": 0.2, "worst_twin": "x"}} for n in runs}
    assert "held-out worst, not told (deg)" in vr._seed_table(runs, held, {"pid": 1, "pdc": 1})
    # a not-told tuning's Monte-Carlo result is never read back as the told tuning's
    told = vr._mc_key("pid", 1, [1.0], "not told", 2, 2)
    assert "tuned" not in told
    assert vr._mc_key("pid", 1, [1.0], "not told", 2, 2, tuned="nominal") == told | {
        "tuned": "nominal"
    }


def test_runs_of_two_tuning_sets_are_not_one_budget() -> None:
    import pytest

    from experiments.verdict_runs import _budget
    from twin.errors import ConfigError

    key = {"iterations": 14, "agents": 10, "leaders": "elitist", "Ts": 0.025}
    same = {"pdc": {1: {"key": dict(key)}}, "pid": {1: {"key": key | {"scenarios": "default"}}}}
    assert _budget(same) == (14, 10, "elitist", 0.025)
    mixed = {"pdc": {1: {"key": dict(key)}}, "pid": {1: {"key": key | {"scenarios": "corners"}}}}
    with pytest.raises(ConfigError, match="scenario set"):
        _budget(mixed)
