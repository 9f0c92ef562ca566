"""The ONE controller registry and the ONE plant registry of the experiments.

Every command (``ellipse``, ``compare``, ``sweep``, the tuning campaigns, the viewer) names its
controller and its plant through these two tables, so one name means one thing everywhere.

Controllers
-----------
A :class:`ControllerEntry` holds a factory called as
``f(*, Ts, joint_names, reference, twin_config, **params)`` (``Ts`` in s, ``joint_names`` the
plant's joints, ``reference`` the reference the plant tracks, ``twin_config`` the
:class:`twin.config.TwinConfig` the controller is TOLD — its calibration, the truth unless the
spec says otherwise — or None for the TS model; for a ``per_twin`` entry also a sequence, one
told config per twin of a batch) returning a fresh controller, the plants
it supports, whether its ``compute()`` broadcasts over a leading twin axis (``batchable``: one
controller object can drive a :class:`twin.batch.BatchedPlant`) and the RMSE bound (deg) the
parametrised registry test holds it to on each supported plant (a short run, see
:data:`RMSE_TEST_DURATION_S`).

The controllers (:data:`CONTROLLERS`, one name one controller everywhere):

* ``pid`` — the strong baseline :func:`controllers.pid.tuned_pid`: anti-windup, velocity
  feed-forward, Coulomb and dead-zone compensation, gains tuned on the coupled twin
  (``controllers/data/tuned_pid.json``);
* ``pdc`` — the tracking fuzzy PDC :func:`controllers.tracking_pdc.tuned_pdc` (the default of
  every command), one pole set per joint, tuned on the coupled twin
  (``controllers/data/tuned_pdc.json``);
* ``pdc-rules`` — the same tracking PDC with per-rule poles (the article's design: each rule its
  own Ackermann gains), :func:`controllers.tracking_pdc.tuned_pdc_rules`, tuned with the same
  GWO budget (``controllers/data/tuned_pdc_rules.json``);
* ``pdc-article`` — the article's law under its shipped reading (the first pass's best,
  ``docs/readings.md``; ``reading=NAME`` for another),
  :func:`controllers.tracking_pdc.article_pdc`.

All broadcast over twins (``batchable``).  ``pid``, ``pdc`` and ``pdc-rules`` ship gains tuned at
Ts = 0.025 s and refuse another period with a :class:`RegistryError` that names the command
regenerating the tuning (``rehabtwin tune coupled``).

Plants
------
A :class:`PlantEntry` holds a factory ``f(*, twin_config, joint)``: ``"ts"`` the article's TS fuzzy
model of one actuator (what the article simulated; it takes no twin parameters), ``"bench"`` the
single-actuator bench twin, ``"coupled"`` the closed-chain twin (both motors, the parallelogram,
the payload).  The single-joint plants (``ts``, ``bench``) track ONE joint of the two-joint
reference, named by ``joint`` (``"q1"`` or ``"q12"``); the plant carries that name, so the loop
refuses a reference column of the other joint.
"""

from __future__ import annotations

import hashlib
import importlib
import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from importlib import resources
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from controllers.article import ARTICLE_POLES, ArticlePolesError
from controllers.article import article_gains as gains
from experiments.run_configs import (
    ArticlePDCParams,
    PDCLMIParams,
    PDCParams,
    PDCRulesParams,
    PIDParams,
)
from identification.ts_plant import TSPlant
from models import bench_scene
from twin.batch import BatchedPlant
from twin.config import ConfigError, TwinConfig
from twin.protocols import Controller, Plant

__all__ = [
    "ARTICLE_POLES",
    "CONTROLLERS",
    "JOINTS",
    "PLANTS",
    "RMSE_TEST_DURATION_S",
    "ControllerEntry",
    "NamedJoint",
    "PlantEntry",
    "RegistryError",
    "article_gains",
    "controller_entry",
    "make_controller",
    "make_plant",
    "plant_entry",
    "plant_scene",
]

#: Joints of the two-joint reference (ellipse through IK): crank angle q1 and coupler angle q12.
JOINTS: tuple[str, str] = ("q1", "q12")

#: Duration (s) of the registry test's runs, scored over their second half.
RMSE_TEST_DURATION_S: float = 3.0


class RegistryError(ConfigError):
    """An unknown controller or plant name, or a controller on a plant it does not support."""


def article_gains(joint_names: tuple[str, ...]) -> NDArray[np.float64]:
    """Ackermann gains of the article's per-joint gain blocks, shape (n_joints, 8, 2)
    (:func:`controllers.article.article_gains` on the article's TS model).

    Raises
    ------
    RegistryError
        For a joint without article poles (valid: ``q1``, ``q12``).
    """

    try:
        return gains(joint_names)
    except ArticlePolesError as exc:
        raise RegistryError(str(exc)) from None


# ---------------------------------------------------------------------------------- controllers
@dataclass(frozen=True, kw_only=True)
class ControllerEntry:
    """One named controller.

    Attributes
    ----------
    name : str
    factory : callable
        ``f(*, Ts, joint_names, reference, twin_config, **params) -> Controller``.
    plants : frozenset of str
        Plant names it supports.
    batchable : bool
        True when ``compute()`` broadcasts over a leading twin axis (measurement and reference
        of shape (nsim, n_joints)), so one instance drives a batched plant.
    rmse_bound_deg : mapping of str to float
        Per supported plant: the largest joint RMSE (deg) the registry test accepts over the
        second half of a :data:`RMSE_TEST_DURATION_S` run along the article's ellipse at the
        default Ts (0.025 s), both joints of a single-joint plant (measured values with a margin,
        written beside each entry; see ``tests/test_registry.py``).
    params : tuple of str
        Keyword parameters the factory accepts (anything else is refused).
    doc : str
        One line for ``--help``.
    per_twin : bool
        True when the factory also takes ``twin_config`` as a SEQUENCE (one told config per
        twin of a batch) and holds per-twin parameters (arrays over the twin axis), so twins
        told different configs share one controller; otherwise
        :attr:`experiments.spec.RunSpec.batch_key` keeps twins told different configs apart.
    config : type, optional
        The typed parameter section (:mod:`experiments.run_configs`) that validates ``params``
        values in a run spec.
    data_files : tuple of str
        The shipped parameter files the factory reads (names under ``controllers/data/``, e.g.
        the tuned gains): their bytes enter :attr:`experiments.spec.RunSpec.hash`, so a re-tune
        (``rehabtwin tune coupled --ship``) makes every stored result of that controller stale
        instead of resuming it.
    """

    name: str
    factory: Callable[..., Controller]
    plants: frozenset[str]
    batchable: bool
    rmse_bound_deg: Mapping[str, float]
    params: tuple[str, ...] = ()
    doc: str = ""
    per_twin: bool = False
    config: type | None = None
    data_files: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.per_twin and not self.batchable:
            raise RegistryError(f"controller {self.name!r}: per_twin needs batchable")
        if set(self.rmse_bound_deg) != set(self.plants):
            raise RegistryError(f"controller {self.name!r}: one RMSE bound per supported plant")


def _tuned_factory(module: str, attr: str) -> Callable[..., Controller]:
    """A registry factory that imports ``module.attr`` only when called (the CLI stays light)."""

    def factory(
        *,
        Ts: float,
        joint_names: tuple[str, ...],
        reference: Any = None,
        twin_config: TwinConfig | None = None,
        **params: Any,
    ) -> Controller:

        f = getattr(importlib.import_module(module), attr)
        return f(
            Ts=Ts,
            reference=reference,
            joint_names=tuple(joint_names),
            twin_config=twin_config,
            **params,
        )

    factory.__name__ = factory.__qualname__ = f"{module}.{attr}"
    return factory


_ALL_PLANTS = frozenset({"ts", "bench", "coupled"})

#: Keyword parameters of :class:`controllers.pid.PID` a spec may override on ``pid`` (the typed
#: section :class:`experiments.run_configs.PIDParams`).
_PID_PARAMS: tuple[str, ...] = PIDParams.names()
#: Keyword parameters of :class:`controllers.tracking_pdc.TrackingPDC` a spec may override
#: (:class:`experiments.run_configs.PDCParams`).
_PDC_PARAMS: tuple[str, ...] = PDCParams.names()

#: Controllers by name, one name one controller everywhere (``ellipse``, ``compare``, ``sweep``,
#: the viewer, the tuning reports):
#:
#: * ``pid``: the strong baseline, :func:`controllers.pid.tuned_pid` — :class:`controllers.pid.PID`
#:   (back-calculation anti-windup, velocity feed-forward, Coulomb and dead-zone compensation)
#:   with the gains tuned on the coupled-twin scenario set, shipped in
#:   ``controllers/data/tuned_pid.json``;
#: * ``pdc``: the tracking fuzzy PDC, :func:`controllers.tracking_pdc.tuned_pdc` (TS-map inverse
#:   feed-forward, integral PDC feedback, compensations) with the parameters tuned on the coupled
#:   twin, shipped in ``controllers/data/tuned_pdc.json``;
#: * ``pdc-article``: the article's law (Eq. 29 on the tracking error, the printed per-joint gain
#:   blocks of :data:`ARTICLE_POLES`, no feed-forward) under a named reading of its conventions
#:   (parameter ``reading``, default :data:`controllers.article_readings.BEST_READING`),
#:   :func:`controllers.tracking_pdc.article_pdc`.
#:
#: ``pid`` and ``pdc`` ship gains tuned at Ts = 0.025 s and refuse any other period (the message
#: names the command that regenerates them).  The twin's simple ``JointPID`` and the TS-model
#: ``PDCController`` stay in :mod:`controllers` (tuning, tests) under no registry name.
#: The RMSE bounds are the registry test's protocol (3 s run at the assumed Ts on the default twin,
#: second half, the larger joint RMSE); the measured value is written beside each bound.
CONTROLLERS: dict[str, ControllerEntry] = {
    e.name: e
    for e in (
        ControllerEntry(
            name="pid",
            factory=_tuned_factory("controllers.pid", "tuned_pid"),
            plants=_ALL_PLANTS,
            batchable=True,
            per_twin=True,  # kc and deadzone scaled per told twin (controllers.compensation)
            # measured ts/bench/coupled 0.296/0.137/0.097 (per-joint gains of the fair campaign at
            # Ts = 0.025 s, sensing defaults)
            rmse_bound_deg={"ts": 0.4, "bench": 0.2, "coupled": 0.15},
            params=_PID_PARAMS,
            config=PIDParams,
            data_files=("tuned_pid.json",),
            doc="strong PID: anti-windup, velocity ff, Coulomb + dead-zone comp. (tuned_pid.json)",
        ),
        ControllerEntry(
            name="pdc",
            factory=_tuned_factory("controllers.tracking_pdc", "tuned_pdc"),
            plants=_ALL_PLANTS,
            batchable=True,
            per_twin=True,  # deadzone and coulomb scaled per told twin
            # measured ts/bench/coupled 0.160/0.089/0.099 at Ts = 0.025 s (inverse law tuned on the
            # coupled twins; on the TS model the compensations act at the reference twin's scale)
            rmse_bound_deg={"ts": 0.25, "bench": 0.15, "coupled": 0.15},
            params=_PDC_PARAMS,
            config=PDCParams,
            data_files=("tuned_pdc.json",),
            doc="tracking fuzzy PDC: TS-inverse ff, integral PDC, comp. (tuned_pdc.json)",
        ),
        ControllerEntry(
            name="pdc-rules",
            factory=_tuned_factory("controllers.tracking_pdc", "tuned_pdc_rules"),
            plants=_ALL_PLANTS,
            batchable=True,
            per_twin=True,  # deadzone and coulomb scaled per told twin
            # measured ts/bench/coupled 0.262/0.124/0.099 at Ts = 0.025 s (per-rule poles from
            # scratch at the campaign's budget, README "Tuned fairly")
            rmse_bound_deg={"ts": 0.5, "bench": 0.35, "coupled": 0.35},
            params=PDCRulesParams.names(),
            config=PDCRulesParams,
            data_files=("tuned_pdc_rules.json",),
            doc="tracking fuzzy PDC, per-rule poles (the article's design; tuned_pdc_rules.json)",
        ),
        ControllerEntry(
            name="pdc-lmi",
            factory=_tuned_factory("controllers.lmi_pdc", "tuned_pdc_lmi"),
            plants=_ALL_PLANTS,
            batchable=True,
            per_twin=True,  # deadzone and coulomb scaled per told twin
            # per-rule gains from LMIs (common P, decay rate, input bound) on the robot's own TS
            # models (rehabtwin identify ts-model), GWO over the LMI knobs (tune coupled);
            # measured bench/coupled 0.981/1.910 at Ts = 0.025 s, ts within 1.3 (the robot's
            # models invert poorly: README "A fuzzy controller designed on this robot")
            rmse_bound_deg={"ts": 1.3, "bench": 1.5, "coupled": 2.5},
            params=PDCLMIParams.names(),
            config=PDCLMIParams,
            data_files=("tuned_pdc_lmi.json", "robot_ts_q1.json", "robot_ts_q12.json"),
            doc="tracking fuzzy PDC, per-rule LMI gains on the robot's TS models "
            "(tuned_pdc_lmi.json)",
        ),
        ControllerEntry(
            name="pdc-article",
            factory=_tuned_factory("controllers.tracking_pdc", "article_pdc"),
            plants=_ALL_PLANTS,
            batchable=True,
            per_twin=True,  # reads no twin parameter: the same controller for every twin
            # the best reading (controllers.article_readings.BEST_READING): the article's law
            # tracks the TS model (the plain reading drifts off on q12); on the nominal twins it
            # lags by several degrees (the model is not the nominal actuator)
            rmse_bound_deg={"ts": 8.0, "bench": 25.0, "coupled": 25.0},  # measured 1.5/9.5/9.5
            params=ArticlePDCParams.names(),
            config=ArticlePDCParams,
            doc="the article's fuzzy PDC (printed gains) under its shipped reading, the first "
            "pass's best (reading=NAME; docs/readings.md)",
        ),
    )
}


#: Digest cache of the shipped data files: path -> ((mtime_ns, size), sha256 hex).
_DATA_DIGESTS: dict[str, tuple[tuple[int, int], str]] = {}


def controller_data_digest(name: str) -> str:
    """SHA-256 (hex) of the shipped parameter files of controller ``name``, in order.

    Empty string for a controller that reads none.  Re-read whenever a file's modification time
    or size changes (a ``--ship`` inside the same process is seen).

    Parameters
    ----------
    name : str
        A registry name.

    Returns
    -------
    str
        The digest, or ``""``.
    """

    files = controller_entry(name).data_files
    if not files:
        return ""
    h = hashlib.sha256()
    root = resources.files("controllers") / "data"
    for f in files:
        path = str(root / f)
        st = os.stat(path)
        key = (st.st_mtime_ns, st.st_size)
        cached = _DATA_DIGESTS.get(path)
        if cached is None or cached[0] != key:
            with open(path, "rb") as fh:
                cached = (key, hashlib.sha256(fh.read()).hexdigest())
            _DATA_DIGESTS[path] = cached
        h.update(f.encode() + b"\0" + cached[1].encode() + b"\0")
    return h.hexdigest()


def controller_entry(name: str) -> ControllerEntry:
    """The registry entry of controller ``name``; unknown names list the valid ones."""
    try:
        return CONTROLLERS[name]
    except (KeyError, TypeError):
        raise RegistryError(
            f"unknown controller {name!r}; valid controllers: {sorted(CONTROLLERS)}"
        ) from None


def make_controller(
    name: str,
    *,
    Ts: float,
    joint_names: tuple[str, ...],
    reference: Any = None,
    twin_config: TwinConfig | list[TwinConfig] | None = None,
    plant: str | None = None,
    **params: Any,
) -> Controller:
    """Build controller ``name`` for ``joint_names`` (checks plant support and parameter names).

    ``twin_config`` is the twin the controller is told (None: the reference twin, e.g. on the
    TS model); a list (one per twin of a batch) only for a ``per_twin`` entry.  Called by
    :func:`experiments.assemble.assemble` only.

    Raises
    ------
    RegistryError
        Unknown name or parameter, an unsupported plant, or a value the controller refuses —
        e.g. ``pid`` / ``pdc`` at a Ts other than the shipped tuning's 0.025 s (the message names
        the command that regenerates the tuning at that period).
    """
    entry = controller_entry(name)
    if plant is not None and plant not in entry.plants:
        raise RegistryError(
            f"controller {name!r} does not support plant {plant!r}; it supports "
            f"{sorted(entry.plants)}"
        )
    unknown = sorted(set(params) - set(entry.params))
    if unknown:
        raise RegistryError(
            f"controller {name!r} takes no parameter(s) {unknown}; valid: {list(entry.params)}"
        )
    if isinstance(twin_config, list | tuple) and not entry.per_twin:
        raise RegistryError(f"controller {name!r} takes one twin config, not one per twin")
    try:
        return entry.factory(
            Ts=Ts,
            joint_names=tuple(joint_names),
            reference=reference,
            twin_config=twin_config,
            **params,
        )
    except RegistryError:
        raise
    except ValueError as exc:  # e.g. shipped gains tuned at another Ts, a bad parameter value
        raise RegistryError(f"controller {name!r}: {exc}") from exc


# ---------------------------------------------------------------------------------- plants
class NamedJoint:
    """A single-joint plant relabelled as joint ``name`` of the robot (everything else forwarded).

    The bench scene's only joint is called ``q1`` in its MJCF; tracking the coupler's reference
    on it makes it the ``q12`` drive, and the record must say so.
    """

    def __init__(self, plant: Any, name: str) -> None:
        if len(plant.joint_names) != 1:
            raise RegistryError(f"NamedJoint wraps a single-joint plant, got {plant.joint_names}")
        self._plant = plant
        self.joint_names: tuple[str, ...] = (name,)

    def __getattr__(self, attr: str) -> Any:
        return getattr(self._plant, attr)

    @property
    def inner(self) -> Any:
        """The wrapped plant."""
        return self._plant

    @property
    def timestep(self) -> float:
        """Physics step (s)."""
        return float(self._plant.timestep)

    def reset(self, q0: ArrayLike | None = None) -> None:
        """Reset the wrapped plant."""
        self._plant.reset(q0)

    def measure(self) -> NDArray[np.float64]:
        """Measured angle (rad)."""
        return self._plant.measure()

    def apply(self, pwm: ArrayLike) -> None:
        """Latch the PWM command (counts)."""
        self._plant.apply(pwm)

    def advance(self, nstep: int) -> None:
        """Advance ``nstep`` internal steps."""
        self._plant.advance(nstep)

    def readouts(self) -> dict[str, NDArray[np.float64]]:
        """The wrapped plant's channels."""
        return self._plant.readouts()


@dataclass(frozen=True, kw_only=True)
class PlantEntry:
    """One named plant.

    Attributes
    ----------
    name : str
    factory : callable
        ``f(*, twin_config, joint, Ts) -> Plant`` (``Ts``: the control period, s, for a plant
        that steps once per tick).
    scene : str or None
        MuJoCo scene family (``twin.batch.BatchedPlant`` can batch it; the bench has one scene
        per joint, :func:`plant_scene`) or None (not MuJoCo).
    single_joint : bool
        True when the plant is one actuator tracking one joint of the reference.
    uses_twin_config : bool
        False for the TS model: it has no twin parameters, a spec that sets any is refused.
    doc : str
    """

    name: str
    factory: Callable[..., Plant]
    scene: str | None
    single_joint: bool
    uses_twin_config: bool
    doc: str = ""
    joints: tuple[str, ...] = field(default=JOINTS)


def _ts(
    *, twin_config: TwinConfig | None = None, joint: str | None = None, Ts: float | None = None
) -> Plant:

    return TSPlant(joint_name=require_joint(joint), Ts=Ts)


def _bench(
    *, twin_config: TwinConfig | None = None, joint: str | None = None, Ts: float | None = None
) -> Plant:

    scene = twin_scene("bench", joint)
    return NamedJoint(BatchedPlant.from_scene(scene, twin_config), require_joint(joint))


def _coupled(
    *, twin_config: TwinConfig | None = None, joint: str | None = None, Ts: float | None = None
) -> Plant:

    if joint is not None:
        raise RegistryError(f"the coupled twin drives both joints {JOINTS}; joint must be None")
    return BatchedPlant.from_scene("coupled", twin_config)


def require_joint(joint: str | None) -> str:
    """``joint`` when it names a joint of the reference (a single-joint plant needs one).

    Raises
    ------
    RegistryError
        For None or another name (the valid ones are listed).
    """
    if joint not in JOINTS:
        raise RegistryError(
            f"a single-joint plant tracks one joint of the reference: joint must be one of "
            f"{list(JOINTS)}, got {joint!r}"
        )
    return joint


#: Plants by name (see the module docstring).
PLANTS: dict[str, PlantEntry] = {
    e.name: e
    for e in (
        PlantEntry(
            name="ts",
            factory=_ts,
            scene=None,
            single_joint=True,
            uses_twin_config=False,
            doc="the article's TS fuzzy model of one actuator (deg/PWM), one joint",
        ),
        PlantEntry(
            name="bench",
            factory=_bench,
            scene="bench",
            single_joint=True,
            uses_twin_config=True,
            doc="single-actuator bench twin (motor, gearbox, crank), one joint",
        ),
        PlantEntry(
            name="coupled",
            factory=_coupled,
            scene="coupled",
            single_joint=False,
            uses_twin_config=True,
            doc="closed-chain twin: both motors, the parallelogram, the payload",
        ),
    )
}


def plant_entry(name: str) -> PlantEntry:
    """The registry entry of plant ``name``; unknown names list the valid ones."""
    try:
        return PLANTS[name]
    except (KeyError, TypeError):
        raise RegistryError(f"unknown plant {name!r}; valid plants: {sorted(PLANTS)}") from None


def plant_scene(name: str, joint: str | None = None) -> str | None:
    """The MuJoCo scene of plant ``name`` tracking ``joint``: the bench of each joint carries
    that joint's effective inertia (``models.bench_scene``); None for the TS model."""
    entry = plant_entry(name)
    if entry.scene == "bench":
        return bench_scene(require_joint(joint))
    return entry.scene


def twin_scene(name: str, joint: str | None = None) -> str:
    """:func:`plant_scene` of a plant that has a scene (a MuJoCo twin).

    Raises
    ------
    RegistryError
        For the TS model (no scene).
    """
    scene = plant_scene(name, joint)
    if scene is None:
        raise RegistryError(f"plant {name!r} is no MuJoCo twin (no scene); valid: bench, coupled")
    return scene


def make_plant(
    name: str,
    *,
    twin_config: TwinConfig | None = None,
    joint: str | None = None,
    Ts: float | None = None,
) -> Plant:
    """Build plant ``name`` (``joint`` names the tracked joint of a single-joint plant; ``Ts``
    the control period, s)."""
    return plant_entry(name).factory(twin_config=twin_config, joint=joint, Ts=Ts)
