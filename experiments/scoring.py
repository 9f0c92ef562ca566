"""Running a built loop and scoring its record: what came of a :class:`~experiments.spec.RunSpec`.

The spec is a value (:mod:`experiments.spec`); :func:`experiments.assemble.assemble` builds its
loop; this module runs that loop (:func:`drive`) and scores the record over ONE window, every
metric and every safety check (:func:`evaluate`), into a :class:`RunResult`; a run that raises
while running is a ``failed`` (or ``invalid``) result keeping its record (:func:`failed_result`).
:func:`experiments.running.run_spec` builds and drives one spec.

The layering (``tests/test_layers.py``): ``running`` / ``execute`` -> ``scoring`` -> ``spec``;
``scoring`` builds nothing (it does not import the assembly).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from experiments.self_calibration import calibrated
from experiments.spec import RunSpec
from twin.errors import PhysicsInvalidError, RehabTwinError
from twin.metrics import summary
from twin.record import RunRecord
from twin.safety import assess

__all__ = [
    "FAILURES",
    "STATUSES",
    "RunResult",
    "default_case",
    "drive",
    "evaluate",
    "failed_result",
]

#: Outcomes of a run: ``ok`` (metrics valid), ``failed`` (the run raised; partial record kept),
#: ``invalid`` (it ran but violated a physics-validity bound: no metric is reported).
STATUSES: tuple[str, ...] = ("ok", "failed", "invalid")

#: What a run may raise while running and still be a result (``failed`` / ``invalid``).
FAILURES: tuple[type[BaseException], ...] = (RehabTwinError, FloatingPointError)


@dataclass(kw_only=True)
class RunResult:
    """What came of a run.

    Attributes
    ----------
    spec : RunSpec
    status : {"ok", "failed", "invalid"}
    reason : str or None
        Why it failed or is invalid.
    record : RunRecord or None
        The ticks recorded (partial for a failed run; None if it failed before the first tick).
    metrics : dict or None
        :func:`twin.metrics.summary` over :meth:`RunSpec.window` (None unless ``ok``).
    safety : dict or None
        :func:`twin.safety.assess` over the same window.
    window : tuple of float
        Scoring window (s).
    wall_s : float
        Wall time of build + run + scoring (s).
    """

    spec: RunSpec
    status: str
    reason: str | None
    record: RunRecord | None
    metrics: dict[str, Any] | None
    safety: dict[str, Any] | None
    window: tuple[float, float]
    wall_s: float = 0.0

    @property
    def ok(self) -> bool:
        """True when the run is scored."""
        return self.status == "ok"

    def row(self, *, case: Mapping[str, Any] | None = None, record: str | None = None) -> dict:
        """One results-store row (see :mod:`experiments.store`)."""
        return {
            "hash": self.spec.hash,
            "status": self.status,
            "error": self.reason,
            "case": dict(case) if case is not None else default_case(self.spec),
            "spec": self.spec.to_dict(),
            "window_s": list(self.window),
            "metrics": self.metrics,
            "safety": self.safety,
            "record": record,
            "wall_s": self.wall_s,
        }


def default_case(spec: RunSpec) -> dict[str, Any]:
    """The identifying columns of a spec: controller, plant, joint."""
    return {"controller": spec.controller, "plant": spec.plant, "joint": spec.joint}


def failed_result(spec: RunSpec, exc: BaseException, wall_s: float) -> RunResult:
    """A ``failed`` (or ``invalid``, for a physics-validity error) result keeping the record."""
    record = getattr(exc, "record", None)
    if record is not None:
        record.meta.update(spec.record_meta())
    invalid = isinstance(exc, PhysicsInvalidError)
    return RunResult(
        spec=spec,
        status="invalid" if invalid else "failed",
        reason=f"{type(exc).__name__}: {exc}",
        record=record,
        metrics=None,
        safety=None,
        window=spec.window(),
        wall_s=wall_s,
    )


def _finite(obj: Any) -> bool:
    if isinstance(obj, dict):
        return all(_finite(v) for v in obj.values())
    if isinstance(obj, list | tuple):
        return all(_finite(v) for v in obj)
    if isinstance(obj, float):
        return math.isfinite(obj)
    return True


def _invalid_reason(safety: Mapping[str, Any]) -> str:
    """Why a record whose physics-validity bounds are violated has no metric (the bounds, the
    worst values, and for the hand's connect what closes it)."""
    bad = [v for v in safety["violations"] if v["name"] in ("loop_gap", "hand_gap")]
    names = ", ".join(
        f"{v['name']} {v['worst']:.4g} > {v['limit']:.4g} {v.get('unit', '')}".strip() for v in bad
    )
    reason = f"physics-validity bound violated: {names}"
    if any(v["name"] == "hand_gap" for v in bad):  # twin.patient.cuff_solref: e h^2 / 2
        reason += (
            " (the hand-handle connect's gap is e h^2/2 for the sites' velocity-product "
            "acceleration e: the arm or the robot moved faster than the physics step "
            "certifies; a smaller physics.timestep keeps it closed)"
        )
    return reason


def evaluate(spec: RunSpec, record: RunRecord, *, wall_s: float = 0.0) -> RunResult:
    """Score a finished record of ``spec``: metrics and safety over one window, and the status.

    Parameters
    ----------
    spec : RunSpec
    record : RunRecord
        The run's ticks (its meta gains :meth:`RunSpec.record_meta`).
    wall_s : float
        Wall time of the run (s), kept in the result.
    """
    record.meta.update(spec.record_meta())
    start, stop = spec.window()
    safety = assess(record, spec.safety_limits(), start=start, stop=stop)
    metrics: dict[str, Any] | None = summary(record, start=start, stop=stop)
    status, reason = "ok", None
    if not safety["valid"]:
        status, reason, metrics = "invalid", _invalid_reason(safety), None
    elif not _finite(metrics):
        status, reason, metrics = "failed", "non-finite metric", None
    if metrics is not None and spec.calibrate:  # the start-up calibration's own metrics
        metrics["calibration"] = calibrated(spec).metrics()
    return RunResult(
        spec=spec,
        status=status,
        reason=reason,
        record=record,
        metrics=metrics,
        safety=safety,
        window=(start, stop),
        wall_s=wall_s,
    )


def drive(
    spec: RunSpec, loop: Any, t0: float, *, on_tick: Callable[[int], None] | None = None
) -> RunResult:
    """Run a built loop of ``spec`` (:func:`experiments.assemble.assemble`) to its end and score
    it; a run that fails while running is a ``failed`` result keeping its record.

    Parameters
    ----------
    spec : RunSpec
    loop : twin.loop.ClosedLoop
        The spec's loop, reset by its ``run``.
    t0 : float
        ``time.perf_counter()`` when building began (the result's ``wall_s`` counts from it).
    on_tick : callable, optional
        The loop's progress report (:meth:`twin.loop.ClosedLoop.run`).
    """
    try:
        record = loop.run(on_tick=on_tick)
    except FAILURES as exc:
        return failed_result(spec, exc, time.perf_counter() - t0)
    return _with_pil(spec, loop, evaluate(spec, record, wall_s=time.perf_counter() - t0))


def _with_pil(spec: RunSpec, loop: Any, result: RunResult) -> RunResult:
    """A PIL run's result with the target's per-tick cycles in ``metrics["pil"]`` (and its
    emulator stopped); any other result as it is."""
    stats = getattr(loop.controller, "statistics", None)
    if spec.pil is not None and stats is not None:
        if result.metrics is not None:
            result.metrics["pil"] = stats()  # per-tick cycles on the emulated target
        loop.controller.close()
    return result
