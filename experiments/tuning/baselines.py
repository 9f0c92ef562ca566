"""Baselines on the article's protocols: PID variants, PDC laws, PDC + coupling feed-forward."""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from controllers.ackermann import rule_gains
from controllers.feedforward import CouplingFeedforward
from controllers.pdc import PDCController, ts_arrays
from controllers.pid import DiscretePID, motor_model_of_plant, tune_pid, tuned_pid
from experiments.tuning.pool import measured_run, protocol_spec, run_jobs, worker_count
from experiments.tuning.protocol import TuningProtocol
from experiments.tuning.report import simulation_text, write_table
from identification.reconstruction import load_printed
from identification.ts_model import TSModel

# ---------------------------------------------------------------------------- baselines
#: Controllers compared by :func:`run_baselines`; ``+coupling`` adds the inverse-dynamics
#: feed-forward (coupled scene only).
BASELINES: tuple[str, ...] = (
    "pid",
    "pid-model",
    "pdc_article",
    "pdc_feedforward",
    "pdc_article+coupling",
    "pdc_feedforward+coupling",
)


def baseline_controller(
    name: str, plant: Any, ref: Any, protocol: TuningProtocol, model: TSModel | None = None
) -> Any:
    """Build a baseline controller for ``plant`` (names in :data:`BASELINES`).

    ``pid``: the one strong PID (:func:`controllers.pid.tuned_pid`, the shipped coupled-twin
    tuning; refused at another Ts).  ``pid-model``: :class:`controllers.pid.DiscretePID` with
    :func:`controllers.pid.tune_pid` on each joint's motor model (twin constants and MuJoCo
    inertia).  PDC: the article's poles, Table 6 on the bench (one joint), Table 8 (q1, q12) on the
    coupled twin.
    """

    if name not in BASELINES:
        raise ValueError(f"unknown baseline {name!r}; valid: {BASELINES}")
    nj = len(plant.joint_names)
    base_name, _, extra = name.partition("+")
    if base_name == "pid":
        ctrl: Any = tuned_pid(Ts=protocol.Ts, reference=ref, joint_names=tuple(plant.joint_names))
    elif base_name == "pid-model":
        gains = [tune_pid(motor_model_of_plant(plant, j), Ts=protocol.Ts) for j in range(nj)]
        ctrl = DiscretePID(gains, Ts=protocol.Ts, n_joints=nj)
    else:
        model = TSModel.article() if model is None else model
        ts = ts_arrays(model)
        pr = load_printed()["poles"]
        keys = ["table6"] if nj == 1 else ["table8_q1", "table8_q2"]
        K = np.stack([rule_gains(ts.A, ts.B, np.asarray(pr[k], dtype=float)) for k in keys])
        ctrl = PDCController(
            model,
            K,
            law=base_name.removeprefix("pdc_"),  # type: ignore[arg-type]
            premise_u=protocol.premise_u,  # type: ignore[arg-type]
            Ts=protocol.Ts,
            preview=ref,
        )
    if extra == "coupling":
        if nj == 1:
            raise ValueError("the coupling feed-forward needs the coupled scene")
        ctrl = CouplingFeedforward(ctrl, plant, ref)
    return ctrl


def _baseline_job(args: tuple[str, str, dict]) -> dict[str, Any]:
    name, scene, proto = args
    protocol = TuningProtocol.from_dict(proto)

    def baseline(*, plant: Any, reference: Any, told: Any) -> Any:
        return baseline_controller(name, plant, reference, protocol)

    spec = protocol_spec(scene, protocol)
    return {"controller": name, "scene": scene} | measured_run(spec, baseline)


def run_baselines(
    out: Path | None,
    protocol: TuningProtocol | None = None,
    *,
    workers: int | None = None,
) -> dict[str, Any]:
    """PID, PDC (both laws) and PDC + coupling feed-forward on the bench (E1) and coupled (E2)
    protocols; writes ``baselines.{md,csv,json}``."""
    protocol = TuningProtocol() if protocol is None else protocol
    workers = worker_count(workers)
    jobs = [(b, "bench", asdict(protocol)) for b in BASELINES if "+" not in b]
    jobs += [(b, "coupled", asdict(protocol)) for b in BASELINES]
    results = run_jobs(_baseline_job, jobs, workers)
    header = [
        "Scene (protocol)",
        "Controller",
        "RMSE q1 (deg)",
        "RMSE q12 (deg)",
        "peak abs PWM (counts)",
    ]
    rows = []
    for r in results:
        proto = "bench, E1 sinusoid" if r["scene"] == "bench" else "coupled, E2 ellipse"
        q12 = simulation_text(r, "q12") if r["scene"] == "coupled" else ""
        rows.append(
            [
                proto,
                r["controller"],
                simulation_text(r, "q1"),
                q12,
                "n/a" if r["failed"] else f"{r['peak_pwm']:.0f}",
            ]
        )
    data = {"protocol": asdict(protocol), "results": results}
    data["markdown"] = write_table(out, "baselines", header, rows, data)
    return data
