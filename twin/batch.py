"""Many twins at once: ``mujoco.batch.Batch`` steps N copies of a scene on C threads.

:class:`BatchedPlant` implements :class:`twin.protocols.Plant` with a leading simulation axis:
``measure()`` returns ``(nsim, n_joints)``, ``apply`` takes ``(nsim, n_joints)`` (or one row for
all), ``readouts()`` returns ``(nsim, ...)`` arrays.  The one loop :func:`twin.loop.run_closed_loop`
drives it unchanged with any controller that broadcasts over a leading axis (the joint PID does);
:func:`split_record` turns the batched record into one :class:`~twin.record.RunRecord` per twin.
MuJoCo's batch is bit-identical to a loop over one ``MjData`` per simulation, so a batched sweep
gives exactly the numbers of sequential runs (tested).

Each twin may have its own :class:`~twin.config.TwinConfig` (payload, motor, friction, driver,
encoder values) as long as all share one :meth:`~twin.config.TwinConfig.structure_key` (the same
state sizes and timestep).  The scene is compiled once per structure; the twins' parameters are
written into copies of that model (no parse-and-compile per twin): 256 twins build in about 1 s
instead of 17.5 s, with 39 MB instead of 1.4 GB (``benchmarks/bench_batch.py``).
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import hashlib
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np
from mujoco import batch as mjbatch
from numpy.typing import ArrayLike, NDArray

from models import scene_path
from twin.config import TwinConfig
from twin.driver import (
    DRIVE_NORMAL,
    DRIVE_OPEN,
    DRIVE_SHORT,
    drive_voltage,
    driver_columns,
    is_saturated,
)
from twin.errors import ConfigError, ModelError, SimulationError
from twin.kinematics import forward, passive_angles
from twin.patient import arm_angles, patient_channels, sensor_force, stretch_velocity
from twin.plant import (
    MotorArrays,
    SceneLayout,
    coupling_torque,
    drive_gears,
    joint_inertias,
    motor_channels,
    read_channels,
    scene_spec,
    scene_versions,
)
from twin.record import split_record

__all__ = ["BatchedPlant", "physics_spec", "split_record"]

# Spec fields a config section may write, and the model arrays the compiler copies them to
# verbatim (spec element attribute, model array, how the element is found in the model).  Each
# twin's values are read from its configured spec and written into its copy of the compiled model
# where they differ from the template's; mj_setConst then recomputes the derived constants
# (subtree masses, invweight0, dof_M0, actuator_acc0, ...).  A section that writes anything else
# is caught by the one-off verification against a full compilation (those twins are then
# compiled in full).
_TRANSFER: dict[str, tuple[tuple[str, str], ...]] = {
    "bodies": (
        ("pos", "body_pos"),
        ("mass", "body_mass"),
        ("inertia", "body_inertia"),
        ("ipos", "body_ipos"),
        ("iquat", "body_iquat"),
        ("gravcomp", "body_gravcomp"),
    ),
    "actuators": (
        ("gear", "actuator_gear"),
        ("dynprm", "actuator_dynprm"),
        ("gainprm", "actuator_gainprm"),
        ("biasprm", "actuator_biasprm"),
        ("ctrlrange", "actuator_ctrlrange"),
        ("forcerange", "actuator_forcerange"),
        ("armature", "actuator_armature"),
        ("damping", "actuator_damping"),
    ),
    "joints": (
        ("damping", "dof_damping"),
        ("armature", "dof_armature"),
        ("frictionloss", "dof_frictionloss"),
        ("stiffness", "jnt_stiffness"),
    ),
}
_OPTION = ("timestep", "gravity", "wind", "density", "viscosity")
_OBJ = {
    "bodies": mujoco.mjtObj.mjOBJ_BODY,
    "actuators": mujoco.mjtObj.mjOBJ_ACTUATOR,
    "joints": mujoco.mjtObj.mjOBJ_JOINT,
}


def physics_spec(scene: str, config: TwinConfig, *, strip: bool = True) -> mujoco.MjSpec:
    """The scene's spec with ``config`` applied and its textures removed.

    Textures are visual only (a batched twin is never rendered) but dominate both the compile
    time (the builtin skybox: ~0.1 s) and the model's size (5 MB of 5.02 MB).
    """
    spec, _ = scene_spec(scene_path(scene))  # a copy of the file parsed once
    config.apply(spec)
    if not strip:
        return spec
    for tex in list(spec.textures):
        spec.delete(tex)
    for mat in spec.materials:
        mat.textures = [""] * len(mat.textures)
    return spec


def _spec_values(spec: mujoco.MjSpec) -> dict[tuple[str, str, str], NDArray[np.float64]]:
    """The transferable values of a configured spec, keyed (collection, element, attribute)."""
    out: dict[tuple[str, str, str], NDArray[np.float64]] = {}
    for coll, attrs in _TRANSFER.items():
        for i, el in enumerate(getattr(spec, coll)):
            name = el.name or f"#{i}"  # unnamed: cannot be found in the model, see _write
            for attr, _ in attrs:
                out[(coll, name, attr)] = np.array(getattr(el, attr), dtype=float).reshape(-1)
    for attr in _OPTION:
        out[("option", "", attr)] = np.array(getattr(spec.option, attr), dtype=float).reshape(-1)
    return out


class _Untransferable(Exception):
    """A changed value whose element cannot be found by name in the model."""


def _write(model: mujoco.MjModel, key: tuple[str, str, str], value: NDArray[np.float64]) -> None:
    coll, name, attr = key
    if coll == "option":
        arr = np.asarray(getattr(model.opt, attr))
        if arr.ndim == 0:
            setattr(model.opt, attr, float(value[0]))
        else:
            arr[:] = value[: arr.size].reshape(arr.shape)
        return
    target = dict(_TRANSFER[coll])[attr]
    i = -1 if name.startswith("#") else mujoco.mj_name2id(model, _OBJ[coll], name)
    if i < 0:
        raise _Untransferable(f"{coll} {name!r}")
    if coll == "joints" and target.startswith("dof_"):
        i = int(model.jnt_dofadr[i])
    row = getattr(model, target)[i]
    row = np.atleast_1d(row)
    getattr(model, target)[i] = value[: row.size].reshape(np.shape(getattr(model, target)[i]))


def _model_arrays(model: mujoco.MjModel) -> dict[str, NDArray[Any]]:
    out = {}
    for name in dir(model):
        if name.startswith("_") or name.startswith("tex_"):
            continue
        value = getattr(model, name, None)
        if isinstance(value, np.ndarray):
            out[name] = value
    for name in dir(model.opt):
        if not name.startswith("_"):
            value = getattr(model.opt, name)
            if isinstance(value, int | float | np.ndarray):
                out[f"opt.{name}"] = np.asarray(value)
    return out


def _differences(a: mujoco.MjModel, b: mujoco.MjModel) -> list[str]:
    """Names of the model arrays in which ``a`` and ``b`` differ (NaN equal to NaN)."""
    fa, fb = _model_arrays(a), _model_arrays(b)
    return sorted(
        n
        for n in fa
        if fa[n].shape != fb[n].shape or not np.array_equal(fa[n], fb[n], equal_nan=True)
    )


@dataclass
class _Template:
    """One compiled model per (scene, structure key), with the spec values it was compiled from."""

    layout: SceneLayout
    values: dict[tuple[str, str, str], NDArray[np.float64]]
    xml_hash: str
    scratch: mujoco.MjData
    verified: set[Any]
    compile_needed: set[Any]


#: Compiled templates, keyed (scene, versions of its files, structure key, textures); bounded
#: (oldest dropped beyond 16).
_TEMPLATES: dict[tuple[str, Any, Any, bool], _Template] = {}


def _template(scene: str, config: TwinConfig, textures: bool = False) -> _Template:
    key = (scene, scene_versions(scene_path(scene)), config.structure_key(), textures)
    tpl = _TEMPLATES.get(key)
    if tpl is None:
        spec = physics_spec(scene, config, strip=not textures)
        try:
            model = spec.compile()
        except Exception as exc:
            raise ModelError(f"cannot compile scene {scene!r}: {exc}") from exc
        xml_hash = hashlib.sha256(spec.to_xml().encode()).hexdigest()
        layout = SceneLayout.of(model, config)
        tpl = _Template(layout, _spec_values(spec), xml_hash, mujoco.MjData(model), set(), set())
        if len(_TEMPLATES) >= 16:
            _TEMPLATES.pop(next(iter(_TEMPLATES)))
        _TEMPLATES[key] = tpl
    return tpl


def _flat(config: TwinConfig | dict[str, Any]) -> dict[str, Any]:
    d = config if isinstance(config, dict) else config.to_dict()
    return {f"{sec}.{k}": v for sec, vals in d.items() for k, v in vals.items()}


def _twin_model(
    scene: str, config: TwinConfig, tpl: _Template
) -> tuple[mujoco.MjModel, frozenset[tuple[str, str, str]]]:
    """The template's model with ``config``'s values written in (no compilation)."""
    values = _spec_values(physics_spec(scene, config, strip=False))  # textures: no values
    changed = frozenset(k for k, v in values.items() if v.tobytes() != tpl.values[k].tobytes())
    if not changed:
        return tpl.layout.model, changed
    model = copy.copy(tpl.layout.model)
    for k in changed:
        _write(model, k, values[k])
    mujoco.mj_setConst(model, tpl.scratch)
    return model, changed


def _check_one_structure(configs: Sequence[TwinConfig]) -> None:
    """Every config of a batch has the first one's model structure (a batch differs in values
    only).

    Raises
    ------
    ConfigError
        Naming the first config that changes the structure.
    """
    key0 = configs[0].structure_key()
    for k, c in enumerate(configs[1:], start=1):
        if c.structure_key() != key0:
            raise ConfigError(
                f"config {k} changes the model structure ({c.structure_key()} vs {key0}); "
                "a batch needs configs that differ only in values (e.g. payload, "
                "friction values with friction enabled in all, one physics timestep)"
            )


def _twin_models(
    scene: str, configs: Sequence[TwinConfig], dicts: Sequence[dict[str, Any]], tpl: Any
) -> tuple[list[mujoco.MjModel], int]:
    """Each twin's model: the template's copy with the twin's values written in, checked once
    per set of changed keys against a full compilation (compiled in full where the transfer
    does not know a field); returns the models and how many were compiled in full."""
    base = _flat(tpl.layout.config)
    models: list[mujoco.MjModel] = []
    compiled = 0
    for c, cd in zip(configs, dicts, strict=True):
        try:
            model, changed = _twin_model(scene, c, tpl)
        except _Untransferable:
            models.append(physics_spec(scene, c).compile())
            compiled += 1
            continue
        flat = _flat(cd)
        vkey = (changed, frozenset(k for k, v in flat.items() if base.get(k) != v))
        if vkey in tpl.compile_needed:
            model = physics_spec(scene, c).compile()
            compiled += 1
        elif vkey[1] and vkey not in tpl.verified:
            ref = physics_spec(scene, c).compile()
            if _differences(model, ref):
                tpl.compile_needed.add(vkey)
                model = ref
                compiled += 1
            else:
                tpl.verified.add(vkey)
        models.append(model)
    if len(models) == 1 and models[0] is tpl.layout.model:
        # one twin: its own copy, so that an edit through .model (a renderer's or a
        # benchmark's option) never reaches the template later plants are built from
        models[0] = copy.copy(models[0])
    return models, compiled


def _twin_hash(xml_hash: str, config_dict: dict[str, Any]) -> str:
    """16 hex digits of SHA-256 of the template's physics MJCF hash and one twin's config."""
    text = xml_hash + json.dumps(config_dict, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _integrator_after_forward(model: mujoco.MjModel) -> Any:
    """The integrator of a step whose forward pass :meth:`BatchedPlant.readouts` already ran
    (one twin), or None where the step must run in full (forward-inverse comparison on, or an
    integrator without a separate entry point)."""
    integrators = {
        mujoco.mjtIntegrator.mjINT_EULER: mujoco.mj_Euler,
        mujoco.mjtIntegrator.mjINT_IMPLICIT: mujoco.mj_implicit,
        mujoco.mjtIntegrator.mjINT_IMPLICITFAST: mujoco.mj_implicit,
    }
    fwdinv = model.opt.enableflags & mujoco.mjtEnableBit.mjENBL_FWDINV
    return None if fwdinv else integrators.get(model.opt.integrator)


class BatchedPlant:
    """N twins of one scene, stepped together by ``mujoco.batch``.

    The scene is compiled once per model structure (:meth:`TwinConfig.structure_key`; cached
    across plants); each twin gets a copy of that compiled model with its own parameter values
    (payload, motor, friction, driver, ...) written into the model's arrays, followed by
    ``mj_setConst``.  The first time a given set of config keys differs from the template's, the
    copy is checked array by array against a full compilation of that twin's spec; should a
    config section edit a spec field the transfer does not know (``_TRANSFER``), twins with that
    set of keys are compiled in full instead (counted in :attr:`compiled`), so the result is
    never wrong, only slower.  The models carry no textures (visual only) unless ``textures``.

    A single run is a batch of one (``nsim == 1``): one ``MjData`` stepped by ``mj_step`` (the
    forward pass of :meth:`readouts` not repeated), the same arrays as rows of one; such a plant
    also offers :attr:`model`, :attr:`data` and :attr:`config` of its one twin (a renderer or a
    viewer draws that model, posed by :meth:`set_joint_angles`).

    Parameters
    ----------
    scene : str
        ``"coupled"`` or ``"bench"``.
    configs : sequence of TwinConfig
        One configuration per twin (its length is ``nsim``), all of one structure key.
    nthread : int
        Worker threads (0: one per CPU; unused by a batch of one).
    textures : bool
        Keep the scene's textures (a plant that is rendered); the physics is the same.

    Attributes
    ----------
    models : list of MjModel
        The model of each twin (twins without a changed value share the template's).
    model_hash : str
        Comma-separated per-twin hashes (16 hex) of the template's physics MJCF and the twin's
        config.

    Raises
    ------
    ConfigError
        If the configurations differ in model structure (the message names the first that does).
    """

    def __init__(
        self,
        scene: str,
        configs: Sequence[TwinConfig],
        *,
        nthread: int = 0,
        textures: bool = False,
    ) -> None:
        if len(configs) == 0:
            raise ConfigError("BatchedPlant needs at least one TwinConfig")
        configs = list(configs)
        _check_one_structure(configs)
        tpl = _template(scene, configs[0], textures)
        first = tpl.layout
        dicts = [c.to_dict() for c in configs]  # once per twin (flat values, hashes)
        models, compiled = _twin_models(scene, configs, dicts, tpl)
        self.models: list[mujoco.MjModel] = models
        #: Twins whose model had to be compiled in full (a section edits a field the transfer
        #: does not know); 0 for the shipped sections.
        self.compiled = compiled
        self._template = tpl
        self.scene = scene
        self.configs = configs
        #: Each twin's config as nested dicts (:meth:`TwinConfig.to_dict`, computed once; read
        #: only: the loop's record meta takes copies).
        self.config_dicts: list[dict[str, Any]] = dicts
        self.nsim = len(configs)
        self.joint_names = first.joint_names
        self.model_hash = ",".join(_twin_hash(tpl.xml_hash, cd) for cd in dicts)
        self._bind_state(nthread)
        self._integrate: Any = _integrator_after_forward(first.model)
        #: True while the one twin's MjData holds mj_forward of the current state and command
        #: (readouts() just ran): the next advance() then skips mj_step's repeat of it.
        #: Many twins: True while the batch's derived fields are mj_forward of the current state
        #: and commands (the tick's last step computed them: readouts() needs no forward).
        self._forward_done = self._fresh = False
        #: True when the fused tick (twin.fused) ran mj_forward at the current state and
        #: command, for the read-outs that follow it
        self._fused_forward = False
        #: Substeps advanced since the last readouts(), and between the last two (the tick's
        #: length as the loop steps it; 0 until learnt): the tick's last step of a batch then
        #: leaves the forward stages computed (Batch.step's stage), which readouts() reads ...
        self._since_read = self._tick_len = 0
        #: ... unless the commands change before the read-outs (a loop latching at the tick):
        #: then that forward would be wasted, and is not asked for again.  Not with a patient:
        #: the arm's stages read derived fields (grip sensor, sites) between the ticks, one
        #: substep behind the state after a step, as mj_step leaves them.
        self._acc_ok = self._acc_last = False  # set once the patient is known (below)
        self._per_twin_drive()
        self._handle_body = mujoco.mj_name2id(first.model, mujoco.mjtObj.mjOBJ_BODY, "handle")
        #: The patient's arm (None without one); per-twin shoulder position and heading.
        self.patient_index = first.patient_index
        self._acc_ok = self.patient_index is None
        if self.patient_index is not None:
            self._bind_patient(first.act_of)
        self._nwarn = len(tpl.scratch.warning.number)
        self._seen = np.zeros(self.nsim * self._nwarn, dtype=np.int64)
        self._key = mujoco.mj_name2id(first.model, mujoco.mjtObj.mjOBJ_KEY, "home")
        self._healthy = True  # no drive fault set: the driver law alone (see _latch)
        self.reset()

    def _bind_state(self, nthread: int) -> None:
        """The state arrays, as rows (nsim, ...): one twin's ``MjData`` viewed as a row of one
        (stepped by ``mj_step``, no batch machinery), or many twins' ``mujoco.batch.Batch``."""
        #: One twin: a single MjData stepped by ``mj_step`` (no batch machinery); many: one
        #: ``mujoco.batch.Batch``.  Either way the state is read and written as rows (nsim, ...).
        self._single = self.nsim == 1
        self._batch: Any = None
        if self._single:
            d = self.data = mujoco.MjData(self.models[0])
            self._qpos, self._qvel, self._act, self._ctrl = (
                d.qpos[None],
                d.qvel[None],
                d.act[None],
                d.ctrl[None],
            )
            self._qacc, self._qfrc_act, self._qfrc_pas, self._site_xpos = (
                d.qacc[None],
                d.qfrc_actuator[None],
                d.qfrc_passive[None],
                d.site_xpos[None],
            )
        else:
            model = self._template.layout.model
            # persistent: one MjData per twin (no state copied in and out at each call; 3-10 %
            # cheaper on the sweep's tick of a forward and three steps, bit-identical)
            b = self._batch = mjbatch.Batch(model, nsim=self.nsim, nthread=nthread, persistent=True)
            b.set_models(self.models)
            self._qpos, self._qvel, self._act, self._ctrl = (
                b.bind("qpos"),
                b.bind("qvel"),
                b.bind("act"),
                b.bind("ctrl"),
            )
            self._qacc, self._qfrc_act, self._qfrc_pas, self._site_xpos = (
                b.bind("qacc"),
                b.bind("qfrc_actuator"),
                b.bind("qfrc_passive"),
                b.bind("site_xpos"),
            )
        self._site_xpos = self._site_xpos.reshape(self.nsim, -1, 3)

    def _per_twin_drive(self) -> None:
        """The drive's values per twin: gear and joint inertia, motor, encoder, driver, the
        mountings, and the drive's state (faults and a supervisor's stop; see set_drive)."""
        first = self._template.layout
        # gear and joint inertia are values: per twin, shape (nsim, n_motors)
        scratch = mujoco.MjData(first.model)  # same structure: one scratch data for all twins
        self.index = dataclasses.replace(
            first.index,
            gear=np.stack([drive_gears(m, first.layouts) for m in self.models]),
            joint_inertia=np.stack(
                [joint_inertias(m, first.layouts, data=scratch) for m in self.models]
            ),
        )
        self._motor = MotorArrays.of(self.configs)
        # the driver the fault path's law needs (one shared config, or columns per twin)
        self._driver = driver_columns([c.driver for c in self.configs])
        # per twin and joint: encoder sign and motor mounting (twin.config direction_<joint>)
        self._enc_dir = np.stack([c.encoder.direction(self.joint_names) for c in self.configs])
        self._drv_dir = np.stack([c.driver.direction(self.joint_names) for c in self.configs])
        # the same values per twin as the compiled latch and encoder read them (twin.step_kernel)
        drivers = [c.driver for c in self.configs]
        self._drive_cols = tuple(
            np.array([float(getattr(d, k)) for d in drivers])
            for k in ("supply_voltage", "pwm_max", "deadzone")
        )
        self._resolution = np.array(
            [_resolution(int(c.encoder.counts_per_rev)) for c in self.configs]
        )
        self._pwm = np.zeros((self.nsim, len(self.joint_names)))
        self._reader: Any = None  # ChannelReader, built on the first readouts()
        # the drive's state per twin (faults and a supervisor's stop; see set_drive)
        self._pristine = list(self.models)
        self._pwm_in = np.zeros_like(self._pwm)
        self._stuck = np.full_like(self._pwm, np.nan)
        self._supply = np.ones_like(self._pwm)
        self._mode = np.zeros(self._pwm.shape, dtype=np.int64)

    def _bind_patient(self, act_of: Any) -> None:
        """The patient's arm per twin: shoulder position and heading, and the arrays its
        channels read (sensor data, site frames)."""
        pats = [c.patient for c in self.configs]
        self._shoulder = np.array([[p.shoulder_x, p.shoulder_y] for p in pats])
        self._heading = np.array([p.heading for p in pats])
        self._act_of: NDArray[np.intp] = act_of
        if self._single:
            self._sensordata = self.data.sensordata[None]
            self._site_xmat = self.data.site_xmat[None]
        else:
            b = self._batch
            self._sensordata, self._site_xmat = b.bind("sensordata"), b.bind("site_xmat")
        self._site_xmat = self._site_xmat.reshape(self.nsim, -1, 9)

    @classmethod
    def from_scene(
        cls, name: str, config: TwinConfig | None = None, *, textures: bool = False
    ) -> BatchedPlant:
        """A batch of one twin of a shipped scene (``"coupled"`` or ``"bench"``,
        :data:`models.SCENES`), ``config`` default :class:`TwinConfig()`."""
        return cls(name, [config if config is not None else TwinConfig()], textures=textures)

    def _one(self, what: str) -> None:
        if not self._single:
            raise AttributeError(f"{what}: a batch of {self.nsim} twins has one per twin")

    @property
    def model(self) -> mujoco.MjModel:
        """The one twin's model (a batch of one; a fault's edits included)."""
        self._one("model")
        return self.models[0]

    @property
    def config(self) -> TwinConfig:
        """The one twin's configuration (a batch of one)."""
        self._one("config")
        return self.configs[0]

    @property
    def layouts(self) -> list[Any]:
        """The drives: where each dcmotor keeps its joint and states
        (:func:`twin.plant.motor_layouts`)."""
        return self._template.layout.layouts

    @property
    def n_joints(self) -> int:
        """Number of actuated joints."""
        return len(self.joint_names)

    @property
    def geometry(self) -> Any:
        """The five-bar's link geometry (:class:`twin.kinematics.Geometry`)."""
        return self._template.layout.geometry

    def invalidate_forward(self) -> None:
        """Forget that the one twin's MjData holds the forward pass of the current state (call
        after writing :attr:`data` directly between :meth:`readouts` and :meth:`advance`)."""
        self._forward_done = self._fresh = self._fused_forward = False

    # ------------------------------------------------------------------ Plant protocol
    @property
    def template_model(self) -> mujoco.MjModel:
        """The compiled model every twin's model is a copy of (one structure: what a
        ``mujoco.batch.Batch`` of these twins is built on)."""
        return self._template.layout.model

    @property
    def timestep(self) -> float:
        """Physics step (s)."""
        return float(self._template.layout.model.opt.timestep)

    @property
    def is_coupled(self) -> bool:
        """True for the closed-chain robot."""
        return self.index.loop is not None

    def reset(self, q0: ArrayLike | None = None) -> None:
        """Reset every twin to ``home`` or to angles ``q0``: (n_joints,) or (nsim, n_joints) rad."""
        self._restore_drive()
        if self._single:
            m, d = self.models[0], self.data
            if self._key >= 0:
                mujoco.mj_resetDataKeyframe(m, d, self._key)
            else:
                mujoco.mj_resetData(m, d)
        else:
            self._batch.reset(keyframe=self._key, stage=mujoco.mjtStage.mjSTAGE_NONE)
        self._act[:] = 0.0
        self._ctrl[:] = 0.0
        self._pwm[:] = 0.0
        if q0 is not None:
            self._pose(q0)
        self._forward()
        self._forward_done = self._fresh = self._acc_last = self._fused_forward = False
        self._since_read = 0
        self._seen[:] = self._warning_counts()

    def _pose(self, q0: ArrayLike) -> None:
        """Write actuated angles ``q0`` (rad), the loop closed analytically, the patient's hand
        on the handle (elbow flexed), every velocity zero; no forward pass."""
        pins = self._template.layout.pins
        q = np.asarray(q0, dtype=float)
        try:
            q = np.broadcast_to(q, self._pwm.shape)
        except ValueError:
            raise ValueError(
                f"joint angles must be ({self.n_joints},) or {self._pwm.shape} values for "
                f"{self.joint_names}, got shape {q.shape}"
            ) from None
        if not np.all(np.isfinite(q)):
            raise ValueError(f"joint angles must be finite, got {q}")
        self._qpos[:, self.index.qadr] = q
        if pins:
            names = self.joint_names
            closed = passive_angles(q[:, names.index("q1")], q[:, names.index("q12")])
            self._qpos[:, pins["coupler_pin"]] = closed[:, 0]
            self._qpos[:, pins["closing_pin"]] = closed[:, 1]
            if self.patient_index is not None:
                hand = forward(q[:, names.index("q1")], q[:, names.index("q12")], self.geometry)
                qs, qe = arm_angles(hand, self._shoulder, self._heading)
                self._qpos[:, self.patient_index.qadr] = np.stack([qs, qe], axis=-1)
        self._qvel[:] = 0.0

    def set_joint_angles(self, q: ArrayLike) -> None:
        """Pose every twin at actuated angles ``q`` (rad; (n_joints,) or (nsim, n_joints)), the
        loop closed analytically, velocities zero, forward kinematics and dynamics recomputed
        (posing for a renderer or a viewer, replaying recorded angles)."""
        self._pose(q)
        self._forward()
        self._forward_done = self._fresh = self._fused_forward = False

    # ------------------------------------------------------------------ read-outs of the state
    def handle_xy(self) -> NDArray[np.float64]:
        """Handle position (m) in the base frame, shape (nsim, 2); NaN on the bench."""
        if self.index.handle < 0:
            return np.full((self.nsim, 2), np.nan)
        return self._site_xpos[:, self.index.handle, :2].copy()

    def loop_gap(self) -> NDArray[np.float64]:
        """Distance (m) between the two sites of the loop-closure pin, shape (nsim,); NaN on
        the bench."""
        if self.index.loop is None:
            return np.full(self.nsim, np.nan)
        s1, s2 = self.index.loop
        return np.linalg.norm(self._site_xpos[:, s1] - self._site_xpos[:, s2], axis=-1)

    def coupling_torque(self) -> NDArray[np.float64]:
        """Torque (N·m) beyond what each joint's own bench would need, shape (nsim, n_joints):
        the cross-coupling (:func:`twin.plant.coupling_torque`); needs forward dynamics at the
        current state (:meth:`readouts` or :meth:`set_joint_angles`)."""
        return coupling_torque(self.index, self._qacc, self._qfrc_act, self._qfrc_pas)

    def _forward(self) -> None:
        """mj_forward of every twin."""
        if self._single:
            mujoco.mj_forward(self.models[0], self.data)
        else:
            self._batch.forward()

    def _warning_counts(self) -> NDArray[np.int64]:
        """MuJoCo's warning counters, twin after twin, shape (nsim * n_warnings,)."""
        if self._single:
            return self.data.warning.number
        return self._batch.warning[..., 1].reshape(-1)

    def _set_models(self) -> None:
        """Hand the twins' (edited) models to the stepper (one twin: stepped with models[0])."""
        self._forward_done = self._fresh = self._fused_forward = False
        if not self._single:
            self._batch.set_models(self.models)

    def measure(self) -> NDArray[np.float64]:
        """Encoder angles (rad), shape (nsim, n_joints)."""
        return _kernels().encoder_angles(  # quantize(direction * q), twin by twin
            self._qpos, self.index.qadr, self._enc_dir, self._resolution
        )

    def joint_state(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """True angles (rad) and velocities (rad/s) of the actuated joints, shape
        (nsim, n_joints) each (:meth:`twin.batch.BatchedPlant.joint_state`)."""
        return self._qpos[:, self.index.qadr].copy(), self._qvel[:, self.index.dadr].copy()

    def latched_command(self) -> NDArray[np.float64]:
        """The PWM command (counts) the driver holds now, as last latched by :meth:`apply`,
        shape (nsim, n_joints) (a copy)."""
        return self._pwm_in.copy()

    def apply(self, pwm: ArrayLike) -> None:
        """Latch PWM commands (counts), shape (nsim, n_joints) or (n_joints,) for all twins."""
        u = np.asarray(pwm, dtype=float)
        if u.shape == self._pwm_in.shape and self._healthy:  # one compiled pass
            self._forward_done = self._fresh = self._fused_forward = False
            if not self._latch_law(u):
                raise ValueError(f"PWM command must be finite, got {u}")
            return
        if not math.isfinite(u.sum()) and not np.all(np.isfinite(u)):  # one sum first
            raise ValueError(f"PWM command must be finite, got {u}")
        try:
            self._pwm_in[:] = u
        except ValueError:
            raise ValueError(
                f"expected PWM commands of shape {self._pwm.shape} or ({self._pwm.shape[1]},) "
                f"for {self.joint_names}, got {u.shape}"
            ) from None
        self._latch()

    def _latch_law(self, u: NDArray[np.float64]) -> bool:
        """The healthy driver's law (:func:`twin.driver.pwm_to_voltage`, exactly) of commands
        ``u`` (nsim, n_joints) latched into the drive and the motors' controls; False (nothing
        written) if a command is not finite."""
        return bool(
            _kernels().latch(
                u,
                self._pwm_in,
                self._pwm,
                self._ctrl,
                self.index.actuators,
                self._drv_dir,
                *self._drive_cols,
            )
        )

    def _latch(self) -> None:
        self._forward_done = self._fresh = self._fused_forward = False
        if self._healthy:  # no drive fault: the law alone (drive_voltage's result, exactly)
            self._latch_law(self._pwm_in)
            return
        self._pwm[:], volts = drive_voltage(
            self._pwm_in, self._stuck, self._supply, self._mode, self._driver
        )
        self._ctrl[:, self.index.actuators] = self._drv_dir * volts  # motor mounting

    # ------------------------------------------------------------------ faults and stops
    # The drive state and the model edits of faults and stops, per twin (rows (nsim, n_joints)).
    def _restore_drive(self) -> None:
        if any(m is not p for m, p in zip(self.models, self._pristine, strict=True)):
            self.models = list(self._pristine)
            self._set_models()
        self._pwm_in[:] = 0.0
        self._stuck[:] = np.nan
        self._supply[:] = 1.0
        self._mode[:] = DRIVE_NORMAL
        self._healthy = True
        self._forward_done = self._fresh = self._fused_forward = False

    def _own_model(self, i: int) -> mujoco.MjModel:
        if self.models[i] is self._pristine[i]:
            self.models[i] = copy.copy(self._pristine[i])
        return self.models[i]

    def set_drive(
        self,
        *,
        stuck: ArrayLike | None = None,
        supply: ArrayLike | None = None,
        mode: ArrayLike | None = None,
    ) -> None:
        """:meth:`twin.batch.BatchedPlant.set_drive` for every twin: arrays (nsim, n_joints) or
        (n_joints,) for all twins."""
        shape = self._pwm.shape
        if stuck is not None:
            self._stuck[:] = np.broadcast_to(np.asarray(stuck, dtype=float), shape)
        if supply is not None:
            self._supply[:] = np.broadcast_to(np.asarray(supply, dtype=float), shape)
        if mode is not None:
            new = np.broadcast_to(np.asarray(mode, dtype=np.int64), shape)
            if not np.all(np.isin(new, (DRIVE_NORMAL, DRIVE_OPEN, DRIVE_SHORT))):
                raise ValueError(f"drive modes are 0 (normal), 1 (open), 2 (short), got {new}")
            opened = (new == DRIVE_OPEN) != (self._mode == DRIVE_OPEN)
            acts = self.index.actuators
            for i in np.flatnonzero(opened.any(axis=1)):
                m = self._own_model(int(i))
                m.actuator_gainprm[acts, 1] = np.where(
                    new[i] == DRIVE_OPEN, 0.0, self._pristine[i].actuator_gainprm[acts, 1]
                )
                if self.index.current is not None:
                    cur = self.index.current[opened[i] & (new[i] == DRIVE_OPEN)]
                    act = self._act[i].copy()
                    act[cur] = 0.0
                    self._act[i] = act
            if opened.any():
                self._set_models()
            self._mode[:] = new
        self._healthy = bool(
            np.all(np.isnan(self._stuck))
            and np.all(self._supply == 1.0)
            and np.all(self._mode == DRIVE_NORMAL)
        )
        self._latch()

    def set_payload(self, mass: ArrayLike) -> None:
        """:meth:`twin.batch.BatchedPlant.set_payload` per twin: ``mass`` (kg) a number for all
        twins or (nsim,) values, NaN leaving a twin's payload as it is."""
        if self._handle_body < 0:
            return
        b = self._handle_body
        masses = np.broadcast_to(np.asarray(mass, dtype=float), (self.nsim,))
        scratch = self._template.scratch
        for i in np.flatnonzero(~np.isnan(masses)):
            m = self._own_model(int(i))
            base = self._pristine[i].body_mass[b] - float(self.configs[i].payload.mass)
            m.body_mass[b] = base + masses[i]
            mujoco.mj_setConst(m, scratch)
        self._set_models()

    def drive_signals(self) -> dict[str, NDArray[np.float64]]:
        """Current (A), bus voltage (V) and output torque (N·m) per twin and motor, shape
        (nsim, n_motors) (:meth:`twin.batch.BatchedPlant.drive_signals`)."""
        ix = self.index
        bus = self._supply * self._drive_cols[0][:, None]  # the nominal supply of each twin
        if ix.current is not None:  # the winding's current is a state: read it (no formulas)
            current = self._act[:, ix.current]
            return {
                "current": current,
                "supply_voltage": bus,
                "motor_torque": self._motor.motor_constant * ix.gear * current,
            }
        mc = motor_channels(
            ix,
            self._motor,
            qvel=self._qvel,
            act=self._act,
            ctrl=self._ctrl,
            open_=self._mode == DRIVE_OPEN,
        )
        return {
            "current": mc["current"],
            "supply_voltage": bus,
            "motor_torque": mc["motor_torque"],
        }

    def advance(self, nstep: int) -> None:
        """Step every twin ``nstep`` times with the latched voltages.

        Raises
        ------
        SimulationError
            On a failed twin, any new MuJoCo warning or a non-finite state (naming the twins).
        """
        if self._single:
            self._step_one(nstep)
        else:
            self._since_read += nstep
            last = self._acc_ok and self._since_read == self._tick_len  # readouts() next
            self._fresh = self._acc_last = False
            try:  # the tick's last: forward at the new state, in the same call (bit-identical)
                self._batch.step(nstep=nstep, stage=_ACC if last else _NONE)
            except mjbatch.SimulationError as exc:
                raise SimulationError(f"twins {list(exc.ids)} failed: {exc}") from exc
            self._fresh = self._acc_last = last
        self.check_state()

    def check_state(self) -> None:
        """Raise :class:`SimulationError` on a new MuJoCo warning (naming the twins and the
        warnings) or a non-finite state; otherwise nothing (the check after every advance)."""
        counts = self._warning_counts()
        if _kernels().state_check(counts, self._seen, self._qpos, self._qvel) == 0:
            return  # no new warning, a finite state (one compiled pass; else say which)
        if (counts != self._seen).any():
            grew = np.flatnonzero(counts > self._seen)
            self._seen[:] = counts
            if grew.size:
                sims = sorted({int(i) // self._nwarn for i in grew})
                names = sorted({mujoco.mjtWarning(int(i) % self._nwarn).name for i in grew})
                raise SimulationError(f"MuJoCo warning(s) {names} in twins {sims}")
        if not math.isfinite(self._qpos.sum() + self._qvel.sum()) and not (
            np.all(np.isfinite(self._qpos)) and np.all(np.isfinite(self._qvel))
        ):  # the sums are finite unless a value is not (or they overflow: then look closer)
            raise SimulationError("non-finite state")

    def fused_stepping(self) -> dict[str, Any] | None:
        """What the fused tick (:mod:`twin.fused`) steps and latches with, in place: the one
        twin's state views, encoder, driver law and warning counters by slot name
        (:data:`twin.fused_kernel.SLOT`), the model's and data's addresses and the integrator
        of a first step after the read-outs' forward pass (its C name, or None); None for many
        twins (``mujoco.batch`` steps them in its threads), a drive fault (its law is Python's)
        or currents that are not a state (no winding inductance: read by formulas).

        The arrays are the plant's own and stay bound for its life (the driver's latch and the
        state check write and read them in place)."""
        ix = self.index
        if not self._single or not self._healthy or ix.current is None:
            return None
        names = {
            mujoco.mj_Euler: "mj_Euler",
            mujoco.mj_implicit: "mj_implicit",
        }
        w = self.data.warning
        return {
            "arrays": {
                "qpos": self._qpos,
                "qvel": self._qvel,
                "act": self._act,
                "ctrl": self._ctrl,
                "pwm_in": self._pwm_in,
                "pwm": self._pwm,
                "seen": self._seen,
                "qadr": ix.qadr,
                "enc_dir": self._enc_dir,
                "resolution": self._resolution,
                "actuators": ix.actuators,
                "drv_dir": self._drv_dir,
                "supply": self._supply,
                "nominal": self._drive_cols[0],
                "pwm_max": self._drive_cols[1],
                "deadzone": self._drive_cols[2],
                "cur_idx": ix.current,
            },
            "warnings": (w.lastinfo.ctypes.data, len(w.number)),
            "data": self.data._address,
            "integrate": None if self._integrate is None else names[self._integrate],
        }

    @property
    def healthy(self) -> bool:
        """No drive fault and no stop mode set (the driver's law alone latches)."""
        return self._healthy

    def fused_stepped(self, forward_done: bool, forwarded: bool) -> None:
        """After the fused tick stepped or latched (``forward_done``: whether the read-outs'
        forward pass still stands, i.e. it did neither); ``forwarded``: it ran ``mj_forward``
        at the state and command it left (the next :meth:`readouts` does not repeat it)."""
        self._forward_done = self._forward_done and forward_done
        self._fresh = self._fresh and forward_done
        self._fused_forward = forwarded

    @property
    def forward_done(self) -> bool:
        """Whether the one twin's data holds the forward pass of its state and command (the
        read-outs ran it; the next step skips its repeat)."""
        return self._forward_done

    def _step_one(self, nstep: int) -> None:
        """``mj_step(m, d, nstep)`` of the one twin, less the forward pass readouts() just ran."""
        m, d = self.models[0], self.data
        if self._forward_done and nstep >= 1:
            # readouts() ran mj_forward at this very state and command: mj_step's own first
            # forward would compute the same values (the solver's warm start changes only in
            # the integrator), so finish that step (checks, integrator) and step the rest
            mujoco.mj_checkPos(m, d)
            mujoco.mj_checkVel(m, d)
            mujoco.mj_checkAcc(m, d)
            self._integrate(m, d)
            nstep -= 1
        self._forward_done = self._fresh = self._fused_forward = False
        if nstep:
            mujoco.mj_step(m, d, nstep)

    # ------------------------------------------------------------------ the patient's arm
    def _need_patient(self) -> Any:
        if self.patient_index is None:
            raise ModelError("these twins have no patient (patient.profile = 'none')")
        return self.patient_index

    def patient_state(self) -> dict[str, NDArray[np.float64]]:
        """The arms now, shape (nsim, ...): joint angles ``q`` (rad), velocities ``qd``
        (rad/s), muscle ``stretch_velocity`` (L0/s, :func:`twin.patient.stretch_velocity`) and,
        for one twin, ``fibre_length`` (L0); ``q`` and ``qd`` are views of the state."""
        ix = self._need_patient()
        q, qd = self._qpos[:, ix.qadr], self._qvel[:, ix.dadr]
        if self._single:  # one compiled pass (the drive's hot path: 20 times per tick)
            flen, vel = ix.arm_muscle_state(q[0], qd[0])
            return {"q": q, "qd": qd, "stretch_velocity": vel[None], "fibre_length": flen[None]}
        return {"q": q, "qd": qd, "stretch_velocity": stretch_velocity(ix, q, qd)}

    def interaction_force_sensor(self) -> NDArray[np.float64]:
        """The grips' force sensors now (N, base frame xy), shape (nsim, 2)."""
        ix = self._need_patient()
        return sensor_force(ix, self._sensordata, self._site_xmat)

    def motor_state(self) -> dict[str, NDArray[np.float64]]:
        """Voltage (V), current (A), temperature (°C), output torque (N·m), shape (nsim, n)."""
        return motor_channels(
            self.index, self._motor, qvel=self._qvel, act=self._act, ctrl=self._ctrl
        )

    def apply_muscles(self, excitation: ArrayLike) -> None:
        """Set the muscles' excitations, shape (nsim, 6) or (6,) for all twins."""
        ix = self._need_patient()
        self._forward_done = self._fresh = self._fused_forward = False
        self._ctrl[:, ix.muscles] = np.broadcast_to(
            np.asarray(excitation, dtype=float), (self.nsim, 6)
        )

    def muscle_peak_force(self) -> NDArray[np.float64]:
        """Peak isometric force of each muscle of each twin (N), shape (nsim, 6)."""
        ix = self._need_patient()
        return np.stack([m.actuator_gainprm[ix.muscles, 2] for m in self.models])

    def readouts(self) -> dict[str, NDArray[np.float64]]:
        """Record channels of every twin, shape (nsim, ...), at the current state (one compiled
        pass, :class:`twin.readout_kernel.ChannelReader`)."""
        if self._fused_forward:  # the fused tick ran mj_forward at this state and command
            self._fused_forward = False
        elif self._single or not self._fresh:
            self._forward()
            if self._acc_last:  # the commands changed since the tick's last step computed it
                self._acc_ok = False
        self._forward_done = self._single and self._integrate is not None
        self._acc_last = False
        if self._since_read:
            self._tick_len, self._since_read = self._since_read, 0
        out = self._robot_channels()
        ix = self.patient_index
        if ix is not None:
            out.update(
                patient_channels(
                    ix,
                    qpos=self._qpos,
                    qvel=self._qvel,
                    ctrl=self._ctrl,
                    act=self._act,
                    qfrc_actuator=self._qfrc_act,
                    sensordata=self._sensordata,
                    site_xmat=self._site_xmat,
                    site_xpos=self._site_xpos,
                    handle=self.index.handle,
                    heading=self._heading.reshape(-1, 1)[:, 0],
                    act_of=self._act_of,
                )
            )
        return out

    def _robot_channels(self) -> dict[str, NDArray[np.float64]]:
        open_ = self._mode == DRIVE_OPEN
        if not open_.any():  # one compiled pass (the formulas of read_channels)
            if self._reader is None:
                from twin.readout_kernel import ChannelReader

                self._reader = ChannelReader(
                    self.index,
                    self._motor,
                    [c.driver.pwm_max for c in self.configs],
                    single=False,
                )
            return self._reader.read(
                self._qpos,
                self._qvel,
                self._act,
                self._ctrl,
                self._qacc,
                self._qfrc_act,
                self._qfrc_pas,
                self._site_xpos,
                self._pwm,
            )
        saturated = is_saturated(self._pwm, self._driver)
        return read_channels(
            self.index,
            self._motor,
            pwm=self._pwm,
            saturated=saturated,
            qpos=self._qpos,
            qvel=self._qvel,
            act=self._act,
            ctrl=self._ctrl,
            qacc=self._qacc,
            qfrc_actuator=self._qfrc_act,
            qfrc_passive=self._qfrc_pas,
            site_xpos=self._site_xpos,
            open_=open_,
        )


@functools.cache
def _kernels() -> Any:
    """The compiled latch, encoder and state check (:mod:`twin.step_kernel`), imported on first
    use: numba's import is not paid by a process that only poses a plant."""
    from twin import step_kernel

    return step_kernel


#: Batch.step's stages: none, or mj_forward at the new state (mjSTAGE_ACC).
_NONE, _ACC = int(mujoco.mjtStage.mjSTAGE_NONE), int(mujoco.mjtStage.mjSTAGE_ACC)


def _resolution(counts_per_rev: int) -> float:
    """An encoder's resolution (rad per count), as :func:`twin.encoder.quantize` computes it;
    0 for an ideal encoder (``counts_per_rev`` 0: the angle unchanged)."""
    return 0.0 if counts_per_rev == 0 else 2.0 * np.pi / counts_per_rev
