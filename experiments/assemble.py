"""The one assembly: run specs -> a :class:`twin.loop.ClosedLoop` (one plant, or one batch).

Every site that runs a closed loop from names (``running.run_spec``, every backend of
:mod:`experiments.execute`, the tuning campaigns, the decoupled ghost of ``render``, the
viewer's live mode) goes through :func:`assemble`; it is the only caller of the plant and
controller factories of :mod:`experiments.registry` and of :class:`twin.batch.BatchedPlant`.

What each part is built from
----------------------------
plant
    The TRUTH: ``spec.twin``: one :class:`twin.batch.BatchedPlant` holding every spec's twin of
    a batch group, a single run's twin as a batch of one (the loop gives its record without the
    twin axis, :attr:`twin.loop.ClosedLoop.single`); the TS model for the ``ts`` plant.
controller
    The registry's factory, told the twin the spec says it knows (:meth:`RunSpec.told_config`:
    ``controller_twin``, else the truth) — per twin in a batch: a controller whose entry has
    ``per_twin`` gets one told config per twin and holds per-twin parameters (arrays over the
    twin axis); :attr:`RunSpec.batch_key` keeps specs apart whose controllers would differ
    otherwise.  A ``calibrate`` spec must have been told its start-up calibration before
    (:func:`experiments.self_calibration.calibrate_specs`: the runners do; the calibration runs
    a loop of its own through this assembly, so it lives above it).
reference
    :func:`build_reference` (one named column for a single-joint plant, :class:`JointOf`).
stages
    :func:`tick_stages`: the layers of the tick (sensing, command path, faults, supervisor), in
    one place, one clearly separated call per layer.

Sites that try controllers the registry does not name (a tuning campaign's candidate gains, a
baseline) hand :func:`assemble` a :data:`ControllerBuilder` instead: it is called with the built
plant, the reference and the told twin(s), so the candidate is told what a registry controller
would be told, and everything else (plant, reference, stages, limits) is the spec's.  A site
that scores many candidates on the same twins passes the plant it built once
(:func:`build_plant`); the loop resets it.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from controllers.admittance import AdmittanceController, Compliance, ForceSensing
from controllers.export.pil import PILController
from controllers.export.sil import SILController
from experiments.registry import (
    JOINTS,
    PLANTS,
    NamedJoint,
    controller_entry,
    make_controller,
    make_plant,
    plant_scene,
    require_joint,
    twin_scene,
)
from experiments.spec import RunSpec, SpecError, thaw
from identification.ts_plant import TSPlant
from twin.batch import BatchedPlant
from twin.config import TwinConfig
from twin.faults import patient_fault_stages
from twin.loop import ClosedLoop, steps_per_tick
from twin.patient import patient_stages
from twin.references import EllipseReference, SinusoidReference
from twin.sensing import sensing_stages
from twin.stages import TickStage
from twin.supervisor import fault_stages

__all__ = [
    "Assembly",
    "ControllerBuilder",
    "JointOf",
    "assemble",
    "build_controller",
    "build_plant",
    "build_reference",
    "compliance_layer",
    "mount_ts_model",
    "parts",
    "tick_stages",
    "two_joint_reference",
]

#: ``f(*, plant, reference, told) -> controller``: a controller the registry does not name, for
#: the built ``plant`` (its ``joint_names``) and ``reference``; ``told`` is the twin config the
#: controller is told (:meth:`RunSpec.told_config`), a list of one per twin for a batch, None on
#: the TS model.
ControllerBuilder = Callable[..., Any]


@dataclass(frozen=True)
class Assembly:
    """The parts :func:`assemble` built, before they are wrapped in a loop.

    Attributes
    ----------
    plant, controller, reference : object
    stages : list of TickStage
    specs : tuple of RunSpec
        The batch group (one spec for a single run), in the twin order of the plant.
    single : bool
        One spec handed in (a single run), not a group.
    """

    plant: Any
    controller: Any
    reference: Any
    stages: list[TickStage]
    specs: tuple[RunSpec, ...]
    single: bool


# ------------------------------------------------------------------------------ the reference
@dataclass(frozen=True)
class JointOf:
    """Column ``column`` (selected by NAME) of a multi-joint reference, as a one-joint reference.

    Attributes
    ----------
    reference : object
        A reference with ``joint_names`` and ``joint(t)`` (rad).
    column : str
        The joint whose angles this reference gives; it is also its only joint name, so the loop
        refuses it for a plant carrying another joint's name.
    """

    reference: Any
    column: str

    def __post_init__(self) -> None:
        if self.column not in tuple(self.reference.joint_names):
            raise SpecError(
                f"reference has joints {tuple(self.reference.joint_names)}, not {self.column!r}"
            )

    @property
    def joint_names(self) -> tuple[str, ...]:
        """The one joint."""
        return (self.column,)

    def joint(self, t: ArrayLike) -> NDArray[np.float64]:
        """Angles (rad) of the named joint, shape (n, 1)."""
        j = tuple(self.reference.joint_names).index(self.column)
        return np.asarray(self.reference.joint(t), dtype=float)[:, j : j + 1]


def two_joint_reference(reference: Mapping[str, Any]) -> Any:
    """The two-joint reference object ``(q1, q12)`` of a normalised reference dict
    (:attr:`RunSpec.reference`)."""

    params = {k: v for k, v in reference.items() if k != "kind"}
    try:
        if reference["kind"] == "ellipse":
            return EllipseReference(**params)
        return SinusoidReference(**params, joint_names=JOINTS)
    except ValueError as exc:
        raise SpecError(f"reference {dict(reference)}: {exc}") from exc


def build_reference(spec: RunSpec) -> Any:
    """The reference the plant of ``spec`` tracks (one named column, :class:`JointOf`, for a
    single-joint plant)."""
    ref = two_joint_reference(spec.reference)
    return JointOf(ref, spec.joint) if spec.joint is not None else ref


def _group(specs: RunSpec | Sequence[RunSpec]) -> tuple[RunSpec, ...]:
    """The batch group of ``specs`` (one spec: a group of one)."""
    if isinstance(specs, RunSpec):
        return (specs,)
    group = tuple(specs)
    if not group:
        raise SpecError("a batch needs at least one run spec")
    key = group[0].batch_key
    if key is None:
        raise SpecError(
            f"controller {group[0].controller!r} on plant {group[0].plant!r} cannot run as a "
            "batch of twins (not batchable); run its specs one at a time"
        )
    for s in group[1:]:
        if s.batch_key != key:
            raise SpecError(
                "the specs of a batch must share plant scene, model structure, Ts, duration, "
                "reference, controller and its parameters (RunSpec.batch_key)"
            )
    return group


def build_plant(specs: RunSpec | Sequence[RunSpec], *, nthread: int = 0) -> Any:
    """The plant of a batch group (every twin; one spec: a batch of one), the TS model of a
    ``ts`` spec.

    Raises
    ------
    RehabTwinError
        A config or timing error (Ts not a whole multiple of the plant's step).
    """

    group = _group(specs)
    first = group[0]
    if PLANTS[first.plant].scene is not None:
        configs = [s.shared_config() for s in group]  # read only: no copy
        plant: Any = BatchedPlant(twin_scene(first.plant, first.joint), configs, nthread=nthread)
        if PLANTS[first.plant].single_joint:
            plant = NamedJoint(plant, require_joint(first.joint))
    else:
        plant = make_plant(first.plant, twin_config=None, joint=first.joint, Ts=first.Ts)
    steps_per_tick(first.Ts, plant.timestep)
    return plant


def told_configs(specs: RunSpec | Sequence[RunSpec]) -> Any:
    """What the controller of one spec is told (a config, None on the TS model), or of a batch
    group (one per twin)."""
    if isinstance(specs, RunSpec):
        return specs.told_config()
    return [s.told_config() for s in _group(specs)]


def build_controller(
    specs: RunSpec | Sequence[RunSpec],
    *,
    plant: Any,
    reference: Any,
    builder: ControllerBuilder | None = None,
) -> Any:
    """The controller of one spec, or the one batchable controller of a batch group, told the
    twin(s) each spec says it knows (:meth:`RunSpec.told_config`), per twin in a batch; from the
    registry, or from ``builder`` (:data:`ControllerBuilder`)."""
    group = _group(specs)
    first = group[0]
    if builder is not None:
        return builder(plant=plant, reference=reference, told=told_configs(specs))
    for spec in group:
        _refuse_mirrored_belief(spec)
    if first.pil is not None:  # processor in the loop (docs/export.md): the firmware, emulated
        return PILController(
            first.pil, reference=reference, Ts=first.Ts, joint_names=tuple(plant.joint_names)
        )
    if first.sil is not None:  # software in the loop (docs/export.md): the compiled C export
        # the exported controller knows the calibration it was exported with (its README and
        # the record's meta["sil"]); one C state per twin of a batch
        return SILController(
            first.sil, reference=reference, Ts=first.Ts, joint_names=tuple(plant.joint_names)
        )
    told: Any = first.told_config()  # one spec: the one twin it is told
    if not isinstance(specs, RunSpec) and controller_entry(first.controller).per_twin:
        told = [s.told_config() for s in group]  # a group: one per twin
    joint_names = plant.joint_names
    return make_controller(
        first.controller,
        Ts=first.Ts,
        joint_names=tuple(joint_names),
        reference=reference,
        twin_config=told,
        plant=first.plant,
        **dict(first.controller_params),
    )


def _refuse_mirrored_belief(spec: RunSpec) -> None:
    """Refuse a controller told a mirrored motor or an inverted encoder.

    Every registered controller computes in the joint frame with +1 mountings and encoder signs
    (``pdc-article`` converts its reading's mirrored q12 at its own boundary); none converts a
    told ``driver.direction_*`` / ``encoder.direction_*`` of -1, so such a run would diverge
    while being reported as a run of that controller.  A TRUE twin with -1 and a controller told
    +1 (the default ``controller_twin`` of a different wiring) is the wiring-error study, and
    stays allowed.

    Raises
    ------
    SpecError
        Naming the keys and what is valid.
    """
    if not PLANTS[spec.plant].uses_twin_config:
        return
    told = spec.shared_told_config()  # read only: no copy
    if told is None:
        told = spec.shared_config()
    bad = [
        f"{sec}.direction_{j}"
        for sec in ("driver", "encoder")
        for j in JOINTS
        if getattr(getattr(told, sec), f"direction_{j}") != 1
    ]
    if bad:
        raise SpecError(
            f"controller {spec.controller!r} is told a twin with {bad} = -1, but the registered "
            "controllers compute in the joint frame with +1 mountings and encoder signs; valid: "
            "tell it +1 (controller_twin with the directions at +1: a wiring-error study) or "
            "keep the twin's directions at +1"
        )


def fault_and_supervisor_stages(specs: Sequence[RunSpec]) -> list[TickStage]:
    """The fault injector and supervisor stages of one run or of one batch group's twins.

    Called once, by :func:`tick_stages`; they go BEFORE the sensing stages, so the
    supervisor's stop goes through the computation delay and no later stage re-applies a
    command over it.  The supervisor's settings are the group's (they are part of
    :attr:`RunSpec.batch_key`); each twin has its own faults and seed.
    """

    first = specs[0]
    joints = (first.joint,) if first.joint is not None else JOINTS
    # the supervisor's calibration: the nominal motor and driver, the wiring (encoder signs,
    # motor mountings) of what the controller is told (firmware knows how it is wired)
    told = first.told_twin_config()
    nominal = TwinConfig()
    signs = {f"direction_{j}": getattr(told.encoder, f"direction_{j}") for j in JOINTS}
    mounts = {f"direction_{j}": getattr(told.driver, f"direction_{j}") for j in JOINTS}
    calibration = dataclasses.replace(
        nominal,
        encoder=dataclasses.replace(nominal.encoder, **signs),
        driver=dataclasses.replace(nominal.driver, **mounts),
    )
    return fault_stages(
        [[dict(e) for e in s.faults] for s in specs],
        None if first.supervisor is None else thaw(first.supervisor),
        configs=[s.shared_config() for s in specs],
        seeds=[s.seed for s in specs],
        joint_names=joints,
        calibration=calibration,
    )


def tick_stages(specs: Sequence[RunSpec]) -> list[TickStage]:
    """The layers of the tick for these specs (one spec, or one per twin of a batch), in order.

    Each layer is one clearly separated call below, built from the TRUE twins (the robot's
    sensors and driver, not what the controller is told); a layer no spec asks for adds
    nothing.  None for the TS model (no twin).
    """

    first = specs[0]
    if not PLANTS[first.plant].uses_twin_config:
        return []
    stages: list[TickStage] = []
    configs = [s.shared_config() for s in specs]  # read only: no copy
    seeds = [s.seed for s in specs]
    # --- faults and supervisor (docs/faults.md), before sensing (twin.faults, twin.supervisor)
    stages += fault_and_supervisor_stages(specs)
    # --- sensing and the command path (docs/sensing.md): encoder noise, integer duty, delay, jitter
    stages += sensing_stages(configs, seed=seeds)
    # --- the patient's muscle drive (docs/patient.md): when the twins carry the arm (coupled scene)
    if plant_scene(first.plant, first.joint) == "coupled":
        stages += patient_stages(configs, Ts=first.Ts)
        # --- a patient's spasm (docs/faults.md, twin.faults): after the muscle drive it overrides
        stages += patient_fault_stages([[dict(e) for e in s.faults] for s in specs])
    return stages


def compliance_layer(
    specs: Sequence[RunSpec], controller: Any, *, plant: Any
) -> tuple[Any, list[TickStage]]:
    """The compliant therapy mode of these specs (``spec.compliance``; docs/patient.md):
    ``(AdmittanceController around controller, [ForceSensing])``, or ``(controller, [])``.

    The force sensing reads what the robot measures (the grip's force sensor, or the motor
    currents through the motor model and friction the controller is TOLD,
    :meth:`RunSpec.told_config`).
    """
    first = specs[0]
    if first.compliance is None:
        return controller, []

    c = Compliance.from_mapping(dict(first.compliance))
    told = [s.told_twin_config() for s in specs]
    sensing = ForceSensing(told, source=c.source, Ts=first.Ts, filter_hz=c.filter_hz)
    wrapped = AdmittanceController(
        controller, sensing, c, Ts=first.Ts, joint_names=tuple(plant.joint_names)
    )
    return wrapped, [sensing]


def mount_ts_model(plant: Any, controller: Any) -> None:
    """Mount the TS model the way the controller's design assumes it (readings of the article).

    The TS model is the actuator in its own frame and is not odd-symmetric, so on the ``ts``
    plant a reading of the article's law that mirrors a joint's actuator
    (:attr:`controllers.article_readings.ReadingPDC.ts_mount`) needs the model mounted the same
    way (:class:`identification.ts_plant.TSPlant` ``direction``).  Controllers without a stated
    mounting (``pdc``, ``pid``) leave the model unmirrored.  The MuJoCo twins are not touched
    (their drive is symmetric in the joint frame; the controller converts at its boundary).
    """

    mount = getattr(controller, "ts_mount", None)
    if mount is not None and isinstance(plant, TSPlant):
        plant.mount(mount[plant.joint_names[0]])


def parts(
    specs: RunSpec | Sequence[RunSpec],
    *,
    nthread: int = 0,
    controller: ControllerBuilder | None = None,
    plant: Any = None,
    reference: Any = None,
) -> Assembly:
    """Build plant, reference, controller and stages of one spec or one batch group
    (``controller``, ``plant`` and ``reference`` as in :func:`assemble`)."""
    group = _group(specs)
    if plant is None:
        plant = build_plant(specs, nthread=nthread)
    if reference is None:
        reference = build_reference(group[0])
    controller = build_controller(specs, plant=plant, reference=reference, builder=controller)
    # --- a reading of the article's law that mirrors a joint mounts the TS model that way
    mount_ts_model(plant, controller)
    stages = tick_stages(group)
    # --- the compliant therapy mode (docs/patient.md): wraps the controller, adds its force sensing
    controller, sensing = compliance_layer(group, controller, plant=plant)
    stages += sensing
    # --- the supervisor judges the motion the controller commands (its setpoint message)
    if sensing and hasattr(controller, "commanded_reference"):
        for st in stages:
            if getattr(st, "name", "") == "supervisor":
                st.commanded = controller.commanded_reference  # type: ignore[attr-defined]
    return Assembly(plant, controller, reference, stages, group, isinstance(specs, RunSpec))


def assemble(
    specs: RunSpec | Sequence[RunSpec],
    *,
    nthread: int = 0,
    meta: dict[str, Any] | None = None,
    controller: ControllerBuilder | None = None,
    plant: Any = None,
    reference: Any = None,
) -> ClosedLoop:
    """The closed loop of one spec (a :class:`RunSpec`: one plant) or of a batch group (a
    sequence of specs with one :attr:`RunSpec.batch_key`: one batched plant, one controller).

    Parameters
    ----------
    specs : RunSpec or sequence of RunSpec
    nthread : int
        C threads of a batched plant (0: one per CPU).
    meta : dict, optional
        Record metadata; default the spec's (:meth:`RunSpec.record_meta`) for one spec.
    controller : ControllerBuilder, optional
        Builds a controller the registry does not name (module docstring); default the
        registry's ``spec.controller`` with ``spec.controller_params``.
    plant : object, optional
        The plant of these specs built earlier by :func:`build_plant` (reused: the loop resets
        it), or a plant of the spec's kind the registry cannot name (a TS model identified
        elsewhere); default built here.
    reference : object, optional
        A reference a spec cannot name (the sampled reference of an earlier record, for the
        decoupled ghost of ``render``), with the plant's joint names; default the spec's.

    Raises
    ------
    RehabTwinError
        A spec that cannot be built (config, timing, a controller refusing its Ts).
    """

    a = parts(specs, nthread=nthread, controller=controller, plant=plant, reference=reference)
    first = a.specs[0]
    if meta is None:
        meta = first.record_meta() if a.single else {}
    return ClosedLoop(
        a.plant,
        a.controller,
        a.reference,
        Ts=first.Ts,
        duration=first.duration,
        meta=meta,
        limits=first.safety_limits(),
        stages=a.stages,
        single=a.single and getattr(a.plant, "nsim", None) == 1,
    )
