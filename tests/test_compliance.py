"""The compliant therapy mode: admittance law, force sensing (sensor, motor currents), the
trade-off, batch = inline, refused parameters, the ``rehabtwin patient`` command
(docs/patient.md)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from controllers.admittance import AdmittanceController, Compliance
from experiments.running import run_spec
from experiments.spec import RunSpec, SpecError
from twin.kinematics import jacobian


class _Inner:
    def __init__(self) -> None:
        self.refs: list[np.ndarray] = []

    def reset(self) -> None:
        self.refs = []

    def compute(self, t: float, y: np.ndarray, r: np.ndarray) -> np.ndarray:
        self.refs.append(np.array(r))
        return np.zeros(2)


class _Sensing:
    value = np.array([3.0, -4.0])


def test_admittance_law_closed_form() -> None:
    """Constant force F: backward Euler gives dx_n = F/K (1 - (B/(B + Ts K))^n), and the inner
    controller tracks r + J(r)^-1 dx."""
    K, B, Ts = 400.0, 20.0, 0.02
    inner = _Inner()
    ctrl = AdmittanceController(
        inner,
        _Sensing(),
        Compliance(stiffness=K, damping=B),  # type: ignore[arg-type]
        Ts=Ts,
        joint_names=("q1", "q12"),
    )
    r = np.array([0.8, 0.6])
    for n in range(1, 30):
        ctrl.compute(n * Ts, r, r)
        want = _Sensing.value / K * (1 - (B / (B + Ts * K)) ** n)
        np.testing.assert_allclose(ctrl.dx, want, rtol=1e-12)
        J = jacobian(r[0], r[1])
        np.testing.assert_allclose(J @ (inner.refs[-1] - r), want, rtol=1e-9, atol=1e-15)
    # the offset is clipped to max_offset
    ctrl = AdmittanceController(
        _Inner(),
        _Sensing(),
        Compliance(
            stiffness=1.0,
            damping=0.0,  # type: ignore[arg-type]
            max_offset=0.01,
        ),
        Ts=Ts,
        joint_names=("q1", "q12"),
    )
    ctrl.compute(0.0, r, r)
    assert np.linalg.norm(ctrl.dx) == pytest.approx(0.01)


def _spec(profile: str, comp: dict | None, duration: float = 1.0) -> RunSpec:
    return RunSpec(
        twin={"patient": {"profile": profile}},
        controller="pid",
        duration=duration,
        compliance=comp,
    )


def test_force_sensing_reads_what_the_robot_can_measure() -> None:
    """The sensor source is the grip's force (one physics step stale); the current source is an
    estimate from K_t N i, friction and J (median error under 1.5 N along the ellipse: 1.19 N
    with the gains shipped at Ts = 0.025 s, under 1 N with those of 0.02 s)."""
    for source, p50 in (("sensor", 0.2), ("current", 1.5)):
        res = run_spec(_spec("resist", {"stiffness": 1e5, "damping": 1e3, "source": source}, 2.0))
        assert res.ok, res.reason
        rec = res.record
        err = np.linalg.norm(rec["patient_force_sensed"] - rec["interaction_force"], axis=1)
        assert np.median(err[1:]) < p50, (source, np.median(err))


def test_compliance_trades_tracking_for_force() -> None:
    """A resisting patient: a softer admittance lowers the peak force and raises the handle
    error, monotonically over stiff, 2000, 300 N/m."""
    out = []
    for comp in (
        None,
        {"stiffness": 2000.0, "damping": 200.0},
        {"stiffness": 300.0, "damping": 30.0},
    ):
        res = run_spec(_spec("resist", comp, 2.0))
        assert res.ok
        out.append(
            (res.metrics["patient"]["peak_force_n"], res.metrics["handle_error_mm"]["rms_mm"])
        )
    force, err = zip(*out, strict=True)
    assert force[0] > force[1] > force[2], force
    assert err[0] < err[1] < err[2], err


@pytest.mark.parametrize(
    ("comp", "key"),
    [
        ({"stiffness": -1.0}, "compliance.stiffness"),
        ({"damping": float("nan")}, "compliance.damping"),
        ({"source": "magic"}, "compliance.source"),
        ({"max_offset": 0.0}, "compliance.max_offset"),
        ({"stiffness": 0.0, "damping": 0.0}, "compliance.stiffness"),
        ({"gain": 1.0}, "compliance key"),
    ],
)
def test_bad_compliance_is_refused(comp: dict, key: str) -> None:
    with pytest.raises(SpecError, match=key):
        _spec("relaxed", comp)


def test_sensor_compliance_needs_a_patient() -> None:
    with pytest.raises(SpecError, match="patient"):
        RunSpec(controller="pid", compliance={"stiffness": 500.0})
    RunSpec(controller="pid", compliance={"stiffness": 500.0, "source": "current"})


def test_patient_command_writes_its_report(tmp_path: Path) -> None:
    from experiments.cli import main

    out = tmp_path / "pat"
    (out).mkdir()
    (out / "mine.txt").write_text("not the command's")
    rc = main(
        [
            "patient",
            "--controller",
            "pid",
            "--profile",
            "relaxed",
            "--profile",
            "resist",
            "--stiffness",
            "300",
            "--duration",
            "0.6",
            "--out",
            str(out),
        ]
    )
    assert rc == 0
    rows = json.loads((out / "patient.json").read_text())
    assert len(rows) == 4 and {r["status"] for r in rows} == {"ok"}
    assert {"patient.md", "patient.csv", "tradeoff.png", "status.json"} <= {
        p.name for p in out.iterdir()
    }
    assert (out / "mine.txt").read_text() == "not the command's"
    fresh = tmp_path / "fresh"
    assert main(["patient", "--profile", "none", "--out", str(fresh)]) == 2
    assert not fresh.exists()
