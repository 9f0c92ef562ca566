"""Tuning on the coupled twin: scenarios, batched scoring = one twin at a time, shipped data."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from controllers.pid import load_tuned_pid, tuned_pid
from controllers.tracking_pdc import load_tuned_pdc, tuned_pdc
from experiments.tuning.coupled import (
    HELD_OUT,
    PDC_SPACE,
    PID_SPACE,
    SCENARIOS,
    CoupledScorer,
    scenario_config,
    score_one_at_a_time,
)
from twin.config import TwinConfig
from twin.constants import ARTICLE_TS_ASSUMED_S as TS
from twin.references import EllipseReference


def test_scenarios_cover_the_issue_set_and_held_out_twins_are_outside() -> None:
    vals = set(SCENARIOS.values())
    assert {p for p, _, _, _, _ in vals} == {0.0, 1.5, 3.0}
    assert {f for _, f, _, _, _ in vals} == {0.7, 1.0, 1.3}
    assert {d for _, _, d, _, _ in vals} == {0.0, 6.0, 10.0, None}
    assert {s for _, _, _, s, _ in vals} == {"nominal", "article"}  # the calibrated twin included
    # the calibrated twin (no friction, no dead zone, lighter rotor) at both payload extremes
    assert {p for p, _, _, s, _ in vals if s == "article"} == {0.0, 1.5, 3.0}
    # a balanced parallelogram in the set, and one held out on the other preset
    assert {s for _, _, _, s, c in vals if c} == {"nominal"}
    assert {s for _, _, _, s, c in HELD_OUT.values() if c} == {"article"}
    assert not vals & set(HELD_OUT.values())


def test_counterweight_scenario_balances_the_coupling() -> None:
    """The counterweight scenario's twin has d12 ~ 0 (closed form of twin.config)."""
    from twin.config import off_diagonal_coefficient

    c = scenario_config(1.5, 1.0, 6.0, "nominal", True)
    assert c.counterweight.distance == 0.1
    k = off_diagonal_coefficient(payload=1.5, counterweight=c.counterweight.mass, distance=0.1)
    assert abs(k) < 1e-6 * off_diagonal_coefficient(payload=1.5)
    assert scenario_config(1.5, 1.0, 6.0, "nominal").counterweight.mass == 0.0


def test_scenario_config_edits_payload_friction_and_dead_zone() -> None:
    base = TwinConfig()
    c = scenario_config(2.0, 1.3, 9.0, "nominal")
    assert c.payload.mass == 2.0 and c.driver.deadzone == 9.0
    for k in ("coulomb", "static", "viscous"):
        assert getattr(c.friction, k) == pytest.approx(1.3 * getattr(base.friction, k))
    assert c.friction.stribeck == base.friction.stribeck
    from twin.presets import load

    a = scenario_config(1.5, 1.0, None, "article")
    assert a.driver.deadzone == load("article").driver.deadzone and a.payload.mass == 1.5


def test_batched_scoring_equals_one_twin_at_a_time() -> None:
    """Two PID candidates on two scenarios: the batch of 4 twins gives the sequential costs."""
    scen = {k: SCENARIOS[k] for k in ("payload 0 kg", "dead zone 10")}
    X = np.array([[800.0, 4000.0, 5.0, 20.0, 5.0, 6.0], [400.0, 1000.0, 0.0, 10.0, 0.0, 0.0]])
    batched = CoupledScorer("pid", scen, n_agents=2, Ts=TS, nthread=1)(X)
    seq = score_one_at_a_time("pid", X, scen, Ts=TS)
    np.testing.assert_allclose(batched, seq, rtol=1e-9)
    assert np.all(np.isfinite(batched)) and np.all(batched > 0)


def test_spaces_are_boxes() -> None:
    for space in (PDC_SPACE, PID_SPACE):
        assert space.dim == len(space.lower) == len(space.upper)
        assert all(lo < hi for lo, hi in zip(space.lower, space.upper, strict=True))


def test_shipped_tuning_loads_with_its_command_and_refuses_another_Ts() -> None:
    d = load_tuned_pdc()
    assert "rehabtwin tune coupled" in d["command"] and isinstance(d["seed"], int)
    Ts = float(d["Ts"])
    ref = EllipseReference()
    ctrl = tuned_pdc(Ts=Ts, reference=ref)
    assert ctrl.K.shape[-3:] == (2, 8, 3)
    poles = np.asarray(d["params"]["poles"])
    assert np.all((poles > 0) & (poles < 1))
    with pytest.raises(ValueError, match="tuned at Ts"):
        tuned_pdc(Ts=2 * Ts, reference=ref)
    p = load_tuned_pid()
    pid = tuned_pid(Ts=float(p["Ts"]), reference=ref)
    assert pid.kp.shape == (2,)
    with pytest.raises(ValueError, match="tuned at Ts"):
        tuned_pid(Ts=2 * float(p["Ts"]))


def test_tuned_pdc_on_one_joint_of_a_two_joint_reference() -> None:
    d = load_tuned_pdc()
    ctrl = tuned_pdc(Ts=float(d["Ts"]), reference=EllipseReference(), joint_names=("q12",))
    assert ctrl.n_joints == 1 and list(ctrl.joint) == [1]


def test_batched_pdc_scoring_equals_one_twin_at_a_time() -> None:
    scen = {"payload 0 kg": SCENARIOS["payload 0 kg"]}
    X = np.array([[0.5, 0.6, 0.7, 0.5, 0.6, 0.7, 1.0, 6.0, 5.0, 5.0]])
    batched = CoupledScorer("pdc", scen, n_agents=1, Ts=TS, nthread=1)(X)
    np.testing.assert_allclose(batched, score_one_at_a_time("pdc", X, scen, Ts=TS), rtol=1e-9)


def test_compensation_scale_is_the_twins_dead_zone_and_coulomb_over_the_reference() -> None:
    from controllers.pid import COMPENSATION_REFERENCE, compensation_scale
    from twin.presets import load

    nominal = TwinConfig()  # the reference twin: 6-count dead zone, 0.6 N·m Coulomb friction
    assert COMPENSATION_REFERENCE == {
        "deadzone_counts": nominal.driver.deadzone,
        "coulomb_Nm": nominal.friction.coulomb,
    }
    assert compensation_scale(None) == (1.0, 1.0)
    assert compensation_scale(nominal) == pytest.approx((1.0, 1.0))
    # 9 counts and friction x 1.3: 9/6 and 1.3 (hand values)
    assert compensation_scale(scenario_config(1.5, 1.3, 9.0, "nominal")) == pytest.approx(
        (1.5, 1.3)
    )
    # the article twin: dead zone 1 count and Coulomb 0.1 N·m (its physical lower bounds):
    # 1/6 of the reference's 6 counts and 0.6 N·m (hand values)
    art = load("article")
    assert (art.driver.deadzone, art.friction.coulomb) == pytest.approx((1.0, 0.1))
    assert compensation_scale(art) == pytest.approx((1.0 / 6.0, 0.1 / 0.6))
    d = nominal.to_dict()
    d["friction"]["enabled"] = False
    assert compensation_scale(TwinConfig.from_dict(d))[1] == 0.0
    with pytest.raises(ValueError, match="d_ref > 0"):
        compensation_scale(nominal, {"deadzone_counts": 0.0, "coulomb_Nm": 0.6})


def test_shipped_compensations_follow_the_twin() -> None:
    """The factories scale the shipped dead-zone / Coulomb terms to the twin they drive."""
    from twin.presets import load

    d, p = load_tuned_pdc(), load_tuned_pid()
    assert d["compensation_reference"] == p["compensation_reference"]
    ref = EllipseReference()
    Ts = float(d["Ts"])
    on_nominal = tuned_pdc(Ts=Ts, reference=ref, twin_config=TwinConfig())
    np.testing.assert_allclose(on_nominal.deadzone, d["params"]["deadzone"])
    np.testing.assert_allclose(on_nominal.coulomb, d["params"]["coulomb"])
    on_article = tuned_pdc(Ts=Ts, reference=ref, twin_config=load("article"))
    np.testing.assert_allclose(on_article.deadzone, np.asarray(d["params"]["deadzone"]) / 6.0)
    np.testing.assert_allclose(on_article.coulomb, np.asarray(d["params"]["coulomb"]) / 6.0)
    wide = tuned_pdc(Ts=Ts, reference=ref, twin_config=scenario_config(1.5, 1.0, 12.0))
    np.testing.assert_allclose(wide.deadzone, 2.0 * np.asarray(d["params"]["deadzone"]))
    pid = tuned_pid(Ts=Ts, reference=ref, twin_config=scenario_config(1.5, 0.5, 3.0))
    np.testing.assert_allclose(pid.deadzone, 0.5 * np.asarray(p["params"]["deadzone"]))
    np.testing.assert_allclose(pid.kc, 0.5 * np.asarray(p["params"]["kc"]))
    np.testing.assert_array_equal(pid.kp, p["params"]["kp"])


# ------------------------------------------------------------------ designs tuned side by side
def _augmented(coef_r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    a1, a2, b = coef_r[:3]
    return np.array([[a1, a2, 0.0], [1.0, 0.0, 0.0], [1.0, 0.0, 1.0]]), np.array([b, 0.0, 0.0])


def test_per_rule_space_places_each_rules_own_poles() -> None:
    """52-D candidate: rule r of joint j gets poles x[3 (8 j + r) : +3] (eigenvalues of its own
    augmented loop, numpy), then ff_scale, dead zone, Coulomb q1 / q12."""
    from experiments.tuning.coupled import PDC_RULES_SPACE, make_controller

    rng = np.random.default_rng(1)
    x = np.concatenate([rng.uniform(0.1, 0.9, 48), [1.1, 4.0, 7.0, 9.0]])
    assert PDC_RULES_SPACE.dim == 52 and PDC_RULES_SPACE.names[3] == "q1_r2_p1"
    ctrl = make_controller("pdc-rules", x, Ts=TS, reference=EllipseReference())
    coef = ctrl.tsmap.coef
    for j in range(2):
        for r in range(8):
            A, B = _augmented(coef[j, r])
            eig = np.linalg.eigvals(A - np.outer(B, ctrl.K[j, r]))
            want = x[3 * (8 * j + r) : 3 * (8 * j + r) + 3]
            np.testing.assert_allclose(np.sort(eig.real), np.sort(want), atol=1e-6)
            assert np.abs(eig.imag).max() < 1e-6
    np.testing.assert_allclose(ctrl.ff_scale, 1.1)
    np.testing.assert_allclose(ctrl.deadzone, 4.0)
    np.testing.assert_allclose(ctrl.coulomb, [7.0, 9.0])


def test_per_rule_design_with_equal_poles_is_the_shared_pole_design() -> None:
    from experiments.tuning.coupled import make_controller

    shared = np.array([0.5, 0.6, 0.7, 0.3, 0.8, 0.4, 1.2, 5.0, 6.0, 8.0])
    rules = np.concatenate([np.tile(shared[0:3], 8), np.tile(shared[3:6], 8), shared[6:]])
    ref = EllipseReference()
    a = make_controller("pdc", shared, Ts=TS, reference=ref)
    b = make_controller("pdc-rules", rules, Ts=TS, reference=ref)
    np.testing.assert_allclose(a.K, b.K, rtol=1e-12)
    y, r = np.radians([30.0, 40.0]), np.radians([30.5, 39.0])
    np.testing.assert_allclose(a.compute(0.0, y, r), b.compute(0.0, y, r), rtol=1e-12)


def test_pid_space_is_per_joint() -> None:
    from experiments.tuning.coupled import PID_SPACE, make_controller

    x = np.array([900.0, 5000.0, 20.0, 10.0, 3.0, 1500.0, 7000.0, 30.0, 15.0, 4.0, 5.0])
    assert PID_SPACE.dim == 11 and PID_SPACE.names[5] == "q12_kp"
    pid = make_controller("pid", x, Ts=TS, reference=EllipseReference())
    np.testing.assert_array_equal(pid.kp, [900.0, 1500.0])
    np.testing.assert_array_equal(pid.ki, [5000.0, 7000.0])
    np.testing.assert_array_equal(pid.kd, [20.0, 30.0])
    np.testing.assert_array_equal(pid.kv, [10.0, 15.0])
    np.testing.assert_array_equal(pid.kc, [3.0, 4.0])
    np.testing.assert_array_equal(pid.deadzone, [5.0])


def test_tuned_files_round_trip_with_the_budget_of_every_run(tmp_path) -> None:
    """tuned_data -> JSON -> the shipped factories give the controller the candidate built."""
    import json

    from controllers.pid import tuned_pid
    from controllers.tracking_pdc import tuned_pdc_rules
    from experiments.tuning.coupled import DESIGNS, CoupledBudget, make_controller, tuned_data

    rng = np.random.default_rng(2)
    budget = CoupledBudget(iterations=3, agents=4, seed=11)
    runs = [{"seed": 11, "cost": 0.2, "wall_s": 1.0}, {"seed": 12, "cost": 0.1, "wall_s": 1.0}]
    ref = EllipseReference()
    for name, x in (
        ("pdc-rules", np.concatenate([rng.uniform(0.1, 0.9, 48), [1.1, 4.0, 7.0, 9.0]])),
        ("pid", np.array([900.0, 5e3, 20.0, 10.0, 3.0, 1500.0, 7e3, 30.0, 15.0, 4.0, 5.0])),
    ):
        d = DESIGNS[name]
        doc = tuned_data(
            d,
            {"x": x, "cost": 0.1, "seed": 12},
            Ts=TS,
            budget=budget,
            command="rehabtwin tune coupled --ship",
            runs=runs,
        )
        assert doc["budget"]["runs"] == 2 and doc["budget"]["seeds"] == [11, 12]
        assert doc["budget"]["evaluations_per_run"] == 12 and doc["space"]["dim"] == d.space.dim
        f = tmp_path / d.file
        f.write_text(json.dumps(doc))
        want = make_controller(d.kind, x, Ts=TS, reference=ref)
        if name == "pid":
            got = tuned_pid(Ts=TS, reference=ref, path=f)
            for k in ("kp", "ki", "kd", "kv", "kc"):
                np.testing.assert_allclose(getattr(got, k), getattr(want, k))
        else:
            got = tuned_pdc_rules(Ts=TS, reference=ref, path=f)
            np.testing.assert_allclose(got.K, want.K, rtol=1e-12)
            np.testing.assert_allclose(got.coulomb, want.coulomb)


def test_held_out_worst_case_reads_only_held_out_rows() -> None:
    from experiments.tuning.coupled import held_out_worst

    v = {
        "nominal (1.5 kg)": {"q1": 9.0, "q12": 9.0},
        "held-out: a": {"q1": 0.1, "q12": 0.3},
        "held-out: b": {"q1": 0.2, "q12": 0.1},
    }
    assert held_out_worst(v) == (0.3, "held-out: a")


def test_a_tuning_not_told_scores_candidates_told_the_nominal_twin() -> None:
    """``belief="nominal"``: every candidate is told the nominal twin.  On a twin whose dead zone
    and Coulomb friction are the nominal ones the cost equals the told one to the bit; on a
    dead zone of 10 counts it differs; the run key names the belief (a told key as before)."""
    from experiments.tuning.coupled import CoupledBudget, _run_key, tune_coupled

    scen = {k: SCENARIOS[k] for k in ("payload 0 kg", "dead zone 10")}
    X = np.array([[800.0, 4000.0, 5.0, 20.0, 5.0, 6.0]])
    told = CoupledScorer("pid", scen, n_agents=1, Ts=TS, nthread=1)
    nominal = CoupledScorer("pid", scen, n_agents=1, Ts=TS, nthread=1, belief="nominal")
    assert {s.controller_twin for s in told.specs} == {None}
    want = scenario_config(*SCENARIOS["nominal (1.5 kg)"]).to_dict()
    assert all(s.controller_twin == want for s in nominal.specs)
    a, b = told.rmse(X)[0], nominal.rmse(X)[0]
    np.testing.assert_array_equal(a[0], b[0])  # payload 0 kg: dead zone 6, Coulomb nominal
    assert not np.allclose(a[1], b[1])  # dead zone 10: the compensation differs
    budget = CoupledBudget()
    assert "belief" not in _run_key("pid", 1, budget, TS)
    assert _run_key("pid", 1, budget, TS, "nominal")["belief"] == "nominal"
    with pytest.raises(ValueError, match="not shipped"):
        tune_coupled(None, ship=True, belief="nominal", designs=("pid",))
    with pytest.raises(ValueError, match="tuning belief"):
        CoupledScorer("pid", scen, n_agents=1, belief="calibrated")


# ---------------------------------------------------------------------------- warm start
def test_rules_from_shared_is_the_same_controller() -> None:
    from experiments.tuning.coupled import make_controller, rules_from_shared

    shared = np.array([0.5, 0.6, 0.7, 0.3, 0.8, 0.4, 1.2, 5.0, 6.0, 8.0])
    rules = rules_from_shared(shared)
    want = np.concatenate([np.tile(shared[0:3], 8), np.tile(shared[3:6], 8), shared[6:]])
    np.testing.assert_array_equal(rules, want)
    ref = EllipseReference()
    a = make_controller("pdc", shared, Ts=TS, reference=ref)
    b = make_controller("pdc-rules", rules, Ts=TS, reference=ref)
    np.testing.assert_array_equal(a.K, b.K)
    with pytest.raises(ValueError, match="10 values"):
        rules_from_shared(rules)


def test_warm_start_is_the_best_source_run_and_its_pack_surrounds_it() -> None:
    from experiments.tuning.coupled import (
        PDC_RULES_SPACE,
        WARM_SPREAD,
        rules_from_shared,
        warm_pack,
        warm_start,
    )

    xs = {s: np.full(10, 0.1 * (s - 2020)) for s in (2025, 2026, 2027)}
    runs = {s: {"x": x.tolist(), "cost": c} for (s, x), c in zip(xs.items(), (0.3, 0.2, 0.2))}
    w = warm_start("pdc-rules-warm", runs, "here")
    assert (w["seed"], w["cost"], w["design"], w["from"]) == (2026, 0.2, "pdc", "here")  # tie
    np.testing.assert_array_equal(w["x"], rules_from_shared(xs[2026]))
    assert warm_start("pdc-rules", runs, "here") is None  # no warm start: none
    with pytest.raises(ValueError, match="holds none"):
        warm_start("pdc-rules-warm", {}, "--warm-from D")
    start = np.asarray(w["x"])
    pack = warm_pack(start, PDC_RULES_SPACE, 10, seed=4)
    lo, hi = np.asarray(PDC_RULES_SPACE.lower), np.asarray(PDC_RULES_SPACE.upper)
    assert pack.shape == (10, 52)
    np.testing.assert_array_equal(pack[0], start)
    assert np.all(pack >= lo) and np.all(pack <= hi)
    spread = np.std((pack[1:] - start) / (hi - lo))  # few clipped: start inside the box
    assert 0.6 * WARM_SPREAD < spread < 1.2 * WARM_SPREAD
    np.testing.assert_array_equal(pack, warm_pack(start, PDC_RULES_SPACE, 10, seed=4))
    assert not np.array_equal(pack, warm_pack(start, PDC_RULES_SPACE, 10, seed=5))


def test_tune_coupled_starts_the_warm_design_from_the_best_pdc_run(tmp_path, monkeypatch) -> None:
    """Orchestration, with the GWO and the validation faked: pdc is tuned first, the warm
    design's pack starts at the best pdc run (expanded to per-rule poles), its run file keys the
    source, a re-run reuses it, and a folder named by ``warm_from`` is a source too."""
    import json

    import experiments.tuning.coupled as tc

    seen: list[tuple[str, int, object]] = []
    costs = {2025: 0.3, 2026: 0.2}

    def fake_gwo(kind, space, budget, Ts, progress, nthread, model, ff_state, belief, init=None):
        seen.append((space.dim, budget.seed, None if init is None else np.array(init)))
        x = np.full(space.dim, 0.1 + 0.01 * (budget.seed - 2025))
        x[-4:] = 1.0, 5.0, 6.0, 8.0
        cost = costs[budget.seed] if init is None else 0.5 * costs[budget.seed]
        return {"x": x, "cost": cost, "history": [cost], "wall_s": 1.0, "cpu_s": 1.0}

    def fake_eval(factories, twins, Ts, belief=None, calibrate=False):
        return {c: {t: {"q1": 0.1, "q12": 0.1} for t in twins} for c in factories}

    monkeypatch.setattr(tc, "_gwo", fake_gwo)
    monkeypatch.setattr(tc, "evaluate_controllers", fake_eval)
    budget = tc.CoupledBudget(iterations=2, agents=4)
    kw = dict(budget=budget, seeds=(2025, 2026), Ts=TS)
    data = tc.tune_coupled(tmp_path / "a", designs=("pdc-rules-warm", "pdc"), **kw)
    assert [(d, s) for d, s, _ in seen] == [(10, 2025), (10, 2026), (52, 2025), (52, 2026)]
    best_pdc = np.full(10, 0.11)
    best_pdc[-4:] = 1.0, 5.0, 6.0, 8.0
    for _, _, init in seen[2:]:
        np.testing.assert_array_equal(init[0], tc.rules_from_shared(best_pdc))
    warm = data["designs"]["pdc-rules-warm"]["gwo"]
    assert warm["warm_start"]["seed"] == 2026 and warm["cost"] == 0.1
    assert "`pdc-rules-warm` starts from `pdc` seed 2026 (0.2000, this call;" in data["markdown"]
    doc = json.loads((tmp_path / "a" / "runs" / "pdc-rules-warm_2026.json").read_text())
    assert doc["key"]["warm_start"]["seed"] == 2026
    seen.clear()
    tc.tune_coupled(tmp_path / "a", designs=("pdc", "pdc-rules-warm"), **kw)
    assert seen == []  # every run reused
    tc.tune_coupled(tmp_path / "b", designs=("pdc-rules-warm",), warm_from=tmp_path / "a", **kw)
    assert [(d, s) for d, s, _ in seen] == [(52, 2025), (52, 2026)]
    np.testing.assert_array_equal(seen[0][2][0], tc.rules_from_shared(best_pdc))
    with pytest.raises(ValueError, match="holds none"):
        tc.tune_coupled(None, designs=("pdc-rules-warm",), **kw)
    with pytest.raises(ValueError, match="holds none"):  # another belief: not a source
        tc.tune_coupled(
            None, designs=("pdc-rules-warm",), warm_from=tmp_path / "a", belief="nominal", **kw
        )


def test_a_warm_started_search_ends_at_or_below_its_source() -> None:
    """On the real scorer (one iteration of three wolves): a per-rule pack of three copies of a
    shared-pole candidate scores exactly as that candidate does (the same controller on the same
    eleven twins, to the bit), and the elitist search ends at or below it."""
    from experiments.tuning.coupled import (
        PDC_RULES_SPACE,
        PDC_SPACE,
        CoupledBudget,
        _gwo,
        rules_from_shared,
    )
    from identification.ts_model import TSModel

    budget = CoupledBudget(iterations=1, agents=3, seed=3)
    model = TSModel.article()
    shared = _gwo("pdc", PDC_SPACE, budget, TS, False, 2, model)
    init = np.tile(rules_from_shared(np.asarray(shared["x"])), (3, 1))
    warm = _gwo("pdc", PDC_RULES_SPACE, budget, TS, False, 2, model, init=init)
    assert warm["history"][0] == shared["cost"]
    assert warm["cost"] <= shared["cost"]


# ---------------------------------------------------------------------------- scenario sets
def test_corner_twins_are_a_half_factorial_of_the_robustness_box() -> None:
    """Each corner sits at a vertex of the robustness preset's ranges (read from its TOML: the
    payload, the Coulomb friction over the nominal twin's, the dead zone), the four of them the
    half of the 2³ design with I = −ABC (every pair of factors' four level pairs once)."""
    import itertools
    import tomllib

    from experiments.tuning.coupled import CORNERS, SCENARIO_SETS

    draw = tomllib.loads(Path("experiments/sweeps/robustness.toml").read_text())["mc"]["draw"]

    def rng(key: str) -> tuple[float, float]:
        lo, hi = (float(v) for v in draw[key].removeprefix("uniform:").split(","))
        return lo, hi

    c_nom = TwinConfig().friction.coulomb
    box = {0: rng("payload.mass"), 1: rng("friction.coulomb"), 2: rng("driver.deadzone")}
    signs = []
    for v in CORNERS.values():
        cfg = scenario_config(*v)
        vals = (cfg.payload.mass, cfg.friction.coulomb, cfg.driver.deadzone)
        row = []
        for i, x in enumerate(vals):
            lo, hi = box[i]
            assert x == pytest.approx(lo) or x == pytest.approx(hi), (v, i, x)
            row.append(1 if x == pytest.approx(hi) else -1)
        signs.append(row)
    assert c_nom * 0.7 == pytest.approx(box[1][0]) and c_nom * 1.3 == pytest.approx(box[1][1])
    assert all(a * b * c == -1 for a, b, c in signs)  # I = -ABC
    for i, j in itertools.combinations(range(3), 2):
        assert sorted((r[i], r[j]) for r in signs) == [(-1, -1), (-1, 1), (1, -1), (1, 1)]
    assert [1, -1, 1] in signs  # heavy, low friction, large dead zone
    assert SCENARIO_SETS["corners"] == SCENARIOS | CORNERS
    from experiments.tuning.coupled import VERTICES

    full = {(v[0], v[1], v[2]) for v in VERTICES.values()}
    assert full == set(itertools.product((0.0, 3.0), (0.7, 1.3), (0.0, 12.0)))
    assert set(CORNERS) < set(VERTICES) and SCENARIO_SETS["box"] == SCENARIOS | VERTICES
    assert not set(HELD_OUT) & set(SCENARIO_SETS["corners"])


def test_a_scenario_set_is_keyed_refused_when_unknown_and_not_shipped() -> None:
    from experiments.tuning.coupled import CoupledBudget, _run_key, tune_coupled

    assert "scenarios" not in _run_key("pid", 1, CoupledBudget(), TS)  # old keys as they were
    key = _run_key("pid", 1, CoupledBudget(scenarios="corners"), TS)
    assert key["scenarios"] == "corners"
    assert len(CoupledBudget(scenarios="corners").twins) == len(SCENARIOS) + 4
    with pytest.raises(ValueError, match=r"unknown scenario set 'edges'; valid: \['default'"):
        tune_coupled(None, designs=("pid",), budget=CoupledBudget(scenarios="edges"))
    with pytest.raises(ValueError, match="compared, not shipped"):
        tune_coupled(None, designs=("pid",), ship=True, budget=CoupledBudget(scenarios="corners"))


def test_a_pdc_lmi_candidate_without_any_decay_rate_scores_inf_not_a_crash(monkeypatch) -> None:
    """A candidate whose LMIs reach no decay rate (max_decay 0: seen in a not-told GWO run,
    where it stopped the whole run) is infeasible: LMIInfeasible naming the joint, and in a
    pack it scores +inf while the pack's other candidate is scored."""
    import experiments.tuning.lmi_design as ld
    from controllers.lmi_pdc import LMIInfeasible

    real = ld._alpha_max

    def amax(joint: str, z: float) -> float:
        return 0.0 if z > 50 else real(joint, 10.0)

    monkeypatch.setattr(ld, "_alpha_max", amax)
    good = np.array([0.5, 10.0, 0.5, 10.0, 1.0, 1.0, 5.0, 6.0, 8.0])
    bad = good.copy()
    bad[3] = 80.0  # q12's integral box
    with pytest.raises(LMIInfeasible, match="q12: no decay rate"):
        ld.lmi_params(bad)
    scen = {"nominal (1.5 kg)": SCENARIOS["nominal (1.5 kg)"]}
    scorer = CoupledScorer("pdc-lmi", scen, n_agents=2, Ts=TS, nthread=1, laps=1.25)
    r = scorer.rmse(np.stack([good, bad]))
    assert np.all(np.isfinite(r[0])) and np.all(np.isinf(r[1]))


def test_cli_refuses_a_warm_start_without_a_source_before_writing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``tune coupled --designs pdc-rules-warm`` with no pdc in the call and no --warm-from, or a
    --warm-from folder with no pdc run of this budget: one line naming it, exit 2, no folder."""
    from experiments.cli import main

    out = tmp_path / "t"
    base = ["tune", "coupled", "--designs", "pdc-rules-warm", "--out", str(out)]
    assert main([*base, "--iterations", "1", "--agents", "3"]) == 2
    err = capsys.readouterr().err
    assert "this call (its source not in --designs, no --warm-from)" in err
    (tmp_path / "empty").mkdir()
    assert (
        main([*base, "--iterations", "1", "--agents", "3", "--warm-from", str(tmp_path / "empty")])
        == 2
    )
    assert f"--warm-from {tmp_path / 'empty'}" in capsys.readouterr().err
    assert not out.exists()
