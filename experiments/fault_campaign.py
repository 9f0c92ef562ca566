"""The fault campaign: every fault kind x controller x fault time along the ellipse (x patient
profile when the campaign has ``patients``), with the safety supervisor on, scored per case
from its record.

:func:`campaign_specs` makes the run specs (faults are RunSpec fields: nothing is assembled by
hand), :func:`case_row` scores one finished run, :func:`run_campaign` runs them through
:func:`experiments.execute.execute` on any backend.  Fault times are Monte-Carlo draws, seeded:
``n_times`` instants ``t_f = settle + U(0, lap)`` (one lap of the ellipse after a settling time,
so the faults fall all along it), the same instants for every kind and controller (common random
numbers: the kinds are compared at the same points of the path); each run lasts
``t_f + horizon``, so the specs of one controller and one instant share a batched plant.

Per case (the columns of :data:`COLUMNS`)
-----------------------------------------
``detected``
    The supervisor tripped at or after the fault's onset.
``latency_ms``
    Trip time - onset (NaN if not detected).
``stop_ms``
    Onset to standstill: the first tick from which the true handle speed stays below
    :data:`STILL_SPEED` (m/s) to the end of the run (NaN if it never does).
``travel_mm``
    True handle path length from the onset to the standstill (to the end of the run if none),
    over every physics substep (the ``fault_travel`` channel of :class:`twin.faults.FaultInjector`).
``peak_speed_mps``
    Largest true handle speed from the onset on, at the ticks and at every physics substep
    between them (``fault_peak_speed``): a speed peak inside a tick (a runaway stopped within
    it) is not missed.
``peak_robot_speed_mps``
    Largest handle speed of ROBOT-DRIVEN motion from the onset on: the true handle speed at
    the instants (every physics substep, ``fault_peak_robot_speed``, and the ticks) at which
    the motors deliver more than :data:`twin.safety.ROBOT_POWER_MIN` (W) into the linkage,
    ``sum_i tau_i qd_i > ROBOT_POWER_MIN`` with ``tau`` the motor torque at the joint
    (:func:`twin.safety.robot_driven_handle_speed`, the quantity the run's own monitor
    :func:`twin.safety.assess` judges too); 0 when the robot never drives.  A stopped
    (driver off), short-braked or damping (yielding) robot moved by the arm delivers no
    positive power: that motion is the patient's, judged by the force at the hand, the
    workspace and the arm's joint loads, not by the robot speed limit; a stuck driver or a
    runaway controller pushing the handle is robot-driven.  ``peak_speed_mps`` (the true
    speed, the patient's motion included) is reported beside it.
``peak_force_N``
    Without a patient: the largest static-equivalent handle force from the onset on,
    ``|J(q)^-T tau|`` with ``tau`` the motor torques at the gearbox outputs, at the ticks and at
    every physics substep between them (``fault_peak_force``) (the force the motors push the
    handle with if the hand held it still).  With the patient's arm (``patient`` not
    ``"none"``): the largest interaction force at the hand, ``|interaction_force|`` (the grip's
    force sensor) at the ticks and at every substep (``fault_peak_hand_force``).
``patient``
    The patient profile attached (:data:`twin.patient.PROFILES`; ``"none"``: the robot alone).
``status``
    The run's status (``ok``, ``failed``, ``invalid``: a physics-validity bound was violated,
    e.g. the patient's hand connection opened past 1e-5 m); a row that is not ``ok`` has no
    metric (NaN, not detected, not within limits) and the summary counts it apart.
``stopped_before_fault`` (also ``pre_fault_trip``)
    The supervisor had tripped before the fault's onset: the robot was already stopped when the
    fault came, so ``detected`` is false for a reason that is not a miss.
``tripped_by`` (also ``reason``)
    The check that tripped the supervisor, before or after the onset (empty if none).
``trip_s``
    The trip's time (s; NaN if none).
``cause``
    The cause the supervisor gave the trip with ``reaction = "cause"``
    (:data:`twin.supervision.cause.CAUSES`; empty otherwise or without a trip).
``within_limits``
    From the onset on: robot-driven peak speed (``peak_robot_speed_mps``) <=
    ``SafetyLimits.handle_speed_max`` (0.25 m/s, ISO 10218-1's reduced speed, which governs
    robot-driven motion), handle inside the workspace annulus and coupler angle within its
    range (:class:`twin.safety.SafetyLimits`), and the force: without a patient, peak force <=
    :data:`FORCE_MAX` (N); with one, the hand's ISO/TS 15066 limits of
    :class:`twin.safety.SafetyLimits` (peak <= ``interaction_force_transient_max``, 280 N; the
    0.5 s sliding mean <= ``interaction_force_quasi_static_max``, 140 N) and the arm's joint
    loads (``|arm_interaction_torque|`` <= ``shoulder_torque_max`` / ``elbow_torque_max``,
    16 N m, at the ticks).
``beyond``
    The limits the run exceeded, ``;``-joined in the order ``robot_speed``, ``force``,
    ``workspace``, ``arm_torque`` (empty: within limits).
``beyond_s``
    The first tick (s) at which a limit was exceeded after the onset (NaN: within limits); at
    or before ``trip_s`` (or with no trip) no reaction could have prevented it.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from experiments.execute import execute
from experiments.spec import RunSpec
from twin.config import TwinConfig
from twin.errors import ConfigError
from twin.kinematics import jacobian
from twin.patient import PROFILES, profile_overrides
from twin.record import RunRecord
from twin.safety import SafetyLimits, handle_speed, robot_driven_handle_speed, sliding_mean
from twin.supervisor import supervisor_summary

__all__ = [
    "COLUMNS",
    "CONTROLLERS",
    "FAULTS",
    "FORCE_MAX",
    "PATIENT_FAULTS",
    "ROBOT_FAULTS",
    "STILL_SPEED",
    "Campaign",
    "campaign_specs",
    "case_row",
    "csv_text",
    "run_campaign",
    "summary_rows",
    "with_patient",
]

#: The CSV's columns, in order.
COLUMNS: tuple[str, ...] = (
    "fault",
    "joint",
    "controller",
    "t_fault_s",
    "detected",
    "latency_ms",
    "stop_ms",
    "travel_mm",
    "peak_speed_mps",
    "peak_robot_speed_mps",
    "peak_force_N",
    "within_limits",
    "patient",
    "status",
    "stopped_before_fault",
    "tripped_by",
    "trip_s",
    "cause",
    "beyond",
    "beyond_s",
)

#: Controllers of the campaign.
CONTROLLERS: tuple[str, ...] = ("pdc", "pid", "pdc-article")

#: The fault of each kind the campaign injects (joint and parameters; permanent unless timed).
FAULTS: dict[str, dict[str, Any]] = {
    "encoder_frozen": {"joint": "q1"},
    "encoder_jump": {"joint": "q1", "counts": 600},
    "encoder_noise": {"joint": "q1", "counts": 60.0, "duration": 0.3},
    "encoder_sign": {"joint": "q1"},
    "driver_stuck": {"joint": "q1", "pwm": 255.0},
    "phase_open": {"joint": "q1"},
    "winding_short": {"joint": "q1"},
    "supply_sag": {"joint": "all", "fraction": 0.5},
    "supply_loss": {"joint": "all"},
    "overrun": {"joint": "all", "miss_every": 1},
    "payload_drop": {"joint": "all"},
    "patient_spasm": {"joint": "all", "muscles": "flexors", "level": 0.5},
    "patient_pull": {"joint": "all", "force": 40.0, "direction": "toward_body", "rise": 0.1},
}

#: The kinds that need the patient's arm (they run only in a campaign with ``patients``).
PATIENT_FAULTS: tuple[str, ...] = ("patient_spasm", "patient_pull")
#: The kinds of a campaign without a patient (the robot's own faults).
ROBOT_FAULTS: tuple[str, ...] = tuple(k for k in FAULTS if k not in PATIENT_FAULTS)

#: Handle speed (m/s) below which the robot counts as standing still.
STILL_SPEED: float = 0.005
#: Largest static-equivalent handle force (N) counted as within limits: ISO/TS 15066:2016
#: Table A.2, body region "hands and fingers", maximal permissible quasi-static contact force
#: 140 N (the limit for the body region a rehabilitation handle is held with).
FORCE_MAX: float = 140.0


@dataclass(frozen=True)
class Campaign:
    """What a campaign runs (SI units).

    Attributes
    ----------
    controllers : tuple of str
    faults : tuple of str
        Fault kinds (:data:`FAULTS`; the :data:`PATIENT_FAULTS` only with ``patients``).
    n_times : int
        Monte-Carlo fault instants along the ellipse.
    seed : int
        Seed of the fault instants (and of each run's noise: ``seed + index``).
    settle, horizon : float
        Time before the first possible fault, and the run length after the fault (s).
    lap_fraction : float
        Part of the lap the instants are drawn over (1: all of it; smaller for quick checks).
    twin : mapping
        The robot (default: the nominal twin with the main job's 1.5 kg payload).
    supervisor : mapping
        The supervisor's settings over its defaults (its own encoder, cause-aware reactions).
    patients : tuple of str
        Patient profiles (:data:`twin.patient.PROFILES`) attached to the twin, one campaign
        each; empty (default): no patient (the robot alone, ``patient`` column ``"none"``).
    """

    controllers: tuple[str, ...] = CONTROLLERS
    faults: tuple[str, ...] = ROBOT_FAULTS
    n_times: int = 4
    seed: int = 2026
    settle: float = 0.5
    horizon: float = 1.0
    lap_fraction: float = 1.0
    twin: Mapping[str, Any] = field(default_factory=lambda: {"payload": {"mass": 1.5}})
    supervisor: Mapping[str, Any] = field(default_factory=dict)
    patients: tuple[str, ...] = ()

    def validate(self) -> None:
        """Raise :class:`ConfigError` on settings a campaign cannot mean."""
        unknown = sorted(set(self.faults) - set(FAULTS))
        if unknown:
            raise ConfigError(f"unknown fault kind(s) {unknown}; valid kinds: {list(FAULTS)}")

        bad = sorted(set(self.patients) - (set(PROFILES) - {"none"}))
        if bad:
            raise ConfigError(
                f"--patient: unknown profile(s) {bad}; valid: {sorted(set(PROFILES) - {'none'})}"
            )
        needs = [k for k in self.faults if k in PATIENT_FAULTS]
        if needs and not self.patients:
            raise ConfigError(
                f"fault kind(s) {needs} need the patient's arm: give --patients NAME [NAME ...]"
            )
        if not self.faults or not self.controllers:
            raise ConfigError("a campaign needs at least one fault kind and one controller")
        if isinstance(self.n_times, bool) or not isinstance(self.n_times, int) or self.n_times < 1:
            raise ConfigError(f"--n (fault instants) must be an integer >= 1, got {self.n_times!r}")
        for name in ("settle", "horizon", "lap_fraction"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ConfigError(f"--{name} must be a positive number of seconds, got {v!r}")

    def times(self, lap: float) -> list[float]:
        """The fault instants (s): ``settle + U(0, lap_fraction * lap)``, seeded, to 1 ms."""
        rng = np.random.default_rng([self.seed, 16])
        span = lap * self.lap_fraction
        return [round(self.settle + float(u) * span, 3) for u in rng.random(self.n_times)]


def campaign_specs(c: Campaign) -> list[tuple[dict[str, Any], RunSpec]]:
    """``[(case, spec)]`` of a campaign: kind x controller x instant (the spec holds the fault)."""
    c.validate()
    probe = RunSpec(controller=c.controllers[0], duration=1.0, twin=c.twin)
    lap = 2 * math.pi / abs(probe.reference["omega"])  # one lap of the ellipse (s)
    twins = (
        {"none": dict(c.twin)}
        if not c.patients
        else {p: with_patient(c.twin, p) for p in c.patients}
    )
    out = []
    n = 0
    for t_f in c.times(lap):
        for patient, twin in twins.items():
            for ctrl in c.controllers:
                for kind in c.faults:
                    event = {"kind": kind, "start": t_f, **FAULTS[kind]}
                    spec = RunSpec(
                        controller=ctrl,
                        duration=round(t_f + c.horizon, 6),
                        twin=twin,
                        faults=[event],
                        supervisor=c.supervisor,
                        seed=c.seed + n,
                        score_start=0.0,
                    )
                    case = {
                        "fault": kind,
                        "joint": event["joint"],
                        "controller": ctrl,
                        "t_fault_s": t_f,
                        "patient": patient,
                    }
                    out.append((case, spec))
                    n += 1
    return out


def with_patient(twin: Mapping[str, Any], profile: str) -> dict[str, Any]:
    """The twin dict with the patient's arm of ``profile`` attached (its preset drive)."""

    cfg = TwinConfig.from_dict(dict(twin)).with_overrides(profile_overrides(profile))
    return cfg.to_dict()


def _handle_speed(record: RunRecord) -> np.ndarray:

    v = handle_speed(record)
    if v is None:
        raise ConfigError("the fault campaign needs the coupled twin (a handle)")
    return v


def _handle_force(record: RunRecord) -> np.ndarray:
    """Static-equivalent handle force (N) per tick: ``|J^-T tau|``."""

    names = record.joint_names
    a, b = names.index("q1"), names.index("q12")
    q, tau = record["q"], record["motor_torque"]
    J = jacobian(q[:, a], q[:, b])
    tau2 = np.stack([tau[:, a], tau[:, b]], axis=-1)[..., None]
    F = np.linalg.solve(np.swapaxes(J, -1, -2), tau2)[..., 0]
    return np.linalg.norm(F, axis=-1)


def _substep_max(record: RunRecord, name: str, after: np.ndarray, tick: float) -> float:
    """The larger of a tick-sampled peak and the substep probe ``name`` (twin.faults) after
    the onset (the probe alone where the record has it with finite values)."""
    if name in record:
        sub = np.asarray(record[name], dtype=float)[after]
        if np.isfinite(sub).any():
            return max(tick, float(np.nanmax(sub)))
    return tick


def case_row(
    case: Mapping[str, Any],
    record: RunRecord | None,
    limits: Any = None,
    *,
    status: str = "ok",
) -> dict:
    """One campaign row from a finished run's record (module docstring).

    ``status`` is the run's (:data:`experiments.scoring.STATUSES`): a run that is not ``"ok"``
    (``"failed"``, or ``"invalid"``: a physics-validity bound was violated, e.g. the hand
    connection opened) gets no metric (NaN, not detected, not within limits).
    """

    limits = limits if limits is not None else SafetyLimits()
    row = {k: case[k] for k in ("fault", "joint", "controller", "t_fault_s")}
    row["patient"] = case.get("patient", "none")
    nan = float("nan")
    if status != "ok" or record is None or len(record) < 2:
        return row | _unscored(status)
    t_f = float(case["t_fault_s"])
    after = record.t >= t_f - 1e-9
    s = supervisor_summary(record) or {"tripped": False, "trip_time_s": None}
    detected = bool(s["tripped"] and s["trip_time_s"] >= t_f - 1e-9)
    latency = (s["trip_time_s"] - t_f) * 1e3 if detected else nan
    v = _handle_speed(record)
    stop, seg = _stop_after(record.t, v, after, t_f)
    travel = _travel(record, seg)
    peak_v = _substep_max(record, "fault_peak_speed", after, float(v[after].max()))
    v_robot = robot_driven_handle_speed(record)
    if v_robot is None:
        raise ConfigError("the fault campaign needs the record's motor_torque channel")
    peak_vr = float(v_robot[after].max())
    peak_f, force_over = _peak_force(record, after, limits)
    over = {  # per limit, the ticks beyond it from the onset on
        "robot_speed": after & (v_robot > (limits.handle_speed_max or math.inf)),
        "force": after & force_over,
        "workspace": after & _outside_envelope(record, limits),
        "arm_torque": after & _arm_overload(record, limits),
    }
    beyond = [name for name, ticks in over.items() if ticks.any()]
    first = min((float(record.t[np.argmax(over[n])]) for n in beyond), default=nan)
    return row | {
        "status": "ok",
        "reason": s.get("reason"),
        "pre_fault_trip": bool(s["tripped"] and not detected),
        "stopped_before_fault": bool(s["tripped"] and not detected),
        "tripped_by": s.get("reason") or "",
        "trip_s": float(s["trip_time_s"]) if s["tripped"] else nan,
        "cause": s.get("cause") or "",
        "detected": detected,
        "latency_ms": latency,
        "stop_ms": stop,
        "travel_mm": travel * 1e3,
        "peak_speed_mps": peak_v,
        "peak_robot_speed_mps": peak_vr,
        "peak_force_N": peak_f,
        "within_limits": not beyond,
        "beyond": ";".join(beyond),
        "beyond_s": first,
    }


def _unscored(status: str) -> dict[str, Any]:
    """The metric columns of a run that is not ``ok``: NaN, not detected, not within limits."""
    nan = float("nan")
    return {
        "status": status if status != "ok" else "failed",
        "reason": None,
        "pre_fault_trip": False,
        "stopped_before_fault": False,
        "tripped_by": "",
        "trip_s": nan,
        "cause": "",
        "detected": False,
        "latency_ms": nan,
        "stop_ms": nan,
        "travel_mm": nan,
        "peak_speed_mps": nan,
        "peak_robot_speed_mps": nan,
        "peak_force_N": nan,
        "within_limits": False,
        "beyond": "",
        "beyond_s": nan,
    }


def _stop_after(
    t: NDArray[np.float64], v: NDArray[np.float64], after: NDArray[np.bool_], t_f: float
) -> tuple[float, slice]:
    """The stop: onset to standstill (the first tick after the handle's last motion above
    :data:`STILL_SPEED`), ms (NaN: still moving at the end; 0: at rest at the onset), and the
    ticks from the onset to the standstill (to the end when it never stops).

    Parameters
    ----------
    t
        Tick times, s.
    v
        Handle speed per tick, m/s.
    after
        The ticks at or after the onset.
    t_f
        The fault's onset, s.
    """
    moving = v > STILL_SPEED
    idx = np.flatnonzero(after)
    last_moving = np.flatnonzero(moving & after)
    k_stop: int | None
    if not len(last_moving):
        k_stop = int(idx[0])
    elif last_moving[-1] + 1 < len(t):
        k_stop = int(last_moving[-1] + 1)
    else:
        k_stop = None
    stop = max(t[k_stop] - t_f, 0.0) * 1e3 if k_stop is not None else float("nan")
    if k_stop is not None and k_stop == idx[0] and not moving[idx[0]]:
        stop = 0.0  # at rest at the onset (e.g. stopped before it)
    end = k_stop if k_stop is not None else len(t) - 1
    return stop, slice(int(idx[0]), end + 1)


def _travel(record: RunRecord, seg: slice) -> float:
    """The handle's path over ``seg``, m: every physics substep's where the record has it,
    else the ticks' handle positions."""
    if "fault_travel" in record and np.isfinite(record["fault_travel"][seg]).all():
        # the path over every physics substep from the onset to the standstill tick
        return float(np.sum(np.asarray(record["fault_travel"], dtype=float)[seg]))
    return float(np.sum(np.linalg.norm(np.diff(record["handle_xy"][seg], axis=0), axis=1)))


def _peak_force(
    record: RunRecord, after: NDArray[np.bool_], limits: Any
) -> tuple[float, NDArray[np.bool_]]:
    """The peak force from the onset on, N, and the ticks beyond its limits: the interaction
    force at the hand (transient: the tick's or its substeps' peak; quasi-static: the sliding
    mean) with a patient, else the motors' static-equivalent handle force against
    :data:`FORCE_MAX` (the tick's or its substeps' peak)."""
    if "interaction_force" in record:  # the patient's hand: the force sensor at the grip
        F = np.linalg.norm(np.asarray(record["interaction_force"], dtype=float), axis=-1)
        peak = _substep_ticks(record, "fault_peak_hand_force", F)
        over = np.zeros(len(F), dtype=bool)
        if limits.interaction_force_transient_max is not None:
            over |= peak > limits.interaction_force_transient_max
        if limits.interaction_force_quasi_static_max is not None:
            n = max(1, round(limits.quasi_static_window_s / record.Ts))
            over |= sliding_mean(F, n) > limits.interaction_force_quasi_static_max
    else:  # no hand: the static-equivalent force of the motors on a hand held still
        peak = _substep_ticks(record, "fault_peak_force", _handle_force(record))
        over = peak > FORCE_MAX
    return float(peak[after].max()), over


def _substep_ticks(record: RunRecord, name: str, tick: NDArray[np.float64]) -> NDArray[np.float64]:
    """Per tick, the larger of the tick's value and the substep probe ``name`` (twin.faults)
    over the tick's substeps (the tick's alone where the probe is absent or NaN)."""
    if name not in record:
        return np.asarray(tick, dtype=float)
    sub = np.asarray(record[name], dtype=float)
    return np.fmax(np.asarray(tick, dtype=float), np.where(np.isfinite(sub), sub, -np.inf))


def _outside_envelope(record: RunRecord, limits: Any) -> NDArray[np.bool_]:
    """Per tick: the handle outside the workspace radii (m), or the coupler beyond its angle
    (rad)."""
    out = np.zeros(len(record.t), dtype=bool)
    if limits.workspace_radii is not None:
        r = np.linalg.norm(record["handle_xy"], axis=-1)
        out |= (r < limits.workspace_radii[0]) | (r > limits.workspace_radii[1])
    if limits.coupler_angle_max is not None:
        names = record.joint_names
        q = record["q"]
        coupler = np.abs(q[:, names.index("q12")] - q[:, names.index("q1")])
        out |= coupler > limits.coupler_angle_max
    return out


def _arm_overload(record: RunRecord, limits: Any) -> NDArray[np.bool_]:
    """Per tick: the torque the hand force imposes on the patient's shoulder or elbow
    (``arm_interaction_torque``, N m) beyond ``shoulder_torque_max`` / ``elbow_torque_max``
    (never without the arm)."""
    out = np.zeros(len(record.t), dtype=bool)
    if "arm_interaction_torque" not in record:
        return out
    tau = np.abs(np.asarray(record["arm_interaction_torque"], dtype=float))
    for j, lim in enumerate((limits.shoulder_torque_max, limits.elbow_torque_max)):
        if lim is not None:
            out |= tau[:, j] > lim
    return out


def run_campaign(
    c: Campaign,
    *,
    backend: str = "batch",
    scheduler: Any = None,
    workers: int | None = None,
    nthread: int = 0,
) -> list[dict[str, Any]]:
    """Run a campaign on ``backend`` and return its rows, in :func:`campaign_specs` order."""

    cases = campaign_specs(c)
    by_hash = {spec.hash: (i, case) for i, (case, spec) in enumerate(cases)}
    rows: list[tuple[int, dict[str, Any]]] = []
    kw: dict[str, Any] = {"backend": backend}
    if backend == "dask":
        kw["scheduler"] = scheduler
    if backend == "processes":
        kw["workers"] = workers
    if backend in ("batch", "processes"):
        kw["nthread"] = nthread
    for result in execute([s for _, s in cases], **kw):
        i, case = by_hash[result.spec.hash]
        ok = result.status == "ok"
        rows.append((i, case_row(case, result.record if ok else None, status=result.status)))
    return [r for _, r in sorted(rows, key=lambda x: x[0])]


def _fmt(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "nan" if math.isnan(v) else f"{v:.6g}"
    return str(v)


def csv_text(rows: Iterable[Mapping[str, Any]]) -> str:
    """The rows as CSV with exactly :data:`COLUMNS` (booleans ``true``/``false``, NaN ``nan``)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(COLUMNS)
    for r in rows:
        w.writerow([_fmt(r[c]) for c in COLUMNS])
    return buf.getvalue()


def summary_rows(rows: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Per fault kind and patient profile, over the cases that ran valid (status ``ok``) with
    the robot running at the onset (no pre-fault trip): cases, detected, latency median / max,
    worst stop, travel, peak speed and force, cases within limits, the controllers with an
    undetected case; the pre-fault trips and the invalid / failed runs counted apart (never
    scored)."""
    out = []
    nan = float("nan")
    keys = dict.fromkeys((r["fault"], r.get("patient", "none")) for r in rows)
    for kind, patient in keys:
        rs = [r for r in rows if r["fault"] == kind and r.get("patient", "none") == patient]
        valid = [r for r in rs if r.get("status", "ok") == "ok"]
        live = [r for r in valid if not r["pre_fault_trip"]]
        lat = [r["latency_ms"] for r in live if r["detected"]]
        stops = [r["stop_ms"] for r in live]

        def worst(key: str, rs: list = live) -> float:
            vals = [r[key] for r in rs if not math.isnan(r[key])]
            return float(max(vals)) if vals else nan

        out.append(
            {
                "fault": kind,
                "patient": patient,
                "cases": len(live),
                "detected": sum(bool(r["detected"]) for r in live),
                "latency_median_ms": float(np.median(lat)) if lat else nan,
                "latency_max_ms": float(max(lat)) if lat else nan,
                "stop_max_ms": worst("stop_ms"),
                "never_stopped": sum(math.isnan(v) for v in stops),
                "travel_max_mm": worst("travel_mm"),
                "peak_speed_max_mps": worst("peak_speed_mps"),
                "peak_robot_speed_max_mps": worst("peak_robot_speed_mps"),
                "peak_force_max_N": worst("peak_force_N"),
                "within_limits": sum(bool(r["within_limits"]) for r in live),
                "undetected_by": sorted({r["controller"] for r in live if not r["detected"]}),
                "pre_fault_trips": len(valid) - len(live),
                "invalid": sum(r.get("status") == "invalid" for r in rs),
                "failed": sum(r.get("status") == "failed" for r in rs),
                "tripped_by": sorted({r["reason"] for r in live if r["detected"]}),
            }
        )
    return out
