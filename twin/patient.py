"""A patient at the handle: the planar arm's numbers, its kinematics, profiles and muscle drive.

The arm (``models/arm/arm.xml``, sources in ``models/arm/README.md``) is attached to the coupled
scene by :class:`twin.config.PatientConfig` (the config section ``patient``); this module holds
what the section, the plants and the tick stage share:

* the arm's geometry (:data:`L_UPPER`, :data:`L_FOREARM`) and its inverse kinematics
  (:func:`arm_angles`, elbow flexed, the right arm of a patient facing the robot);
* the six muscles (:data:`MUSCLES`: shoulder flexor/extensor, elbow flexor/extensor,
  bi-articular flexor/extensor) and the profiles (:data:`PROFILES`: field values of the
  ``patient`` section, applied by ``--patient NAME``);
* the Modified Ashworth grades: the published data (:func:`ashworth_data`) and the calibrated
  reflex and non-neural stiffness (:data:`ASHWORTH_CALIBRATION`, :func:`ashworth_fields`);
* :class:`PatientIndex` (where a compiled model keeps the arm) and :func:`patient_channels`
  (the record channels of the arm, for one plant or a batch);
* :class:`MuscleDrive`, the tick stage (:mod:`twin.stages`) that sets the muscles' excitations
  every ``drive_period`` s (substep interrupts): co-contraction + stretch reflex + voluntary drive
  along / against the path + tremor + motor noise, all per twin of a batch.

Sign conventions
----------------
``interaction_force`` is the force the ROBOT's handle applies to the patient's hand (N, base
frame xy); the patient pushes on the robot with its opposite.  ``arm_interaction_torque`` is
``J_handᵀ F`` on the arm's (shoulder, elbow) joints: the torque that force applies to them.
``hand_power = F · v_hand`` (W) is the mechanical power the robot delivers to the patient; its
integral is the work done on the patient (:func:`twin.metrics.summary`).
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar, Protocol

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from twin.errors import ConfigError
from twin.protocols import twin_plant
from twin.stages import LoopView, TickStage

if TYPE_CHECKING:  # pragma: no cover
    from twin.protocols import Plant

__all__ = [
    "ARM_PREFIX",
    "ASHWORTH_CALIBRATION",
    "ASHWORTH_GRADES",
    "CUFF_SOLIMP",
    "L_FOREARM",
    "L_UPPER",
    "MUSCLES",
    "PROFILES",
    "REFLEX_MUSCLES",
    "MuscleDrive",
    "PatientIndex",
    "PatientSection",
    "PatientTwin",
    "arm_angles",
    "ashworth_data",
    "ashworth_fields",
    "ashworth_grade",
    "cuff_solref",
    "hand_position",
    "patient_channels",
    "patient_stages",
    "reflex_excitation",
]

#: Prefix of every element the arm adds to the scene (``arm_shoulder``, ``arm_sf``, ...).
ARM_PREFIX: str = "arm_"
#: Shoulder–elbow length l1 (m) and elbow–grip length l2 (m) of ``models/arm/arm.xml``.
L_UPPER: float = 0.31
L_FOREARM: float = 0.34
#: Height of the robot's handle site above the base (m): crank l1 at 0.06 + coupler 0.015.
HANDLE_HEIGHT: float = 0.075
#: The six muscles (actuator names without the prefix) and whether each is a flexor.
MUSCLES: tuple[str, ...] = ("sf", "se", "ef", "ee", "bf", "be")
FLEXOR: NDArray[np.bool_] = np.array([True, False, True, False, True, False])
#: Joint ranges of the arm (rad), as in ``arm.xml`` ([AAOS], README).
SHOULDER_RANGE: tuple[float, float] = (-2.356194, 0.785398)
ELBOW_RANGE: tuple[float, float] = (0.0, 2.617994)

#: Muscles with a stretch reflex: the elbow flexors (``ef``, ``bf``), the group the Modified
#: Ashworth scale grades at the elbow and the published data below measure.  [S] The extensors and
#: the shoulder's mono-articular pair have none (no data to calibrate them).
REFLEX_MUSCLES: NDArray[np.bool_] = np.array([False, False, True, False, True, False])
#: Shoulder angle (rad) at which an elbow threshold angle is turned into the reflex muscles'
#: threshold fibre lengths (the reference posture of ``models/arm``: the handle at the robot's home,
#: also the stretch bench's shoulder angle).
REFLEX_SHOULDER: float = -0.8308
#: Body mass (kg) of the arm's adult (Winter's fractions in ``models/arm/README.md``): the
#: mass-normalised regressions below are taken at it.
BODY_MASS: float = 68.0
#: Modified Ashworth grades (Bohannon & Smith 1987; 1+ written 1.5).
ASHWORTH_GRADES: tuple[float, ...] = (0.0, 1.0, 1.5, 2.0, 3.0, 4.0)


def ashworth_grade(grade: object) -> float:
    """A Modified Ashworth grade from ``0, 1, 1+, 2, 3, 4`` (or 1.5 for 1+).

    Raises
    ------
    ConfigError
        For anything else (the valid grades are listed).
    """
    text = str(grade).strip()
    try:
        g = 1.5 if text == "1+" else float(text)
    except ValueError:
        g = math.nan
    if g not in ASHWORTH_GRADES:
        raise ConfigError(
            f"Modified Ashworth grade {grade!r} is not one of 0, 1, 1+, 2, 3, 4 (1+ may be 1.5)"
        )
    return g


def ashworth_data(grade: object) -> dict[str, float]:
    """The published elbow-flexor spasticity of a Modified Ashworth grade (the calibration target).

    Linear regressions on the grade ``G`` of stroke patients' elbow flexors, as a published
    reaching model uses them (``defineSpasticity``, MATLAB arm model of stroke deficits; the
    coefficients there are attributed to Levin & Feldman 2003 and to McCrea, Eng & Hodgson 2003,
    J. Neurosci. Methods 128:121-128, 17 chronic stroke survivors, constant-velocity elbow
    extensions at 30-180 deg/s):

    * static (tonic) stretch reflex threshold ``gamma = 73.37 - 5.70 G`` deg of elbow angle and
      the velocity sensitivity of the dynamic threshold ``mu = 0.25 s`` (Feldman's
      ``lambda* = lambda - mu w``);
    * stiffness ``K = (2.22e-4 G + 1.62e-4)`` and damping ``B = (7.12e-5 G + 2.47e-5)`` N m (s)
      per deg per kg of body mass, of the spring-damper fit ``T = K (theta0 - theta) + B w`` of
      the torque resisting the stretch.

    ``gamma`` is read as an interior elbow angle (180 deg = full extension; the reading under
    which a higher grade puts the threshold earlier in the stretch, as the scale's description
    and the threshold studies say; the flexion-angle reading would do the opposite), so the
    threshold in this arm's flexion angle is ``theta_lambda = 180 - gamma`` deg.

    Returns
    -------
    dict
        ``threshold_angle`` (rad, elbow flexion angle below which a slow stretch is resisted by the
        reflex), ``mu`` (s), ``stiffness`` (N m/rad), ``damping`` (N m s/rad) at
        :data:`BODY_MASS`.
    """
    g = ashworth_grade(grade)
    per_deg = 180.0 / math.pi * BODY_MASS
    return {
        "threshold_angle": math.radians(180.0 - (73.37 - 5.70 * g)),
        "mu": 0.25,
        "stiffness": (2.22e-4 * g + 1.62e-4) * per_deg,
        "damping": (7.12e-5 * g + 2.47e-5) * per_deg,
    }


#: Per Modified Ashworth grade: the stretch reflex's gain (excitation per L0 of fibre stretch beyond
#: the dynamic threshold) and the non-neural elbow stiffness (N m/rad) that make the passive-stretch
#: bench (:mod:`twin.stretch`) match :func:`ashworth_data` (as increments over grade 0, the relaxed
#: arm): fitted by ``python -m twin.stretch`` (:func:`twin.stretch.calibrate`, 4 speeds 0.5-3
#: rad/s; the fit and its residual in ``models/arm/README.md``, checked by
#: ``tests/test_arm_muscles.py``).
ASHWORTH_CALIBRATION: dict[float, tuple[float, float]] = {
    0.0: (0.0, 0.0),
    1.0: (0.07169, 0.05225),
    1.5: (0.10603, 0.07280),
    2.0: (0.13984, 0.08707),
    3.0: (0.20539, 0.10884),
    4.0: (0.26908, 0.11934),
}


def ashworth_fields(grade: object) -> dict[str, float]:
    """The ``patient`` fields of a Modified Ashworth grade: the published threshold and ``mu``
    (:func:`ashworth_data`) and the calibrated gain and non-neural stiffness
    (:data:`ASHWORTH_CALIBRATION`)."""
    g = ashworth_grade(grade)
    data = ashworth_data(g)
    gain, k_nn = ASHWORTH_CALIBRATION[g]
    return {
        "reflex_gain": gain,
        "reflex_threshold_angle": data["threshold_angle"],
        "reflex_mu": data["mu"],
        "nonneural_stiffness": k_nn,
    }


#: Profiles: the ``patient`` section's field values each name sets (``--patient NAME``; later
#: ``--set patient.KEY=...`` win).  Fields a profile does not name keep their defaults.
PROFILES: dict[str, dict[str, Any]] = {
    "none": {},
    "relaxed": {},
    "spastic": {**ashworth_fields(2.0), "noise": 0.005},
    "rigid": {"cocontraction": 0.15, "noise": 0.005},
    "weak": {"strength": 0.3, "voluntary_force": 10.0, "noise": 0.005},
    "assist": {"voluntary_force": 10.0, "noise": 0.005},
    "resist": {"voluntary_force": -10.0, "noise": 0.005},
    "tremor": {"tremor_amplitude": 0.1, "tremor_frequency": 5.0, "noise": 0.005},
}


def profile_overrides(name: str) -> dict[str, Any]:
    """Dotted overrides (``{"patient.profile": name, "patient.KEY": value}``) of a profile.

    Raises
    ------
    ConfigError
        For an unknown profile (the valid ones are listed).
    """
    if name not in PROFILES:
        raise ConfigError(f"patient.profile {name!r} is not a profile; valid: {sorted(PROFILES)}")
    return {"patient.profile": name}  # the profile's fields follow (PatientConfig.profile_fields)


# ---------------------------------------------------------------------- the hand-handle connect
#: solimp of the hand-handle connect: impedance 0.9999 everywhere (nearly hard; MuJoCo's
#: regulariser R = (1 - d)/d A leaves a force-induced gap below 1e-10 m/N).
CUFF_SOLIMP: tuple[float, ...] = (0.9999, 0.9999, 0.001, 0.5, 2.0)


def cuff_solref(timestep: float) -> tuple[float, float]:
    """solref of the hand-handle ``connect`` at the physics step ``timestep`` (s): MuJoCo's
    direct form ``(-k, -b)`` with ``k = 1/h^2`` (1/s^2) and ``b = 1/h`` (1/s), ``h = timestep``.

    MuJoCo stabilises an equality constraint by the reference acceleration
    ``a_ref = -b v - k r`` (``r`` the gap, ``v`` its rate) and does not see the velocity-product
    acceleration ``e`` of the constraint (the relative centripetal/Coriolis acceleration of the
    two sites, ~ arm joint speed^2 x segment length).  With semi-implicit Euler at step ``h`` the
    gap's homogeneous dynamics are ``[r, v]+ = A [r, v]``,
    ``A = [[1 - h^2 k, h (1 - h b)], [-h k, 1 - h b]]``, characteristic polynomial
    ``z^2 - (2 - h b - h^2 k) z + (1 - h b)``; a constant ``e`` (the sites' exact kinematics
    against the constraint's linear extrapolation) leaves the steady gap
    ``r = e (1 - h b / 2) / k``.  ``h b = 1`` and ``h^2 k = 1`` put both poles at 0 (deadbeat: a
    disturbance is corrected in one step) with the steady gap ``e h^2 / 2``.  The conventional
    ``solref = (2 h, 1)`` (time constant at MuJoCo's 2 h floor, critically damped in continuous
    time) has ``k = 1/(4 h^2)``, ``b = 1/h``: poles 0 and 0.75 and a 4x larger gap, ``2 e h^2``.
    Stiffer than deadbeat the poles leave the unit circle (``k = 2.5/h^2``, ``b = 1.5/h``:
    ``z = -2.2``; the scene diverges in its first step).

    At ``h = 0.5 ms`` the gap is 0.125 um per m/s^2 of velocity-product acceleration: below the
    1e-5 m validity bound up to ``e = 80 m/s^2``, where ``(2 h, 1)`` stops at 20 m/s^2 (the
    hand at ~2 m/s with the arm's joints at 4-7 rad/s reaches ``e ~ 30 m/s^2``).  The force the
    connect carries adds < 1e-10 m/N (``CUFF_SOLIMP``; 1.7e-11 m/N on a 1.5 kg point): the
    connect is not too soft for strap forces, its gap is the velocity-product term.

    Parameters
    ----------
    timestep : float
        Physics step (s), > 0.

    Returns
    -------
    (float, float)
        ``(-k, -b)``: ``(-1/h^2, -1/h)``.
    """
    h = float(timestep)
    if not (math.isfinite(h) and h > 0):
        raise ConfigError(f"physics.timestep must be a positive number of s, got {timestep!r}")
    return (-1.0 / h**2, -1.0 / h)


# ---------------------------------------------------------------------- kinematics
def _rot(heading: float) -> NDArray[np.float64]:
    c, s = math.cos(heading), math.sin(heading)
    return np.array([[c, -s], [s, c]])


def arm_angles(
    hand: ArrayLike, shoulder: ArrayLike, heading: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Shoulder and elbow angles (rad) that put the grip at ``hand`` (elbow flexed, q_e > 0).

    Parameters
    ----------
    hand : array_like, shape (..., 2)
        Grip position in the base frame (m).
    shoulder : array_like, shape (..., 2)
        Shoulder position in the base frame (m).
    heading : array_like, shape (...)
        Direction of the arm frame's +x in the base frame (rad; the shoulder angle's zero).

    Returns
    -------
    q_shoulder, q_elbow : ndarray, shape (...)

    Raises
    ------
    ConfigError
        If the hand is out of the arm's reach.
    """
    d = np.asarray(hand, dtype=float) - np.asarray(shoulder, dtype=float)
    h = np.asarray(heading, dtype=float)
    c, s = np.cos(h), np.sin(h)
    px, py = c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]
    r2 = px**2 + py**2
    ce = (r2 - L_UPPER**2 - L_FOREARM**2) / (2 * L_UPPER * L_FOREARM)
    if np.any(np.abs(ce) > 1):
        raise ConfigError(
            f"the patient's hand cannot reach the handle: shoulder-hand distance "
            f"{np.sqrt(r2).max():.3f} m outside [{abs(L_UPPER - L_FOREARM):.2f}, "
            f"{L_UPPER + L_FOREARM:.2f}] m (move patient.shoulder_x / shoulder_y)"
        )
    qe = np.arccos(ce)
    qs = np.arctan2(py, px) - np.arctan2(L_FOREARM * np.sin(qe), L_UPPER + L_FOREARM * np.cos(qe))
    return qs, qe


def hand_position(
    qs: ArrayLike, qe: ArrayLike, shoulder: ArrayLike, heading: ArrayLike
) -> NDArray[np.float64]:
    """Grip position (m, base frame) of arm angles ``qs``, ``qe`` (rad); shape (..., 2)."""
    qs, qe, h = (np.asarray(v, dtype=float) for v in (qs, qe, heading))
    a1, a2 = h + qs, h + qs + qe
    x = L_UPPER * np.cos(a1) + L_FOREARM * np.cos(a2)
    y = L_UPPER * np.sin(a1) + L_FOREARM * np.sin(a2)
    return np.asarray(shoulder, dtype=float) + np.stack([x, y], axis=-1)


def hand_jacobian(qs: ArrayLike, qe: ArrayLike, heading: ArrayLike) -> NDArray[np.float64]:
    """d(hand xy)/d(qs, qe) in the base frame, shape (..., 2, 2)."""
    qs, qe, h = (np.asarray(v, dtype=float) for v in (qs, qe, heading))
    a1, a2 = h + qs, h + qs + qe
    J = np.empty((*a1.shape, 2, 2))
    J[..., 0, 0] = -L_UPPER * np.sin(a1) - L_FOREARM * np.sin(a2)
    J[..., 0, 1] = -L_FOREARM * np.sin(a2)
    J[..., 1, 0] = L_UPPER * np.cos(a1) + L_FOREARM * np.cos(a2)
    J[..., 1, 1] = L_FOREARM * np.cos(a2)
    return J


# ---------------------------------------------------------------------- compiled-model index
#: Degrees of the polynomial model of the muscles' tendon lengths in (shoulder, elbow), fitted per
#: compiled model on Chebyshev nodes over the joint ranges (:meth:`PatientIndex.of`; accuracy
#: tested against MuJoCo's own tendon lengths and moment arms in ``tests/test_arm_muscles.py``).
LENGTH_DEGREES: tuple[int, int] = (6, 10)


_LO = np.array([SHOULDER_RANGE[0], ELBOW_RANGE[0]])
_HI = np.array([SHOULDER_RANGE[1], ELBOW_RANGE[1]])


@dataclass(frozen=True)
class PatientIndex:
    """Where a compiled scene keeps the arm, and its muscles' geometry (fixed per model).

    Attributes
    ----------
    qadr, dadr : ndarray of int
        qpos / dof addresses of (arm_shoulder, arm_elbow).
    muscles : ndarray of int
        Actuator ids of the six muscles (order :data:`MUSCLES`).
    L0, LT : ndarray, shape (6,)
        Optimal fibre length and tendon slack length of each muscle (m), as MuJoCo defines them
        from the actuator's ``range`` and ``lengthrange``: ``L0 = diff(lengthrange) /
        diff(range)``, ``LT = lengthrange[0] - range[0] L0``.
    coef : ndarray, shape (6, ds + 1, de + 1)
        Tendon length of each muscle (m) as a polynomial in the normalised joint angles
        (:data:`LENGTH_DEGREES`), fitted to the compiled model's spatial tendons.
    sensor : int
        sensordata address of the 3-axis force sensor at the grip.
    grip_site : int
        Site id of the force sensor's site (its frame rotates the reading into the base frame).
    hand_site : int
        Site id of the arm's grip point ``arm_hand``.
    """

    qadr: NDArray[np.intp]
    dadr: NDArray[np.intp]
    muscles: NDArray[np.intp]
    L0: NDArray[np.float64]
    LT: NDArray[np.float64]
    coef: NDArray[np.float64]
    sensor: int
    grip_site: int
    hand_site: int

    @classmethod
    def of(cls, m: mujoco.MjModel) -> PatientIndex | None:
        """The arm of a compiled model, or None when it has none."""
        if mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, ARM_PREFIX + "shoulder") < 0:
            return None
        joints = [m.joint(ARM_PREFIX + n).id for n in ("shoulder", "elbow")]
        acts = np.array([m.actuator(ARM_PREFIX + n).id for n in MUSCLES])
        qadr = np.array([m.jnt_qposadr[j] for j in joints])
        dadr = np.array([m.jnt_dofadr[j] for j in joints])
        lr = m.actuator_lengthrange[acts]
        rng = m.actuator_gainprm[acts, :2]
        L0 = (lr[:, 1] - lr[:, 0]) / (rng[:, 1] - rng[:, 0])
        LT = lr[:, 0] - rng[:, 0] * L0
        coef = fit_lengths(m, qadr, m.actuator_trnid[acts, 0])
        sensor = m.sensor(ARM_PREFIX + "interaction_force")
        return cls(
            qadr=qadr,
            dadr=dadr,
            muscles=acts,
            L0=L0,
            LT=LT,
            coef=coef,
            sensor=int(m.sensor_adr[sensor.id]),
            grip_site=int(m.sensor_objid[sensor.id]),
            hand_site=m.site(ARM_PREFIX + "hand").id,
        )

    def tendon_length(self, q: ArrayLike) -> NDArray[np.float64]:
        """Tendon (muscle-tendon unit) length of each muscle (m) at arm angles ``q`` (..., 2)."""
        from twin.arm_kernel import lengths

        return lengths(np.asarray(q, dtype=float), _LO, _HI, self.coef, False)[0]

    def length_jacobian(self, q: ArrayLike) -> NDArray[np.float64]:
        """d(tendon length)/d(shoulder, elbow) of each muscle (m/rad), shape (..., 6, 2): minus
        the moment arms (a flexor shortens as its joint flexes: its moment arm is > 0)."""
        from twin.arm_kernel import lengths

        J = lengths(np.asarray(q, dtype=float), _LO, _HI, self.coef, True)[1]
        assert J is not None
        return J

    def muscle_state(
        self, q: ArrayLike, qd: ArrayLike
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(fibre length (L0), fibre lengthening velocity (L0/s)) of each muscle at arm angles
        ``q`` and velocities ``qd`` (..., 2), from one pass of the tendon model (the values of
        :meth:`fibre_length` and :func:`stretch_velocity`)."""
        from twin.arm_kernel import lengths

        L, J = lengths(np.asarray(q, dtype=float), _LO, _HI, self.coef, True)
        assert J is not None
        qd = np.asarray(qd, dtype=float)
        v = (J[..., 0] * qd[..., 0, None] + J[..., 1] * qd[..., 1, None]) / self.L0
        return (L - self.LT) / self.L0, v

    def arm_muscle_state(
        self, q: NDArray[np.float64], qd: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """:meth:`muscle_state` of ONE arm (``q``, ``qd`` of shape (2,)) in one compiled call
        (:func:`twin.arm_kernel.muscle_state`): the same bits, for the drive's 20 updates per
        tick."""
        from twin.arm_kernel import muscle_state

        return muscle_state(q, qd, _LO, _HI, self.coef, self.L0, self.LT)

    def moment_arms(self, q: ArrayLike) -> NDArray[np.float64]:
        """Moment arm of each muscle about (shoulder, elbow) (m), shape (..., 6, 2): ``-dl/dq``,
        > 0 where the muscle flexes the joint."""
        return -self.length_jacobian(q)

    def fibre_length(self, q: ArrayLike) -> NDArray[np.float64]:
        """Normalised fibre length ``(l - LT) / L0`` of each muscle (1) at ``q`` (..., 2)."""
        return (self.tendon_length(q) - self.LT) / self.L0


def fit_lengths(
    m: mujoco.MjModel, qadr: NDArray[np.intp], tendons: NDArray[np.intp]
) -> NDArray[np.float64]:
    """Least-squares polynomial (:data:`LENGTH_DEGREES`) of the tendons' lengths over the arm's
    joint ranges, from MuJoCo's own tendon geometry (Chebyshev nodes, 3x oversampled).

    Fitted once per geometry (:data:`_FITS`, keyed by every model array the tendon lengths
    depend on): a plant built again from the same model reuses the coefficients (the same
    numbers: the same least-squares problem).  Besides the 10 ms of the fit, this keeps a
    rebuilt plant from waking OpenBLAS's worker threads, which spin for ~0.1 s of CPU after a
    threaded call (``benchmarks/bench_patient.py --cpu`` counted it in the arm's tick).
    """
    key = _geometry_key(m, qadr, tendons)
    hit = _FITS.get(key)
    if hit is None:
        hit = _FITS[key] = _fit_lengths(m, qadr, tendons)
        if len(_FITS) > 32:
            _FITS.pop(next(iter(_FITS)))
    return hit.copy()


#: Fitted tendon-length polynomials by geometry (:func:`fit_lengths`).
_FITS: dict[bytes, NDArray[np.float64]] = {}

#: The model arrays that tendon lengths depend on (kinematic tree, sites, wrapping geometry).
_GEOMETRY_FIELDS = (
    "qpos0",
    "body_parentid",
    "body_jntadr",
    "body_jntnum",
    "body_pos",
    "body_quat",
    "jnt_type",
    "jnt_bodyid",
    "jnt_pos",
    "jnt_axis",
    "site_bodyid",
    "site_pos",
    "site_quat",
    "geom_type",
    "geom_bodyid",
    "geom_pos",
    "geom_quat",
    "geom_size",
    "tendon_adr",
    "tendon_num",
    "wrap_type",
    "wrap_objid",
    "wrap_prm",
)


def _geometry_key(m: mujoco.MjModel, qadr: NDArray[np.intp], tendons: NDArray[np.intp]) -> bytes:
    h = hashlib.sha256()
    for name in _GEOMETRY_FIELDS:
        a = np.ascontiguousarray(getattr(m, name))
        h.update(name.encode() + str(a.shape).encode() + a.tobytes())
    h.update(np.asarray(qadr, dtype=np.int64).tobytes() + b"|")
    h.update(np.asarray(tendons, dtype=np.int64).tobytes() + str(LENGTH_DEGREES).encode())
    return h.digest()


def _fit_lengths(
    m: mujoco.MjModel, qadr: NDArray[np.intp], tendons: NDArray[np.intp]
) -> NDArray[np.float64]:
    ds, de = LENGTH_DEGREES
    d = mujoco.MjData(m)
    ns, ne = 3 * (ds + 1), 3 * (de + 1)
    xs = np.cos(np.pi * (np.arange(ns) + 0.5) / ns)
    xe = np.cos(np.pi * (np.arange(ne) + 0.5) / ne)
    lo = np.array([SHOULDER_RANGE[0], ELBOW_RANGE[0]])
    hi = np.array([SHOULDER_RANGE[1], ELBOW_RANGE[1]])
    rows, vals = [], []
    for a in xs:
        for b in xe:
            q = (lo + hi) / 2 + np.array([a, b]) * (hi - lo) / 2
            d.qpos[qadr] = q
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            mujoco.mj_tendon(m, d)
            rows.append(np.outer(a ** np.arange(ds + 1), b ** np.arange(de + 1)).ravel())
            vals.append(d.ten_length[tendons].copy())
    sol, *_ = np.linalg.lstsq(np.array(rows), np.array(vals), rcond=None)
    return np.ascontiguousarray(sol.T.reshape(len(tendons), ds + 1, de + 1))


def stretch_velocity(
    ix: PatientIndex, q: NDArray[np.float64], qd: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Fibre lengthening velocity of the six muscles (L0/s, > 0 stretched) at arm angles ``q``
    and velocities ``qd`` (..., 2): ``(dl/dq . qd) / L0`` (rigid tendons: the fibre takes the
    whole length change)."""
    J = ix.length_jacobian(q)
    qd = np.asarray(qd, dtype=float)
    return (J[..., 0] * qd[..., 0, None] + J[..., 1] * qd[..., 1, None]) / ix.L0


def sensor_force(
    ix: PatientIndex, sensordata: NDArray[np.float64], site_xmat: NDArray[np.float64]
) -> NDArray[np.float64]:
    """The force sensor's reading as the force on the patient's hand, base frame xy (N).

    MuJoCo's ``force`` sensor gives the force the grip body (the handle's cuff) receives from
    its parent, the handle, in the site frame; the grip passes it on, through the hand-handle
    connect, to the hand (the grip is massless).  Arrays may carry leading batch axes
    (``site_xmat`` shaped (..., nsite, 9)).
    """
    f = sensordata[..., ix.sensor : ix.sensor + 3]
    R = site_xmat[..., ix.grip_site, :].reshape(*f.shape[:-1], 3, 3)
    # R f, first two rows (x, y), written out: einsum's dispatch costs more than this
    return np.stack(
        [
            R[..., 0, 0] * f[..., 0] + R[..., 0, 1] * f[..., 1] + R[..., 0, 2] * f[..., 2],
            R[..., 1, 0] * f[..., 0] + R[..., 1, 1] * f[..., 1] + R[..., 1, 2] * f[..., 2],
        ],
        axis=-1,
    )


def patient_channels(
    ix: PatientIndex,
    *,
    qpos: NDArray[np.float64],
    qvel: NDArray[np.float64],
    ctrl: NDArray[np.float64],
    act: NDArray[np.float64],
    qfrc_actuator: NDArray[np.float64],
    sensordata: NDArray[np.float64],
    site_xmat: NDArray[np.float64],
    site_xpos: NDArray[np.float64],
    handle: int,
    heading: NDArray[np.float64],
    act_of: NDArray[np.intp],
) -> dict[str, NDArray[np.float64]]:
    """Record channels of the arm (one MjData's arrays, or a batch's with a leading axis).

    ``heading`` is the arm frame's heading (rad; shape () or (nsim, 1)); ``act_of`` the activation
    index of each muscle.
    """
    from twin.arm_kernel import channels

    out = channels(
        ix,
        sensordata,
        site_xmat,
        site_xpos,
        qpos,
        qvel,
        heading,
        handle,
        _LO,
        _HI,
        L_UPPER,
        L_FOREARM,
    )
    out["arm_muscle_torque"] = qfrc_actuator[..., ix.dadr].copy()
    out["muscle_excitation"] = ctrl[..., ix.muscles].copy()
    out["muscle_activation"] = act[..., act_of].copy()
    return out


#: Record channels of the arm and their units (registered in :data:`twin.record.CHANNELS`).
PATIENT_CHANNELS: dict[str, str] = {
    "interaction_force": (
        "N, force of the robot's handle on the patient's hand (force sensor at the grip), base "
        "frame xy"
    ),
    "arm_q": "rad, patient arm joint angles (shoulder, elbow)",
    "arm_qd": "rad/s, patient arm joint velocities (shoulder, elbow)",
    "arm_interaction_torque": (
        "N m, torque of the interaction force on the arm's joints (J_hand^T F; shoulder, elbow)"
    ),
    "arm_muscle_torque": "N m, torque of the six muscles on the arm's joints (shoulder, elbow)",
    "muscle_excitation": "1, neural excitation of the six muscles (sf, se, ef, ee, bf, be)",
    "muscle_activation": "1, activation of the six muscles (first-order dynamics of MuJoCo)",
    "muscle_stretch_velocity": (
        "L0/s, fibre lengthening velocity of each muscle in optimal fibre lengths per second "
        "(positive: stretched)"
    ),
    "muscle_fibre_length": "L0, normalised fibre length (l - LT) / L0 of each muscle",
    "hand_power": "W, mechanical power the robot delivers to the patient's hand (F . v_hand)",
    "hand_gap": "m, distance between the patient's grip point and the robot's handle site",
    "patient_force_sensed": (
        "N, interaction force as the compliant controller's sensor reports it (force sensor or "
        "motor-current estimate), base frame xy"
    ),
}


# ---------------------------------------------------------------------- the muscle drive
def _col(values: Sequence[float]) -> NDArray[np.float64]:
    """One row per twin, shape (nsim, 1)."""
    return np.asarray(values, dtype=float).reshape(-1, 1)


class PatientSection(Protocol):
    """What the drive reads of a twin's ``patient`` section by name (:class:`twin.config.
    PatientConfig` is one; a protocol, so that this module, whose numbers the config validates
    against, does not import the config).  The drive terms are read with ``getattr``."""

    __dataclass_fields__: ClassVar[dict[str, Any]]
    drive_period: float
    seed: int

    @property
    def enabled(self) -> bool:
        """True when the scene carries the arm."""
        ...


class PatientTwin(Protocol):
    """A twin's config with a ``patient`` section (:class:`twin.config.TwinConfig` is one)."""

    @property
    def patient(self) -> PatientSection:
        """The patient section."""
        ...


class MuscleDrive(TickStage):
    """The patient's neural drive: the excitation of the six muscles, set every ``period`` s.

    ``e = clip(cocontraction + reflex + voluntary + tremor + noise, 0, 1)`` per muscle, where

    * ``reflex`` (:func:`reflex_excitation`): the elbow flexors' stretch reflex with a length
      and velocity threshold, ``gain * max(l + mu v - lambda, 0)`` of the fibre length ``l`` (L0)
      and lengthening velocity ``v`` (L0/s) ``reflex_delay`` s ago;
    * ``voluntary``: the joint torque ``J_handᵀ (f t)`` of a hand force ``f``
      (``voluntary_force`` N; > 0 along the path's direction of travel, < 0 against it; ``t`` the
      unit tangent of the reference handle path at ``t``) produced by the mono-articular
      muscles, ``e = |tau_j| / (F0 r_j(q))`` (``F0`` scaled by ``strength``, ``r_j`` the
      posture's moment arm) on the flexor (tau > 0) or extensor;
    * ``tremor``: ``A max(±sin(2 pi f t + phi_j), 0)`` on the flexor (+) / extensor (-) of each
      joint, ``phi_j`` drawn from the twin's seed;
    * ``noise``: Gaussian, std ``noise``, drawn each update from the twin's seed.

    Parameters
    ----------
    configs : sequence of PatientTwin
        One per twin of the plant (:class:`twin.config.TwinConfig`; a single run: one); every
        one with the arm.  Arrays are rows of twins, (nsim, 6).
    Ts : float
        Control period (s).
    """

    name = "patient"

    def __init__(self, configs: Sequence[PatientTwin], *, Ts: float) -> None:
        pats = [c.patient for c in configs]
        self.configs = list(configs)
        self.Ts = float(Ts)
        self.nsim = len(pats)
        get = lambda k: _col([getattr(p, k) for p in pats])  # noqa: E731
        self.cocontraction = get("cocontraction")
        self.threshold_angle = get("reflex_threshold_angle")
        self.mu = get("reflex_mu")
        self.gain = np.where(REFLEX_MUSCLES, get("reflex_gain"), 0.0)
        self.delay = get("reflex_delay")
        self.voluntary = get("voluntary_force")
        self.amp = get("tremor_amplitude")
        self.freq = get("tremor_frequency")
        self.noise = get("noise")
        self.heading = get("heading")
        self.period = float(pats[0].drive_period)
        if any(p.drive_period != self.period for p in pats):
            raise ConfigError("patient.drive_period must be equal for the twins of one batch")
        self.seeds = [int(p.seed) for p in pats]
        self.plant: Any = None
        self.handle_ref: NDArray[np.float64] | None = None

    # -------------------------------------------------------------- helpers
    @property
    def last_excitation(self) -> NDArray[np.float64]:
        """The six excitations of the last update (zeros from :meth:`reset` to the first)."""
        return self._last

    def _substeps(self, nstep: int, timestep: float) -> list[int]:
        every = max(1, round(self.period / timestep))
        return list(range(0, nstep, every))

    def reset(self, loop: LoopView) -> None:
        """Bind the plant, read the reference handle path, draw the seeded phases and noise."""
        plant = self.plant = twin_plant(loop.plant, self.name)
        self.ix: PatientIndex = plant.patient_index
        self.timestep = float(plant.timestep)
        self._subs = self._substeps(loop.nstep, self.timestep)
        self.handle_ref = loop.handle_ref
        self._rngs = [np.random.default_rng([int(s), 15]) for s in self.seeds]
        phases = np.stack([rng.uniform(0, 2 * np.pi, 2) for rng in self._rngs])  # (nsim, 2)
        self.phase = phases
        self.F0 = np.asarray(plant.muscle_peak_force(), dtype=float)  # (6,) or (nsim, 6)
        # the reflex muscles' threshold fibre lengths (L0): their fibre length at the elbow's
        # threshold angle, the shoulder at REFLEX_SHOULDER (inf: no reflex)
        q_thr = np.stack(
            [np.full(np.shape(self.threshold_angle), REFLEX_SHOULDER), self.threshold_angle], -1
        )
        lam = self.ix.fibre_length(q_thr)  # (1, 6) or (nsim, 1, 6)
        lam = lam.reshape(-1, 6)
        self.lam = np.where(REFLEX_MUSCLES, lam, np.inf)
        nd = max(0, round(float(np.max(self.delay)) / self.period))
        self._delay_steps = np.round(np.asarray(self.delay) / self.period).astype(int)
        self._hist = np.zeros((nd + 1, self.nsim, 6))
        self._n = 0
        self._rows = np.arange(self.nsim)
        model = getattr(plant, "model", None)
        model = model if model is not None else plant.models[0]  # type: ignore[attr-defined]
        self._cocon = cocontraction_pattern(self.ix, model)
        self._last = np.zeros((self.nsim, 6))
        # what the drive has (terms that are zero for every twin are skipped)
        self._reflex = bool(np.any(self.gain > 0))
        self._vol = bool(np.any(self.voluntary != 0))
        self._tremor = bool(np.any(self.amp > 0))
        self._noisy = bool(np.any(self.noise > 0))
        self._active = bool(
            self._reflex
            or self._vol
            or self._tremor
            or self._noisy
            or np.any(self.cocontraction > 0)
        )
        self._noise_block = np.zeros((0, self.nsim, 6))
        ref = self.handle_ref
        if ref is not None and len(ref) >= 2:  # unit tangent of the path at each tick
            d = np.diff(np.asarray(ref, dtype=float), axis=0)
            d = np.vstack([d, d[-1:]])
            n = np.linalg.norm(d, axis=1, keepdims=True)
            self._tangents = np.divide(d, n, out=np.zeros_like(d), where=n > 0)
        else:
            self._tangents = np.zeros((1, 2))

    def interrupts(self, k: int, nstep: int) -> Sequence[int]:
        """Every ``drive_period`` (default 1 ms) of the tick; none when every term of every twin
        is zero (a relaxed arm: the excitations stay 0)."""
        return self._subs if self._active else ()

    def _tangent(self, t: float) -> NDArray[np.float64]:
        """Unit tangent of the reference handle path at ``t`` (zeros without a path)."""
        return self._tangents[min(int(t / self.Ts + 1e-9), len(self._tangents) - 1)]

    def _noise(self) -> NDArray[np.float64]:
        """Standard normal draws of this update (each twin from its own seeded stream)."""
        if not len(self._noise_block):
            m = max(1, len(self._subs))
            self._noise_block = np.stack([rng.standard_normal((m, 6)) for rng in self._rngs], 1)
        z, self._noise_block = self._noise_block[0], self._noise_block[1:]
        return z

    def excitation(self, t: float, state: Mapping[str, NDArray[np.float64]]) -> NDArray:
        """The six excitations at time ``t`` (s) from the arm's state (one update)."""
        if self.nsim == 1 and not (self._vol or self._tremor) and "fibre_length" in state:
            return self._excitation_one(state)
        e = self.cocontraction * self._cocon
        if self._reflex:
            hist = self._hist
            i = self._n % len(hist)  # ring buffer of the stretch velocities
            # ring buffer of the dynamic stretch l + mu v beyond the threshold (L0)
            fl = state.get("fibre_length")  # one plant's state carries it (same numbers)
            fl = self.ix.fibre_length(state["q"]) if fl is None else fl
            hist[i] = fl + self.mu * state["stretch_velocity"]
            back = np.minimum(self._delay_steps[..., 0], self._n)
            idx = (i - back) % len(hist)
            delayed = hist[idx, self._rows]
            e = e + reflex_excitation(delayed, self.lam, self.gain)
        self._n += 1
        if self._vol:  # hand force f t -> joint torque J^T f t -> mono-articular muscles
            q = state["q"]
            J = hand_jacobian(q[..., 0], q[..., 1], self.heading[..., 0])
            # the mono-articular pairs' torque per unit excitation (N m) at this posture
            r = np.abs(self.ix.moment_arms(q)[..., [0, 2], [0, 1]])
            tau = (
                np.einsum("...ji,j->...i", J, self._tangent(t))
                * self.voluntary
                / (self.F0[..., [0, 2]] * r)
            )
            e = e + np.stack(
                [
                    np.maximum(tau[..., 0], 0),
                    np.maximum(-tau[..., 0], 0),
                    np.maximum(tau[..., 1], 0),
                    np.maximum(-tau[..., 1], 0),
                    0 * tau[..., 0],
                    0 * tau[..., 0],
                ],
                axis=-1,
            )
        if self._tremor:
            s = np.sin(2 * np.pi * self.freq * t + self.phase)  # (2,) or (nsim, 2)
            z = np.zeros_like(s[..., 0])
            e = e + self.amp * np.stack(
                [
                    np.maximum(s[..., 0], 0),
                    np.maximum(-s[..., 0], 0),
                    np.maximum(s[..., 1], 0),
                    np.maximum(-s[..., 1], 0),
                    z,
                    z,
                ],
                axis=-1,
            )
        if self._noisy:
            e = e + self.noise * self._noise()
        return np.minimum(np.maximum(e, 0.0), 1.0)

    def _excitation_one(self, state: Mapping[str, NDArray[np.float64]]) -> NDArray[np.float64]:
        """:meth:`excitation` of a plant of one twin without voluntary or tremor terms, in one
        compiled call (:func:`twin.arm_kernel.drive_one`; the same numbers), shape (1, 6)."""
        from twin.arm_kernel import drive_one

        hist = self._hist[:, 0]
        i = self._n % len(hist)
        idx = (i - min(int(self._delay_steps[0, 0]), self._n)) % len(hist)
        self._n += 1
        z = self._noise()[0] if self._noisy else self._cocon
        out = np.empty((1, 6))
        drive_one(
            float(self.cocontraction[0, 0]),
            self._cocon,
            self._reflex,
            hist,
            i,
            idx,
            state["fibre_length"][0],
            state["stretch_velocity"][0],
            float(self.mu[0, 0]),
            self.lam[0],
            self.gain[0],
            self._noisy,
            float(self.noise[0, 0]),
            z,
            out[0],
        )
        return out

    def on_interrupt(self, k: int, j: int, plant: Plant) -> None:
        """Update the excitations from the arm's state now."""
        t = k * self.Ts + j * self.timestep
        e = self.excitation(t, self.plant.patient_state())
        self._last = e
        self.plant.apply_muscles(e)

    def meta(self) -> Mapping[str, Any]:
        """The patient sections driven."""
        return {
            "period_s": self.period,
            "patients": [dataclasses.asdict(c.patient) for c in self.configs],
        }


def cocontraction_pattern(ix: PatientIndex, model: mujoco.MjModel) -> NDArray[np.float64]:
    """Relative excitations (1, max 1) of the six muscles for a co-contraction that adds no net
    torque at the reference posture (shoulder :data:`REFLEX_SHOULDER`, elbow 90 deg).

    Equal excitations of Arm26's muscles would not cancel (the elbow flexors' isometric torque
    per unit excitation is 1.6x the extensors' there), so a "rigid" patient would pull the hand.
    The pattern is the one closest to uniform (least squares) with ``A w = 0``, ``A`` the two
    joints' torque per unit excitation (moment arm x F0 x FL at the posture, MuJoCo's own gain),
    then scaled so its largest entry is 1 [S].
    """
    q = np.array([REFLEX_SHOULDER, math.pi / 2])
    length = ix.tendon_length(q)
    gain = np.empty(6)
    for k, a in enumerate(ix.muscles):
        prm = np.array(model.actuator_gainprm[a, :9], dtype=float)
        lr = np.array(model.actuator_lengthrange[a], dtype=float)
        gain[k] = -mujoco.mju_muscleGain(
            float(length[k]), 0.0, lr, float(model.actuator_acc0[a]), prm
        )
    A = ix.moment_arms(q).T * gain  # (2, 6): N m per unit excitation
    one = np.ones(6)
    w = one - A.T @ np.linalg.solve(A @ A.T, A @ one)
    w = np.clip(w, 0.0, None)
    return w / w.max()


def reflex_excitation(
    dynamic_stretch: ArrayLike, threshold: ArrayLike, gain: ArrayLike
) -> NDArray[np.float64]:
    """The stretch reflex's excitation (1): ``gain * max(s - lambda, 0)``.

    A tonic stretch reflex with Feldman's threshold: ``s = l + mu v`` is the muscle's dynamic
    stretch (fibre length ``l`` in L0 plus ``mu`` s times its lengthening velocity ``v`` in L0/s,
    taken ``reflex_delay`` s ago), ``lambda`` the threshold fibre length.  The reflex is silent
    below the threshold and grows with both the stretch and its speed above it: a faster stretch
    crosses the threshold at a shorter length (Lance 1980: velocity-dependent; the length
    threshold gives the "catch" of the Modified Ashworth scale).  :class:`MuscleDrive` adds it
    to the other terms; the passive-stretch bench uses the same function.
    """
    s = np.asarray(dynamic_stretch, dtype=float)
    return np.asarray(gain, dtype=float) * np.maximum(s - np.asarray(threshold, dtype=float), 0.0)


def patient_stages(configs: Sequence[PatientTwin], *, Ts: float) -> list[TickStage]:
    """The patient's tick stages of a run: ``[MuscleDrive]`` when the twins carry the arm, else
    ``[]`` (the main job without a patient is unchanged).

    Parameters
    ----------
    configs : sequence of TwinConfig
        One per twin of the plant (a single run: one).
    Ts : float
        Control period (s).
    """
    cfgs = list(configs)
    if not cfgs[0].patient.enabled:
        return []
    return [MuscleDrive(cfgs, Ts=Ts)]
