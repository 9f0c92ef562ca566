"""LMI-designed PDC (controllers.lmi_pdc) and the robot TS identification (identification.robot_ts):
independent checks — eigenvalues of the designed loop of a 1-rule model inside the certified rate,
the Lyapunov inequality re-checked in numpy, an input bound no gain can meet refused with its
margin, an exact ARX truth identified to round-off, and the plateau of a known curve."""

from __future__ import annotations

import numpy as np
import pytest

from controllers.lmi_pdc import LMIInfeasible, design_lmi
from controllers.tracking_pdc import augmented_models
from identification.robot_ts import JointRecord, identify_joint, plateau_epoch
from identification.ts_model import TSModel
from twin.constants import ARTICLE_TS_ASSUMED_S as TS


def _one_rule(a1: float = 1.9, a2: float = -0.9, b: float = 0.01) -> TSModel:
    """A TS model with 8 identical rules: exactly the ARX θ⁺ = a1 θ + a2 θ₁ + b u."""
    cons = np.tile([a1, a2, b, 0.0], (8, 1))
    return TSModel(
        input_names=("theta_k", "theta_km1", "u_k"),
        centers=[[0.0, 50.0], [0.0, 50.0], [-50.0, 50.0]],
        sigmas=[[30.0, 30.0], [30.0, 30.0], [40.0, 40.0]],
        consequents=cons,
        Ts=0.02,
        name="arx",
    )


@pytest.mark.parametrize("decay", [0.2, 0.5])
def test_lmi_gains_place_a_loop_inside_the_certified_rate(decay: float) -> None:
    m = _one_rule()
    d = design_lmi(m, decay=decay, z_ratio=5.0)
    A, B = augmented_models(np.array([1.9, -0.9, 0.01, 0.0]))
    for K in d.K:  # every rule the same model: every rule's loop is certified
        G = A - np.outer(B, K)
        assert np.abs(np.linalg.eigvals(G)).max() <= (1 - decay) * (1 + 1e-4)
        # the Lyapunov inequality itself, in numpy: ρ² P − Gᵀ P G ⪰ 0 at ρ = (1 − α)(1 + 1e-4),
        # the re-check's documented tolerance
        Q = ((1 - decay) * (1 + 1e-4)) ** 2 * d.P - G.T @ d.P @ G
        assert np.linalg.eigvalsh(0.5 * (Q + Q.T)).min() >= -1e-7 * np.abs(d.P).max()
    assert d.rho_certified <= (1 - decay) * (1 + 1e-4)


def test_an_input_bound_no_gain_meets_is_refused_with_the_margin() -> None:
    m = _one_rule()
    with pytest.raises(LMIInfeasible, match=r"largest feasible decay rate there is .* \(margin"):
        design_lmi(m, decay=0.6, z_ratio=5.0, u_max=1e-3)


def test_bad_values_are_refused() -> None:
    with pytest.raises(ValueError, match="decay"):
        design_lmi(_one_rule(), decay=1.2)
    with pytest.raises(ValueError, match="region"):
        design_lmi(_one_rule(), decay=0.3, region="everywhere")


def test_identification_recovers_an_exact_arx_truth() -> None:
    rng = np.random.default_rng(3)

    def record(seed: int) -> JointRecord:
        r = np.random.default_rng(seed)
        u = np.repeat(r.uniform(-60, 60, 60), 10)
        th = np.empty(u.size)
        th[:2] = 30.0
        for k in range(1, u.size - 1):  # stable ARX: poles 0.9 and 0.8
            th[k + 1] = 1.7 * th[k] - 0.72 * th[k - 1] + 0.01 * u[k] + 0.6
        return JointRecord(theta=th, u=u, name=str(seed))

    res = identify_joint(
        [record(1), record(2)], [record(int(rng.integers(100)) + 10)], joint="q1", Ts=0.02, epochs=3
    )
    assert res.validation[0]["one_step_rmse_deg"] < 1e-4
    assert res.validation[0]["free_run_fit_pct"] > 99.9
    assert set(res.premise_box) == {"theta_k", "theta_km1", "u_k", "dtheta_k"}


def test_plateau_of_a_known_curve() -> None:
    curve = [1.0, 0.5, 0.3, 0.2, 0.2, 0.2, 0.2]
    assert plateau_epoch(curve) == 3


def test_a_tuned_lmi_design_round_trips_through_its_file(tmp_path) -> None:
    """tuned_data -> JSON -> tuned_pdc_lmi gives the controller the candidate built, with a
    certificate per joint whose rate is inside 1 − decay."""
    import json

    from controllers.lmi_pdc import tuned_pdc_lmi
    from experiments.tuning.coupled import DESIGNS, CoupledBudget, make_controller, tuned_data
    from twin.references import EllipseReference

    d = DESIGNS["pdc-lmi"]
    x = np.array([0.5, 10.0, 0.4, 20.0, 1.1, 0.9, 5.0, 8.0, 9.0])
    doc = tuned_data(
        d,
        {"x": x, "cost": 0.1, "seed": 1},
        Ts=TS,
        budget=CoupledBudget(),
        command="rehabtwin tune coupled --designs pdc-lmi --ship",
    )
    for c, a in zip(doc["params"]["certificate"], doc["params"]["decay"], strict=True):
        assert c["rho_certified"] <= (1 - a) * (1 + 1e-4) and c["loops"] == 8
    f = tmp_path / d.file
    f.write_text(json.dumps(doc))
    ref = EllipseReference()
    got = tuned_pdc_lmi(Ts=TS, reference=ref, path=f)
    want = make_controller(d.kind, x, Ts=TS, reference=ref)
    np.testing.assert_allclose(got.K, want.K)
    np.testing.assert_allclose(got.ff_scale, [1.1, 0.9])
    with pytest.raises(ValueError, match="Ts"):
        tuned_pdc_lmi(Ts=0.03, reference=ref, path=f)


def test_cli_refuses_an_unreachable_decay_rate_with_exit_2(tmp_path, capsys) -> None:
    from experiments.cli import main

    out = tmp_path / "lmi"
    assert main(["tune", "lmi", "--joint", "q1", "--decay", "0.99", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "infeasible" in err and "margin -" in err
    assert not out.exists()  # nothing written, nothing shipped
