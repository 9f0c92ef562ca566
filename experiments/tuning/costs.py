"""Internal-model costs: the PDC on the article's TS model (``RMS_GWO``), vectorised over a pack."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from controllers.ackermann import acker_gain_2x2
from controllers.pdc import ts_arrays
from controllers.pdc_kernel import pdc_rmse_batch
from experiments.tuning.protocol import TuningProtocol
from identification.ts_model import TSModel


# ---------------------------------------------------------------------------- internal-model cost
def _gains_of(X: NDArray[np.float64], A: NDArray[np.float64], B: NDArray[np.float64]):
    P = np.asarray(X, dtype=float).reshape(X.shape[0], A.shape[0], 2)
    return acker_gain_2x2(A[None], B[None], P)


def e1_cost(model: TSModel, protocol: TuningProtocol):
    """Vectorised E1 cost ``X (S, 16) -> RMS_GWO (S,)`` in degrees."""
    ts = ts_arrays(model)
    r = protocol.samples_deg(protocol.e1_reference(), protocol.n_e1)[:, 0]
    r = np.ascontiguousarray(r)

    def cost(X: NDArray[np.float64]) -> NDArray[np.float64]:
        K = _gains_of(X, ts.A, ts.B)
        return pdc_rmse_batch(
            ts, K, r, theta0_deg=float(r[0]), law=protocol.law, premise_u=protocol.premise_u
        )

    return cost


def e2_cost(model: TSModel, protocol: TuningProtocol, *, per_joint: bool = False):
    """Vectorised E2 cost ``X (S, 32) -> RMS1_GWO + RMS2_GWO (S,)`` (or both, ``per_joint``)."""
    ts = ts_arrays(model)
    R = protocol.samples_deg(protocol.e2_reference(), protocol.n_e2)
    refs = [np.ascontiguousarray(R[:, j]) for j in range(2)]
    d = 2 * ts.n_rules

    def cost(X: NDArray[np.float64]) -> NDArray[np.float64]:
        X = np.asarray(X, dtype=float)
        out = []
        for j in range(2):
            K = _gains_of(X[:, j * d : (j + 1) * d], ts.A, ts.B)
            out.append(
                pdc_rmse_batch(
                    ts,
                    K,
                    refs[j],
                    theta0_deg=float(refs[j][0]),
                    law=protocol.law,
                    premise_u=protocol.premise_u,
                )
            )
        both = np.stack(out, axis=1)
        return both if per_joint else both.sum(axis=1)

    return cost
