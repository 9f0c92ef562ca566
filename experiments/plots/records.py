"""What a figure reads from a run record: its plant level, scoring window, caption, and the
per-joint series of a plant level (a two-joint record or one single-joint record per joint)."""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from experiments.plots.style import JOINT_LABELS, LEVEL_LABELS, LEVELS
from twin.record import RunRecord
from twin.units import rad_to_deg


def _spec(meta: Mapping[str, Any]) -> Mapping[str, Any]:
    spec = meta.get("spec")
    return spec if isinstance(spec, Mapping) else {}


def record_level(record: RunRecord) -> str | None:
    """Plant level of a record (``"ts"``, ``"bench"``, ``"coupled"``), or ``None`` if unknown.

    From the run spec (``meta["spec"]["plant"]``) when present, else from the plant class and
    scene the loop recorded (``TSPlant``; ``BatchedPlant`` with scene ``"bench"`` / ``"coupled"``).
    """
    meta = record.meta
    plant = _spec(meta).get("plant")
    if plant in LEVELS:
        return str(plant)
    if meta.get("plant") in LEVELS:
        return str(meta["plant"])
    if meta.get("plant") == "TSPlant":
        return "ts"
    scene = meta.get("scene")
    if scene in ("bench", "coupled"):
        return str(scene)
    return None


def controller_name(meta: Mapping[str, Any]) -> str | None:
    """The controller's registry name a record's ``meta`` names (its spec, job or own key),
    or None."""
    name = _spec(meta).get("controller")
    if name is None and isinstance(meta.get("job"), Mapping):
        name = meta["job"].get("controller")
    return str(name) if name is not None else meta.get("controller")


def payload_kg(meta: Mapping[str, Any]) -> float | None:
    """The payload mass (kg) of the twin a record's ``meta`` describes, or None."""
    for cfg in (
        _spec(meta).get("twin"),
        meta.get("plant_config"),
        meta.get("job", {}).get("twin_config") if isinstance(meta.get("job"), Mapping) else None,
    ):
        if isinstance(cfg, Mapping) and isinstance(cfg.get("payload"), Mapping):
            mass = cfg["payload"].get("mass")
            if mass is not None:
                return float(mass)
    return None


def meta_Ts(meta: Mapping[str, Any]) -> float | None:
    """The control period (s) a record's ``meta`` names, or None."""
    ts = _spec(meta).get("Ts", meta.get("Ts"))
    return float(ts) if ts is not None else None


def scoring_window(record: RunRecord) -> tuple[float, float | None] | None:
    """The scoring window ``(start, stop)`` in s of a record (``stop`` None = to the end).

    From ``meta["score_window_s"]`` (the resolved window a run spec writes), else
    ``meta["spec"]["score_start"/"score_stop"]``, else ``meta["score_start"/"score_stop"]``;
    ``None`` when the record does not say.
    """
    resolved = record.meta.get("score_window_s")
    if isinstance(resolved, Sequence) and len(resolved) == 2 and resolved[0] is not None:
        return float(resolved[0]), (float(resolved[1]) if resolved[1] is not None else None)
    for src in (_spec(record.meta), record.meta):
        if src.get("score_start") is not None:
            stop = src.get("score_stop")
            return float(src["score_start"]), (float(stop) if stop is not None else None)
    return None


def window_text(window: tuple[float, float | None] | None, end: float | None = None) -> str:
    """The caption's phrase for a scoring window ``(start, stop)`` in s (``stop`` None: to
    ``end``, or to the end); empty for no window."""
    if window is None:
        return ""
    start, stop = window
    if stop is None and end is None:
        return f"scored from {start:.3g} s to the end"
    return f"scored {start:.3g}–{stop if stop is not None else end:.3g} s"


def run_caption(
    record: RunRecord,
    *,
    window: tuple[float, float | None] | None = None,
    level: bool = True,
    controller: bool = True,
) -> str:
    """One-line caption of a run from its metadata: controller, plant, payload, Ts, window.

    Absent keys are left out.  ``window`` overrides :func:`scoring_window`.
    """
    meta = record.meta
    parts = []
    name = controller_name(meta)
    if controller and name:
        parts.append(f"controller {name}")
    lvl = record_level(record)
    if level and lvl:
        parts.append(LEVEL_LABELS[lvl])
    mass = payload_kg(meta)
    if mass is not None and lvl != "ts":
        parts.append(f"payload {mass:g} kg")
    ts = meta_Ts(meta)
    if ts is not None:
        parts.append(f"Ts = {ts:g} s")
    win = window if window is not None else scoring_window(record)
    end = float(record.t[-1] + (ts or 0.0)) if len(record.t) else None
    if win is not None:
        parts.append(window_text(win, end))
    if meta.get("failed"):
        parts.append(f"ABORTED at t = {end:.3g} s" if end is not None else "ABORTED")
    return " · ".join(parts)


# ------------------------------------------------------------------------------ joint series
class JointSeries:
    """One joint of one run: time (s), reference and measured angle (deg), PWM (counts)."""

    def __init__(self, t: NDArray, ref: NDArray, meas: NDArray, pwm: NDArray | None) -> None:
        self.t, self.ref, self.meas, self.pwm = t, ref, meas, pwm

    @property
    def err(self) -> NDArray:
        """Tracking error ``ref - meas`` (deg)."""
        return self.ref - self.meas


def joint_series(record: RunRecord, j: int) -> JointSeries:
    """Joint ``j`` of a single run's record as a :class:`JointSeries` (angles in deg).

    Raises
    ------
    ValueError
        Without ``q_ref`` / ``q_meas`` channels, or for a batched (3-D) record."""
    if "q_meas" not in record or "q_ref" not in record:
        raise ValueError(
            f"record needs channels 'q_ref' and 'q_meas' to plot tracking; it has "
            f"{sorted(record.channels)}"
        )
    q_ref, q_meas = np.asarray(record["q_ref"]), np.asarray(record["q_meas"])
    if q_meas.ndim != 2:
        raise ValueError(
            f"q_meas has shape {q_meas.shape}; plot one twin at a time (split a batched record "
            "with twin.batch.split_record)"
        )
    pwm = np.asarray(record["pwm"])[:, j] if "pwm" in record else None
    return JointSeries(record.t, rad_to_deg(q_ref[:, j]), rad_to_deg(q_meas[:, j]), pwm)


def _single_joint_name(record: RunRecord, fallback: str) -> str:
    spec_joint = _spec(record.meta).get("joint")
    if spec_joint is not None:
        return str(spec_joint)
    if record.meta.get("joint") is not None:
        return str(record.meta["joint"])
    if len(record.joint_names) == 1 and record.joint_names[0] in JOINT_LABELS:
        return record.joint_names[0]
    return fallback


def level_joints(value: Any, joint_names: Sequence[str]) -> dict[str, tuple[RunRecord, int]]:
    """Normalise one level's value to ``{joint name: (record, column)}``.

    A level is a two-joint record (coupled twin), or one single-joint record per joint (the
    decoupled levels): a mapping joint -> record, or a sequence in ``joint_names`` order.
    """
    if isinstance(value, RunRecord):
        if len(value.joint_names) == 1 and len(joint_names) > 1:
            name = _single_joint_name(value, joint_names[0])
            return {name: (value, 0)}
        return {n: (value, j) for j, n in enumerate(value.joint_names)}
    if isinstance(value, Mapping):
        return {str(n): (rec, 0) for n, rec in value.items()}
    if isinstance(value, Iterable):
        recs = list(value)
        positional = [joint_names[k] if k < len(joint_names) else f"j{k}" for k in range(len(recs))]
        names = [_single_joint_name(r, p) for r, p in zip(recs, positional, strict=True)]
        if len(set(names)) < len(names):  # records that all call their joint "q1": by position
            names = positional
        return {n: (r, 0) for n, r in zip(names, recs, strict=True)}
    raise TypeError(f"a plant level must be a RunRecord, a list or a dict of them, got {value!r}")


def join_joint_records(records: Mapping[str, RunRecord]) -> RunRecord:
    """Join single-joint records (one per joint, same time base) into one multi-joint record.

    Parameters
    ----------
    records : mapping of joint name to RunRecord
        Each a single-joint run (a decoupled plant level), keyed by the joint it tracked.

    Returns
    -------
    RunRecord
        Per-joint channels stacked in the mapping's order; ``meta`` of the first record with
        ``joint_names`` replaced.
    """
    names = list(records)
    recs = [records[n] for n in names]
    if not recs:
        raise ValueError("no records to join")
    t = recs[0].t
    for n, r in zip(names, recs, strict=True):
        if len(r.joint_names) not in (0, 1):
            raise ValueError(f"record for joint {n!r} has joints {r.joint_names}; need one")
        if r.t.shape != t.shape or not np.allclose(r.t, t):
            raise ValueError(f"record for joint {n!r} is on another time base than {names[0]!r}")
    common = set.intersection(*(set(r.channels) for r in recs))
    channels = {}
    for ch in sorted(common):
        arrs = [np.asarray(r[ch]) for r in recs]
        if all(a.ndim == 2 and a.shape[1] == 1 for a in arrs):
            channels[ch] = np.concatenate(arrs, axis=1)
    meta = dict(recs[0].meta)
    meta["joint_names"] = names
    return RunRecord(t=t.copy(), channels=channels, meta=meta)


def levels_in_order(records_by_level: Mapping[str, Any]) -> list[str]:
    """The plant levels of ``records_by_level`` in the order of :data:`LEVELS`.

    Raises
    ------
    ValueError
        For an unknown level or none."""
    unknown = [k for k in records_by_level if k not in LEVELS]
    if unknown:
        raise ValueError(f"unknown plant level(s) {unknown}; valid levels: {list(LEVELS)}")
    if not records_by_level:
        raise ValueError(f"no plant levels given; valid levels: {list(LEVELS)}")
    return [lvl for lvl in LEVELS if lvl in records_by_level]


def first_record(value: Any) -> RunRecord:
    """The first :class:`twin.record.RunRecord` of a record, a mapping of records or a sequence."""
    if isinstance(value, RunRecord):
        return value
    if isinstance(value, Mapping):
        return next(iter(value.values()))
    return next(iter(value))
