"""A run is a value: :class:`RunSpec` says everything a closed-loop run needs.

A spec is frozen, round-trips through JSON (:meth:`RunSpec.to_dict` / :meth:`RunSpec.from_dict`)
and has a content hash (:attr:`RunSpec.hash`, 16 hex digits of SHA-256 of its canonical JSON), so
a results store can key rows by it and skip what it already computed.  This module holds the
value, its validation, hash, (de)serialisation and accessors, nothing else: it neither builds,
runs nor scores a run.  :func:`experiments.assemble.assemble` turns a spec into a
:class:`twin.loop.ClosedLoop` (the registries of :mod:`experiments.registry`),
:func:`experiments.scoring.drive` runs that loop and scores the record over ONE window (every
metric and every safety check) into a :class:`experiments.scoring.RunResult`, and
:func:`experiments.running.run_spec` does both.

Truth and belief
----------------
``twin`` is the robot as it is (the plant); ``controller_twin`` is what the controller is told
(its calibration; None: the truth).  Only the controller reads ``controller_twin``.

Reference
---------
``{"kind": "ellipse", "a", "b", "xc", "yc" (m), "omega" (rad/s)}`` (the article's Eq. 40, through
inverse kinematics to the joints) or ``{"kind": "sine", "amplitude" (rad), "frequency" (Hz),
"offset", "phase" (rad)}`` (article §4.3, the same angle on every joint).  Missing keys take the
article's values.

Joint of a single-joint plant
-----------------------------
The ``ts`` and ``bench`` plants are one actuator; ``joint`` (``"q1"`` or ``"q12"``) says which
joint of the two-joint reference it tracks.  The plant is built carrying that joint's name and the
reference column is selected BY NAME (:class:`experiments.assemble.JointOf`), so tracking q1's
reference on the q12 drive cannot happen by accident: the loop refuses mismatched names.

Scoring window
--------------
``score_start`` None: the second lap of the ellipse (``2 pi / |omega|`` s on) or the second period
of the sine, or the second half of a shorter run; ``score_stop`` None: the end of the run.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, ClassVar

import numpy as np

from controllers.admittance import Compliance
from controllers.export.pil import read_pil_manifest
from controllers.export.sil import read_manifest
from experiments.provenance import code_fingerprint, model_fingerprint
from experiments.registry import (
    JOINTS,
    PLANTS,
    RegistryError,
    controller_data_digest,
    controller_entry,
    plant_entry,
    plant_scene,
)
from experiments.run_configs import (
    REFERENCE_KINDS,
    SpecError,
    controller_config,
    reference_config,
    reference_dict,
)
from twin import constants as C
from twin.config import ConfigError, TwinConfig
from twin.errors import RehabTwinError
from twin.faults import parse_faults
from twin.loop import steps_per_tick
from twin.safety import SafetyLimits
from twin.supervisor import SupervisorConfig, schedule

__all__ = [
    "REFERENCE_DEFAULTS",
    "RunSpec",
    "SpecError",
    "canonical_json",
    "check_memory",
    "default_score_start",
    "thaw",
]

#: Default parameters of each reference kind (the article's values; SI units), from the typed
#: sections :mod:`experiments.run_configs`.
REFERENCE_DEFAULTS: dict[str, dict[str, float]] = {
    kind: {k: v for k, v in reference_dict(cls()).items() if k != "kind"}
    for kind, cls in REFERENCE_KINDS.items()
}


# ------------------------------------------------------------------------------ helpers
def _freeze(value: Any) -> Any:
    if isinstance(value, Mapping):
        return MappingProxyType({k: _freeze(v) for k, v in value.items()})
    if isinstance(value, list | tuple):
        return tuple(_freeze(v) for v in value)
    return value


#: Leaf types :func:`thaw` returns as they are without asking further (the usual ones).
_LEAVES = frozenset({float, int, str, bool, type(None)})


def thaw(value: Any) -> Any:
    """A frozen value (read-only mappings, tuples) as plain dicts and lists, recursively."""
    kind = type(value)
    if kind in _LEAVES:
        return value
    if kind is MappingProxyType or kind is dict or isinstance(value, Mapping):
        return {k: thaw(v) for k, v in value.items()}
    if kind is tuple or isinstance(value, tuple):
        return [thaw(v) for v in value]
    return value


def _number(where: str, value: Any, *, positive: bool = False, allow_none: bool = False) -> Any:
    if value is None and allow_none:
        return None
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise SpecError(f"{where} must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v) or (positive and v <= 0):
        raise SpecError(
            f"{where} must be a finite{' positive' if positive else ''} number, got {v}"
        )
    return v


def _like_defaults(data: Any, template: Any) -> Any:
    """Integers where the default is a float become floats (``0`` and ``0.0`` hash alike)."""
    if isinstance(data, dict) and isinstance(template, dict):
        return {k: _like_defaults(v, template.get(k)) for k, v in data.items()}
    if isinstance(template, float) and isinstance(data, int) and not isinstance(data, bool):
        return float(data)
    return data


def canonical_json(data: Any) -> str:
    """Sorted-key compact JSON (no NaN): the text a spec's hash is taken of."""
    return json.dumps(data, sort_keys=True, separators=(",", ":"), allow_nan=False)


def default_score_start(reference: Mapping[str, Any], duration: float) -> float:
    """Start (s) of the default scoring window: the second lap / period, or the second half."""
    if reference["kind"] == "ellipse":
        period = 2 * math.pi / abs(reference["omega"])
    else:
        period = 1.0 / abs(reference["frequency"])
    return min(period, duration / 2)


def _reference(data: Mapping[str, Any] | None) -> dict[str, Any]:
    """The normalised reference mapping (every key, floats) of the typed section
    (:func:`experiments.run_configs.reference_config`)."""
    return reference_dict(reference_config(data))


# ------------------------------------------------------------------------------ the spec
@dataclass(frozen=True, kw_only=True)
class RunSpec:
    """Everything one closed-loop run needs (frozen; JSON; content hash).

    Attributes
    ----------
    plant : {"ts", "bench", "coupled"}
        Plant registry name (:data:`experiments.registry.PLANTS`).
    twin : mapping
        Full :class:`twin.config.TwinConfig` as nested dicts (missing keys: defaults); must be
        the defaults for the ``ts`` plant, which has no twin parameters.
    reference : mapping
        Reference parameters (module docstring), default the article's ellipse.
    controller : str
        Controller registry name (:data:`experiments.registry.CONTROLLERS`).
    controller_params : mapping
        Keyword parameters of the controller factory (names checked against the entry).
    Ts : float
        Control period (s).
    duration : float
        Run length (s).
    score_start, score_stop : float or None
        Scoring window (s); None: the default window (module docstring).
    joint : {"q1", "q12"} or None
        The joint a single-joint plant tracks; None for the coupled twin.
    seed : int
        Seed of anything random in the run (Monte-Carlo draws record theirs here).
    limits : mapping or None
        Overrides of :class:`twin.safety.SafetyLimits` (None: the documented defaults).
    compliance : mapping or None
        The compliant therapy mode (:class:`controllers.admittance.Compliance`: ``stiffness``
        N/m, ``damping`` N·s/m, ``source`` ``"sensor"`` / ``"current"``, ``max_offset`` m)
        around the controller; None: the controller tracks the path stiffly.  Coupled twin
        only; the force sensor needs a patient (``twin.patient.profile``).
    controller_twin : mapping or None
        The twin configuration the controller is TOLD (its calibration: what its dead-zone and
        Coulomb compensations are scaled to), as nested dicts like ``twin``; None: the
        controller is told the truth, ``twin``.  It changes the controller and nothing else
        (the plant is always ``twin``).  Not allowed on the ``ts`` plant (no twin).  Left out of
        :meth:`to_dict` (and so of the hash) when None, so specs written before the field
        existed keep their hash.
    faults : tuple of mapping
        Timed fault events (:mod:`twin.faults`; normalised by :func:`twin.faults.parse_faults`),
        empty: none.  Left out of :meth:`to_dict` (and so of the hash) when empty.
    supervisor : mapping or None
        Settings of the safety supervisor (:class:`twin.supervisor.SupervisorConfig`; missing
        keys: defaults), None: no supervisor.  Left out of :meth:`to_dict` when None.
    sil : str or None
        Software in the loop: the directory of an exported C controller
        (``rehabtwin export --controller NAME --out DIR``); the run's controller is then the
        compiled C code (:class:`controllers.export.sil.SILController`), which must be the
        export of ``controller`` at this ``Ts``.  :attr:`hash` also covers the export's source
        SHA-256, so a re-export with other tables is another case in a results store.  None:
        the Python controller.
    pil : str or None
        Processor in the loop: the directory of an export built for a microcontroller
        (``rehabtwin export --target atmega2560|cortex-m4f``); the run's controller is its
        firmware in an emulator (:class:`controllers.export.pil.PILController`), which must be
        the export of ``controller`` at this ``Ts``; the metrics carry its per-tick cycles
        (``metrics["pil"]``).  The hash covers the firmware's SHA-256.  Not with ``sil``.
    """

    plant: str = "coupled"
    twin: Mapping[str, Any] = field(default_factory=dict)
    reference: Mapping[str, Any] = field(default_factory=lambda: {"kind": "ellipse"})
    controller: str = "pdc"
    controller_params: Mapping[str, Any] = field(default_factory=dict)
    Ts: float = C.ARTICLE_TS_ASSUMED_S
    duration: float = 4 * math.pi
    score_start: float | None = None
    score_stop: float | None = None
    joint: str | None = None  # "q1" / "q12" (validated)
    seed: int = 0
    limits: Mapping[str, Any] | None = None
    controller_twin: Mapping[str, Any] | None = None
    faults: Sequence[Mapping[str, Any]] = ()  # a list is frozen to a tuple
    supervisor: Mapping[str, Any] | None = None
    compliance: Mapping[str, Any] | None = None
    sil: str | None = None
    pil: str | None = None
    calibrate: bool = False  # controller_twin = the start-up calibration's estimate (i26)

    #: Optional fields left out of :meth:`to_dict` (and the hash) while at their default (None
    #: or empty): a spec written before the field existed reads back with the same hash.  A
    #: field added later (faults, supervisor, sil, ...) joins this tuple.
    OPTIONAL_FIELDS: ClassVar[tuple[str, ...]] = (
        "controller_twin",
        "compliance",
        "sil",
        "pil",
        "faults",
        "supervisor",
        "calibrate",
    )

    def __post_init__(self) -> None:
        """Validate every field (a section at a time) and store its normalised, frozen form.

        Raises
        ------
        RegistryError
            A controller that does not support the plant.
        SpecError
            Any field the run cannot mean, naming it and what is valid.
        """
        entry = plant_entry(self.plant)
        ctrl = controller_entry(self.controller)
        self._check_plant(entry, ctrl)
        template = TwinConfig().to_dict()
        twin, config = self._validated_twin(entry, template)
        self._check_controller_params(ctrl)
        Ts, duration, start, stop = self._validated_times()
        self._check_seed()
        check_memory(duration, Ts)
        if entry.uses_twin_config:
            _check_timing(config, Ts)
        limits = None if self.limits is None else _normalise_limits(thaw(self.limits))
        compliance = self._validated_compliance(config)
        told, told_config = self._validated_controller_twin(entry, template)
        sil, sil_sha = _check_sil(self.sil, self.controller, Ts)
        pil, pil_sha = _check_sil(self.pil, self.controller, Ts, pil=True)
        if sil is not None and pil is not None:
            raise SpecError("sil and pil both given: a run's controller is one of them")
        setter = object.__setattr__
        setter(self, "pil", pil)
        setter(self, "_pil_sha", pil_sha)
        setter(self, "sil", sil)
        setter(self, "_sil_sha", sil_sha)
        setter(self, "_config", config)  # the validated config, copied out by twin_config()
        setter(self, "calibrate", _check_calibrate(self, entry))
        setter(self, "_told", told_config)  # None: told the truth
        setter(self, "controller_twin", None if told is None else _freeze(told))
        setter(self, "twin", _freeze(twin))
        setter(self, "reference", _freeze(_reference(thaw(self.reference))))
        setter(self, "controller_params", _freeze(thaw(self.controller_params)))
        setter(self, "limits", None if limits is None else _freeze(limits))
        faults, supervisor = _faults_and_supervisor(self, config, duration, Ts)
        setter(self, "faults", faults)
        setter(self, "supervisor", supervisor)
        setter(self, "compliance", None if compliance is None else _freeze(compliance))
        setter(self, "Ts", Ts)
        setter(self, "duration", duration)
        setter(self, "score_start", start)
        setter(self, "score_stop", stop)
        setter(self, "seed", int(self.seed))
        self._check_window_ticks()

    def _check_plant(self, entry: Any, ctrl: Any) -> None:
        """The controller supports the plant; a single-joint plant names its joint, the
        coupled twin none."""
        if self.plant not in ctrl.plants:
            raise RegistryError(
                f"controller {self.controller!r} does not support plant {self.plant!r}; it "
                f"supports {sorted(ctrl.plants)}"
            )
        if entry.single_joint and self.joint not in JOINTS:
            raise SpecError(
                f"plant {self.plant!r} is one actuator: joint must name the reference joint it "
                f"tracks, one of {list(JOINTS)}, got {self.joint!r}"
            )
        if not entry.single_joint and self.joint is not None:
            raise SpecError(
                f"plant {self.plant!r} drives both joints {list(JOINTS)}; joint must be None, "
                f"got {self.joint!r}"
            )

    def _validated_twin(
        self, entry: Any, template: dict[str, Any]
    ) -> tuple[dict[str, Any], TwinConfig]:
        """The twin's parameters, validated: the full nested dict (the defaults' layout) and
        the :class:`twin.config.TwinConfig`.  The TS model takes none; a patient's arm needs
        the coupled robot."""
        if not isinstance(self.twin, Mapping):
            raise SpecError(f"twin must be a mapping of config sections, got {self.twin!r}")
        twin = _like_defaults(thaw(self.twin), template)
        config = TwinConfig.from_dict(twin)
        config.validate()
        twin = _like_defaults(config.to_dict(), template)
        if not entry.uses_twin_config and twin != template:
            changed = sorted(
                f"{s}.{k}" for s, sec in twin.items() for k, v in sec.items() if template[s][k] != v
            )
            raise SpecError(
                f"plant {self.plant!r} is the article's identified TS model; it takes no twin "
                f"parameters, got {changed}"
            )
        if config.patient.enabled and self.plant != "coupled":
            raise SpecError(
                f"a patient's arm (patient.profile {config.patient.profile!r}) holds the coupled "
                f"robot's handle; plant {self.plant!r} has none: use plant 'coupled', or "
                "patient.profile 'none'"
            )
        return twin, config

    def _check_controller_params(self, ctrl: Any) -> None:
        """The controller's parameters are a mapping of names it takes (values checked by its
        typed section when it has one)."""
        if not isinstance(self.controller_params, Mapping):
            raise SpecError("controller_params must be a mapping")
        unknown = sorted(set(self.controller_params) - set(ctrl.params))
        if unknown:
            raise SpecError(
                f"controller {self.controller!r} takes no parameter(s) {unknown}; valid: "
                f"{list(ctrl.params)}"
            )
        if ctrl.config is not None:  # the typed section: values checked, stored as given
            controller_config(self.controller, thaw(self.controller_params))

    def _validated_times(self) -> tuple[float, float, float | None, float | None]:
        """``(Ts, duration, score_start, score_stop)``, s: positive, at least one period, and
        a scoring window inside the run."""
        Ts = _number("Ts", self.Ts, positive=True)
        duration = _number("duration", self.duration, positive=True)
        if duration < Ts:
            raise SpecError(f"duration ({duration} s) must be at least one period Ts ({Ts} s)")
        start = _number("score_start", self.score_start, allow_none=True)
        stop = _number("score_stop", self.score_stop, allow_none=True)
        lo = 0.0 if start is None else start
        hi = duration if stop is None else stop
        if not (0.0 <= lo < hi <= duration + 1e-12):
            raise SpecError(
                f"scoring window [{start}, {stop}] s must satisfy 0 <= start < stop <= duration "
                f"({duration} s)"
            )
        return Ts, duration, start, stop

    def _check_seed(self) -> None:
        """The seed is a non-negative integer (numpy's SeedSequence)."""
        if isinstance(self.seed, bool) or not isinstance(self.seed, int | np.integer):
            raise SpecError(f"seed must be an integer, got {self.seed!r}")
        if self.seed < 0:
            raise SpecError(f"seed must be >= 0 (numpy's SeedSequence), got {self.seed}")

    def _validated_compliance(self, config: TwinConfig) -> dict[str, Any] | None:
        """The compliant mode's settings, normalised (None: stiff); the coupled plant only, and
        the force sensor only with a patient's grip."""
        if self.compliance is None:
            return None
        try:
            compliance = Compliance.from_mapping(thaw(self.compliance)).to_dict()
        except ConfigError as exc:
            raise SpecError(str(exc)) from None
        if self.plant != "coupled":
            raise SpecError(f"compliance needs the coupled plant, not {self.plant!r}")
        if compliance["source"] == "sensor" and not config.patient.enabled:
            raise SpecError(
                "compliance.source 'sensor' reads the force sensor at the patient's grip: "
                "set twin.patient.profile (e.g. --patient relaxed) or use source 'current'"
            )
        return compliance

    def _validated_controller_twin(
        self, entry: Any, template: dict[str, Any]
    ) -> tuple[dict[str, Any] | None, TwinConfig | None]:
        """The twin the controller is told, validated: ``(nested dict, TwinConfig)``, or
        ``(None, None)`` when it is told the truth; not on the TS model."""
        if self.controller_twin is None:
            return None, None
        if not entry.uses_twin_config:
            raise SpecError(
                f"plant {self.plant!r} is the article's identified TS model; a controller "
                "on it cannot be told a twin (controller_twin must be None)"
            )
        if not isinstance(self.controller_twin, Mapping):
            raise SpecError(
                "controller_twin must be a mapping of config sections (or None: told the "
                f"truth), got {self.controller_twin!r}"
            )
        told = _like_defaults(thaw(self.controller_twin), template)
        try:
            told_config = TwinConfig.from_dict(told)
            told_config.validate()
        except ConfigError as exc:
            raise SpecError(f"controller_twin: {exc}") from exc
        return _like_defaults(told_config.to_dict(), template), told_config

    def _check_window_ticks(self) -> None:
        """The scoring window holds at least one control tick of the run."""
        Ts, duration = self.Ts, self.duration
        w0, w1 = self.window()
        n_ticks = round(duration / Ts)
        first = max(0, math.ceil(w0 / Ts - 1e-9))
        if not (first < n_ticks and first * Ts < w1):
            raise SpecError(
                f"scoring window [{w0:g}, {w1:g}) s holds no control tick of the run (ticks at "
                f"k * {Ts:g} s, k = 0 .. {n_ticks - 1}); valid: a longer duration, or "
                "score_start / score_stop around at least one tick"
            )

    # -------------------------------------------------------------- value semantics
    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-ready dict (every field; an optional field only when it is set)."""
        return {
            f.name: thaw(getattr(self, f.name))
            for f in dataclasses.fields(self)
            if not (f.name in self.OPTIONAL_FIELDS and getattr(self, f.name) in (None, (), False))
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> RunSpec:
        """Inverse of :meth:`to_dict`; unknown keys are refused, naming the valid ones."""
        if not isinstance(data, Mapping):
            raise SpecError(f"a run spec must be a mapping, got {type(data).__name__}")
        names = {f.name for f in dataclasses.fields(cls)}
        data = {k: v for k, v in data.items() if k != "produced_by"}  # config.json's provenance
        unknown = sorted(set(data) - names)
        if unknown:
            raise SpecError(f"unknown run-spec key(s) {unknown}; valid keys: {sorted(names)}")
        return cls(**dict(data))

    def to_json(self) -> str:
        """Canonical JSON text (sorted keys; computed once, the spec is frozen)."""
        text = self.__dict__.get("_json")
        if text is None:
            text = canonical_json(self.to_dict())
            object.__setattr__(self, "_json", text)
        return text

    @classmethod
    def from_json(cls, text: str) -> RunSpec:
        """Inverse of :meth:`to_json`."""
        return cls.from_dict(json.loads(text))

    @property
    def hash(self) -> str:
        """16 hex digits of SHA-256 of the canonical JSON, of the controller's shipped
        parameter files (:func:`experiments.registry.controller_data_digest`), of the model
        files the plant compiles and of the code (:mod:`experiments.provenance`): equal specs
        with the same shipped gains, model and code, equal hashes; a re-tune, an edit of a
        model file or of the code changes the hash (a results store never resumes rows that
        another model, gains or code produced)."""
        h = self.__dict__.get("_hash")
        if h is None:
            text = self.to_json()
            if self.sil is not None:  # content-addressed: a re-export is another spec
                text += "\0sil " + str(self.__dict__["_sil_sha"])
            if self.pil is not None:  # the firmware's files
                text += "\0pil " + str(self.__dict__["_pil_sha"])
            data = controller_data_digest(self.controller)
            if data:
                text += "\0data " + data

            if PLANTS[self.plant].uses_twin_config:  # the TS model compiles no MJCF
                text += "\0model " + model_fingerprint()
            text += "\0code " + code_fingerprint()
            h = hashlib.sha256(text.encode()).hexdigest()[:16]
            object.__setattr__(self, "_hash", h)
        return h

    def __hash__(self) -> int:
        return hash(self.to_json())

    def __eq__(self, other: object) -> bool:
        return isinstance(other, RunSpec) and self.to_json() == other.to_json()

    def __reduce__(self) -> tuple[Any, ...]:
        # read-only mappings do not pickle: a spec travels (processes, Dask) as its fields
        # thawed, with what validation computed (the twin configs, cached hash and key), and is
        # restored as it was, without validating again (about 1 ms per spec)
        fields = _field_names()
        state = {k: thaw(v) if k in fields else v for k, v in self.__dict__.items()}
        return (_restore_spec, (state,))

    def replace(self, **changes: Any) -> RunSpec:
        """A copy with fields changed (validated again)."""
        return RunSpec.from_dict(self.to_dict() | changes)

    def twin_config(self) -> TwinConfig:
        """The twin configuration as a :class:`twin.config.TwinConfig` (a fresh copy)."""
        return self.shared_config().clone()

    def shared_config(self) -> TwinConfig:
        """The validated twin configuration itself, not a copy: READ ONLY (the assembly reads
        it for every twin of a batch without copying; :meth:`twin_config` for a copy)."""
        config: TwinConfig = self.__dict__["_config"]
        return config

    def shared_told_config(self) -> TwinConfig | None:
        """The validated config the controller is told, itself (READ ONLY), or None when it is
        told the truth (:meth:`told_config` for a copy that is never None on a twin plant).

        Raises
        ------
        SpecError
            On a ``calibrate`` spec not yet told its calibration (:meth:`tell_calibration`).
        """
        told: TwinConfig | None = self.__dict__["_told"]
        if told is None and self.calibrate:
            raise SpecError(
                "this spec's controller is told its start-up calibration (calibrate), which has "
                "not run for it: experiments.self_calibration.calibrate_specs runs it and tells "
                "the spec (the runners do, before they assemble)"
            )
        return told

    def tell_calibration(self, belief: TwinConfig) -> None:
        """Tell a ``calibrate`` spec its start-up calibration's estimate ``belief``: from now on
        the controller's told config (:meth:`told_config`).

        The belief is derived data kept on the spec like its hash (it is not part of the value:
        :meth:`to_dict`, :attr:`hash` and equality are unchanged); it travels with the spec to
        a worker process.  The calibration itself runs a closed loop, so it lives above this
        module (:func:`experiments.self_calibration.calibrate_specs`).

        Raises
        ------
        SpecError
            For a spec without ``calibrate`` (its controller is told ``controller_twin`` or the
            truth), or a belief that is not a :class:`twin.config.TwinConfig`.
        """
        if not self.calibrate:
            raise SpecError("tell_calibration: this spec has calibrate false (nothing to tell)")
        if not isinstance(belief, TwinConfig):
            raise SpecError(f"tell_calibration needs a TwinConfig, got {type(belief).__name__}")
        object.__setattr__(self, "_told", belief)

    @property
    def calibration_told(self) -> bool:
        """True when the controller's told config is known: a spec without ``calibrate``, or one
        told its start-up calibration (:meth:`tell_calibration`)."""
        return not self.calibrate or self.__dict__["_told"] is not None

    def safety_limits(self) -> SafetyLimits:
        """The run's :class:`twin.safety.SafetyLimits` (``limits``; None: the defaults)."""
        return SafetyLimits() if self.limits is None else SafetyLimits.from_dict(thaw(self.limits))

    def told_config(self) -> TwinConfig | None:
        """The twin configuration the controller is told (a fresh copy): ``controller_twin``,
        else the truth (:meth:`twin_config`); None on the ``ts`` plant (no twin)."""
        if not PLANTS[self.plant].uses_twin_config:
            return None
        told = self.shared_told_config()
        return self.twin_config() if told is None else told.clone()

    def told_twin_config(self) -> TwinConfig:
        """:meth:`told_config` of a spec on a MuJoCo twin (a fresh copy, never None).

        Raises
        ------
        SpecError
            On the ``ts`` plant (no twin to tell).
        """
        told = self.told_config()
        if told is None:
            raise SpecError(f"plant {self.plant!r} has no twin: nothing is told")
        return told

    @property
    def told_truth(self) -> bool:
        """True when the controller is told the truth (``controller_twin`` None, no
        ``calibrate``)."""
        return self.controller_twin is None and not self.calibrate

    def window(self) -> tuple[float, float]:
        """The scoring window ``(start, stop)`` in s."""
        start = (
            default_score_start(self.reference, self.duration)
            if self.score_start is None
            else self.score_start
        )
        stop = self.duration if self.score_stop is None else self.score_stop
        return float(start), float(stop)

    @property
    def batch_key(self) -> tuple[Any, ...] | None:
        """Specs with equal keys can share one :class:`twin.batch.BatchedPlant` and one
        controller (None: never).

        The key holds everything the batch shares: scene, model structure, Ts, duration,
        reference, controller and its parameters, limits, the stages' settings (none yet).  The
        twins' values may differ; what the controller is told may differ only for a controller
        whose entry is ``per_twin`` (it holds per-twin parameters), else it enters the key.
        """
        if "_batch_key" in self.__dict__:  # computed once: the spec is frozen
            return self.__dict__["_batch_key"]
        key = self._batch_key()
        object.__setattr__(self, "_batch_key", key)
        return key

    def _batch_key(self) -> tuple[Any, ...] | None:
        entry = PLANTS[self.plant]
        ctrl = controller_entry(self.controller)
        if entry.scene is None or not ctrl.batchable:
            return None
        cfg = self.shared_config()  # read only
        told = None
        if not ctrl.per_twin:
            told_cfg = self.told_config()
            told = None if told_cfg is None else canonical_json(told_cfg.to_dict())
        return (
            plant_scene(self.plant, self.joint),
            _structure_key(cfg),
            self.Ts,
            self.duration,
            canonical_json(thaw(self.reference)),
            self.controller,
            canonical_json(thaw(self.controller_params)),
            self.joint,
            canonical_json(thaw(self.limits)),
            canonical_json(thaw(self.compliance)),
            told,
            canonical_json(thaw(self.supervisor)),  # faults differ per twin of a batch,
            bool(self.faults),  # ... but a twin without any has no fault stage (its own record)
            self.sil,
            self.pil,
        )

    # -------------------------------------------------------------- the record's meta
    def record_meta(self) -> dict[str, Any]:
        """What a record of this spec carries in its meta."""
        start, stop = self.window()
        meta = {"spec": self.to_dict(), "spec_hash": self.hash, "score_window_s": [start, stop]}
        if self.sil is not None:
            m = read_manifest(self.sil)
            meta["sil"] = {
                "dir": self.sil,
                "prefix": m["prefix"],
                "source_sha256": m["source_sha256"],
                "calibration_twin": m.get("calibration_twin", {}),
            }
        if self.pil is not None:
            m = read_pil_manifest(self.pil)
            meta["pil"] = {
                "dir": self.pil,
                "prefix": m["prefix"],
                "target": m["target"],
                "source_sha256": m["source_sha256"],
                "files": m["pil_files"],
                "calibration_twin": m.get("calibration_twin", {}),
            }
        return meta


@functools.cache
def _field_names() -> frozenset[str]:
    return frozenset(f.name for f in dataclasses.fields(RunSpec))


def _restore_spec(state: dict[str, Any]) -> RunSpec:
    """The spec :meth:`RunSpec.__reduce__` pickled: fields frozen again as validation froze
    them, the rest (validated configs, caches) as they were."""
    spec = object.__new__(RunSpec)
    fields = _field_names()
    for k, v in state.items():
        object.__setattr__(spec, k, _freeze(v) if k in fields else v)
    return spec


#: Memory one run holds per control tick, bytes (measured: about 1.1 kB a tick for the coupled
#: twin with the supervisor at 0.02 s, peak RSS over a 400 s run; twice that as the bound).
BYTES_PER_TICK: int = 2048


@functools.cache
def _memory_available() -> int:
    """Bytes of memory available to a run (``MemAvailable`` of /proc/meminfo, else the physical
    memory), read once per process."""
    try:
        with open("/proc/meminfo", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return int(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (OSError, ValueError):
        return 1 << 40


def check_memory(duration: float, Ts: float) -> None:
    """Refuse a run whose record would not fit in memory, with the estimate.

    Raises
    ------
    SpecError
        Naming the estimate (:data:`BYTES_PER_TICK` a tick), what is available and the longest
        duration that fits.
    """
    need = (duration / Ts + 1) * BYTES_PER_TICK
    have = _memory_available()
    if need > have:
        longest = max(have / BYTES_PER_TICK - 1, 1) * Ts
        raise SpecError(
            f"duration {duration:g} s at Ts = {Ts:g} s needs about {need / 2**30:.3g} GiB of "
            f"memory ({BYTES_PER_TICK} B a tick), {have / 2**30:.3g} GiB are available; valid: "
            f"duration <= {longest:.4g} s"
        )


def _faults_and_supervisor(
    spec: RunSpec, config: TwinConfig, duration: float, Ts: float
) -> tuple[tuple[Any, ...], Any]:
    """The spec's normalised, frozen ``faults`` and ``supervisor`` (validated)."""

    faults = spec.faults
    if faults is None:
        faults = ()
    if isinstance(faults, Mapping) or not isinstance(faults, list | tuple):
        raise SpecError(f"faults must be a list of fault events, got {faults!r}")
    if faults and not PLANTS[spec.plant].uses_twin_config:
        raise SpecError(f"plant {spec.plant!r} (the TS model) takes no faults; use bench/coupled")
    joints = (spec.joint,) if spec.joint is not None else JOINTS
    events = parse_faults(
        thaw(faults), joint_names=joints, duration=duration, pwm_max=config.driver.pwm_max
    )
    for i, ev in enumerate(events):
        if ev["kind"] in ("patient_spasm", "patient_pull") and not config.patient.enabled:
            raise SpecError(
                f"faults[{i}].kind: a {ev['kind']} needs the patient's arm; set "
                "patient.profile (e.g. --set patient.profile=relaxed)"
            )
    sup = spec.supervisor
    if sup is not None:
        if not PLANTS[spec.plant].uses_twin_config:
            raise SpecError(f"plant {spec.plant!r} (the TS model) has no drive to supervise")

        cfg = SupervisorConfig.from_dict(thaw(sup))
        if not cfg.period <= duration:
            raise SpecError(
                f"supervisor.period ({cfg.period:g} s) is longer than the run ({duration:g} s): "
                "it would never check; valid: a period <= the duration (default 0.005 s)"
            )
        schedule(cfg.period, Ts, steps_per_tick(Ts, config.physics.timestep), duration=duration)
        sup = _freeze(cfg.to_dict())
    return tuple(_freeze(e) for e in events), sup


def _check_timing(config: TwinConfig, Ts: float) -> None:
    """A command latches before the next sample: ``timing.delay + timing.jitter < Ts`` (s)."""
    lag = config.timing.delay + config.timing.jitter
    if not lag < Ts:
        raise SpecError(
            f"timing.delay + timing.jitter ({config.timing.delay:g} + "
            f"{config.timing.jitter:g} = {lag:g} s) must stay below the control period "
            f"Ts = {Ts:g} s (a command latches before the next sample)"
        )


def _check_sil(
    sil: Any, controller: str, Ts: float, *, pil: bool = False
) -> tuple[str | None, str | None]:
    """The ``sil`` (or, ``pil``, the ``pil``) field (None or an export directory of
    ``controller`` at ``Ts``) and the export's source SHA-256 (``pil``: of its firmware's files
    too)."""
    if sil is None:
        return None, None
    if pil:
        return _check_pil(sil, controller, Ts)
    if not isinstance(sil, str | bytes) and not hasattr(sil, "__fspath__"):
        raise SpecError(f"sil must be the path of an exported controller directory, got {sil!r}")

    path = os.fsdecode(os.fspath(sil))
    if not path:
        raise SpecError("sil must be a non-empty path (or None for the Python controller)")

    try:
        m = read_manifest(path)
    except (OSError, RehabTwinError) as exc:
        raise SpecError(str(exc)) from None
    if m["controller"] != controller:
        raise SpecError(
            f"sil: {path!r} holds the export of controller {m['controller']!r}, the spec runs "
            f"{controller!r}; export {controller!r} or set controller to {m['controller']!r}"
        )
    if abs(float(m["Ts"]) - Ts) > 1e-9 * Ts:
        raise SpecError(
            f"sil: {path!r} was exported for Ts = {m['Ts']:g} s, the spec has Ts = {Ts:g} s"
        )
    return path, str(m["source_sha256"])


def _check_pil(pil: Any, controller: str, Ts: float) -> tuple[str, str]:
    """The ``pil`` field: an export of ``controller`` at ``Ts`` built for a target."""

    if not isinstance(pil, str | bytes) and not hasattr(pil, "__fspath__"):
        raise SpecError(f"pil must be the path of an export built for a target, got {pil!r}")
    path = os.fsdecode(os.fspath(pil))
    if not path:
        raise SpecError("pil must be a non-empty path (or None)")

    try:
        m = read_pil_manifest(path)
    except (OSError, RehabTwinError) as exc:
        raise SpecError(str(exc)) from None
    if m["controller"] != controller:
        raise SpecError(
            f"pil: {path!r} holds the export of controller {m['controller']!r}, the spec runs "
            f"{controller!r}; export {controller!r} or set controller to {m['controller']!r}"
        )
    if abs(float(m["Ts"]) - Ts) > 1e-9 * Ts:
        raise SpecError(
            f"pil: {path!r} was exported for Ts = {m['Ts']:g} s, the spec has Ts = {Ts:g} s"
        )
    digest = hashlib.sha256(json.dumps(m["pil_files"], sort_keys=True).encode()).hexdigest()
    return path, f"{m['source_sha256']}/{digest}"


def _normalise_limits(limits: Any) -> dict[str, Any]:
    if not isinstance(limits, Mapping):
        raise SpecError(f"limits must be a mapping of SafetyLimits fields, got {limits!r}")
    return SafetyLimits.from_dict(dict(limits), source="run spec limits").to_dict()


def _structure_key(cfg: TwinConfig) -> Any:
    return cfg.structure_key()


def _check_calibrate(spec: RunSpec, entry: Any) -> bool:
    """``spec.calibrate`` as a bool, refused where it cannot mean anything (i26)."""
    if spec.calibrate not in (True, False):
        raise SpecError(f"calibrate must be true or false, got {spec.calibrate!r}")
    if spec.calibrate and (spec.plant != "coupled" or spec.controller_twin is not None):
        raise SpecError(
            "calibrate runs the start-up calibration on the coupled twin and tells the "
            "controller its estimate: it needs plant 'coupled' and no controller_twin"
        )
    return bool(spec.calibrate)
