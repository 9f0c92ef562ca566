"""The article's TS structure identified on THIS robot: one joint of the coupled twin.

The article's model (:meth:`identification.ts_model.TSModel.article`) describes another actuator;
this module fits the same structure — inputs ``θ(k)``, ``θ(k−1)``, ``u(k)`` (deg, deg, PWM
counts), two Gaussian MFs each, 8 first-order rules, output ``θ(k+1)`` — with ANFIS
(:func:`identification.anfis.train_anfis`) on records of one joint of the coupled twin, whose
excitation (built in :mod:`experiments.robot_ts_runs`) contains the coupling of the other joint,
payloads over 0–3 kg, the friction and the dead zone.

Records are kept apart: the regressors of each record are built on that record alone (no
regressor straddles two records), then stacked.  Validation is on held-out records (other
payloads, other seeds), per record:

* one-step RMSE (deg): ``θ(k+1)`` predicted from measured ``θ(k), θ(k−1)`` and the command;
* free-run fit (%, :func:`identification.arx.fit_percent`): the model simulated from the first
  two measured angles with the record's command only.  The records are closed-loop (a
  stabilising controller plus a dither), the joint integrates its input, so the free run drifts
  where the model's gain is off; the number is the honest open-loop figure, not a closed-loop one;
* ``K``-step fit (%, :func:`identification.arx.narx_k_step`, ``K = K_STEP`` ticks).

The learning curve's plateau is the first epoch after which the checking RMSE improves by less
than :data:`PLATEAU_RTOL` (relative) over the remaining epochs.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from identification.anfis import AnfisOptions, train_anfis
from identification.arx import fit_percent, narx_k_step, rmse
from identification.ts_model import TSModel

__all__ = [
    "INPUTS",
    "K_STEP",
    "PLATEAU_RTOL",
    "JointRecord",
    "RobotTSResult",
    "identify_joint",
    "plateau_epoch",
    "regressors",
]

#: The article's regressors (Table 3's best three-input structure, §4.1).
INPUTS: tuple[str, str, str] = ("theta_k", "theta_km1", "u_k")
#: Horizon (ticks) of the k-step-ahead fit.
K_STEP = 10
#: Relative improvement of the checking RMSE below which the learning curve has levelled off.
PLATEAU_RTOL = 1e-3


@dataclass(frozen=True)
class JointRecord:
    """One record of one joint: measured angle ``theta`` (deg) and command ``u`` (counts).

    ``theta[k]`` is measured at tick ``k``, before ``u[k]`` is applied.
    """

    theta: NDArray[np.float64]
    u: NDArray[np.float64]
    name: str = ""

    def __post_init__(self) -> None:
        th = np.asarray(self.theta, dtype=float).ravel()
        u = np.asarray(self.u, dtype=float).ravel()
        if th.shape != u.shape or th.size < 4:
            raise ValueError(
                f"record {self.name!r}: theta and u must have one length >= 4, got "
                f"{th.shape}, {u.shape}"
            )
        if not (np.isfinite(th).all() and np.isfinite(u).all()):
            raise ValueError(f"record {self.name!r}: non-finite samples")
        object.__setattr__(self, "theta", th)
        object.__setattr__(self, "u", u)


def regressors(records: Sequence[JointRecord]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Stacked regressors ``[θ(k), θ(k−1), u(k)]`` and targets ``θ(k+1)`` (per record).

    Parameters
    ----------
    records : sequence of JointRecord

    Returns
    -------
    X : ndarray, shape (N, 3)
    y : ndarray, shape (N,)
    """
    if not records:
        raise ValueError("no records")
    Xs, ys = [], []
    for r in records:
        th, u = r.theta, r.u
        Xs.append(np.column_stack([th[1:-1], th[:-2], u[1:-1]]))
        ys.append(th[2:])
    return np.vstack(Xs), np.concatenate(ys)


def plateau_epoch(curve: ArrayLike, rtol: float = PLATEAU_RTOL) -> int:
    """First epoch (0-based) after which the curve's best value improves by less than ``rtol``.

    ``curve[e]`` is an error per epoch; the plateau is the first ``e`` with
    ``min(curve[e:]) >= (1 − rtol) · curve[e]``.
    """
    c = np.asarray(curve, dtype=float).ravel()
    if c.size == 0:
        raise ValueError("empty learning curve")
    tail_min = np.minimum.accumulate(c[::-1])[::-1]
    ok = np.flatnonzero(tail_min >= (1.0 - rtol) * c)
    return int(ok[0]) if ok.size else c.size - 1


def _validate(model: TSModel, rec: JointRecord) -> dict[str, Any]:
    X, y = regressors([rec])
    one = rmse(y, model.predict(X))
    sim = model.simulate(rec.u[1:-1], rec.theta[:2])
    free = (
        fit_percent(rec.theta[1:], sim)
        if np.all(np.isfinite(sim)) and sim.shape == rec.theta[1:].shape
        else None
    )
    pk = narx_k_step(model, rec.theta, rec.u, K_STEP)
    ok = np.isfinite(pk)
    return {
        "record": rec.name,
        "samples": int(rec.theta.size),
        "one_step_rmse_deg": one,
        "free_run_fit_pct": free,
        f"k{K_STEP}_fit_pct": fit_percent(rec.theta[ok], pk[ok]),
    }


@dataclass
class RobotTSResult:
    """A TS model of one joint and its fit (:func:`identify_joint`)."""

    model: TSModel
    train_rmse: NDArray[np.float64]
    check_rmse: NDArray[np.float64]
    plateau_epoch: int
    validation: list[dict[str, Any]]
    premise_box: dict[str, list[float]]

    def report(self) -> dict[str, Any]:
        """JSON-ready summary (learning curve, per-record validation, premise box)."""
        return {
            "epochs": int(self.train_rmse.size),
            "best_epoch": int(np.argmin(self.check_rmse)) if self.check_rmse.size else None,
            "plateau_epoch": self.plateau_epoch,
            "train_rmse_deg": [float(v) for v in self.train_rmse],
            "check_rmse_deg": [float(v) for v in self.check_rmse],
            "validation": self.validation,
            "premise_box": self.premise_box,
        }


def identify_joint(
    train: Sequence[JointRecord],
    check: Sequence[JointRecord],
    *,
    joint: str,
    Ts: float,
    epochs: int = 60,
    meta: dict[str, Any] | None = None,
) -> RobotTSResult:
    """ANFIS fit of the article's structure on one joint's records, checked on held-out ones.

    Parameters
    ----------
    train, check : sequence of JointRecord
        Training and held-out records (deg, counts) at the control period ``Ts``.
    joint : str
        The joint's name (``"q1"`` or ``"q12"``), recorded in the model's name.
    Ts : float
        Sampling period (s) the model's per-sample coefficients hold at.
    epochs : int
        ANFIS epochs (the best checking epoch is returned).
    meta : dict, optional
        Provenance recorded in the model.

    Returns
    -------
    RobotTSResult
    """
    if not check:
        raise ValueError("held-out records are required (validation)")
    X, y = regressors(train)
    Xc, yc = regressors(check)
    res = train_anfis(
        X,
        y,
        (2, 2, 2),
        options=AnfisOptions(epochs=epochs),
        check=(Xc, yc),
        input_names=INPUTS,
        output_name="theta_kp1",
        Ts=Ts,
    )
    m = res.model
    m.name = f"robot_{joint}"
    m.mf_names = (("Neg", "Pos"),) * 3
    box = {n: [float(X[:, i].min()), float(X[:, i].max())] for i, n in enumerate(INPUTS)}
    d = X[:, 0] - X[:, 1]
    box["dtheta_k"] = [float(d.min()), float(d.max())]  # θ(k) − θ(k−1), deg per tick
    m.meta = dict(meta or {}) | {
        "joint": joint,
        "units": {"theta": "deg", "u": "PWM counts"},
        "train_samples": int(y.size),
        "check_samples": int(yc.size),
        "epochs": int(epochs),
        "best_epoch": int(res.best_epoch),
        "train_rmse_deg": float(res.train_rmse[res.best_epoch]),
        "check_rmse_deg": float(res.check_rmse[res.best_epoch]),
        "premise_box": box,
    }
    validation = [_validate(m, r) for r in check]
    return RobotTSResult(
        model=m,
        train_rmse=np.asarray(res.train_rmse, dtype=float),
        check_rmse=np.asarray(res.check_rmse, dtype=float),
        plateau_epoch=plateau_epoch(res.check_rmse),
        validation=validation,
        premise_box=box,
    )
