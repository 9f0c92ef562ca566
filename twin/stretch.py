"""The passive-stretch bench: the patient's elbow extended at set speeds, as a clinician or a
motorised spasticity test does, and the torque resisting it.

The arm alone (:meth:`twin.config.PatientConfig.arm_spec`: the twin's ``models/arm`` with the
``patient`` section's passive joints, non-neural stiffness and strength) is held at the shoulder
(:data:`twin.patient.REFLEX_SHOULDER`) while its elbow is moved kinematically: held at
``start`` for ``hold`` s, extended at a constant ``speed`` to ``stop``, held again.  The muscles
get the twin's own stretch reflex (:func:`twin.patient.reflex_excitation`, the
``MuscleDrive``'s law, from the same ``patient`` fields, delayed by ``reflex_delay``) and nothing
else; MuJoCo integrates their activations.  The resisting torque is the flexing torque of the
muscles and the passive joint on the elbow, ``qfrc_actuator + qfrc_passive`` (N·m, > 0 resists
the extension; the elbow moves at constant speed and the shoulder is held, so no inertial term
enters during the ramp).

:func:`spring_damper_fit` analyses the ramps as McCrea, Eng & Hodgson (2003) analysed their
patients: one least-squares fit ``T = K (-theta) + B w + c`` over the constant-velocity parts of
all speeds; :func:`calibrate` finds, per Modified Ashworth grade, the reflex gain that gives the
published damping ``B`` and the non-neural stiffness that then gives the published ``K``
(:func:`twin.patient.ashworth_data`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from twin.config import PatientConfig
from twin.errors import ConfigError
from twin.patient import (
    ASHWORTH_GRADES,
    ELBOW_RANGE,
    MUSCLES,
    REFLEX_MUSCLES,
    REFLEX_SHOULDER,
    PatientIndex,
    ashworth_data,
    ashworth_fields,
    fit_lengths,
    reflex_excitation,
)

__all__ = [
    "SPEEDS",
    "StretchTrial",
    "arm_model",
    "calibrate",
    "grade_config",
    "spring_damper_fit",
    "stretch_trial",
]

#: Stretch speeds of the bench (rad/s): 0.5-3 rad/s, the span of McCrea et al.'s 30-180 deg/s.
SPEEDS: tuple[float, ...] = (0.5, 1.0, 2.0, 3.0)
#: Elbow angles (rad) the ramp starts and stops at: 137.5 deg to 11.5 deg of flexion, inside the
#: range (no joint-limit force) [S].
START, STOP = 2.4, 0.2
#: Bench physics step (s), the twin's.
TIMESTEP = 0.0005


@dataclass(frozen=True)
class StretchTrial:
    """One ramp: time (s), elbow angle (rad) and extension speed (rad/s, > 0 extending), the
    resisting torque (N·m) and its passive part (joint + muscles' passive force, N·m), the
    reflex muscles' excitation (1), and the mask of the constant-velocity ramp."""

    speed: float
    t: NDArray[np.float64]
    angle: NDArray[np.float64]
    velocity: NDArray[np.float64]
    torque: NDArray[np.float64]
    excitation: NDArray[np.float64]
    ramp: NDArray[np.bool_]


def arm_model(pcfg: PatientConfig) -> tuple[mujoco.MjModel, PatientIndex]:
    """The patient arm alone (compiled at :data:`TIMESTEP`, with a force sensor at the hand)
    and its index."""
    spec = pcfg.arm_spec()
    spec.option.timestep = TIMESTEP
    # the bench's own force sensor site for PatientIndex (the arm alone has no grip)
    spec.add_sensor(
        name="interaction_force",
        type=mujoco.mjtSensor.mjSENS_FORCE,
        objtype=mujoco.mjtObj.mjOBJ_SITE,
        objname="hand",
    )
    m = spec.compile()
    ix = _index(m)
    return m, ix


def _index(m: mujoco.MjModel) -> PatientIndex:
    """The arm's :class:`PatientIndex` in the unprefixed bench model."""
    joints = [m.joint(n).id for n in ("shoulder", "elbow")]
    acts = np.array([m.actuator(n).id for n in MUSCLES])
    qadr = np.array([m.jnt_qposadr[j] for j in joints])
    lr = m.actuator_lengthrange[acts]
    rng = m.actuator_gainprm[acts, :2]
    L0 = (lr[:, 1] - lr[:, 0]) / (rng[:, 1] - rng[:, 0])
    return PatientIndex(
        qadr=qadr,
        dadr=np.array([m.jnt_dofadr[j] for j in joints]),
        muscles=acts,
        L0=L0,
        LT=lr[:, 0] - rng[:, 0] * L0,
        coef=fit_lengths(m, qadr, m.actuator_trnid[acts, 0]),
        sensor=0,
        grip_site=m.site("hand").id,
        hand_site=m.site("hand").id,
    )


def stretch_trial(
    pcfg: PatientConfig,
    speed: float,
    *,
    start: float = START,
    stop: float = STOP,
    hold: float = 0.3,
    shoulder: float = REFLEX_SHOULDER,
    model: tuple[mujoco.MjModel, PatientIndex] | None = None,
) -> StretchTrial:
    """Extend the elbow from ``start`` to ``stop`` (rad) at ``speed`` (rad/s) and record the
    resisting torque (module docstring).

    Raises
    ------
    ConfigError
        For a speed outside (0, 10] rad/s or angles outside the elbow's range.
    """
    if not (math.isfinite(speed) and 0 < speed <= 10):
        raise ConfigError(f"stretch speed must lie in (0, 10] rad/s, got {speed!r}")
    if not (ELBOW_RANGE[0] <= stop < start <= ELBOW_RANGE[1]):
        raise ConfigError(
            f"stretch from {start} to {stop} rad: need {ELBOW_RANGE} and stop < start"
        )
    m, ix = model if model is not None else arm_model(pcfg)
    d = mujoco.MjData(m)
    h = m.opt.timestep
    ramp_t = (start - stop) / speed
    n = round((2 * hold + ramp_t) / h)
    t = np.arange(n) * h
    angle = np.clip(start - speed * (t - hold), stop, start)
    vel = np.where((t >= hold) & (t < hold + ramp_t), speed, 0.0)  # extension speed
    ramp = (t >= hold + 0.05) & (t < hold + ramp_t - h)  # constant-velocity part, onset skipped
    gain = np.where(REFLEX_MUSCLES, pcfg.reflex_gain, 0.0)
    lam = np.where(
        REFLEX_MUSCLES, ix.fibre_length(np.array([shoulder, pcfg.reflex_threshold_angle])), np.inf
    )
    delay = max(0, round(pcfg.reflex_delay / h))
    hist = np.zeros((delay + 1, 6))
    torque = np.empty(n)
    exc = np.empty((n, 2))
    je = ix.dadr[1]
    for k in range(n):
        q = np.array([shoulder, angle[k]])
        qd = np.array([0.0, -vel[k]])
        d.qpos[ix.qadr] = q
        d.qvel[ix.dadr] = qd
        v = (ix.length_jacobian(q) @ qd) / ix.L0
        hist[k % (delay + 1)] = ix.fibre_length(q) + pcfg.reflex_mu * v
        s = hist[(k - delay) % (delay + 1)] if k >= delay else hist[0]
        e = np.minimum(reflex_excitation(s, lam, gain), 1.0)
        d.ctrl[ix.muscles] = e
        mujoco.mj_step(m, d)  # forward at the set state, then the activations' step
        torque[k] = d.qfrc_actuator[je] + d.qfrc_passive[je]
        exc[k] = e[REFLEX_MUSCLES]
    return StretchTrial(
        speed=float(speed), t=t, angle=angle, velocity=vel, torque=torque, excitation=exc, ramp=ramp
    )


def spring_damper_fit(trials: Sequence[StretchTrial]) -> dict[str, float]:
    """McCrea et al.'s (2003) linear spring-damper fit over the ramps of all speeds:
    ``T = K (-theta) + B w + c`` (least squares), and its RMS residual (N·m)."""
    A = np.concatenate(
        [
            np.stack([-tr.angle[tr.ramp], tr.velocity[tr.ramp], np.ones(int(tr.ramp.sum()))], -1)
            for tr in trials
        ]
    )
    y = np.concatenate([tr.torque[tr.ramp] for tr in trials])
    sol, *_ = np.linalg.lstsq(A, y, rcond=None)
    res = y - A @ sol
    return {
        "stiffness": float(sol[0]),
        "damping": float(sol[1]),
        "offset": float(sol[2]),
        "rms": float(np.sqrt(np.mean(res**2))),
    }


def grade_config(grade: object, base: PatientConfig | None = None) -> PatientConfig:
    """The ``patient`` section of a Modified Ashworth grade (:func:`twin.patient.ashworth_fields`)
    over ``base`` (default: the relaxed arm)."""
    base = base if base is not None else PatientConfig(profile="relaxed")
    fields: dict[str, Any] = dict(ashworth_fields(grade))
    cfg = dataclasses.replace(base, **fields)
    cfg.validate()
    return cfg


def _bench_fit(pcfg: PatientConfig, speeds: Sequence[float]) -> dict[str, float]:
    model = arm_model(pcfg)
    return spring_damper_fit([stretch_trial(pcfg, s, model=model) for s in speeds])


def calibrate(
    grades: Sequence[float] = ASHWORTH_GRADES, speeds: Sequence[float] = SPEEDS
) -> dict[float, dict[str, Any]]:
    """Per grade, the reflex gain and non-neural elbow stiffness that fit the published ``B``
    and ``K`` (:func:`twin.patient.ashworth_data`) on the bench, as increments over grade 0.

    Grade 0 is the relaxed arm (no reflex, no added stiffness); grade ``G`` must add what the
    regressions add from 0 to ``G``: ``B(G) - B(0)`` and ``K(G) - K(0)`` over the relaxed arm's
    own fit (the relaxed arm's fit, with its muscles' passive force near full extension, lies above
    the regressions' grade-0 intercept: reported, not hidden).  The fitted damping depends on the
    reflex gain alone (the non-neural stiffness adds to ``K`` only): the gain is the root of
    ``B(g) - B_target`` (secant), then ``k_nn = max(K_target - K(g), 0)``.
    """
    out: dict[float, dict[str, Any]] = {}
    relaxed = _bench_fit(PatientConfig(profile="relaxed"), speeds)
    zero = ashworth_data(0.0)
    for g in grades:
        data = dict(ashworth_data(g))
        data["damping_target"] = relaxed["damping"] + data["damping"] - zero["damping"]
        data["stiffness_target"] = relaxed["stiffness"] + data["stiffness"] - zero["stiffness"]
        base = dataclasses.replace(
            PatientConfig(profile="relaxed"),
            reflex_threshold_angle=data["threshold_angle"],
            reflex_mu=data["mu"],
        )

        def fit(gain: float, base: PatientConfig = base) -> dict[str, float]:
            return _bench_fit(dataclasses.replace(base, reflex_gain=gain), speeds)

        f0 = fit(0.0)
        gain, f = 0.0, f0
        target = data["damping_target"]
        if f0["damping"] < target - 1e-6:
            a, fa = 0.0, f0["damping"] - target
            b = 0.05
            fb = fit(b)["damping"] - target
            for _ in range(12):
                if abs(fb - fa) < 1e-12:
                    break
                c = max(0.0, b - fb * (b - a) / (fb - fa))
                a, fa = b, fb
                f = fit(c)
                b, fb = c, f["damping"] - target
                if abs(fb) < 1e-3 * target:
                    break
            gain = b
            f = fit(gain)
        k_nn = max(data["stiffness_target"] - f["stiffness"], 0.0)
        final = _bench_fit(
            dataclasses.replace(base, reflex_gain=gain, nonneural_stiffness=k_nn), speeds
        )
        out[float(g)] = {
            "reflex_gain": gain,
            "nonneural_stiffness": k_nn,
            "fit": final,
            "data": data,
            "relaxed": relaxed,
        }
    return out


def calibration_table(rows: dict[float, dict[str, Any]]) -> str:
    """Markdown of :func:`calibrate`'s result (the README's table)."""
    rel = next(iter(rows.values()))["relaxed"]
    lines = [
        f"Relaxed arm (grade 0) on the bench: K {rel['stiffness']:.3f} N m/rad, "
        f"B {rel['damping']:.3f} N m s/rad (fit RMS {rel['rms']:.2f} N m).",
        "",
        "| grade | threshold (deg flexion) | reflex gain (1/L0) | non-neural K (N m/rad) | "
        "K model / data (N m/rad) | B model / data (N m s/rad) | fit RMS (N m) |",
        "|---|---|---|---|---|---|---|",
    ]
    for g, r in rows.items():
        d, f = r["data"], r["fit"]
        name = "1+" if g == 1.5 else f"{g:g}"
        lines.append(
            f"| {name} | {math.degrees(d['threshold_angle']):.1f} | {r['reflex_gain']:.5f} | "
            f"{r['nonneural_stiffness']:.5f} | {f['stiffness']:.3f} / "
            f"{d['stiffness_target']:.3f} | {f['damping']:.3f} / {d['damping_target']:.3f} | "
            f"{f['rms']:.2f} |"
        )
    return "\n".join(lines)


if __name__ == "__main__":  # pragma: no cover - the README's calibration table
    result = calibrate()
    print(calibration_table(result))
    print(
        {
            g: (round(r["reflex_gain"], 5), round(r["nonneural_stiffness"], 5))
            for g, r in result.items()
        }
    )
