"""Configuration of the twin: one ``kw_only`` dataclass per section, each validating its own fields
and writing itself into a model spec (the mjlab ``validate`` / ``edit_spec`` pattern).

Every default comes from :mod:`twin.constants` (which cites its sources).  Output-side (gearbox)
friction values are converted to the motor shaft, where MuJoCo's ``dcmotor`` works, here and only
here.  A new model parameter is one new :class:`Section` subclass and one field of
:class:`TwinConfig`.

Loading refuses what a config cannot mean, naming the source, the section and the key:
unknown keys (the valid ones are listed), a bool that is not a bool (``"no"``), a number that is a
string, NaN or infinite, an integer field given ``2.5``, and non-physical values (each section's
:meth:`Section.validate`).  A config round-trips through plain dicts (``to_dict`` / ``from_dict``),
JSON and TOML files (:meth:`TwinConfig.load`) and dotted overrides (``"payload.mass=2"``).
"""

from __future__ import annotations

import copy
import dataclasses
import json
import math
import numbers
import os
import tomllib
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

import mujoco
import numpy as np

from models import scene_path
from twin import constants as C
from twin import patient as P
from twin.errors import ConfigError

__all__ = [
    "MAX_STABLE_TIMESTEP",
    "ConfigError",
    "DriverConfig",
    "EncoderConfig",
    "FrictionConfig",
    "MotorConfig",
    "PatientConfig",
    "PayloadConfig",
    "PhysicsConfig",
    "Section",
    "TimingConfig",
    "TwinConfig",
    "parse_override",
]

T = TypeVar("T")

#: Largest physics timestep (s) accepted by :class:`PhysicsConfig`.  Measured on the coupled twin
#: (article's ellipse, ``JointPID``, Ts = 0.05 s, 4 pi s; largest loop-closure gap over the ticks):
#:
#: ========  ==========  ==========  ==========
#: timestep  no payload  5 kg        1000 kg
#: ========  ==========  ==========  ==========
#: 0.5 ms    9.8e-8 m    2.9e-7 m    1.9e-7 m
#: 1 ms      8.7e-7 m    2.6e-6 m    1.1e-6 m
#: 1.25 ms   1.4e-6 m    5.3e-6 m    2.0e-6 m
#: 2 ms      6.1e-6 m    2.0e-5 m    8.7e-6 m
#: 2.5 ms    1.3e-5 m    3.8e-5 m    1.2e-5 m
#: 50 ms     0.16 m (the chain opens)
#: ========  ==========  ==========  ==========
#:
#: The gap grows about as timestep**3; the loop-gap validity bound of :mod:`twin.safety` is
#: 1e-5 m, so 1 ms keeps a factor 4 of margin on the 5 kg case (2 ms already fails it).  The same
#: bound holds for the bench (no loop) to keep one config meaning for every scene.
MAX_STABLE_TIMESTEP: float = 0.001


def _positive(name: str, value: float, *, allow_zero: bool = False) -> None:
    ok = math.isfinite(value) and (value >= 0.0 if allow_zero else value > 0.0)
    if not ok:
        bound = ">= 0" if allow_zero else "> 0"
        raise ConfigError(f"{name} must be finite and {bound}, got {value!r}")


def _check_value(where: str, kind: type, value: Any) -> Any:
    """Return ``value`` converted to ``kind`` (float, int, bool, str) or raise ConfigError."""
    if type(value) is kind and not (isinstance(value, float) and not math.isfinite(value)):
        return value  # already of its type (the common case, without the abc checks below)
    if kind is str:
        if isinstance(value, str):
            return value
        raise ConfigError(f"{where} must be a string, got {value!r} ({type(value).__name__})")
    if kind is bool:
        if isinstance(value, bool):
            return value
        raise ConfigError(f"{where} must be a bool (true or false), got {value!r}")
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        what = "an integer" if kind is int else "a finite real number"
        raise ConfigError(f"{where} must be {what}, got {value!r} ({type(value).__name__})")
    if kind is int:
        if not isinstance(value, numbers.Integral):
            raise ConfigError(f"{where} must be an integer, got {value!r}")
        return int(value)
    if not math.isfinite(float(value)):
        raise ConfigError(f"{where} must be a finite real number, got {value!r}")
    return float(value)


#: Caches of :func:`_field_types` and :func:`_valid_keys`, by class (a dict, not
#: ``functools.cache``: a dataclass with ``eq`` has unhashable instances, and the type checker
#: takes the class for them).
_FIELD_TYPES: dict[type, dict[str, type]] = {}
_VALID_KEYS: dict[type, tuple[str, ...]] = {}


def _field_types(cls: type) -> dict[str, type]:
    """Field name -> resolved type of a dataclass (cached: ``get_type_hints`` is slow)."""
    hit = _FIELD_TYPES.get(cls)
    if hit is None:
        hints = typing.get_type_hints(cls)
        hit = _FIELD_TYPES[cls] = {f.name: hints[f.name] for f in dataclasses.fields(cls)}
    return hit


def _valid_keys(cls: type) -> tuple[str, ...]:
    hit = _VALID_KEYS.get(cls)
    if hit is None:
        hit = _VALID_KEYS[cls] = tuple(
            f"{name}.{key}" for name, sec in _field_types(cls).items() for key in _field_types(sec)
        )
    return hit


_SCALARS = (bool, int, float, str)


def _scalar_fields(sec: Any) -> dict[str, Any] | None:
    """``{field: value}`` of a section whose values are all scalars (bool, int, float, str,
    None), else None."""
    if not isinstance(sec, Section) or not dataclasses.is_dataclass(sec):
        return None
    values = {name: getattr(sec, name) for name in type(sec).field_types()}
    for v in values.values():
        if v is not None and not isinstance(v, _SCALARS):
            return None
    return values


def _shallow(obj: Any) -> Any:
    """A shallow copy of a plain (``__dict__``) dataclass instance."""
    new = object.__new__(type(obj))
    new.__dict__.update(obj.__dict__)
    return new


class Section:
    """Base of every config section (a ``kw_only`` dataclass of bool, int, float and str fields).

    Subclasses override :meth:`validate` (calling ``super().validate()`` first),
    :meth:`edit_spec` and, where a value changes the compiled model's state sizes,
    :meth:`structure_key`.
    """

    #: Name of the section in :class:`TwinConfig` (used in error messages).
    name: typing.ClassVar[str] = ""

    @classmethod
    def field_types(cls) -> dict[str, type]:
        """Type (bool, int or float) of every field (computed once per class)."""
        return _field_types(cls)

    def validate(self) -> None:
        """Raise :class:`ConfigError` on a value of the wrong type (bool, int, finite float)."""
        for key, kind in self.field_types().items():
            _check_value(f"{self.name}.{key}", kind, getattr(self, key))

    def edit_spec(self, spec: mujoco.MjSpec) -> None:
        """Write this section into a model spec (before compilation); default: nothing."""

    def structure_key(self) -> tuple[Any, ...]:
        """Values of this section that change the compiled model's structure (default none)."""
        return ()


def _dcmotors(spec: mujoco.MjSpec) -> list[Any]:
    acts = [a for a in spec.actuators if a.dyntype == mujoco.mjtDyn.mjDYN_DCMOTOR]
    if not acts:
        raise ConfigError("the model has no dcmotor actuator to configure")
    return acts


def _set_actdim(act: Any) -> None:
    """Activation count of a dcmotor: one state each for temperature, LuGre bristle, current."""
    act.actdim = int(act.dynprm[2] > 0) + int(act.dynprm[5] > 0) + int(act.dynprm[0] > 0)


#: Joints that carry a per-joint direction field (``direction_<joint>``).
DIRECTION_JOINTS: tuple[str, ...] = ("q1", "q12")


def _check_directions(section: Any) -> None:
    for j in DIRECTION_JOINTS:
        v = getattr(section, f"direction_{j}")
        if v not in (1, -1):
            raise ConfigError(
                f"{section.name}.direction_{j} must be +1 or -1 (motor mounting / encoder "
                f"sign), got {v!r}"
            )


def _directions(section: Any, joint_names: typing.Sequence[str]) -> np.ndarray:
    out = []
    for j in joint_names:
        if j not in DIRECTION_JOINTS:
            raise ConfigError(
                f"{section.name}: no direction for joint {j!r}; valid joints: "
                f"{list(DIRECTION_JOINTS)}"
            )
        out.append(float(getattr(section, f"direction_{j}")))
    return np.asarray(out)


@dataclass(kw_only=True)
class MotorConfig(Section):
    """Geared DC motor (values on the motor shaft unless stated).

    Attributes
    ----------
    resistance : float
        Terminal resistance at ``reference_temperature`` (ohm).
    motor_constant : float
        Torque constant = back-EMF constant on the motor shaft (N·m/A = V·s/rad).
    gear_ratio : float
        Gearbox reduction (motor turns per output turn).
    rotor_inertia : float
        Rotor inertia (kg·m²); reflected to the joint as ``gear_ratio**2 * rotor_inertia``.
    inductance : float
        Winding inductance (H); 0 disables the electrical dynamics (one state less).
    thermal_resistance : float
        Winding-to-ambient thermal resistance (K/W); 0 disables the thermal model (one state less).
    thermal_timeconst : float
        Thermal time constant (s).
    tempcoef : float
        Temperature coefficient of the resistance (1/K).
    reference_temperature, ambient_temperature : float
        Temperatures (°C).
    """

    name: typing.ClassVar[str] = "motor"

    resistance: float = C.RESISTANCE
    motor_constant: float = C.K_MOTOR
    gear_ratio: float = C.GEAR_RATIO
    rotor_inertia: float = C.ROTOR_INERTIA
    inductance: float = C.INDUCTANCE
    thermal_resistance: float = C.THERMAL_RESISTANCE
    thermal_timeconst: float = C.THERMAL_TIMECONST
    tempcoef: float = C.COPPER_TEMPCOEF
    reference_temperature: float = C.REFERENCE_TEMPERATURE
    ambient_temperature: float = C.AMBIENT_TEMPERATURE

    def validate(self) -> None:
        """Raise :class:`ConfigError` on a non-physical value."""
        super().validate()
        for name in ("resistance", "motor_constant", "gear_ratio"):
            _positive(f"motor.{name}", getattr(self, name))
        for name in ("rotor_inertia", "inductance", "thermal_resistance", "tempcoef"):
            _positive(f"motor.{name}", getattr(self, name), allow_zero=True)
        if self.thermal_resistance > 0:
            _positive("motor.thermal_timeconst", self.thermal_timeconst)
        for name in ("reference_temperature", "ambient_temperature"):
            if getattr(self, name) <= -273.15:
                raise ConfigError(
                    f"motor.{name} must lie above -273.15 °C, got {getattr(self, name)}"
                )

    def edit_spec(self, spec: mujoco.MjSpec) -> None:
        """Motor constant, resistance, inductance, thermal model, gear and rotor inertia of every
        ``dcmotor`` (the LuGre parameters already in the spec are kept for :class:`FrictionConfig`).
        """
        thermal = (
            [
                self.thermal_resistance,
                0.0,
                self.thermal_timeconst,
                self.tempcoef,
                self.reference_temperature,
                self.ambient_temperature,
            ]
            if self.thermal_resistance > 0
            else [0.0] * 6
        )
        for act in _dcmotors(spec):
            lugre = [act.dynprm[5], act.dynprm[6], act.biasprm[3], act.biasprm[4], act.biasprm[5]]
            act.set_to_dcmotor(
                motorconst=[self.motor_constant, self.motor_constant],
                resistance=self.resistance,
                inductance=[self.inductance, 0.0],
                thermal=thermal,
                lugre=lugre,
            )
            act.gear = [self.gear_ratio, 0, 0, 0, 0, 0]
            act.armature = self.rotor_inertia

    def structure_key(self) -> tuple[Any, ...]:
        """Whether the thermal and the current states exist."""
        return ("thermal", self.thermal_resistance > 0, "current", self.inductance > 0)

    @property
    def output_constant(self) -> float:
        """Torque constant at the gearbox output (N·m/A)."""
        return self.motor_constant * self.gear_ratio


@dataclass(kw_only=True)
class FrictionConfig(Section):
    """Gearbox friction at the OUTPUT shaft (LuGre + viscous).

    Attributes
    ----------
    enabled : bool
        False removes all gearbox friction (the ideal motor of the ratings).
    coulomb, static : float
        Coulomb and breakaway torques (N·m); ``coulomb = 0`` removes the LuGre state.
    stribeck : float
        Stribeck velocity (rad/s).
    viscous : float
        Viscous coefficient (N·m·s/rad).
    bristle_stiffness, bristle_damping : float
        LuGre sigma0 (N·m/rad) and sigma1 (N·m·s/rad).
    """

    name: typing.ClassVar[str] = "friction"

    enabled: bool = True
    coulomb: float = C.FRICTION_COULOMB
    static: float = C.FRICTION_STATIC
    stribeck: float = C.FRICTION_STRIBECK
    viscous: float = C.FRICTION_VISCOUS
    bristle_stiffness: float = C.FRICTION_BRISTLE_STIFFNESS
    bristle_damping: float = C.FRICTION_BRISTLE_DAMPING

    def validate(self) -> None:
        """Raise :class:`ConfigError` on a non-physical value."""
        super().validate()
        for name in ("coulomb", "static", "viscous", "bristle_damping"):
            _positive(f"friction.{name}", getattr(self, name), allow_zero=True)
        if self.lugre:
            _positive("friction.bristle_stiffness", self.bristle_stiffness)
            _positive("friction.stribeck", self.stribeck)
            if self.static < self.coulomb:
                raise ConfigError(
                    f"friction.static ({self.static}) must be >= friction.coulomb ({self.coulomb})"
                )

    @property
    def lugre(self) -> bool:
        """True when the LuGre (bristle) state exists."""
        return self.enabled and self.coulomb > 0

    def edit_spec(self, spec: mujoco.MjSpec) -> None:
        """LuGre and viscous parameters of every ``dcmotor``, converted to the motor shaft with the
        actuator's gear (written by :class:`MotorConfig`, which :meth:`TwinConfig.apply` runs
        first): stiffness and damping / N², torques / N, Stribeck velocity × N, viscous / N².
        """
        for act in _dcmotors(spec):
            N = float(act.gear[0])
            if self.lugre:
                lugre = [
                    self.bristle_stiffness / N**2,
                    self.bristle_damping / N**2,
                    self.coulomb / N,
                    self.static / N,
                    self.stribeck * N,
                ]
            else:
                lugre = [0.0] * 5
            act.dynprm[5], act.dynprm[6] = lugre[0], lugre[1]
            act.biasprm[3], act.biasprm[4], act.biasprm[5] = lugre[2], lugre[3], lugre[4]
            act.damping = [self.viscous / N**2 if self.enabled else 0.0, 0.0, 0.0]
            _set_actdim(act)

    def structure_key(self) -> tuple[Any, ...]:
        """Whether the LuGre state exists."""
        return ("lugre", self.lugre)


@dataclass(kw_only=True)
class DriverConfig(Section):
    """PWM H-bridge driver: counts -> terminal voltage.

    ``V = supply * sign(u) * max(|u| - deadzone, 0) / (pwm_max - deadzone)`` after clipping ``u`` to
    ``[-pwm_max, pwm_max]``: zero output inside the dead zone, full supply at full scale.  The
    driver counts a tick as saturated when ``|u| >= pwm_max`` at its input, whichever layer
    (controller or driver) clipped the command (:func:`twin.driver.is_saturated`).

    Attributes
    ----------
    supply_voltage : float
        Bridge supply (V).
    pwm_max : float
        Full-scale command (counts).
    deadzone : float
        Dead zone (counts), ``0 <= deadzone < pwm_max``.
    pwm_resolution : float
        Duty step the bridge takes (counts): the command is rounded to a whole number of steps
        before it latches (:class:`twin.sensing.DutyQuantiser`); 1 = the integer 8-bit duty,
        0 = an ideal continuous duty.
    direction_q1, direction_q12 : int
        Motor mounting per joint, +1 or −1: with −1 a positive PWM turns the joint negatively
        (the motor is mirrored; the voltage reaching the motor is ``direction · V(u)``).  The
        article's convention is +1 (its TS model moves θ up for positive PWM from rest:
        +255 from θ = 0 settles near +373°, ``docs/ts_reconstruction.md``).
    """

    name: typing.ClassVar[str] = "driver"

    supply_voltage: float = C.V_NOMINAL
    pwm_max: float = 255.0
    deadzone: float = C.PWM_DEADZONE
    pwm_resolution: float = C.PWM_RESOLUTION
    direction_q1: int = 1
    direction_q12: int = 1

    def direction(self, joint_names: typing.Sequence[str]) -> np.ndarray:
        """The mounting sign of each named joint (``q1`` / ``q12``), shape (n_joints,)."""
        return _directions(self, joint_names)

    def validate(self) -> None:
        """Raise :class:`ConfigError` on an invalid value."""
        super().validate()
        _check_directions(self)
        _positive("driver.supply_voltage", self.supply_voltage)
        _positive("driver.pwm_max", self.pwm_max)
        if not (math.isfinite(self.deadzone) and 0.0 <= self.deadzone < self.pwm_max):
            raise ConfigError(
                f"driver.deadzone must lie in [0, pwm_max={self.pwm_max}), got {self.deadzone!r}"
            )
        _positive("driver.pwm_resolution", self.pwm_resolution, allow_zero=True)
        if self.pwm_resolution > self.pwm_max:
            raise ConfigError(
                f"driver.pwm_resolution = {self.pwm_resolution!r} counts exceeds pwm_max = "
                f"{self.pwm_max}; valid: 0 (continuous) <= pwm_resolution <= pwm_max"
            )

    def edit_spec(self, spec: mujoco.MjSpec) -> None:
        """Control range of every ``dcmotor``: ``[-supply_voltage, supply_voltage]`` (V)."""
        for act in _dcmotors(spec):
            act.ctrlrange = [-self.supply_voltage, self.supply_voltage]


@dataclass(kw_only=True)
class EncoderConfig(Section):
    """Incremental encoder at the output shaft (measurement side: no spec edit).

    Attributes
    ----------
    counts_per_rev : int
        Counts per output revolution (after quadrature); 0 = an ideal angle sensor (no
        quantisation and, having no counts, no count noise).
    noise_counts : float
        Standard deviation of the count noise (counts, seeded per run): each sample reports
        ``round(noise_counts * z)`` extra counts, ``z ~ N(0, 1)`` (:class:`twin.sensing.
        EncoderNoise`); 0 = a noise-free counter.
    direction_q1, direction_q12 : int
        Encoder sign per joint, +1 or −1: with −1 the measurement is ``−q`` (an encoder counting
        the other way that the firmware does not correct; the record's ``q_meas`` and every
        metric computed from it are then in that frame).  Default +1.
    """

    name: typing.ClassVar[str] = "encoder"

    counts_per_rev: int = C.ENCODER_CPR
    noise_counts: float = C.ENCODER_NOISE_COUNTS
    direction_q1: int = 1
    direction_q12: int = 1

    def direction(self, joint_names: typing.Sequence[str]) -> np.ndarray:
        """The encoder sign of each named joint (``q1`` / ``q12``), shape (n_joints,)."""
        return _directions(self, joint_names)

    def validate(self) -> None:
        """Raise :class:`ConfigError` on an invalid value."""
        super().validate()
        _check_directions(self)
        if self.counts_per_rev < 0:
            raise ConfigError(
                "encoder.counts_per_rev must be a non-negative integer, "
                f"got {self.counts_per_rev!r}"
            )
        _positive("encoder.noise_counts", self.noise_counts, allow_zero=True)


@dataclass(kw_only=True)
class TimingConfig(Section):
    """The microcontroller's computation delay and its jitter (the command path; no spec edit).

    The command computed from the sample at ``t_k`` latches at ``t_k + delay + U(0, jitter)``,
    rounded to the physics step; until then the previous command holds
    (:class:`twin.sensing.ComputeDelay`).  Both must stay below the control period (checked when
    a run starts).

    Attributes
    ----------
    delay : float
        Computation delay (s), ``>= 0``.
    jitter : float
        Largest extra delay (s), uniform, seeded per run; ``>= 0``.
    """

    name: typing.ClassVar[str] = "timing"

    delay: float = C.COMPUTE_DELAY
    jitter: float = C.COMPUTE_JITTER

    def validate(self) -> None:
        """Raise :class:`ConfigError` on a negative or non-finite delay or jitter."""
        super().validate()
        _positive("timing.delay", self.delay, allow_zero=True)
        _positive("timing.jitter", self.jitter, allow_zero=True)


#: Distance (m) in the robot's plane from the elbow (the coupler's pin on crank l1) to the
#: handle's centre of mass, where a payload sits: the coupler l3 and its extension l5
#: (``models/parallelogram/robot.xml``: handle body at 0.3 m along the coupler).
HANDLE_LEVER_ARM_M: float = C.L3 + C.L5


@dataclass(kw_only=True)
class PayloadConfig(Section):
    """Extra mass at the handle (a patient's arm, a test weight).

    Attributes
    ----------
    mass : float
        Mass added to the handle body (kg), at the handle's centre of mass; the handle's
        inertia tensor is kept.  On a bench (no handle body) the joint carries what it sees of
        that point mass in the coupled robot: ``m l1²`` on q1 (the elbow at l1 from the axis)
        and ``m (l3 + l5)²`` on q12 (the handle at l3 + l5 from the elbow along the coupler,
        which stays parallel to crank l2), added to the joint's armature, so a bench keeps
        the coupled robot's d11 / d22 with the payload (they are pose-independent for the
        parallelogram; d12 = (k0 + m l1 (l3 + l5)) sin(q12 − q1) is the coupling).
    """

    name: typing.ClassVar[str] = "payload"

    mass: float = 0.0

    def validate(self) -> None:
        """Raise :class:`ConfigError` on an invalid value."""
        super().validate()
        _positive("payload.mass", self.mass, allow_zero=True)

    def edit_spec(self, spec: mujoco.MjSpec) -> None:
        """Add :attr:`mass` to the ``handle`` body, or its share of inertia to a bench joint."""
        if self.mass <= 0:
            return
        handle = spec.body("handle")
        if handle is not None:
            handle.mass = handle.mass + self.mass
            return
        names = {j.name for j in spec.joints}
        if "q1" in names:
            spec.joint("q1").armature += self.mass * C.L1**2
        elif "q12" in names:
            spec.joint("q12").armature += self.mass * HANDLE_LEVER_ARM_M**2


@dataclass(kw_only=True)
class PhysicsConfig(Section):
    """Physics integration settings.

    Attributes
    ----------
    timestep : float
        Physics step (s), ``0 < timestep <=`` :data:`MAX_STABLE_TIMESTEP` (1 ms): above it the
        stiff loop closure of the coupled twin opens (its gap exceeds the 1e-5 m validity bound).
    """

    name: typing.ClassVar[str] = "physics"

    timestep: float = C.PHYSICS_TIMESTEP

    def validate(self) -> None:
        """Raise :class:`ConfigError` on a timestep that is not positive or above the bound."""
        super().validate()
        _positive("physics.timestep", self.timestep)
        if self.timestep > MAX_STABLE_TIMESTEP:
            raise ConfigError(
                f"physics.timestep = {self.timestep!r} s exceeds the stable bound "
                f"{MAX_STABLE_TIMESTEP} s: above it the closed chain's loop gap exceeds 1e-5 m "
                "(see twin.config.MAX_STABLE_TIMESTEP); valid: 0 < timestep <= "
                f"{MAX_STABLE_TIMESTEP} s"
            )

    def edit_spec(self, spec: mujoco.MjSpec) -> None:
        """The option's timestep."""
        spec.option.timestep = self.timestep

    def structure_key(self) -> tuple[Any, ...]:
        """The timestep: a batch steps every twin with one timestep."""
        return ("timestep", self.timestep)


@dataclass(kw_only=True)
class TwinConfig:
    """Complete configuration of a twin scene: one field per :class:`Section`.

    :meth:`apply` runs the sections' :meth:`Section.edit_spec` in field order (motor before
    friction: friction converts with the gear the motor section wrote).
    """

    motor: MotorConfig = field(default_factory=MotorConfig)
    friction: FrictionConfig = field(default_factory=FrictionConfig)
    driver: DriverConfig = field(default_factory=DriverConfig)
    encoder: EncoderConfig = field(default_factory=EncoderConfig)
    timing: TimingConfig = field(default_factory=TimingConfig)
    payload: PayloadConfig = field(default_factory=PayloadConfig)
    physics: PhysicsConfig = field(default_factory=PhysicsConfig)
    counterweight: CounterweightConfig = field(default_factory=lambda: CounterweightConfig())
    tilt: TiltConfig = field(default_factory=lambda: TiltConfig())
    patient: PatientConfig = field(default_factory=lambda: PatientConfig())

    # ------------------------------------------------------------------ sections
    @classmethod
    def section_types(cls) -> dict[str, type[Section]]:
        """Section name -> section class, in application order (computed once per class)."""
        return _field_types(cls)

    @classmethod
    def valid_keys(cls) -> list[str]:
        """Every dotted key ``section.field`` a config accepts."""
        return list(_valid_keys(cls))

    def sections(self) -> list[Section]:
        """The section objects, in application order."""
        return [getattr(self, name) for name in self.section_types()]

    def validate(self) -> None:
        """Validate every section (types first, then physical meaning)."""
        for name, kind in self.section_types().items():
            sec = getattr(self, name)
            if not isinstance(sec, kind):
                raise ConfigError(f"section {name!r} must be a {kind.__name__}, got {sec!r}")
            sec.validate()

    # ------------------------------------------------------------------ (de)serialisation
    def to_dict(self) -> dict[str, Any]:
        """Return the config as nested plain dicts (``dataclasses.asdict``'s result)."""
        out: dict[str, Any] = {}
        for name in self.section_types():
            values = _scalar_fields(getattr(self, name))
            if values is None:  # not a plain section: the general (slower) path
                return dataclasses.asdict(self)
            out[name] = values
        return out

    def clone(self) -> TwinConfig:
        """An independent copy (``copy.deepcopy``'s result: sections hold only scalars, so a
        shallow copy of each section is a deep copy)."""

        new = _shallow(self)
        for name in self.section_types():
            sec = getattr(self, name)
            if _scalar_fields(sec) is None or not hasattr(sec, "__dict__"):
                return copy.deepcopy(self)
            new.__dict__[name] = _shallow(sec)
        return new

    @classmethod
    def from_dict(cls, data: dict[str, Any], *, source: str = "<config>") -> TwinConfig:
        """Build a config from nested dicts; missing keys keep their defaults.

        Parameters
        ----------
        data : dict
            ``{section: {key: value}}``.
        source : str
            Where the data came from (a file name), named in every error.

        Raises
        ------
        ConfigError
            On an unknown section or key (the message lists the valid ones), a value of the wrong
            type (a bool that is not a bool, a non-numeric or non-finite number, a non-integer
            for an integer field) or a non-physical value; the message names source, section
            and key.
        """
        types = cls.section_types()
        if not isinstance(data, dict):
            raise ConfigError(f"{source}: a config must be a mapping of sections, got {data!r}")
        unknown = sorted(set(data) - set(types))
        if unknown:
            raise ConfigError(
                f"{source}: unknown section(s) {unknown} in the config; valid keys: {sorted(types)}"
            )
        kwargs: dict[str, Any] = {}
        for name, values in data.items():
            sec_cls = types[name]
            if not isinstance(values, dict):
                raise ConfigError(
                    f"{source}: section {name!r} must be a mapping of keys, got {values!r}"
                )
            ftypes = sec_cls.field_types()
            bad = sorted(set(values) - set(ftypes))
            if bad:
                raise ConfigError(
                    f"{source}: unknown key(s) {bad} in section {name!r}; valid keys: "
                    f"{sorted(ftypes)}"
                )
            try:
                checked = {k: _check_value(f"{name}.{k}", ftypes[k], v) for k, v in values.items()}
                if name == "patient" and "profile" in checked:  # a profile fills its fields
                    checked = PatientConfig.profile_fields(checked["profile"]) | checked
            except ConfigError as exc:
                raise ConfigError(f"{source}: {exc}") from None
            kwargs[name] = sec_cls(**checked)
        cfg = cls(**kwargs)
        try:
            cfg.validate()
        except ConfigError as exc:
            raise ConfigError(f"{source}: {exc}") from None
        return cfg

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> TwinConfig:
        """Read a config file: JSON (``.json``) or TOML (``.toml``), ``{section: {key: value}}``.

        Raises
        ------
        ConfigError
            If the file is missing or unreadable, not valid JSON/TOML, or has a bad entry (see
            :meth:`from_dict`; the message names the file).
        """
        path = Path(path)
        suffix = path.suffix.lower()
        if suffix not in (".json", ".toml"):
            raise ConfigError(f"{str(path)!r}: config files are .json or .toml, got {suffix!r}")
        try:
            text = path.read_text(encoding="utf-8")
        except OSError as exc:
            raise ConfigError(f"cannot read config file {str(path)!r}: {exc}") from None
        try:
            data = tomllib.loads(text) if suffix == ".toml" else json.loads(text)
        except (tomllib.TOMLDecodeError, json.JSONDecodeError) as exc:
            raise ConfigError(f"{str(path)!r} is not valid {suffix[1:].upper()}: {exc}") from None
        return cls.from_dict(data, source=str(path))

    def with_overrides(
        self, overrides: dict[str, Any], *, source: str = "<overrides>"
    ) -> TwinConfig:
        """A new config with dotted keys replaced: ``cfg.with_overrides({"payload.mass": 2.0})``.

        Raises
        ------
        ConfigError
            On an unknown dotted key (the valid ones are listed) or a bad value (as
            :meth:`from_dict`).
        """
        data = self.to_dict()
        if "patient.profile" in overrides:  # a new profile resets the drive to its values
            profile = overrides["patient.profile"]
            if isinstance(profile, str):
                drive = PatientConfig.profile_fields(profile, source=source)
                data["patient"] = {k: v for k, v in data["patient"].items() if k not in drive}
        for key, value in overrides.items():
            section, name = _split_key(key, self.valid_keys())
            data[section][name] = value
        return type(self).from_dict(data, source=source)

    def structure_key(self) -> tuple[Any, ...]:
        """Hashable key of what changes the compiled model's structure (its state sizes) or must
        be shared by twins stepped together (the timestep): configs with equal keys compile, for
        one scene, to models that differ only in values, so one ``mujoco.batch`` can step them.
        """
        return tuple(
            (name, sec.structure_key())
            for name, sec in zip(self.section_types(), self.sections(), strict=True)
            if sec.structure_key()
        )

    def apply(self, spec: mujoco.MjSpec) -> None:
        """Validate, then write every section into a model spec (before compilation).

        Raises
        ------
        ConfigError
            On an invalid value, or a model without a ``dcmotor`` actuator.
        """
        self.validate()
        for sec in self.sections():
            sec.edit_spec(spec)


def _split_key(key: Any, valid: list[str]) -> tuple[str, str]:
    if not isinstance(key, str) or key not in valid:
        raise ConfigError(f"unknown config key {key!r}; valid keys: {', '.join(valid)}")
    section, name = key.split(".", 1)
    return section, name


def parse_override(text: str) -> tuple[str, Any]:
    """Parse ``"section.key=value"`` (the value a JSON literal) into ``(key, value)``.

    ``parse_override("payload.mass=2")`` gives ``("payload.mass", 2.0)``: the value is converted to
    the field's type (a float field takes ``2``, an integer field refuses ``2.5``, a bool takes
    only ``true`` / ``false``).

    Raises
    ------
    ConfigError
        Without ``=``, for an unknown key (the valid keys are listed), or a value that is not a
        JSON literal of the field's type.
    """
    valid = TwinConfig.valid_keys()
    if not isinstance(text, str) or "=" not in text:
        raise ConfigError(
            f"override {text!r} must read 'section.key=value'; valid keys: {', '.join(valid)}"
        )
    key, raw = (s.strip() for s in text.split("=", 1))
    section, name = _split_key(key, valid)
    kind = TwinConfig.section_types()[section].field_types()[name]
    try:
        value = json.loads(raw)
    except json.JSONDecodeError:
        if kind is str:  # a bare word for a string field: patient.profile=spastic
            return key, raw
        raise ConfigError(
            f"override {text!r}: value {raw!r} is not a JSON literal (a number, true or false)"
        ) from None
    return key, _check_value(key, kind, value)


# ---------------------------------------------------------------------------- [phys] sections
#: Density of the counterweight (kg/m³): steel.
COUNTERWEIGHT_DENSITY: float = 7850.0
#: Height of the counterweight's cylinder (m); its radius follows from mass and density.
COUNTERWEIGHT_HEIGHT: float = 0.03


def _counterweight_radius(mass: float) -> float:
    return math.sqrt(mass / (COUNTERWEIGHT_DENSITY * math.pi * COUNTERWEIGHT_HEIGHT))


@dataclass(kw_only=True)
class CounterweightConfig(Section):
    """A counterweight on the coupler, behind the elbow (the coupler pin at the tip of crank l1).

    The coupler carries the handle ahead of the elbow; a mass ``m`` at ``distance`` ``s`` behind
    it, on the coupler's axis, lowers the off-diagonal term of the parallelogram's mass matrix,
    ``d12 = (k0 - m s l1) sin(q12 - q1)``, and cancels it at the balanced mass
    ``m s = k0 / l1`` (:func:`balancing_mass`; ``models/parallelogram/README.md``).  The diagonal
    terms grow by ``m l1²`` (d11) and ``m s² + I_cw`` (d22).

    On the coupled robot :meth:`edit_spec` adds a body ``counterweight`` (a steel cylinder) to
    the coupler.  On a bench it adds what that joint sees of it to the joint's armature (q1:
    ``m l1²``; q12: ``m s² + I_cw``), so a bench keeps the coupled robot's d11 / d22.

    Attributes
    ----------
    mass : float
        Counterweight mass (kg), >= 0; 0 means none.
    distance : float
        Distance behind the elbow along the coupler (m), > 0.
    """

    name: typing.ClassVar[str] = "counterweight"

    mass: float = 0.0
    distance: float = 0.1

    def validate(self) -> None:
        """Raise :class:`ConfigError` on a negative mass or a non-positive distance."""
        super().validate()
        _positive("counterweight.mass", self.mass, allow_zero=True)
        _positive("counterweight.distance", self.distance)
        if self.distance > 0.5:
            raise ConfigError(
                f"counterweight.distance = {self.distance} m is longer than the robot "
                "(valid: 0 < distance <= 0.5 m)"
            )

    @property
    def own_inertia(self) -> float:
        """Inertia of the cylinder about its own vertical axis (kg·m²): ``m r² / 2``."""
        return 0.5 * self.mass * _counterweight_radius(self.mass) ** 2 if self.mass > 0 else 0.0

    def edit_spec(self, spec: mujoco.MjSpec) -> None:
        """Add the counterweight body to the coupler, or its share of inertia to a bench joint."""
        if self.mass <= 0:
            return
        coupler = spec.body("coupler")
        if coupler is not None:
            r = _counterweight_radius(self.mass)
            h = COUNTERWEIGHT_HEIGHT
            body = coupler.add_body(name="counterweight", pos=[-self.distance, 0.0, 0.0])
            body.mass = self.mass
            body.ipos = [0.0, 0.0, 0.0]
            body.iquat = [1.0, 0.0, 0.0, 0.0]
            ixx = self.mass * (3 * r * r + h * h) / 12.0
            body.inertia = [ixx, ixx, self.own_inertia]
            body.explicitinertial = True
            body.add_geom(
                name="counterweight_visual",
                type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                size=[r, h / 2, 0],
                contype=0,
                conaffinity=0,
                group=2,
                density=0,
                rgba=[0.25, 0.25, 0.28, 1],
            )
            return
        names = {j.name for j in spec.joints}
        if "q1" in names:
            spec.joint("q1").armature += self.mass * C.L1**2
        elif "q12" in names:
            spec.joint("q12").armature += self.mass * self.distance**2 + self.own_inertia

    def structure_key(self) -> tuple[Any, ...]:
        """A counterweight body changes the body count of the coupled robot."""
        return ("counterweight", self.mass > 0)


def balancing_mass(distance: float, *, payload: float = 0.0) -> float:
    """Counterweight mass (kg) at ``distance`` m behind the elbow that makes d12 vanish.

    ``d12 = k0 sin(q12 - q1)`` with ``k0 = l1 (m_c a_c + (m_h + m_p) L_h) + l2 m_cl a_cl``
    (coupler of mass m_c, centre a_c ahead of the elbow; handle m_h plus payload m_p at L_h;
    closing link m_cl with centre a_cl along it, pinned at l2 on crank l2); the counterweight
    adds ``-m s l1 sin(q12 - q1)``, so ``m = k0 / (s l1)``.  ``k0`` is read off the compiled
    coupled robot (its reduced mass matrix at one configuration), so it follows the MJCF.

    Parameters
    ----------
    distance : float
        Counterweight distance ``s`` behind the elbow (m), > 0.
    payload : float
        Payload at the handle (kg), >= 0.

    Returns
    -------
    float
        The balancing mass (kg).
    """
    CounterweightConfig(mass=0.0, distance=distance).validate()
    _positive("payload", payload, allow_zero=True)
    return off_diagonal_coefficient(payload=payload) / (distance * C.L1)


def off_diagonal_coefficient(
    *, payload: float = 0.0, counterweight: float = 0.0, distance: float = 0.1
) -> float:
    """``k`` in ``d12 = k sin(q12 - q1)`` of the coupled robot (kg·m²), from ``mj_fullM``."""

    cfg = TwinConfig(
        payload=PayloadConfig(mass=payload),
        counterweight=CounterweightConfig(mass=counterweight, distance=distance),
    )
    spec = mujoco.MjSpec.from_file(str(scene_path("coupled")))
    cfg.apply(spec)
    m = spec.compile()
    d = mujoco.MjData(m)
    q1, q12 = 1.0, 0.5
    qpos = {"q1": q1, "q12": q12, "coupler_pin": q12 - q1, "closing_pin": q1 - q12}
    T = np.zeros((m.nv, 2))
    cols = {"q1": [1, 0], "q12": [0, 1], "coupler_pin": [-1, 1], "closing_pin": [1, -1]}
    for name, row in cols.items():
        j = m.joint(name).id
        d.qpos[m.jnt_qposadr[j]] = qpos[name]
        T[m.jnt_dofadr[j]] = row
    mujoco.mj_forward(m, d)
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, M)
    return float((T.T @ M @ T)[0, 1] / math.sin(q12 - q1))


@dataclass(kw_only=True)
class TiltConfig(Section):
    """Tilt of the robot's plane about the base x axis, so gravity loads the joints.

    The robot moves in its base xy plane (vertical joint axes).  Tilting that plane by ``angle``
    about the horizontal x axis (a patient-side mounting angle; +y side raised for a positive
    angle) is, in the robot's frame, gravity ``g (0, -sin a, -cos a)``; :meth:`edit_spec` sets
    that vector (magnitude kept from the model).  0 is the horizontal table of the article.

    Attributes
    ----------
    angle : float
        Tilt angle (rad), ``|angle| <= pi/2``.
    """

    name: typing.ClassVar[str] = "tilt"

    angle: float = 0.0

    def validate(self) -> None:
        """Raise :class:`ConfigError` outside [-pi/2, pi/2]."""
        super().validate()
        if not abs(self.angle) <= math.pi / 2:
            raise ConfigError(
                f"tilt.angle must lie in [-pi/2, pi/2] rad, got {self.angle!r} (a vertical plane "
                "is pi/2)"
            )

    def edit_spec(self, spec: mujoco.MjSpec) -> None:
        """Rotate the gravity vector into the tilted plane's frame."""
        g = math.sqrt(sum(float(v) ** 2 for v in spec.option.gravity))
        spec.option.gravity = [0.0, -g * math.sin(self.angle), -g * math.cos(self.angle)]


# ---------------------------------------------------------------------------- patient
#: The arm's MJCF (sources of every number in its README).
ARM_MODEL: Path = Path(__file__).resolve().parent.parent / "models" / "arm" / "arm.xml"


def _in_range(where: str, value: float, lo: float, hi: float, unit: str) -> None:
    if not lo <= value <= hi:
        raise ConfigError(f"{where} must lie in [{lo}, {hi}] {unit}, got {value!r}")


def _adopt_options(child: mujoco.MjSpec, parent: mujoco.MjSpec) -> None:
    """Give ``child`` the ``<option>`` values of ``parent`` before it is attached: MuJoCo keeps
    the parent's where they differ and warns ("Attach conflict", e.g. a physics timestep the
    twin's config set); the child's own values mean nothing once attached."""
    for name in dir(parent.option):
        if name.startswith("_"):
            continue
        value = getattr(parent.option, name)
        if callable(value):
            continue
        try:
            setattr(child.option, name, value)
        except (AttributeError, TypeError):
            pass


@dataclass(kw_only=True)
class PatientConfig(Section):
    """A patient's arm strapped to the handle (``models/arm/arm.xml``) and its neural drive.

    ``profile = "none"`` (the default) adds nothing: the twin without a patient is unchanged.
    Any other profile attaches the planar shoulder–elbow arm (six muscles) to the coupled scene
    with its shoulder at (``shoulder_x``, ``shoulder_y``) in the robot's base frame, at the
    handle's height, its hand tied to the handle by a stiff ``connect`` (its constraint
    stabilisation deadbeat at the physics step: :func:`twin.patient.cuff_solref`) through a
    massless cuff that carries a force sensor (the interaction force, a measured channel).  A
    profile (:data:`twin.patient.PROFILES`; ``--patient NAME``) is a name and a set of the drive
    fields below: a section that names a profile takes that profile's values for the drive fields
    it does not give, and ``--set patient.profile=NAME`` resets them to the profile's; the drive law
    (:class:`twin.patient.MuscleDrive`) is the same for all.

    Attributes
    ----------
    profile : str
        ``none``, ``relaxed``, ``spastic``, ``rigid``, ``weak``, ``assist``, ``resist`` or
        ``tremor`` (a label; the fields are the truth).
    shoulder_x, shoulder_y : float
        Shoulder position in the robot's base frame (m); the hand must reach the handle at the
        robot's home (the ellipse centre) within the arm's joint ranges.
    heading : float
        Direction of the arm frame's +x (the shoulder angle's zero: the patient's forward) in the
        base frame (rad); default -pi/2, facing the robot.
    strength : float
        Fraction of the muscles' peak isometric forces, (0, 2] (weak: 0.3).
    stiffness_shoulder, stiffness_elbow : float
        Passive joint stiffness (N·m/rad), >= 0.
    damping_shoulder, damping_elbow : float
        Passive joint damping (N·m·s/rad), >= 0.
    cocontraction : float
        Baseline excitation of all six muscles, [0, 1] (rigid).
    reflex_gain : float
        Gain of the elbow flexors' stretch reflex (excitation per optimal fibre length of dynamic
        stretch beyond the threshold, :func:`twin.patient.reflex_excitation`), [0, 50].
    reflex_threshold_angle : float
        Elbow flexion angle (rad) of the reflex's static threshold: a slow stretch (extension)
        past it is resisted; in the elbow's range [0, 2.618].
    reflex_mu : float
        Velocity sensitivity of the dynamic threshold (s; Feldman's mu), [0, 1].
    reflex_delay : float
        Reflex latency (s), [0, 0.2].
    nonneural_stiffness, nonneural_damping : float
        Non-neural (tissue) elbow stiffness (N·m/rad, [0, 20]) and damping (N·m·s/rad, [0, 5])
        added to the passive elbow's (a spastic grade's, :func:`twin.patient.ashworth_fields`).
    voluntary_force : float
        Hand force the patient means to apply along the path's direction of travel (N; < 0
        against it), |f| <= 200.
    tremor_amplitude : float
        Excitation amplitude of the tremor, [0, 1].
    tremor_frequency : float
        Tremor frequency (Hz), (0, 25].
    noise : float
        Std of the excitation noise per update (1), [0, 0.5].
    drive_period : float
        Period of the excitation updates (s), (0, 0.02] (the stage's substep interrupts).
    seed : int
        Seed of the tremor phases and the drive noise.
    """

    name: typing.ClassVar[str] = "patient"

    profile: str = "none"
    shoulder_x: float = 0.10
    shoulder_y: float = 0.78
    heading: float = -math.pi / 2
    strength: float = 1.0
    stiffness_shoulder: float = 2.0
    stiffness_elbow: float = 1.5
    damping_shoulder: float = 0.2
    damping_elbow: float = 0.15
    cocontraction: float = 0.0
    reflex_gain: float = 0.0
    reflex_threshold_angle: float = 1.8610
    reflex_mu: float = 0.25
    reflex_delay: float = 0.03
    nonneural_stiffness: float = 0.0
    nonneural_damping: float = 0.0
    voluntary_force: float = 0.0
    tremor_amplitude: float = 0.0
    tremor_frequency: float = 5.0
    noise: float = 0.0
    drive_period: float = 0.001
    seed: int = 0

    @classmethod
    def profile_fields(cls, profile: str, *, source: str = "") -> dict[str, Any]:
        """The drive fields of ``profile``: every field some profile sets, at this profile's
        value or the default (so a profile given without them, in a file or by ``--set
        patient.profile=NAME``, means its preset; geometry and passive fields are kept).

        Raises
        ------
        ConfigError
            For an unknown profile (the valid ones are listed).
        """

        if profile not in P.PROFILES:
            where = f"{source}: " if source else ""
            raise ConfigError(
                f"{where}patient.profile {profile!r} is not a profile; valid: {sorted(P.PROFILES)}"
            )
        default = cls()
        keys = sorted({k for preset in P.PROFILES.values() for k in preset})
        return {k: P.PROFILES[profile].get(k, getattr(default, k)) for k in keys}

    @property
    def enabled(self) -> bool:
        """True when the scene carries the arm (``profile != "none"``)."""
        return self.profile != "none"

    def validate(self) -> None:
        """Raise :class:`ConfigError` naming ``patient.KEY`` on a value the patient cannot mean."""

        super().validate()
        if self.profile not in P.PROFILES:
            raise ConfigError(
                f"patient.profile {self.profile!r} is not a profile; valid: {sorted(P.PROFILES)}"
            )
        if not self.enabled:
            default = PatientConfig()
            changed = [
                k
                for k in self.field_types()
                if k != "profile" and getattr(self, k) != getattr(default, k)
            ]
            if changed:
                raise ConfigError(
                    f"patient.{changed[0]} is set but patient.profile is 'none' (no arm); "
                    f"choose a profile, one of {sorted(p for p in P.PROFILES if p != 'none')}"
                )
            return
        _in_range("patient.strength", self.strength, 1e-3, 2.0, "(fraction of peak force)")
        for k in ("stiffness_shoulder", "stiffness_elbow", "damping_shoulder", "damping_elbow"):
            _positive(f"patient.{k}", getattr(self, k), allow_zero=True)
        # physiological ranges of the reflex and tissue parameters (twin.patient.ashworth_data
        # spans gain 0-~10, threshold 1.86-2.26 rad, mu 0.25 s, K 0.6-4.1 N m/rad)
        _in_range("patient.reflex_gain", self.reflex_gain, 0.0, 50.0, "(excitation per L0)")
        _in_range(
            "patient.reflex_threshold_angle",
            self.reflex_threshold_angle,
            0.0,
            2.617994,
            "rad (the elbow's range)",
        )
        _in_range("patient.reflex_mu", self.reflex_mu, 0.0, 1.0, "s")
        _in_range("patient.nonneural_stiffness", self.nonneural_stiffness, 0.0, 20.0, "N m/rad")
        _in_range("patient.nonneural_damping", self.nonneural_damping, 0.0, 5.0, "N m s/rad")
        _in_range("patient.cocontraction", self.cocontraction, 0.0, 1.0, "(excitation)")
        _in_range("patient.reflex_delay", self.reflex_delay, 0.0, 0.2, "s")
        _in_range("patient.voluntary_force", self.voluntary_force, -200.0, 200.0, "N")
        _in_range("patient.tremor_amplitude", self.tremor_amplitude, 0.0, 1.0, "(excitation)")
        _in_range("patient.tremor_frequency", self.tremor_frequency, 1e-3, 25.0, "Hz")
        _in_range("patient.noise", self.noise, 0.0, 0.5, "(excitation std)")
        _in_range("patient.drive_period", self.drive_period, 1e-4, 0.02, "s")
        _in_range("patient.heading", self.heading, -2 * math.pi, 2 * math.pi, "rad")
        if self.seed < 0:
            raise ConfigError(f"patient.seed must be a non-negative integer, got {self.seed!r}")
        home = (C.ELLIPSE_XC, C.ELLIPSE_YC)
        dist = math.dist(home, (self.shoulder_x, self.shoulder_y))
        lo, hi = abs(P.L_UPPER - P.L_FOREARM) + 0.02, P.L_UPPER + P.L_FOREARM - 0.01
        if not lo <= dist <= hi:
            raise ConfigError(
                f"patient.shoulder_x/shoulder_y = ({self.shoulder_x}, {self.shoulder_y}) m puts "
                f"the shoulder {dist:.3f} m from the handle's home {home} m; valid: {lo:.2f} to "
                f"{hi:.2f} m (the arm's reach)"
            )
        qs, _qe = (
            float(v) for v in P.arm_angles(home, (self.shoulder_x, self.shoulder_y), self.heading)
        )
        qs = (qs + math.pi) % (2 * math.pi) - math.pi
        if not (P.SHOULDER_RANGE[0] <= qs <= P.SHOULDER_RANGE[1]):
            raise ConfigError(
                f"patient.heading = {self.heading} rad with the shoulder at ({self.shoulder_x}, "
                f"{self.shoulder_y}) m needs a shoulder angle {qs:.3f} rad at the handle's home, "
                f"outside the arm's range {P.SHOULDER_RANGE} rad (face the patient to the robot)"
            )

    def arm_spec(self) -> mujoco.MjSpec:
        """The arm alone (``models/arm/arm.xml``) with this section's passive joints (the
        non-neural stiffness and damping added at the elbow) and ``strength``: what
        :meth:`edit_spec` attaches, and the passive-stretch bench (:mod:`twin.stretch`) moves."""
        arm = mujoco.MjSpec.from_file(str(ARM_MODEL))
        for jname, k, b in (
            ("shoulder", self.stiffness_shoulder, self.damping_shoulder),
            (
                "elbow",
                self.stiffness_elbow + self.nonneural_stiffness,
                self.damping_elbow + self.nonneural_damping,
            ),
        ):
            j = arm.joint(jname)
            j.stiffness = [k, 0.0, 0.0] if hasattr(j.stiffness, "__len__") else k
            j.damping = [b, 0.0, 0.0] if hasattr(j.damping, "__len__") else b
        for act in arm.actuators:
            act.gainprm[2] = act.gainprm[2] * self.strength
            act.biasprm[2] = act.biasprm[2] * self.strength
        return arm

    def edit_spec(self, spec: mujoco.MjSpec) -> None:
        """Attach the arm to a scene with a ``handle`` body (the bench has none: nothing)."""
        if not self.enabled:
            return

        handle = spec.body("handle")
        if handle is None:
            return
        arm = self.arm_spec()
        _adopt_options(arm, spec)  # the scene's physics settings: no attach conflict
        keys = [(key, list(key.qpos)) for key in spec.keys]  # attaching clears the keys' qpos
        frame = spec.worldbody.add_frame(
            pos=[self.shoulder_x, self.shoulder_y, P.HANDLE_HEIGHT],
            euler=[0.0, 0.0, self.heading],
        )
        frame.attach_body(arm.body("shoulder_base"), P.ARM_PREFIX, "")
        # the cuff: a massless body fixed to the handle; its force sensor reads what the handle
        # passes to the hand through the connect below
        site = next(s for s in spec.sites if s.name == "handle")
        grip = handle.add_body(name=P.ARM_PREFIX + "grip", pos=list(site.pos))
        grip.add_site(name=P.ARM_PREFIX + "grip", size=[0.006, 0, 0], group=4)
        spec.add_equality(
            name=P.ARM_PREFIX + "hand_cuff",
            type=mujoco.mjtEq.mjEQ_CONNECT,
            objtype=mujoco.mjtObj.mjOBJ_SITE,
            name1=P.ARM_PREFIX + "hand",
            name2=P.ARM_PREFIX + "grip",
            solref=list(P.cuff_solref(spec.option.timestep)),  # the physics section ran first
            solimp=list(P.CUFF_SOLIMP),
        )
        spec.add_sensor(
            name=P.ARM_PREFIX + "interaction_force",
            type=mujoco.mjtSensor.mjSENS_FORCE,
            objtype=mujoco.mjtObj.mjOBJ_SITE,
            objname=P.ARM_PREFIX + "grip",
        )
        qs, qe = P.arm_angles(
            (C.ELLIPSE_XC, C.ELLIPSE_YC), (self.shoulder_x, self.shoulder_y), self.heading
        )
        for key, qpos in keys:
            if qpos:  # the arm's joints come last in qpos (attached last to the world)
                key.qpos = [*qpos, float(qs), float(qe)]

    def structure_key(self) -> tuple[Any, ...]:
        """Whether the arm exists (its bodies, joints, muscles and sensor); empty without it, so
        the key of a twin without a patient is what it was before the section existed."""
        return ("arm", True) if self.enabled else ()
