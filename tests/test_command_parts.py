"""The command decomposition (experiments.command_parts) against the controllers' own formulas."""

from __future__ import annotations

import numpy as np
import pytest

from experiments.assemble import build_reference
from experiments.command_parts import (
    PARTS,
    CommandPartsError,
    command_parts,
    decompose,
    shares,
)
from experiments.running import run_spec
from experiments.spec import RunSpec
from twin.units import rad_to_deg

TWIN = {"payload": {"mass": 1.5}}


def _run(controller: str, duration: float = 1.0):
    spec = RunSpec(plant="coupled", controller=controller, twin=TWIN, duration=duration)
    res = run_spec(spec)
    assert res.status == "ok"
    return spec, res


def test_pid_parts_are_its_feedforward_and_compensation_terms():
    from experiments.assemble import parts as assembly_parts

    spec, res = _run("pid")
    rec = res.record
    p = command_parts(spec, rec)
    total = p["compensation"] + p["feedforward"] + p["feedback"]
    np.testing.assert_allclose(total, rec["u_ctrl"], atol=1e-9)
    ctrl = assembly_parts(spec).controller
    Ts = spec.Ts
    ref = build_reference(spec)
    rdot = (ref.joint(rec.t + Ts) - ref.joint(rec.t - Ts)) / (2 * Ts)
    # feed-forward = kv ṙ (unsaturated: the counterfactual is clipped at 255 counts like u)
    np.testing.assert_allclose(p["feedforward"], ctrl.kv * rdot, rtol=1e-9, atol=1e-9)
    # compensation = Coulomb term + dead-zone inverse of (feedback + feed-forward + Coulomb)
    coul = ctrl.kc * np.tanh(rdot / ctrl.coulomb_velocity)
    v = p["feedforward"] + p["feedback"] + coul
    d, w = ctrl.deadzone, ctrl.deadzone_width
    expected = coul + d * (np.clip(v / w, -1, 1) - v / 255.0)
    ok = np.abs(rec["u_ctrl"]) < 255
    assert ok.mean() > 0.9
    np.testing.assert_allclose(p["compensation"][ok], expected[ok], atol=1e-9)


def test_pdc_feedforward_puts_the_ts_model_on_the_next_reference():
    from experiments.assemble import parts as assembly_parts

    spec, res = _run("pdc")
    rec = res.record
    p = command_parts(spec, rec)
    ctrl = assembly_parts(spec).controller
    th = rad_to_deg(rec["q_meas"])
    ref = build_reference(spec)
    rn = rad_to_deg(ref.joint(rec.t + spec.Ts))
    u = p["feedforward"] / ctrl.ff_scale
    inside = np.all(np.abs(p["feedforward"]) < 254, axis=1)
    inside[0] = False  # tick 0: θ(k−1) = θ(k)
    k = np.flatnonzero(inside)
    assert len(k) > 20
    pred = ctrl.tsmap(th[k], th[k - 1], u[k])  # the model's θ(k+1) under the feed-forward alone
    np.testing.assert_allclose(pred, rn[k], atol=1e-3)  # deg


def test_shares_definitions_and_sum():
    t = np.arange(4) * 0.02
    comp = np.array([[1.0], [1.0], [-1.0], [1.0]])
    ff = np.array([[2.0], [0.0], [2.0], [0.0]])
    fb = np.array([[0.0], [-2.0], [0.0], [1.0]])
    parts = {"compensation": comp, "feedforward": ff, "feedback": fb, "command": comp + ff + fb}
    s = shares(parts, t, ("q1",))
    u = comp + ff + fb  # 3, -1, 1, 2
    assert s["rms_ratio"]["feedforward"]["q1"] == pytest.approx(np.sqrt(2.0) / np.sqrt(15 / 4))
    assert s["projection"]["compensation"]["q1"] == pytest.approx((3 - 1 - 1 + 2) / 15)
    assert sum(s["projection"][k]["q1"] for k in PARTS) == pytest.approx(1.0)
    assert s["rms_counts"]["command"]["q1"] == pytest.approx(np.sqrt(np.mean(u**2)))


def test_a_record_of_another_controller_is_refused_and_article_has_no_feedforward():
    spec, res = _run("pdc-article", duration=0.5)
    out = decompose(spec, res)
    assert out["rms_ratio"]["feedforward"] == {"q1": 0.0, "q12": 0.0}
    other = RunSpec(plant="coupled", controller="pid", twin=TWIN, duration=0.5)
    with pytest.raises(CommandPartsError, match="not a run of this spec"):
        command_parts(other, res.record)
