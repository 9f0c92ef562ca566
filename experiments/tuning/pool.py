"""Twin runs of a gain set and the process pool that overlaps them with the GWO work."""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict
from multiprocessing import get_context
from typing import Any

import numpy as np
from numpy.typing import NDArray

from controllers.pdc import PDCController
from experiments.assemble import assemble
from experiments.spec import RunSpec
from experiments.tuning.protocol import TuningProtocol
from identification.ts_model import TSModel
from identification.ts_plant import TSPlant
from twin.metrics import joint_rmse_deg
from twin.plant import SimulationError


# ---------------------------------------------------------------------------- twin runs
def simulate_on_twin(
    scene: str,
    gains: NDArray[np.float64],
    protocol: TuningProtocol,
    model: TSModel | None = None,
    *,
    law: str | None = None,
) -> dict[str, Any]:
    """Run the PDC with ``gains`` on a plant and return per-joint RMSE (deg).

    Parameters
    ----------
    scene : {"bench", "coupled", "ts"}
        ``"bench"``: E1 protocol on the single-actuator twin; ``"coupled"``: E2 protocol on the
        closed-chain twin; ``"ts"``: E1 protocol on :class:`identification.ts_plant.TSPlant`.
    gains : ndarray, shape (r, 2) or (n_joints, r, 2)
    protocol : TuningProtocol
    model : TSModel, optional
        Default the article's.
    law : str, optional
        Override of ``protocol.law``.

    Returns
    -------
    dict
        ``{"rmse_deg": {joint: value}, "failed": str | None, "wall_s": float, ...}``;
        a run the twin aborts (MuJoCo warning, non-finite state) is reported with NaN RMSE.
    """
    given = model
    model = TSModel.article() if model is None else model
    law = protocol.law if law is None else law
    spec = protocol_spec(scene, protocol)

    def pdc(*, plant: Any, reference: Any, told: Any) -> Any:
        return PDCController(
            model,
            gains,
            n_joints=len(plant.joint_names),
            law=law,  # type: ignore[arg-type]
            premise_u=protocol.premise_u,  # type: ignore[arg-type]
            Ts=protocol.Ts,
            preview=reference,
        )

    # a TS model identified elsewhere is a plant the registry cannot name: handed in
    plant = TSPlant(given) if scene == "ts" and given is not None else None
    return {"scene": scene, "law": law} | measured_run(spec, pdc, plant=plant)


def protocol_spec(scene: str, protocol: TuningProtocol) -> Any:
    """The run spec of a protocol's task on a scene: E1 (the sine, joint q1) on ``"bench"`` and
    ``"ts"``, E2 (the ellipse) on ``"coupled"``, on the protocol's twin and Ts (the controller
    is handed to the assembly; the spec's controller name only labels the run)."""

    _, n = protocol.task(scene)
    twin = {} if scene == "ts" else protocol.twin_config().to_dict()
    kind = "ellipse" if scene == "coupled" else "sine"
    return RunSpec(
        plant=scene,
        twin=twin,
        reference={"kind": kind},
        controller="pdc-article",
        Ts=protocol.Ts,
        duration=n * protocol.Ts,
        joint=None if scene == "coupled" else "q1",
    )


def measured_run(spec: Any, builder: Any, *, plant: Any = None) -> dict[str, Any]:
    """The run of ``spec`` with the controller ``builder`` makes (:func:`experiments.assemble.
    assemble`): per-joint RMSE (deg), peak |PWM|, failure, wall time.

    A run the twin aborts (MuJoCo warning, non-finite state) is reported with NaN RMSE and peak.
    """

    t0 = time.perf_counter()
    failed = None
    loop = assemble(spec, controller=builder, plant=plant)
    try:
        rec = loop.run()
        rmse = joint_rmse_deg(rec)
        peak = float(np.abs(rec["pwm"]).max())
    except (SimulationError, FloatingPointError) as exc:
        failed = str(exc)
        rmse = {name: float("nan") for name in loop.plant.joint_names}
        peak = float("nan")
    return {
        "rmse_deg": rmse,
        "peak_pwm": peak,
        "failed": failed,
        "wall_s": time.perf_counter() - t0,
    }


def _twin_job(args: tuple[str, list, dict, str | None]) -> dict[str, Any]:
    scene, gains, proto, law = args
    return simulate_on_twin(scene, np.asarray(gains), TuningProtocol.from_dict(proto), law=law)


def _payload(job: tuple[str, Any, TuningProtocol, str | None]) -> tuple[str, list, dict, Any]:
    scene, gains, protocol, law = job
    return scene, np.asarray(gains).tolist(), asdict(protocol), law


class TwinRunner:
    """Runs twin jobs in a process pool started at once (``workers > 1``), else inline.

    The pool uses the ``spawn`` start method: numba's worker threads may already run in this
    process, and forking a threaded process is not safe.  Jobs are submitted as soon as their
    gains exist, so twin runs overlap the remaining GWO work.
    """

    def __init__(self, workers: int) -> None:
        self.pool = (
            ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn"))
            if workers > 1
            else None
        )

    def submit(self, job: tuple[str, Any, TuningProtocol, str | None]):
        """Start a twin run (:func:`simulate_on_twin` arguments); returns its ``result()``."""
        return self.call(_twin_job, _payload(job))

    def call(self, fn, payload):
        """Start ``fn(payload)`` (a picklable module-level function); returns its ``result()``."""
        if self.pool is None:
            return lambda: fn(payload)
        return self.pool.submit(fn, payload).result

    def close(self) -> None:
        """Shut the pool down (waits for the jobs started)."""
        if self.pool is not None:
            self.pool.shutdown()

    def __enter__(self) -> TwinRunner:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def as_finished(fn: Callable[[Any], Any], payloads: Sequence[Any], workers: int) -> Iterator[Any]:
    """``fn(p)`` for each payload, yielded as each finishes: in a ``spawn`` pool of ``workers``
    processes when there is more than one worker and one payload (completion order), else inline
    in order.  ``fn`` is a picklable module-level function."""
    if workers > 1 and len(payloads) > 1:
        with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn")) as ex:
            for fut in as_completed([ex.submit(fn, p) for p in payloads]):
                yield fut.result()
    else:
        for p in payloads:
            yield fn(p)


def run_twin_jobs(jobs: list[tuple[str, Any, TuningProtocol, str | None]], workers: int):
    """Run twin-evaluation jobs ``(name, gains, protocol, twin)`` in a :class:`TwinRunner`
    pool of ``workers`` processes (:func:`run_jobs`); their results in job order."""
    return run_jobs(_twin_job, [_payload(j) for j in jobs], workers)


def run_jobs(fn, payloads: list, workers: int) -> list:
    """``[fn(p) for p in payloads]``, in a :class:`TwinRunner` pool when worth it."""
    with TwinRunner(workers if len(payloads) > 1 else 1) as runner:
        pending = [runner.call(fn, p) for p in payloads]
        return [p() for p in pending]


def worker_count(workers: int | None) -> int:
    """The number of worker processes: ``workers``, or by default ``min(2, CPUs)``.

    Raises
    ------
    ValueError
        For a worker count that is not a positive integer."""
    if workers is None:
        return max(1, min(2, os.cpu_count() or 1))
    if int(workers) != workers or workers < 1:
        raise ValueError(f"workers must be a positive integer, got {workers}")
    return int(workers)
