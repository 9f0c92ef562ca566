"""The supervisor's compiled instant (:mod:`twin.supervisor_kernel`) keeps numpy's bits.

Its 2 x 2 helpers against the numpy calls the supervisor made before (``J @ w`` and
``np.linalg.solve``) over realistic postures, bit for bit, and against closed forms.  The rules
themselves are guarded by ``tests/test_supervisor_rules.py`` and its mutants
(``scripts/supervisor_mutants.py``).
"""

from __future__ import annotations

import numpy as np

from twin.kinematics import jacobian
from twin.supervisor_kernel import matvec2, solve2

N = 4000


def _postures(seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    q1 = rng.uniform(-1.5, 1.5, N)
    q12 = q1 + rng.uniform(0.2, 1.4, N) * rng.choice([-1.0, 1.0], N)  # |q12 - q1| < coupler_max
    return q1, q12


def test_matvec2_is_numpys_matmul_bit_for_bit() -> None:
    q1, q12 = _postures(0)
    J = jacobian(q1, q12)
    w = np.random.default_rng(1).normal(0.0, 2.0, (N, 2))
    batch = (J @ w[..., None])[..., 0]
    got = np.array([matvec2(*J[k].ravel(), *w[k]) for k in range(N)])
    np.testing.assert_array_equal(got, batch)
    # one twin's (1, 2, 2) product, as the supervisor computed it per instant
    for k in range(0, N, 97):
        np.testing.assert_array_equal(got[k], (J[k : k + 1] @ w[k : k + 1, :, None])[0, :, 0])
    # and the product it is: J w to rounding
    np.testing.assert_allclose(got, np.einsum("nij,nj->ni", J, w), rtol=1e-14, atol=1e-15)


def test_solve2_is_lapacks_dgesv_bit_for_bit() -> None:
    q1, q12 = _postures(2)
    A = np.swapaxes(jacobian(q1, q12), -1, -2)  # J^T F = tau: the handle force of torques
    tau = np.random.default_rng(3).normal(0.0, 3.0, (N, 2))
    want = np.linalg.solve(A, tau[..., None])[..., 0]
    got = np.array([solve2(*A[k].ravel(), *tau[k]) for k in range(N)])
    np.testing.assert_array_equal(got, want)
    # independent: the solution satisfies A F = tau, and a pivoting case (|a10| > |a00|)
    np.testing.assert_allclose(np.einsum("nij,nj->ni", A, got), tau, atol=1e-12)
    np.testing.assert_allclose(solve2(0.0, 1.0, 2.0, 3.0, 4.0, 5.0), (-3.5, 4.0), rtol=1e-15)
