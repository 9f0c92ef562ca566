"""The one simulation loop: physics at its step, controller every Ts, zero-order hold.

Per tick ``k`` (``t_k = k Ts``): measure, compute the command from the reference, latch it, read
the plant's channels, then advance the physics by ``Ts / timestep`` steps with the command held.
"""

from __future__ import annotations

import math
import platform
from typing import Any, Protocol

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from twin.errors import SimulationError, TimingError
from twin.protocols import Controller, Plant
from twin.record import RunRecord


class Reference(Protocol):
    """What the loop needs of a reference (see :mod:`twin.references`)."""

    joint_names: tuple[str, ...]

    def joint(self, t: ArrayLike) -> NDArray[np.float64]:
        """Joint angles (rad), shape (n, n_joints)."""
        ...


def steps_per_tick(Ts: float, timestep: float) -> int:
    """Number of physics steps per control period.

    Raises
    ------
    TimingError
        If ``Ts`` is not positive or not a whole multiple of ``timestep``.
    """
    if not (math.isfinite(Ts) and Ts > 0):
        raise TimingError(f"control period Ts must be a positive number of seconds, got {Ts!r}")
    ratio = Ts / timestep
    n = round(ratio)
    if n < 1 or abs(ratio - n) > 1e-9 * max(1.0, ratio):
        raise TimingError(
            f"control period Ts = {Ts!r} s is not a whole multiple of the physics timestep "
            f"{timestep!r} s (ratio {ratio:.6g}); valid periods are k * {timestep!r} s, "
            "k = 1, 2, ..."
        )
    return int(n)


def run_closed_loop(
    plant: Plant,
    controller: Controller,
    reference: Reference,
    *,
    duration: float,
    Ts: float,
    q0: ArrayLike | None = None,
    meta: dict[str, Any] | None = None,
) -> RunRecord:
    """Run ``controller`` on ``plant`` along ``reference`` and return the record.

    Parameters
    ----------
    plant : Plant
        Any plant (TS model, bench twin, coupled twin).
    controller : Controller
        Called once per tick with the measured and reference joint angles (rad).
    reference : Reference
        Sampled at ``t_k = k Ts``, ``k = 0 .. round(duration / Ts) - 1``.
    duration : float
        Run length (s).
    Ts : float
        Control period (s), a whole multiple of ``plant.timestep``.
    q0 : array_like, optional
        Initial joint angles (rad); default the reference at ``t = 0``.
    meta : dict, optional
        Extra metadata merged into the record's (config, seed, ...).

    Returns
    -------
    RunRecord

    Raises
    ------
    TimingError
        On a bad ``Ts`` or ``duration``.
    SimulationError
        On a MuJoCo warning, a non-finite state or a non-finite controller command;
        ``exc.record`` holds the ticks recorded so far.
    """
    nstep = steps_per_tick(Ts, plant.timestep)
    if not (math.isfinite(duration) and duration >= Ts):
        raise TimingError(
            f"duration must be at least one control period ({Ts} s), got {duration!r}"
        )
    if tuple(reference.joint_names) != tuple(plant.joint_names):
        raise ValueError(
            f"reference joints {tuple(reference.joint_names)} do not match the plant's "
            f"{tuple(plant.joint_names)}"
        )
    n = round(duration / Ts)
    t = np.arange(n) * Ts
    q_ref = np.asarray(reference.joint(t), dtype=float)
    nj = len(plant.joint_names)
    if q_ref.shape != (n, nj):
        raise ValueError(f"reference returned shape {q_ref.shape}, expected {(n, nj)}")
    handle_fn = getattr(reference, "handle", None)
    handle_ref = np.asarray(handle_fn(t), dtype=float) if callable(handle_fn) else None

    plant.reset(q_ref[0] if q0 is None else q0)
    controller.reset()

    buffers: dict[str, NDArray[Any]] = {}
    channels: dict[str, NDArray[Any]] = {"q_ref": q_ref}
    if handle_ref is not None:
        channels["handle_ref_xy"] = handle_ref
    q_meas: NDArray[np.float64] | None = None
    record_meta = {
        "Ts": Ts,
        "timestep": plant.timestep,
        "steps_per_tick": nstep,
        "duration": n * Ts,
        "joint_names": list(plant.joint_names),
        "plant": type(plant).__name__,
        "controller": type(controller).__name__,
        "reference": type(reference).__name__,
        "scene": getattr(plant, "scene", None),
        "model_hash": getattr(plant, "model_hash", None),
        "versions": {
            "mujoco": mujoco.__version__,
            "numpy": np.__version__,
            "python": platform.python_version(),
        },
    }
    config = getattr(plant, "config", None)
    if config is not None and hasattr(config, "to_dict"):
        record_meta["plant_config"] = config.to_dict()
    configs = getattr(plant, "configs", None)  # a batched plant: one config per twin
    if configs is not None:
        record_meta["plant_configs"] = [c.to_dict() for c in configs]
    record_meta.update(meta or {})

    k = 0
    done = 0  # ticks fully recorded
    try:
        for k in range(n):
            y = plant.measure()
            if q_meas is None:  # (n, n_joints), or (n, nsim, n_joints) for a batched plant
                q_meas = channels["q_meas"] = np.empty((n, *np.shape(y)))
            q_meas[k] = y
            u = controller.compute(float(t[k]), y, q_ref[k])
            if not np.all(np.isfinite(u)):
                raise SimulationError(
                    f"controller returned a non-finite command {u} at t = {t[k]} s"
                )
            plant.apply(u)
            values = plant.readouts()
            if k == 0:
                for name, v in values.items():
                    v = np.asarray(v)
                    buffers[name] = np.empty((n, *v.shape), dtype=v.dtype)
            for name, v in values.items():
                buffers[name][k] = v
            done = k + 1
            plant.advance(nstep)
    except SimulationError as exc:
        channels.update(buffers)
        if q_meas is None or not buffers:  # failed before the first tick was recorded
            channels.pop("q_meas", None)
            channels = {c: v for c, v in channels.items() if c in ("q_ref", "handle_ref_xy")}
        record = RunRecord(t=t, channels=channels, meta=record_meta).truncated(done)
        record.meta["failed"] = str(exc)
        exc.record = record
        raise
    channels.update(buffers)
    return RunRecord(t=t, channels=channels, meta=record_meta)
