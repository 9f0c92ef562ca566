"""Typed sections of a run spec: the reference and each controller's parameters.

Like the twin's sections (:mod:`twin.config`), each is a frozen dataclass with ``validate()``
(a :class:`RunConfigError` naming ``section.key`` and what is valid), ``from_dict`` (unknown keys
refused, naming the valid ones) and ``to_dict``.  :class:`experiments.spec.RunSpec` keeps them as
JSON mappings (its hash is of that JSON): ``to_dict`` gives back exactly the mapping a spec
stores, so specs written before these types existed keep their hash.

Reference (``RunSpec.reference``)
---------------------------------
:class:`EllipseReferenceConfig` (the article's Eq. 40 through inverse kinematics; SI units) or
:class:`SineReferenceConfig` (article §4.3, the same angle on every joint), chosen by ``kind``.

Controller parameters (``RunSpec.controller_params``)
------------------------------------------------------
One dataclass per registry controller (:data:`CONTROLLER_CONFIGS`); a field left None keeps the
shipped value.  Numbers may be scalars or per-joint lists (the controllers broadcast them).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from twin import constants as C
from twin.config import ConfigError

__all__ = [
    "CONTROLLER_CONFIGS",
    "REFERENCE_KINDS",
    "ArticlePDCParams",
    "EllipseReferenceConfig",
    "PDCParams",
    "PDCRulesParams",
    "PIDParams",
    "RunConfigError",
    "SineReferenceConfig",
    "SpecError",
    "controller_config",
    "reference_config",
    "reference_dict",
]


class SpecError(ConfigError):
    """A run spec that cannot mean a run (the message names the field and what is valid)."""


class RunConfigError(SpecError):
    """A reference or controller setting that cannot mean a run (names ``section.key``)."""


def _real(where: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise RunConfigError(f"{where} must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise RunConfigError(f"{where} must be a finite number, got {v}")
    return v


def _unknown(where: str, data: Mapping[str, Any], valid: list[str]) -> None:
    unknown = sorted(set(data) - set(valid))
    if unknown:
        raise RunConfigError(f"unknown key(s) {unknown} of {where}; valid keys: {sorted(valid)}")


# ---------------------------------------------------------------------------------- references
@dataclass(frozen=True, kw_only=True)
class EllipseReferenceConfig:
    """The article's ellipse (Eq. 40): semi-axes ``a``, ``b`` and centre ``xc``, ``yc`` (m) of
    the handle path, angular rate ``omega`` (rad/s; its sign sets the direction)."""

    kind: ClassVar[str] = "ellipse"
    a: float = C.ELLIPSE_A
    b: float = C.ELLIPSE_B
    xc: float = C.ELLIPSE_XC
    yc: float = C.ELLIPSE_YC
    omega: float = 1.0

    def validate(self) -> None:
        """Raise :class:`RunConfigError` on a non-finite value or a zero ``a``, ``b``, ``omega``."""
        for f in dataclasses.fields(self):
            _real(f"reference.{f.name}", getattr(self, f.name))
        for key in ("a", "b", "omega"):
            if getattr(self, key) == 0:
                raise RunConfigError(f"reference.{key} must be non-zero for an ellipse")

    def period(self) -> float:
        """One lap (s)."""
        return 2 * math.pi / abs(self.omega)


@dataclass(frozen=True, kw_only=True)
class SineReferenceConfig:
    """The article's sine (§4.3): ``offset + amplitude sin(2 pi frequency t + phase)`` (rad, Hz,
    rad) on every joint."""

    kind: ClassVar[str] = "sine"
    amplitude: float = math.radians(C.SINE_AMPLITUDE_DEG)
    frequency: float = C.SINE_FREQUENCY_HZ
    offset: float = 0.0
    phase: float = 0.0

    def validate(self) -> None:
        """Raise :class:`RunConfigError` on a non-finite value or a zero ``frequency``."""
        for f in dataclasses.fields(self):
            _real(f"reference.{f.name}", getattr(self, f.name))
        if self.frequency == 0:
            raise RunConfigError("reference.frequency must be non-zero (Hz)")

    def period(self) -> float:
        """One period (s)."""
        return 1.0 / abs(self.frequency)


ReferenceConfig = EllipseReferenceConfig | SineReferenceConfig

#: Reference kinds by name.
REFERENCE_KINDS: dict[str, type[EllipseReferenceConfig] | type[SineReferenceConfig]] = {
    "ellipse": EllipseReferenceConfig,
    "sine": SineReferenceConfig,
}


def reference_config(data: Mapping[str, Any] | None) -> ReferenceConfig:
    """The typed reference of a mapping ``{"kind", ...}`` (missing keys: the article's values).

    Raises
    ------
    RunConfigError
        An unknown kind or key (the valid ones named), a non-number, a zero semi-axis, rate or
        frequency.
    """
    data = dict(data or {"kind": "ellipse"})
    kind = data.pop("kind", "ellipse")
    if kind not in REFERENCE_KINDS:
        raise RunConfigError(
            f"unknown reference kind {kind!r}; valid kinds: {sorted(REFERENCE_KINDS)}"
        )
    cls = REFERENCE_KINDS[kind]
    names = [f.name for f in dataclasses.fields(cls)]
    _unknown(f"the {kind} reference", data, names)
    values = {k: _real(f"reference.{k}", v) for k, v in data.items()}
    cfg = cls(**values)
    cfg.validate()
    return cfg


def reference_dict(cfg: ReferenceConfig) -> dict[str, Any]:
    """``{"kind", every field}`` (floats): the mapping a run spec stores."""
    return {"kind": cfg.kind} | {
        f.name: float(getattr(cfg, f.name)) for f in dataclasses.fields(cfg)
    }


# ---------------------------------------------------------------------------------- controllers
def _array(where: str, value: Any, *, lo: float | None = None, positive: bool = False) -> None:
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise RunConfigError(
            f"{where} must be a number or a list of numbers, got {value!r}"
        ) from None
    if a.size == 0 or not np.all(np.isfinite(a)):
        raise RunConfigError(f"{where} must be finite numbers, got {value!r}")
    if positive and np.any(a <= 0):
        raise RunConfigError(f"{where} must be > 0, got {value!r}")
    if lo is not None and np.any(a < lo):
        raise RunConfigError(f"{where} must be >= {lo:g}, got {value!r}")


class _Params:
    """Shared behaviour of the controller parameter sections (None: the shipped value)."""

    controller: ClassVar[str] = ""
    #: field -> ("nonneg" | "positive" | "real" | "bool" | "choice:a,b" | "poles")
    rules: ClassVar[dict[str, str]] = {}

    @classmethod
    def names(cls) -> tuple[str, ...]:
        """The parameter names, in the factory's order."""
        return tuple(f.name for f in dataclasses.fields(cls))  # type: ignore[arg-type]

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Any:
        """The typed parameters of a mapping (unknown names refused, naming the valid ones)."""
        if not isinstance(data, Mapping):
            raise RunConfigError("controller_params must be a mapping")
        unknown = sorted(set(data) - set(cls.names()))
        if unknown:
            raise RunConfigError(
                f"controller {cls.controller!r} takes no parameter(s) {unknown}; valid: "
                f"{list(cls.names())}"
            )
        return cls(**dict(data))

    def to_dict(self) -> dict[str, Any]:
        """The set parameters (None fields left out), as given: the mapping a spec stores."""
        return {n: getattr(self, n) for n in self.names() if getattr(self, n) is not None}

    def validate(self) -> None:
        """Raise :class:`RunConfigError` naming ``controller_params.KEY`` and what is valid."""
        for name, rule in self.rules.items():
            value = getattr(self, name)
            if value is None:
                continue
            where = f"controller_params.{name} of {self.controller!r}"
            if rule == "bool":
                if not isinstance(value, bool):
                    raise RunConfigError(f"{where} must be true or false, got {value!r}")
            elif rule.startswith("choice:"):
                valid = rule.split(":", 1)[1].split(",")
                if value not in valid:
                    raise RunConfigError(f"{where} must be one of {valid}, got {value!r}")
            elif rule == "reading":
                from controllers.article_readings import ReadingError, parse_reading

                try:
                    parse_reading(value)
                except ReadingError as exc:
                    raise RunConfigError(f"{where}: {exc}") from None
            elif rule == "poles":
                _array(where, value)
                if np.any(np.abs(np.asarray(value, dtype=float)) >= 1):
                    raise RunConfigError(
                        f"{where}: discrete poles must lie inside the unit circle, |p| < 1"
                    )
            else:
                _array(
                    where, value, lo=0.0 if rule == "nonneg" else None, positive=rule == "positive"
                )


@dataclass(frozen=True, kw_only=True)
class PIDParams(_Params):
    """Overrides of the shipped ``pid`` (:class:`controllers.pid.PID`): gains in counts/rad,
    counts/(rad s), counts s/rad, counts per rad/s; Coulomb and dead-zone compensation (counts);
    filter time ``tf`` (s); anti-windup ``kaw`` (1/s); ``coulomb_velocity`` (rad/s);
    ``deadzone_width`` and ``u_max`` (counts)."""

    controller: ClassVar[str] = "pid"
    rules: ClassVar[dict[str, str]] = {
        "kp": "nonneg",
        "ki": "nonneg",
        "kd": "nonneg",
        "kv": "nonneg",
        "kc": "nonneg",
        "deadzone": "nonneg",
        "tf": "nonneg",
        "kaw": "nonneg",
        "coulomb_velocity": "positive",
        "deadzone_width": "positive",
        "u_max": "positive",
    }
    kp: Any = None
    ki: Any = None
    kd: Any = None
    kv: Any = None
    kc: Any = None
    deadzone: Any = None
    tf: Any = None
    kaw: Any = None
    coulomb_velocity: Any = None
    deadzone_width: Any = None
    u_max: Any = None


@dataclass(frozen=True, kw_only=True)
class PDCParams(_Params):
    """Overrides of the shipped ``pdc`` (:class:`controllers.tracking_pdc.TrackingPDC`):
    discrete ``poles`` (|p| < 1), ``integral`` action, the feed-forward ``ff_state`` and its
    ``ff_scale``, dead-zone and Coulomb compensation (counts), their blend width (counts) and
    velocity scale (deg/s), the saturation ``pwm_limit`` (counts), the rule ``blend`` and
    ``b_min``."""

    controller: ClassVar[str] = "pdc"
    rules: ClassVar[dict[str, str]] = {
        "poles": "poles",
        "integral": "bool",
        "ff_state": "choice:inverse,reference,measured,none",
        "ff_scale": "real",
        "deadzone": "nonneg",
        "coulomb": "nonneg",
        "deadzone_width": "positive",
        "coulomb_velocity": "positive",
        "pwm_limit": "positive",
        "blend": "choice:input,pdc",
        "b_min": "positive",
    }
    poles: Any = None
    integral: Any = None
    ff_state: Any = None
    ff_scale: Any = None
    deadzone: Any = None
    coulomb: Any = None
    deadzone_width: Any = None
    coulomb_velocity: Any = None
    pwm_limit: Any = None
    blend: Any = None
    b_min: Any = None


@dataclass(frozen=True, kw_only=True)
class PDCRulesParams(PDCParams):
    """Overrides of ``pdc-rules`` (the shipped per-rule-pole PDC): those of :class:`PDCParams`."""

    controller: ClassVar[str] = "pdc-rules"


@dataclass(frozen=True, kw_only=True)
class PDCLMIParams(PDCParams):
    """Overrides of ``pdc-lmi`` (the LMI-designed PDC): those of :class:`PDCParams` (``poles``
    replaces the designed gains by Ackermann gains on the robot's TS models)."""

    controller: ClassVar[str] = "pdc-lmi"


@dataclass(frozen=True, kw_only=True)
class ArticlePDCParams(_Params):
    """Overrides of ``pdc-article``: the saturation ``pwm_limit`` (counts) and the ``reading``
    of the article's law (a name of :mod:`controllers.article_readings`; default its
    ``BEST_READING``)."""

    controller: ClassVar[str] = "pdc-article"
    rules: ClassVar[dict[str, str]] = {"pwm_limit": "positive", "reading": "reading"}
    pwm_limit: Any = None
    reading: Any = None


#: The parameter section of each registry controller.
CONTROLLER_CONFIGS: dict[str, type[_Params]] = {
    c.controller: c for c in (PIDParams, PDCParams, PDCRulesParams, PDCLMIParams, ArticlePDCParams)
}


def controller_config(name: str, data: Mapping[str, Any]) -> Any:
    """The typed, validated parameters of controller ``name`` (a registry name)."""
    cls = CONTROLLER_CONFIGS.get(name)
    if cls is None:
        raise RunConfigError(
            f"no parameter section for controller {name!r}; valid: {sorted(CONTROLLER_CONFIGS)}"
        )
    cfg = cls.from_dict(data)
    cfg.validate()
    return cfg
