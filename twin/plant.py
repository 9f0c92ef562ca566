"""The MuJoCo scenes: loading (parse and compile caches), the drives' layout, the read-out
formulas.

The plant itself, for both MJCF scenes (the coupled closed-chain robot ``"coupled"`` and the
single-actuator bench ``"bench"``), one twin or many, is :class:`twin.batch.BatchedPlant`; it
reads a compiled scene's structure through :class:`SceneLayout`.
"""

from __future__ import annotations

import copy
import hashlib
import json
import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from twin.config import TwinConfig
from twin.driver import (
    DRIVE_NORMAL,
    DRIVE_OPEN,
    DRIVE_SHORT,
)
from twin.errors import ModelError, SimulationError
from twin.kinematics import Geometry, passive_angles
from twin.patient import (
    PatientIndex,
)

__all__ = [
    "DRIVE_NORMAL",
    "DRIVE_OPEN",
    "DRIVE_SHORT",
    "ModelError",
    "SceneLayout",
    "SimulationError",
]


def axis_inertia(m: mujoco.MjModel, joint: int) -> float:
    """Inertia (kg·m²) of the joint's own body about the joint axis (children excluded)."""
    b = int(m.jnt_bodyid[joint])
    flat = np.zeros(9)
    mujoco.mju_quat2Mat(flat, m.body_iquat[b])
    R = flat.reshape(3, 3)
    axis = m.jnt_axis[joint]
    inertia = R @ np.diag(m.body_inertia[b]) @ R.T
    d = m.body_ipos[b] - m.jnt_pos[joint]
    perp = d - axis * (d @ axis)
    return float(axis @ inertia @ axis + m.body_mass[b] * (perp @ perp))


def drive_gears(m: mujoco.MjModel, layouts: list[_MotorLayout]) -> NDArray[np.float64]:
    """Gear ratio of each drive of a compiled model."""
    return np.array([m.actuator_gear[lay.actuator, 0] for lay in layouts])


def drive_inertias(m: mujoco.MjModel, layouts: list[_MotorLayout]) -> NDArray[np.float64]:
    """Inertia of each drive's own body about its axis (kg·m²): crank body + dof armature +
    reflected rotor (``gear**2 * J_rotor``), the links it carries excluded."""
    return np.array(
        [
            axis_inertia(m, lay.joint)
            + m.dof_armature[lay.dadr]
            + m.actuator_gear[lay.actuator, 0] ** 2 * m.actuator_armature[lay.actuator]
            for lay in layouts
        ]
    )


#: A pose inside the coupled robot's workspace (q1, q12 in rad) where the constant diagonal terms
#: of its mass matrix are read (any closed pose gives the same values).
_INERTIA_POSE: tuple[float, float] = (0.7, 0.5)


def joint_inertias(
    m: mujoco.MjModel,
    layouts: list[_MotorLayout],
    *,
    data: mujoco.MjData | None = None,
) -> NDArray[np.float64]:
    """The inertia each actuated joint's own bench carries (kg·m²): ``d_jj`` of the joint.

    On the coupled robot: the constant diagonal terms d11 (q1) and d22 (q12) of the
    parallelogram's mass matrix over (q1, q12), ``Tᵀ M T`` with the loop's velocity map ``T``
    (``coupler_pin = q12 − q1``, ``closing_pin = q1 − q12``), reflected rotors, payload and
    counterweight included: the benches (``models.bench_scene`` with the same
    ``twin.config.PayloadConfig`` / ``CounterweightConfig``) carry the same d11 / d22, so
    coupled − bench is the cross-coupling alone (d12 q̈ and the velocity products).  On a
    single-joint scene: ``M[0, 0]``.

    Parameters
    ----------
    m : MjModel
    layouts : list
        The drives of ``m``.
    data : MjData, optional
        Scratch data of a model of the same structure (overwritten); default a new one.
    """
    d = mujoco.MjData(m) if data is None else data
    names = [m.joint(lay.joint).name for lay in layouts]
    cols = {
        "q1": [1.0, 0.0],
        "q12": [0.0, 1.0],
        "coupler_pin": [-1.0, 1.0],
        "closing_pin": [1.0, -1.0],
    }
    pins = [n for n in PASSIVE_PINS if mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n) >= 0]
    d.qvel[:] = 0.0
    if pins:
        if sorted(names) != ["q1", "q12"]:
            raise ModelError(f"a closed chain needs drives q1 and q12, got {names}")
        T = np.zeros((m.nv, 2))
        for name, row in cols.items():
            T[m.jnt_dofadr[m.joint(name).id]] = row
        q1, q12 = _INERTIA_POSE
        d.qpos[:] = m.qpos0
        d.qpos[m.jnt_qposadr[m.joint("q1").id]] = q1
        d.qpos[m.jnt_qposadr[m.joint("q12").id]] = q12
        coupler, closing = passive_angles(q1, q12)
        d.qpos[m.jnt_qposadr[m.joint("coupler_pin").id]] = coupler
        d.qpos[m.jnt_qposadr[m.joint("closing_pin").id]] = closing
        T = T[:, [("q1", "q12").index(n) for n in names]]
    else:
        T = np.zeros((m.nv, len(layouts)))
        for k, lay in enumerate(layouts):
            T[lay.dadr, k] = 1.0
        d.qpos[:] = m.qpos0
    mujoco.mj_kinematics(m, d)
    mujoco.mj_comPos(m, d)
    mujoco.mj_crb(m, d)
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, M)
    return np.diag(T.T @ M @ T).copy()


@dataclass(frozen=True)
class _MotorLayout:
    """Where one dcmotor keeps its activation states."""

    actuator: int
    joint: int
    qadr: int
    dadr: int
    temp: int | None
    lugre: int | None
    current: int | None


#: Passive pin names of the coupled robot (closed analytically by :meth:`set_joint_angles`).
PASSIVE_PINS: tuple[str, str] = ("coupler_pin", "closing_pin")


def check_warnings(data: mujoco.MjData, seen: NDArray[np.int64]) -> None:
    """Raise :class:`SimulationError` if any MuJoCo warning counter grew past ``seen``.

    ``seen`` is updated in place, so the check can be repeated.
    """
    counts = data.warning.number
    if not (counts != seen).any():  # the common case, one comparison
        return
    grew = np.flatnonzero(counts > seen)
    seen[:] = counts
    if grew.size:
        names = [mujoco.mjtWarning(int(i)).name for i in grew]
        raise SimulationError(f"MuJoCo warning(s) {names} at t = {data.time:.6f} s")


#: A model file's version: (path, modification time in ns, size in bytes).
FileStat = tuple[str, int, int]
#: Parsed scene files (path, versions of every file it reads) -> (spec, canonical XML of the
#: unconfigured scene).
_PARSED: dict[tuple[str, tuple[FileStat, ...]], tuple[mujoco.MjSpec, str]] = {}
#: Compiled models (path, file versions, config JSON) -> (model, hash); bounded, oldest dropped.
_COMPILED: dict[tuple[str, tuple[FileStat, ...], str], tuple[mujoco.MjModel, str]] = {}
_COMPILED_MAX = 8
#: Scene path -> (the files it reads, their versions when they were listed).
_READS: dict[str, tuple[tuple[Path, ...], tuple[FileStat, ...]]] = {}


def _stats(files: tuple[Path, ...]) -> tuple[FileStat, ...]:
    out = []
    for f in files:
        try:
            st = f.stat()
        except OSError:  # a listed file removed: a version of its own
            out.append((str(f), -1, -1))
        else:
            out.append((str(f), st.st_mtime_ns, st.st_size))
    return tuple(out)


def _files_read(scene: Path) -> tuple[Path, ...]:
    """``scene`` and every file its ``<include>`` chain and ``file=`` attributes name (asset
    files looked up in the compiler's ``meshdir``/``texturedir``/``assetdir`` and beside the
    scene), those that exist; an unparsable XML adds nothing (MuJoCo's parse reports it)."""
    base = scene.parent
    found: list[Path] = [scene]
    todo = [scene]
    while todo:
        xml = todo.pop()
        try:
            root = ET.parse(xml).getroot()
        except (ET.ParseError, OSError):
            continue
        dirs = [base]
        for comp in root.iter("compiler"):
            for attr in ("meshdir", "texturedir", "assetdir"):
                if comp.get(attr):
                    dirs.insert(0, base / str(comp.get(attr)))
        for el in root.iter():
            name = el.get("file")
            if not name:
                continue
            here = [xml.parent, base] if el.tag == "include" else dirs
            for d in here:
                cand = (d / name).resolve()
                if cand.is_file():
                    if cand not in found:
                        found.append(cand)
                        if el.tag == "include":
                            todo.append(cand)
                    break
    return tuple(found)


def scene_versions(path: str | os.PathLike[str]) -> tuple[FileStat, ...]:
    """The version of every file the scene at ``path`` reads (itself, its ``<include>``s, its
    asset files): ``(path, mtime_ns, size)`` each, from ``stat`` alone while none changed.

    The list of files is read from the XML once and again only when one of them changed (a new
    ``<include>`` can only come from an edit of a file already listed).  Keys the parse and
    compile caches, so an edit of an included ``robot.xml`` inside one process is seen.
    """
    path = Path(path).resolve()
    key = str(path)
    known = _READS.get(key)
    if known is not None:
        now = _stats(known[0])
        if now == known[1]:
            return now
    files = _files_read(path)
    now = _stats(files)
    _READS[key] = (files, now)
    return now


def scene_spec(path: str | os.PathLike[str]) -> tuple[mujoco.MjSpec, str]:
    """A fresh copy of the parsed MJCF at ``path`` and the canonical XML of the file as parsed
    (parsed once per version of the files it reads, :func:`scene_versions`, and process;
    ``MjSpec.copy`` is ~20x cheaper than parsing).

    Raises
    ------
    ModelError
        If the file cannot be parsed.
    """
    path = Path(path)
    key = (str(path.resolve()), scene_versions(path))
    hit = _PARSED.get(key)
    if hit is None:
        try:
            spec = mujoco.MjSpec.from_file(str(path))
        except Exception as exc:  # mujoco raises ValueError with the parser message
            raise ModelError(f"cannot parse MJCF {str(path)!r}: {exc}") from exc
        hit = _PARSED[key] = (spec, spec.to_xml())
    return hit[0].copy(), hit[1]


def compiled_model(path: Path, config: TwinConfig) -> tuple[mujoco.MjModel, str]:
    """The scene at ``path`` compiled with ``config`` applied, and its 16-hex model hash.

    The hash is SHA-256 of the scene's canonical XML and the config's canonical JSON: the two
    inputs that determine the compiled model (``config.apply`` is a pure edit of the spec).
    Compiled models are cached per (versions of the files read, config); a hit returns a copy
    (``copy.copy(MjModel)``: about 2 ms against 15-50 ms for the compile with the textures).
    """
    cfg_json = json.dumps(config.to_dict(), sort_keys=True, separators=(",", ":"))
    key = (str(path.resolve()), scene_versions(path), cfg_json)
    hit = _COMPILED.get(key)
    if hit is None:
        spec, xml = scene_spec(path)
        config.apply(spec)
        try:
            model = spec.compile()
        except Exception as exc:
            raise ModelError(f"cannot compile MJCF {str(path)!r}: {exc}") from exc
        digest = hashlib.sha256((xml + "\n" + cfg_json).encode()).hexdigest()[:16]
        if len(_COMPILED) >= _COMPILED_MAX:
            _COMPILED.pop(next(iter(_COMPILED)))
        hit = _COMPILED[key] = (model, digest)
    return copy.copy(hit[0]), hit[1]


def motor_layouts(m: mujoco.MjModel) -> list[_MotorLayout]:
    """Where each dcmotor of a compiled model keeps its joint and activation states.

    Raises
    ------
    ModelError
        A dcmotor that does not drive a joint, an unexpected activation layout, no dcmotor.
    """
    layouts = []
    for i in range(m.nu):
        if m.actuator_dyntype[i] != mujoco.mjtDyn.mjDYN_DCMOTOR:
            continue
        if m.actuator_trntype[i] != mujoco.mjtTrn.mjTRN_JOINT:
            raise ModelError(f"actuator {m.actuator(i).name!r} must drive a joint")
        j = int(m.actuator_trnid[i, 0])
        dyn = m.actuator_dynprm[i]
        # activation order of dcmotor: [temperature, LuGre bristle, current], each if enabled
        k = int(m.actuator_actadr[i])
        temp = lugre = cur = None
        if dyn[2] > 0:  # thermal resistance
            temp, k = k, k + 1
        if dyn[5] > 0:  # LuGre stiffness
            lugre, k = k, k + 1
        if dyn[0] > 0:  # electrical time constant
            cur, k = k, k + 1
        if k != m.actuator_actadr[i] + m.actuator_actnum[i]:
            raise ModelError(f"unexpected activation layout of dcmotor {m.actuator(i).name!r}")
        layouts.append(
            _MotorLayout(i, j, int(m.jnt_qposadr[j]), int(m.jnt_dofadr[j]), temp, lugre, cur)
        )
    if not layouts:
        raise ModelError("the model has no dcmotor actuator")
    return layouts


@dataclass(frozen=True)
class SceneLayout:
    """What a compiled scene's structure fixes, read once per template of
    :class:`twin.batch.BatchedPlant`: the drives, the record channels' addresses, the passive
    pins, the patient's arm.

    Attributes
    ----------
    model : MjModel
        The compiled model it was read from (with ``config`` applied).
    config : TwinConfig
        The configuration ``model`` was compiled with.
    layouts : list
        The drives (:func:`motor_layouts`).
    joint_names : tuple of str
        The actuated joints, in drive order.
    index : ChannelIndex
        Where the record channels read (gear and ``d_jj`` of ``model``).
    pins : dict
        qpos address of each passive pin (:data:`PASSIVE_PINS`) the scene has.
    patient_index : PatientIndex or None
        Where the patient's arm lives (None without one).
    act_of : ndarray or None
        Activation address of each muscle (None without a patient).
    geometry : Geometry
        The five-bar's link geometry.
    """

    model: mujoco.MjModel
    config: TwinConfig
    layouts: list[_MotorLayout]
    joint_names: tuple[str, ...]
    index: ChannelIndex
    pins: dict[str, int]
    patient_index: PatientIndex | None
    act_of: NDArray[np.intp] | None
    geometry: Geometry

    @classmethod
    def of(cls, model: mujoco.MjModel, config: TwinConfig) -> SceneLayout:
        """The layout of ``model`` (compiled with ``config``).

        Raises
        ------
        ModelError
            On drives the plant cannot model (:func:`motor_layouts`; thermal or inductance
            options that differ between motors).
        """
        m = model
        layouts = motor_layouts(m)
        handle = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "handle")
        eq = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_EQUALITY, "loop_closure")
        flags = {(lay.temp is None, lay.current is None) for lay in layouts}
        if len(flags) != 1:
            raise ModelError("all dcmotors of a scene need the same thermal/inductance options")
        lay0 = layouts[0]
        index = ChannelIndex(
            qadr=np.array([lay.qadr for lay in layouts]),
            dadr=np.array([lay.dadr for lay in layouts]),
            actuators=np.array([lay.actuator for lay in layouts]),
            temp=None if lay0.temp is None else np.array([x.temp for x in layouts]),
            current=None if lay0.current is None else np.array([x.current for x in layouts]),
            gear=drive_gears(m, layouts),
            # d_jj: the inertia each joint's own bench carries (d11 / d22, payload included)
            joint_inertia=joint_inertias(m, layouts),
            handle=int(handle),
            loop=(int(m.eq_obj1id[eq]), int(m.eq_obj2id[eq])) if eq >= 0 else None,
        )
        pins = {
            name: int(m.jnt_qposadr[m.joint(name).id])
            for name in PASSIVE_PINS
            if mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name) >= 0
        }
        patient = PatientIndex.of(m)
        act_of = None if patient is None else m.actuator_actadr[patient.muscles].astype(np.intp)
        return cls(
            model=m,
            config=config,
            layouts=layouts,
            joint_names=tuple(m.joint(lay.joint).name for lay in layouts),
            index=index,
            pins=pins,
            patient_index=patient,
            act_of=act_of,
            geometry=Geometry(),
        )


# ---------------------------------------------------------------------- read-out formulas
# Shared by every plant (twin.batch.BatchedPlant: rows of twins) and the tests' references:
# every array may carry leading batch axes; indices address the last axis.


@dataclass(frozen=True)
class ChannelIndex:
    """Where a compiled scene keeps what the record channels read (fixed per model structure).

    Attributes
    ----------
    qadr, dadr : ndarray of int
        qpos / dof addresses of the actuated joints.
    actuators : ndarray of int
        The dcmotor actuator of each joint.
    temp, current : ndarray of int or None
        Activation index of winding temperature rise and armature current per motor (None when
        the thermal model / the inductance is off).
    gear : ndarray
        Gear ratio per motor.
    joint_inertia : ndarray
        ``d_jj`` per actuated joint (kg·m²): the inertia the joint's own bench carries — the
        coupled robot's constant diagonal mass-matrix term with its payload, reflected rotor
        included (:func:`joint_inertias`); what :func:`coupling_torque` subtracts.
    handle : int
        Site id of the handle, -1 on the bench.
    loop : tuple of int or None
        Site ids of the two halves of the loop-closure pin.
    """

    qadr: NDArray[np.intp]
    dadr: NDArray[np.intp]
    actuators: NDArray[np.intp]
    temp: NDArray[np.intp] | None
    current: NDArray[np.intp] | None
    gear: NDArray[np.float64]
    joint_inertia: NDArray[np.float64]
    handle: int
    loop: tuple[int, int] | None


@dataclass(frozen=True)
class MotorArrays:
    """Motor constants of one or many twins, shaped to broadcast against (..., n_motors)."""

    resistance: NDArray[np.float64]
    motor_constant: NDArray[np.float64]
    tempcoef: NDArray[np.float64]
    reference_temperature: NDArray[np.float64]
    ambient_temperature: NDArray[np.float64]

    @classmethod
    def of(cls, configs: list[TwinConfig]) -> MotorArrays:
        """Constants of ``configs``: shape (1,) for one config, (n, 1) for n > 1."""
        shape = (1,) if len(configs) == 1 else (len(configs), 1)

        def col(name: str) -> NDArray[np.float64]:
            return np.array([getattr(c.motor, name) for c in configs], dtype=float).reshape(shape)

        return cls(**{f: col(f) for f in cls.__dataclass_fields__})


def motor_channels(
    ix: ChannelIndex,
    motor: MotorArrays,
    *,
    qvel: NDArray[np.float64],
    act: NDArray[np.float64],
    ctrl: NDArray[np.float64],
    open_: NDArray[np.bool_] | None = None,
) -> dict[str, NDArray[np.float64]]:
    """Voltage (V), current (A), winding temperature (°C) and output torque (N·m) per motor.

    Without inductance the current is algebraic, ``i = (V - K N qd) / R(T)`` with
    ``R(T) = R (1 + alpha (T - T_ref))``.  ``open_`` marks motors whose circuit is open
    (:data:`DRIVE_OPEN`): their algebraic current is 0 (with inductance the current is the
    simulated state, which an open circuit holds at 0).
    """
    volt = ctrl[..., ix.actuators]
    temp = motor.ambient_temperature + (act[..., ix.temp] if ix.temp is not None else 0.0)
    temp = np.broadcast_to(temp, volt.shape).copy()
    if ix.current is not None:
        current = act[..., ix.current].copy()
    else:
        r = motor.resistance * (1 + motor.tempcoef * (temp - motor.reference_temperature))
        current = (volt - motor.motor_constant * ix.gear * qvel[..., ix.dadr]) / r
        if open_ is not None and np.any(open_):  # algebraic current: an open circuit has none
            current = np.where(open_, 0.0, current)
    torque = motor.motor_constant * ix.gear * current
    return {"voltage": volt.copy(), "current": current, "temperature": temp, "motor_torque": torque}


def coupling_torque(
    ix: ChannelIndex,
    qacc: NDArray[np.float64],
    qfrc_actuator: NDArray[np.float64],
    qfrc_passive: NDArray[np.float64],
) -> NDArray[np.float64]:
    """Torque (N·m) beyond what each joint's own bench would need: the cross-coupling.

    ``tau_c,j = d_jj qacc_j − tau_actuator,j − tau_passive,j`` with ``d_jj`` the joint's constant
    diagonal term of the coupled robot's mass matrix, payload and reflected rotor included
    (``ix.joint_inertia``, :func:`joint_inertias`) — exactly the inertia the joint's bench
    carries.  So ``tau_c`` is the cross-coupling ``−(d_jk qacc_k + velocity products)`` alone
    (both follow from ``d12 = k sin(q12 − q1)``): zero on the bench, zero at the balanced
    counterweight for the run's payload (k = 0, ``twin.config.balancing_mass``), ``Jᵀ F`` for a
    static handle force ``F``.
    Arrays from forward dynamics at one state.
    """
    d = ix.dadr
    return ix.joint_inertia * qacc[..., d] - qfrc_actuator[..., d] - qfrc_passive[..., d]


def read_channels(
    ix: ChannelIndex,
    motor: MotorArrays,
    *,
    pwm: NDArray[np.float64],
    saturated: NDArray[np.bool_],
    qpos: NDArray[np.float64],
    qvel: NDArray[np.float64],
    act: NDArray[np.float64],
    ctrl: NDArray[np.float64],
    qacc: NDArray[np.float64],
    qfrc_actuator: NDArray[np.float64],
    qfrc_passive: NDArray[np.float64],
    site_xpos: NDArray[np.float64],
    open_: NDArray[np.bool_] | None = None,
) -> dict[str, NDArray[Any]]:
    """All record channels from a plant's MjData arrays (``site_xpos`` shaped (..., nsite, 3));
    ``open_`` as in :func:`motor_channels`."""
    out = {
        "q": qpos[..., ix.qadr].copy(),
        "qd": qvel[..., ix.dadr].copy(),
        "pwm": pwm.copy(),
        "saturated": np.asarray(saturated),
        "coupling_torque": coupling_torque(ix, qacc, qfrc_actuator, qfrc_passive),
    }
    out.update(motor_channels(ix, motor, qvel=qvel, act=act, ctrl=ctrl, open_=open_))
    if ix.loop is not None:
        out["handle_xy"] = site_xpos[..., ix.handle, :2].copy()
        s1, s2 = ix.loop
        out["loop_gap"] = np.linalg.norm(site_xpos[..., s1, :] - site_xpos[..., s2, :], axis=-1)
    return out
