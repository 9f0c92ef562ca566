"""The admittance loop serves its inner controller the shifted path ahead and behind, not the
unshifted one (the feed-forward aimed at the path while the feedback aimed at the
shifted reference)."""

from __future__ import annotations

import numpy as np
import pytest

from controllers.admittance import AdmittanceController, Compliance
from experiments.running import build_parts
from twin.kinematics import inverse, jacobian


class _Line:
    """A reference handle path, straight in x at 0.05 m/s, as joint angles (rad)."""

    def joint(self, t):
        t = np.atleast_1d(np.asarray(t, dtype=float))
        xy = np.stack([0.02 + 0.05 * t, 0.2 + 0 * t], axis=-1)
        return inverse(xy[:, 0], xy[:, 1])


class _Recorder:
    """An inner controller that records the reference and the preview it is given."""

    def __init__(self, reference) -> None:
        self.reference = reference
        self.joint = None
        self.seen: list[tuple[np.ndarray, tuple[np.ndarray, np.ndarray]]] = []

    def reset(self) -> None:
        self._pv = None

    def use_preview(self, preview) -> None:
        self._pv = preview

    def compute(self, t, measurement, reference):
        self.seen.append((np.array(reference), self._pv.around(t)))
        return np.zeros(2)


class _Force:
    value = np.array([3.0, -2.0])  # N, held


@pytest.mark.parametrize("K, B", [(200.0, 100.0), (2000.0, 50.0)])
def test_the_preview_is_the_shifted_reference_of_the_neighbouring_ticks(K: float, B: float):
    """With the force held, the preview ahead at tick k is the reference handed over at k+1
    and the preview behind the one at k-1 (independently: path + J^-1 dx of the offset
    recursion written out here)."""
    Ts, ref = 0.02, _Line()
    inner = _Recorder(ref)
    adm = AdmittanceController(
        inner, _Force(), Compliance(stiffness=K, damping=B), Ts=Ts, joint_names=("q1", "q12")
    )
    n = 12
    for k in range(n):
        adm.compute(k * Ts, np.zeros(2), ref.joint(k * Ts)[0])
    dx = [np.zeros(2)]  # offset before the first tick, then backward Euler per tick
    for _ in range(n + 1):
        dx.append((B * dx[-1] + Ts * _Force.value) / (B + Ts * K))

    def shifted(k: int, d: np.ndarray) -> np.ndarray:
        r = ref.joint(k * Ts)[0]
        return r + np.linalg.solve(jacobian(r[0], r[1]), d)

    for k in range(1, n - 1):
        r_k, (behind, ahead) = inner.seen[k]
        np.testing.assert_allclose(r_k, shifted(k, dx[k + 1]), atol=1e-12)
        np.testing.assert_allclose(ahead, inner.seen[k + 1][0], atol=1e-12)
        np.testing.assert_allclose(behind, inner.seen[k - 1][0], atol=1e-12)
        assert np.abs(ahead - ref.joint((k + 1) * Ts)[0]).max() > 1e-4  # it is shifted


def test_the_exported_controller_takes_the_shifted_preview_too(tmp_path, monkeypatch):
    """The SIL library wrapped in the admittance gets the same r(k±1) as the Python controller:
    in lockstep on the same measurements and force, the PWM within 1 count over 40 ticks."""
    from controllers.export.sil import SILController
    from experiments.exporting import export_controller
    from experiments.spec import RunSpec

    monkeypatch.setenv("REHABTWIN_SIL_CACHE", str(tmp_path / "cache"))
    exp = export_controller("pdc", tmp_path / "pdc", measure=False)
    spec = RunSpec(controller="pdc", duration=1.0)
    plant, py, ref = build_parts(spec)
    sil = SILController(exp.directory, reference=ref, Ts=spec.Ts, joint_names=plant.joint_names)
    comp = Compliance(stiffness=200.0, damping=20.0, max_offset=0.05)
    wrap = [
        AdmittanceController(c, _Force(), comp, Ts=spec.Ts, joint_names=plant.joint_names)
        for c in (py, sil)
    ]
    rng = np.random.default_rng(0)
    for k in range(40):
        t = k * spec.Ts
        r = np.asarray(ref.joint(t), dtype=float).reshape(-1)
        y = r + rng.normal(0.0, 0.002, 2)
        u_py, u_c = (w.compute(t, y, r) for w in wrap)
        assert np.abs(u_c - np.rint(u_py)).max() <= 1, k
    assert np.abs(wrap[0].dx).max() > 1e-3  # the offset is there
