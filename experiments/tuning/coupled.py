"""Tuning on the coupled twin itself: GWO over a scenario set of batched twins, worst case.

Every candidate of a GWO pack is scored on the same set of coupled twins (:data:`SCENARIOS`:
nominal = the main job's 1.5 kg payload, payload 0 and 3 kg, gearbox friction −30 % / +30 %, PWM
dead zone 0 and 10 counts, and the twin calibrated to the article's TS model — ``twin.presets``
``"article"``: lighter rotor, no Coulomb friction, no dead zone — with 0, 1.5 and 3 kg), all of
them stepped together: one :class:`twin.batch.BatchedPlant`
holds ``agents × scenarios`` twins and one controller with per-twin parameters drives them
through the one loop, assembled by :func:`experiments.assemble.assemble`.  The cost of a
candidate is the worst case over its scenarios of the larger joint RMSE (deg) over the second
lap of the article's ellipse; a failed twin (MuJoCo warning, non-finite state) scores +inf.
The candidates' dead-zone and Coulomb compensations are stated for the nominal twin and scaled
to each scenario twin (:func:`controllers.compensation.compensation_factors`), as the shipped
factories do.  The winner is then validated on held-out twins outside the set (:data:`HELD_OUT`).

The designs (:data:`DESIGNS`) are tuned on the same set, the same way — the same number of
GWO runs (one per seed), agents and iterations for each, so the same number of cost evaluations:

* ``pdc`` — :class:`controllers.tracking_pdc.TrackingPDC` (article's TS model, full-map inverse
  feed-forward, integral PDC, compensations) with ONE pole set per joint (every rule the same
  poles: the feedback is one LTI system per joint); decision vector :data:`PDC_SPACE` (10-D).
* ``pdc-rules`` — the same controller with per-rule poles, the article's design (each rule its
  own Ackermann gains of the augmented model, GWO over the per-rule poles); decision vector
  :data:`PDC_RULES_SPACE` (52-D: 8 rules × 3 poles × 2 joints + the same 4 compensation terms).
* ``pid`` — :class:`controllers.pid.PID` (anti-windup, velocity feed-forward, Coulomb and
  dead-zone compensation) with gains PER JOINT; decision vector :data:`PID_SPACE` (11-D).
* ``pdc-lmi`` — per-rule gains from LMIs on the robot's own TS models, GWO over the LMI
  design's knobs (:data:`PDC_LMI_SPACE`, 9-D; :mod:`experiments.tuning.lmi_design`).
* ``pdc-rules-warm`` — ``pdc-rules``' controller and 52-D box, the search warm-started from the
  best ``pdc`` run (lowest tuning cost over its seeds, of this call or of a folder named by
  ``warm_from``): its per-joint poles given to every rule (:func:`rules_from_shared`, the same
  controller) as the first wolf, the other wolves around it (:func:`warm_pack`).  The elitist
  leaders keep the best position seen, so its tuning cost is at most the source's; its budget
  is the source's search plus its own (each recorded).

Per design the run with the lowest tuning cost is selected; the selected candidates are compared
on the held-out twins (:data:`HELD_OUT`), whose worst case names the winner
(:func:`held_out_worst`).

The shipped results are ``controllers/data/tuned_pdc.json``, ``tuned_pdc_rules.json`` and
``tuned_pid.json`` (``rehabtwin tune coupled --ship``); each records the command, the seeds and
cost of every run, the budget, the search box, Ts and the selected cost.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from controllers.compensation import COMPENSATION_REFERENCE, compensation_factors
from controllers.gwo import grey_wolf
from controllers.lmi_pdc import LMI_FILE, ROBOT_TS_FILES, LMIInfeasible
from controllers.pid import PID
from controllers.tracking_pdc import TrackingPDC
from experiments.assemble import assemble, build_plant
from experiments.provenance import produced_by
from experiments.self_calibration import calibrate_specs
from experiments.spec import RunSpec
from experiments.tuning.lmi_design import (
    LMI_FIXED,
    PDC_LMI_SPACE_BOUNDS,
    lmi_kwargs,
    lmi_params,
    robot_models,
)
from experiments.tuning.pool import as_finished
from identification.ts_model import TSModel
from twin.config import TwinConfig, balancing_mass
from twin.constants import ARTICLE_TS_ASSUMED_S, COUNTERWEIGHT_DISTANCE_M
from twin.plant import SimulationError
from twin.presets import load
from twin.record import atomic_write_text
from twin.references import EllipseReference

__all__ = [
    "DESIGNS",
    "HELD_OUT",
    "PDC_RULES_SPACE",
    "PDC_SPACE",
    "PID_SHARED_SPACE",
    "PID_SPACE",
    "SCENARIOS",
    "TUNING_BELIEFS",
    "CoupledScorer",
    "Design",
    "ParamSpace",
    "held_out_worst",
    "scenario_config",
    "scenario_spec",
    "tune_coupled",
]

#: Friction fields scaled by a friction factor.
_FRICTION_KEYS = ("coulomb", "static", "viscous")

Scenario = tuple[float, float, float | None, str, bool]

#: The tuning set: name -> (payload kg, friction factor, dead zone counts or None = the preset's,
#: twin preset, counterweight).  ``nominal`` is the default twin (rated motor, friction on, dead
#: zone 6); ``article`` is phys's bench twin calibrated to the article's TS model
#: (``twin.presets``); counterweight True: the coupler carries the mass that balances the
#: parallelogram for that payload (:func:`twin.config.balancing_mass` at
#: :data:`twin.constants.COUNTERWEIGHT_DISTANCE_M`), which removes the coupling torque and
#: raises q1's inertia.
SCENARIOS: dict[str, Scenario] = {
    "nominal (1.5 kg)": (1.5, 1.0, 6.0, "nominal", False),
    "payload 0 kg": (0.0, 1.0, 6.0, "nominal", False),
    "payload 3 kg": (3.0, 1.0, 6.0, "nominal", False),
    "friction -30 %": (1.5, 0.7, 6.0, "nominal", False),
    "friction +30 %": (1.5, 1.3, 6.0, "nominal", False),
    "dead zone 0": (1.5, 1.0, 0.0, "nominal", False),
    "dead zone 10": (1.5, 1.0, 10.0, "nominal", False),
    "calibrated twin (article preset), 1.5 kg": (1.5, 1.0, None, "article", False),
    "calibrated twin (article preset), 0 kg": (0.0, 1.0, None, "article", False),
    "calibrated twin (article preset), 3 kg": (3.0, 1.0, None, "article", False),
    "counterweight balanced, 1.5 kg": (1.5, 1.0, 6.0, "nominal", True),
}
#: The eight vertices of the robustness preset's box (payload 0 / 3 kg, friction −30 / +30 %, dead
#: zone 0 / 12 counts; ``experiments/sweeps/robustness.toml``), the full 2³ factorial.
VERTICES: dict[str, Scenario] = {
    f"corner: {m:g} kg, friction {'-30' if f < 1 else '+30'} %, dead zone {dz:g}": (
        m,
        f,
        dz,
        "nominal",
        False,
    )
    for m in (0.0, 3.0)
    for f in (0.7, 1.3)
    for dz in (0.0, 12.0)
}
#: The half of :data:`VERTICES` with the defining relation I = −ABC (resolution III: each
#: factor's two levels twice, every pair of factors' four combinations once), the half that holds
#: the heavy, low-friction, large-dead-zone vertex where the default set's verdict found its tail
#: (README "The fair verdict").
CORNERS: dict[str, Scenario] = {
    k: v
    for k, v in VERTICES.items()
    if (1 if v[0] > 0 else -1) * (1 if v[1] > 1 else -1) * (1 if (v[2] or 0.0) > 0 else -1) == -1
}
#: The tuning sets ``tune coupled --scenarios`` names: ``default`` (:data:`SCENARIOS`, one factor
#: at a time), ``corners`` (:data:`SCENARIOS` and :data:`CORNERS`) and ``box`` (:data:`SCENARIOS`
#: and all :data:`VERTICES`).
SCENARIO_SETS: dict[str, dict[str, Scenario]] = {
    "default": SCENARIOS,
    "corners": SCENARIOS | CORNERS,
    "box": SCENARIOS | VERTICES,
}
#: Held-out twins, none of them in the tuning set (five inside its ranges, two outside).
HELD_OUT: dict[str, Scenario] = {
    "2.25 kg, friction +15 %, dead zone 8": (2.25, 1.15, 8.0, "nominal", False),
    "0.75 kg, friction -15 %, dead zone 3": (0.75, 0.85, 3.0, "nominal", False),
    "calibrated twin, 0.75 kg, dead zone 4": (0.75, 1.0, 4.0, "article", False),
    "calibrated twin, 2.25 kg, dead zone 2": (2.25, 1.0, 2.0, "article", False),
    "4 kg (beyond the set)": (4.0, 1.0, 6.0, "nominal", False),
    "1.5 kg, friction +45 %, dead zone 12 (beyond)": (1.5, 1.45, 12.0, "nominal", False),
    "calibrated twin, 1.5 kg, counterweight balanced": (1.5, 1.0, None, "article", True),
}


def scenario_spec(
    config: TwinConfig,
    *,
    kind: str,
    Ts: float,
    duration: float,
    controller_twin: TwinConfig | None = None,
) -> Any:
    """The run spec of a scenario twin along the article's ellipse (the assembly builds its
    plant and loop; the controller is the candidate a site hands in, ``kind`` only names its
    family in the spec).  ``controller_twin``: the twin the controller is told (None: the
    truth, ``config``)."""

    return RunSpec(
        plant="coupled",
        twin=config.to_dict(),
        controller="pid" if kind == "pid" else "pdc",
        Ts=Ts,
        duration=duration,
        controller_twin=None if controller_twin is None else controller_twin.to_dict(),
    )


def scenario_config(
    payload: float,
    friction: float,
    deadzone: float | None = None,
    preset: str = "nominal",
    counterweight: bool = False,
    *,
    base: TwinConfig | None = None,
) -> TwinConfig:
    """The twin of a scenario: the preset (or ``base``) with payload (kg), friction × factor,
    dead zone (counts; ``None`` keeps the preset's) and, with ``counterweight``, the mass that
    balances the parallelogram for that payload
    (:data:`twin.constants.COUNTERWEIGHT_DISTANCE_M` behind the elbow)."""

    base = load(preset) if base is None else base
    d = base.to_dict()
    d["payload"]["mass"] = float(payload)
    for k in _FRICTION_KEYS:
        d["friction"][k] = float(d["friction"][k]) * float(friction)
    if deadzone is not None:
        d["driver"]["deadzone"] = float(deadzone)
    if counterweight:
        d["counterweight"]["mass"] = balancing_mass(COUNTERWEIGHT_DISTANCE_M, payload=payload)
        d["counterweight"]["distance"] = COUNTERWEIGHT_DISTANCE_M
    return TwinConfig.from_dict(d)


@dataclass(frozen=True)
class ParamSpace:
    """A box of named parameters and how a row of the GWO pack maps onto them.

    Attributes
    ----------
    names : tuple of str
        One name per dimension.
    lower, upper : tuple of float
        Box bounds.
    """

    names: tuple[str, ...]
    lower: tuple[float, ...]
    upper: tuple[float, ...]

    @property
    def dim(self) -> int:
        """Number of dimensions."""
        return len(self.names)

    def as_dict(self, x: NDArray[np.float64]) -> dict[str, float]:
        """One candidate as ``{name: value}``."""
        return {n: float(v) for n, v in zip(self.names, np.asarray(x).ravel(), strict=True)}


#: PDC with one pole set per joint (every rule the same poles: one LTI feedback per joint): three
#: real augmented poles per joint, feed-forward scale, dead-zone compensation (counts, shared),
#: Coulomb compensation (counts, per joint) — 10-D.
PDC_SPACE = ParamSpace(
    names=(
        "q1_p1",
        "q1_p2",
        "q1_p3",
        "q12_p1",
        "q12_p2",
        "q12_p3",
        "ff_scale",
        "deadzone",
        "q1_coulomb",
        "q12_coulomb",
    ),
    lower=(0.05,) * 6 + (0.5, 0.0, 0.0, 0.0),
    upper=(0.95,) * 6 + (1.5, 12.0, 40.0, 40.0),
)
#: Rules of the article's TS model (per-rule poles: one pole set per rule and joint).
N_RULES = 8
#: PDC with per-rule poles (the article's design: each rule its own Ackermann gains): three real
#: augmented poles per rule and joint (8 rules x 3 poles x 2 joints = 48, rule-major within a
#: joint), then the same four compensation parameters as :data:`PDC_SPACE` — 52-D.
PDC_RULES_SPACE = ParamSpace(
    names=(
        *(
            f"{j}_r{r + 1}_p{k + 1}"
            for j in ("q1", "q12")
            for r in range(N_RULES)
            for k in range(3)
        ),
        "ff_scale",
        "deadzone",
        "q1_coulomb",
        "q12_coulomb",
    ),
    lower=(0.05,) * (2 * N_RULES * 3) + (0.5, 0.0, 0.0, 0.0),
    upper=(0.95,) * (2 * N_RULES * 3) + (1.5, 12.0, 40.0, 40.0),
)
#: PID gains, one set per joint: kp counts/rad, ki counts/(rad s), kd counts s/rad, kv counts
#: per rad/s, kc counts (per joint), dead zone counts (shared, as the PDC's) — 11-D.
PID_SPACE = ParamSpace(
    names=(
        *(f"{j}_{k}" for j in ("q1", "q12") for k in ("kp", "ki", "kd", "kv", "kc")),
        "deadzone",
    ),
    lower=(100.0, 0.0, 0.0, 0.0, 0.0) * 2 + (0.0,),
    upper=(4000.0, 40000.0, 60.0, 60.0, 40.0) * 2 + (12.0,),
)
#: The earlier PID space, one gain set shared by both joints (kp, ki, kd, kv, kc, dead zone) — 6-D.
PID_SHARED_SPACE = ParamSpace(
    names=("kp", "ki", "kd", "kv", "kc", "deadzone"),
    lower=(100.0, 0.0, 0.0, 0.0, 0.0, 0.0),
    upper=(4000.0, 40000.0, 60.0, 60.0, 40.0, 12.0),
)
#: The LMI-designed PDC's knobs (:mod:`experiments.tuning.lmi_design`): per joint the decay rate
#: (fraction of the largest the LMIs reach) and the integral box, per-joint ff_scale, dead zone,
#: Coulomb ×2 — 9-D.
PDC_LMI_SPACE = ParamSpace(
    names=tuple(n for n, _, _ in PDC_LMI_SPACE_BOUNDS),
    lower=tuple(lo for _, lo, _ in PDC_LMI_SPACE_BOUNDS),
    upper=tuple(hi for _, _, hi in PDC_LMI_SPACE_BOUNDS),
)
#: Fixed PDC settings (not tuned; the law ``ff_state`` is the design's, :data:`DESIGNS`).
PDC_FIXED: dict[str, Any] = {
    "integral": True,
    "blend": "input",
    "deadzone_width": 1.0,
    "coulomb_velocity": 2.0,
}
#: Fixed PID settings.
PID_FIXED: dict[str, Any] = {"coulomb_velocity": 0.03}


@dataclass(frozen=True)
class Design:
    """One controller design tuned by :func:`tune_coupled`: a registry name, its controller
    family (``kind``: the :class:`CoupledScorer` / :func:`make_controller` family, "pdc" or
    "pid"), its search box, the shipped file it writes and the PDC law."""

    name: str
    kind: str
    space: ParamSpace
    file: str
    ff_state: str = "inverse"
    doc: str = ""
    warm_from: str | None = None
    family: str = ""

    @property
    def controller(self) -> str:
        """The registry controller a run spec of this design names (its family's: a design
        searched differently, e.g. warm-started, drives the same controller)."""
        return self.family or self.name


#: The designs, every one tuned with the same GWO runs (seeds), agents and iterations on the same
#: scenario twins.
DESIGNS: dict[str, Design] = {
    d.name: d
    for d in (
        Design(
            "pdc",
            "pdc",
            PDC_SPACE,
            "tuned_pdc.json",
            doc="tracking PDC, one pole set per joint (every rule the same poles)",
        ),
        Design(
            "pdc-rules",
            "pdc",
            PDC_RULES_SPACE,
            "tuned_pdc_rules.json",
            doc="tracking PDC, per-rule poles (the article's design)",
        ),
        Design("pid", "pid", PID_SPACE, "tuned_pid.json", doc="strong PID, gains per joint"),
        Design(
            "pdc-lmi",
            "pdc-lmi",
            PDC_LMI_SPACE,
            "tuned_pdc_lmi.json",
            doc="tracking PDC, per-rule gains from LMIs on the robot's TS models",
        ),
        Design(
            "pdc-rules-warm",
            "pdc",
            PDC_RULES_SPACE,
            "tuned_pdc_rules_warm.json",
            doc="tracking PDC, per-rule poles searched from the best shared design",
            warm_from="pdc",
            family="pdc-rules",
        ),
    )
}
#: Spread of a warm pack around its start (:func:`warm_pack`), a fraction of each box width.
WARM_SPREAD = 0.03


def rules_from_shared(x: NDArray[np.float64]) -> NDArray[np.float64]:
    """A :data:`PDC_SPACE` candidate (poles per joint) as the :data:`PDC_RULES_SPACE` candidate
    that is the same controller: each joint's three poles given to each of its rules, the four
    compensation terms kept."""
    x = np.asarray(x, dtype=float).reshape(-1)
    if x.shape != (PDC_SPACE.dim,):
        raise ValueError(f"a shared-pole PDC candidate has {PDC_SPACE.dim} values, got {x.size}")
    poles = np.repeat(x[:6].reshape(2, 1, 3), N_RULES, axis=1)
    return np.concatenate([poles.reshape(-1), x[6:]])


def warm_pack(
    start: NDArray[np.float64], space: ParamSpace, n_agents: int, seed: int
) -> NDArray[np.float64]:
    """The initial pack of a warm-started search: ``start`` itself, then ``n_agents − 1`` wolves
    around it (Gaussian, σ = :data:`WARM_SPREAD` of each box width, clipped to the box; drawn
    from ``seed``, apart from the GWO's own generator)."""
    lo, hi = np.asarray(space.lower), np.asarray(space.upper)
    start = np.clip(np.asarray(start, dtype=float), lo, hi)
    rng = np.random.default_rng([int(seed), 0x3A4D])
    cloud = start + WARM_SPREAD * (hi - lo) * rng.standard_normal((n_agents - 1, space.dim))
    return np.vstack([start, np.clip(cloud, lo, hi)])


def _twin_scales(twins: Any, n: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Dead-zone and Coulomb factors (:func:`controllers.compensation.compensation_factors`),
    ``(n, 1)`` each, of one twin config, a list of ``n`` (one per row), or ``None`` (the
    reference twin)."""
    if twins is None or isinstance(twins, TwinConfig):
        twins = [twins] * n
    if len(twins) != n:
        raise ValueError(f"{len(twins)} twin configs for {n} candidate rows")
    return compensation_factors(list(twins))


def pdc_kwargs(
    X: NDArray[np.float64], ff_state: str = "inverse", twins: Any = None
) -> dict[str, Any]:
    """TrackingPDC arguments of a pack ``X (S, d)`` (leading axis = twin), or of one candidate
    ``x (d,)`` (no twin axis): ``d = 10`` (:data:`PDC_SPACE`, poles per joint) or ``d = 52``
    (:data:`PDC_RULES_SPACE`, poles per rule and joint).  The compensations are stated for the
    reference twin and scaled to each row's twin (``twins``: one config, one per row, or
    ``None``)."""
    X = np.asarray(X, dtype=float)
    one = X.ndim == 1
    X = np.atleast_2d(X)
    S, d = X.shape
    poles: NDArray[np.float64]
    if d == PDC_SPACE.dim:
        poles = X[:, :6].reshape(S, 2, 3)
    elif d == PDC_RULES_SPACE.dim:
        poles = X[:, : 2 * N_RULES * 3].reshape(S, 2, N_RULES, 3)
    else:
        raise ValueError(
            f"a PDC candidate has {PDC_SPACE.dim} (poles per joint) or {PDC_RULES_SPACE.dim} "
            f"(poles per rule) parameters, got {d}"
        )
    f_dz, f_c = _twin_scales(twins, S)
    out = {
        "poles": poles,
        "ff_scale": X[:, -4:-3],
        "deadzone": X[:, -3:-2] * f_dz,
        "coulomb": X[:, -2:] * f_c,
    }
    if one:
        out = {k: v[0] for k, v in out.items()}
    return out | {"ff_state": ff_state, **PDC_FIXED}


_PID_KEYS = ("kp", "ki", "kd", "kv", "kc")
#: Controller families the scorer builds.
_KINDS = ("pdc", "pdc-rules", "pid", "pdc-lmi")


def pid_kwargs(X: NDArray[np.float64], twins: Any = None) -> dict[str, Any]:
    """PID arguments of a pack ``X (S, d)``, or of one candidate ``x (d,)`` (no twin axis):
    ``d = 11`` (:data:`PID_SPACE`, gains per joint) or ``d = 6`` (:data:`PID_SHARED_SPACE`);
    ``kc`` and ``deadzone`` scaled to each row's twin as in :func:`pdc_kwargs`."""
    X = np.asarray(X, dtype=float)
    one = X.ndim == 1
    X = np.atleast_2d(X)
    d = X.shape[1]
    if d == PID_SPACE.dim:  # (S, 2) per gain: joint columns
        out = {k: X[:, [i, 5 + i]] for i, k in enumerate(_PID_KEYS)}
        out["deadzone"] = X[:, 10:11]
    elif d == PID_SHARED_SPACE.dim:
        out = {k: X[:, i : i + 1] for i, k in enumerate((*_PID_KEYS, "deadzone"))}
    else:
        raise ValueError(
            f"a PID candidate has {PID_SPACE.dim} (gains per joint) or {PID_SHARED_SPACE.dim} "
            f"(shared gains) parameters, got {d}"
        )
    f_dz, f_c = _twin_scales(twins, X.shape[0])
    out["kc"], out["deadzone"] = out["kc"] * f_c, out["deadzone"] * f_dz
    if one:
        out = {k: v[0] for k, v in out.items()}
    return out | PID_FIXED


def make_controller(
    kind: str,
    X: NDArray[np.float64],
    *,
    Ts: float,
    reference: Any,
    model: TSModel | None = None,
    ff_state: str = "inverse",
    twins: Any = None,
) -> Any:
    """The controller of ``kind`` ("pdc", "pdc-rules" or "pid"; the parameter count of ``X`` says
    which space) for a pack ``X`` (per-twin parameters) or one candidate ``x`` (1-D: a controller
    for one twin); ``twins`` the twin config(s) driven (the compensations are scaled to them;
    ``None`` = the reference twin)."""
    if kind in ("pdc", "pdc-rules"):
        m = TSModel.article() if model is None else model
        return TrackingPDC(m, Ts=Ts, reference=reference, **pdc_kwargs(X, ff_state, twins))
    if kind == "pid":
        return PID(Ts=Ts, reference=reference, **pid_kwargs(X, twins))
    if kind == "pdc-lmi":
        scales = _twin_scales(twins, np.atleast_2d(X).shape[0])
        return TrackingPDC(robot_models(), Ts=Ts, reference=reference, **lmi_kwargs(X, *scales))
    raise ValueError(f"unknown controller kind {kind!r}; valid: {_KINDS}")


def second_lap_rmse(q_ref: NDArray, q_meas: NDArray, t: NDArray, start: float) -> NDArray:
    """RMSE (deg) per twin and joint over ``t >= start``: q_meas (n, nsim, nj), q_ref (n, nj)."""
    sel = t >= start
    err = np.degrees(q_meas[sel] - q_ref[sel][:, None, :])
    return np.sqrt(np.mean(err**2, axis=0))


#: What the candidates of a tuning can be told (:class:`CoupledScorer`): each scenario twin's
#: truth, or the nominal twin (the way an uncalibrated robot runs).
TUNING_BELIEFS: tuple[str, ...] = ("truth", "nominal")


def tuning_told(belief: str) -> TwinConfig | None:
    """The twin a controller tuned under ``belief`` (:data:`TUNING_BELIEFS`) is told: None for
    ``truth`` (each twin its own), the nominal scenario twin for ``nominal``."""
    if belief not in TUNING_BELIEFS:
        raise ValueError(f"unknown tuning belief {belief!r}; valid: {list(TUNING_BELIEFS)}")
    return None if belief == "truth" else scenario_config(*SCENARIOS["nominal (1.5 kg)"])


class CoupledScorer:
    """Scores packs of candidates on batched coupled twins (module docstring).

    Parameters
    ----------
    kind : {"pdc", "pid"}
    scenarios : dict name -> (payload, friction factor, dead zone)
    n_agents : int
        Pack size scored per call (the batch holds ``n_agents × len(scenarios)`` twins).
    Ts : float
        Control period (s).
    laps : float
        Run length in laps of the ellipse (2: score the second).
    base : TwinConfig, optional
        Twin that every scenario modifies instead of its preset.
    model : TSModel, optional
        TS model of the PDC (default the article's).
    nthread : int
        Threads of the batch (0: one per CPU).
    ff_state : str
        Feed-forward structure of the PDC (:class:`~controllers.tracking_pdc.TrackingPDC`).
    belief : str
        What every candidate is told while it is scored (:data:`TUNING_BELIEFS`): ``truth``
        (each scenario twin, its compensations scaled to the twin's dead zone and Coulomb
        friction: how every shipped gain was tuned) or ``nominal`` (the nominal twin, whatever
        twin it drives: tuned the way an uncalibrated robot runs).
    """

    def __init__(
        self,
        kind: str,
        scenarios: dict[str, Scenario],
        *,
        n_agents: int,
        Ts: float = ARTICLE_TS_ASSUMED_S,
        laps: float = 2.0,
        base: TwinConfig | None = None,
        model: TSModel | None = None,
        nthread: int = 2,
        ff_state: str = "inverse",
        belief: str = "truth",
    ) -> None:
        if kind not in _KINDS:
            raise ValueError(f"unknown controller kind {kind!r}; valid: {_KINDS}")
        if belief not in TUNING_BELIEFS:
            raise ValueError(f"unknown tuning belief {belief!r}; valid: {list(TUNING_BELIEFS)}")
        if int(n_agents) != n_agents or n_agents < 1:
            raise ValueError(f"n_agents must be a positive integer, got {n_agents}")
        if not scenarios:
            raise ValueError("the scenario set is empty")
        self.kind = kind
        self.scenarios = dict(scenarios)
        self.n_agents = int(n_agents)
        self.Ts = float(Ts)
        self.reference = EllipseReference()
        self.period = 2 * math.pi / self.reference.omega
        self.duration = laps * self.period
        self.start = (laps - 1.0) * self.period
        self.model = model
        self.ff_state = ff_state
        self.configs = [scenario_config(*v, base=base) for v in self.scenarios.values()]
        self.nthread = nthread
        # one batch per model structure (e.g. the calibrated twin has no LuGre state)
        groups: dict[Any, list[int]] = {}
        for i, c in enumerate(self.configs):
            groups.setdefault(c.structure_key(), []).append(i)
        self.groups = list(groups.values())
        # one run spec per scenario twin: the one assembly builds the batches and the loops;
        # told: the twin itself, not told: the nominal twin, whatever twin the candidate drives
        self.belief = belief
        told = tuning_told(belief)
        self.specs = [
            scenario_spec(c, kind=kind, Ts=self.Ts, duration=self.duration, controller_twin=told)
            for c in self.configs
        ]
        self.plants = [
            build_plant([self.specs[i] for i in g] * self.n_agents, nthread=nthread)
            for g in self.groups
        ]

    @property
    def n_scenarios(self) -> int:
        """Number of scenarios."""
        return len(self.configs)

    def rmse(self, X: NDArray[np.float64]) -> NDArray[np.float64]:
        """Second-lap RMSE (deg), shape ``(S, n_scenarios, 2)``; ``inf`` for a failed batch run.

        A failing twin aborts the batched run; the pack is then re-scored in halves so that only
        the failing candidates get ``inf``.
        """
        X = np.atleast_2d(np.asarray(X, dtype=float))
        if X.shape[0] != self.n_agents:
            return np.concatenate([self._rmse_sub(X[i : i + 1]) for i in range(X.shape[0])])
        out = np.empty((X.shape[0], self.n_scenarios, 2))
        for g, plant in zip(self.groups, self.plants, strict=True):
            out[:, g] = self._rmse_batch(X, plant, g)
        return out

    def _rmse_batch(self, X: NDArray[np.float64], plant: Any, group: list[int]) -> NDArray:
        S, n = X.shape[0], len(group)
        Xt = np.repeat(X, n, axis=0)  # twin index = agent * n + scenario of the group
        specs = [self.specs[i] for i in group] * S  # the plant's order

        def candidates(*, plant: Any, reference: Any, told: Any) -> Any:
            return make_controller(
                self.kind,
                Xt,
                Ts=self.Ts,
                reference=reference,
                model=self.model,
                ff_state=self.ff_state,
                twins=told,
            )

        try:
            rec = assemble(specs, plant=plant, controller=candidates).run()
        except (SimulationError, FloatingPointError, LMIInfeasible):  # LMIs: a pdc-lmi row
            if S == 1:
                return np.full((1, n, 2), np.inf)
            return np.concatenate([self._rmse_sub(X[i : i + 1], group) for i in range(S)])
        r = second_lap_rmse(rec["q_ref"], rec["q_meas"], rec.t, self.start)
        r = np.where(np.isfinite(r), r, np.inf)
        return r.reshape(S, n, 2)

    def _rmse_sub(self, X: NDArray[np.float64], group: list[int] | None = None) -> NDArray:
        """One candidate on its own batches (all groups, or one)."""
        groups = self.groups if group is None else [group]
        out = np.empty((1, self.n_scenarios, 2))
        for g in groups:
            plant = build_plant([self.specs[i] for i in g], nthread=self.nthread)
            out[:, g] = self._rmse_batch(X, plant, g)
        return out if group is None else out[:, group]

    def __call__(self, X: NDArray[np.float64]) -> NDArray[np.float64]:
        """GWO cost: worst case over scenarios and joints of the second-lap RMSE (deg)."""
        return self.rmse(X).max(axis=(1, 2))


def score_one_at_a_time(
    kind: str,
    X: NDArray[np.float64],
    scenarios: dict[str, Scenario],
    *,
    Ts: float = ARTICLE_TS_ASSUMED_S,
    model: TSModel | None = None,
    ff_state: str = "inverse",
) -> NDArray[np.float64]:
    """The same cost as :class:`CoupledScorer`, one twin (a batch of one) at a time."""
    ref = EllipseReference()
    period = 2 * math.pi / ref.omega
    out = np.empty(len(X))
    for i, x in enumerate(np.atleast_2d(X)):
        worst = 0.0
        for v in scenarios.values():
            spec = scenario_spec(scenario_config(*v), kind=kind, Ts=Ts, duration=2 * period)

            def candidate(*, plant: Any, reference: Any, told: Any, x: Any = x) -> Any:
                return make_controller(
                    kind, x, Ts=Ts, reference=reference, model=model, ff_state=ff_state, twins=told
                )

            try:
                rec = assemble(spec, controller=candidate).run()
            except SimulationError:
                worst = np.inf
                break
            q_meas = rec["q_meas"].reshape(len(rec.t), 1, -1)
            worst = max(worst, float(second_lap_rmse(rec["q_ref"], q_meas, rec.t, period).max()))
        out[i] = worst
    return out


# ---------------------------------------------------------------------------- campaign
@dataclass(frozen=True, kw_only=True)
class CoupledBudget:
    """GWO budget per controller: iterations, agents, seed, leader rule."""

    iterations: int = 12
    agents: int = 10
    seed: int = 2025
    leaders: str = "elitist"
    extra: dict[str, Any] = field(default_factory=dict)
    scenarios: str = "default"

    def validate(self) -> None:
        """Refuse a scenario set :data:`SCENARIO_SETS` does not name (listing the valid ones)."""
        if self.scenarios not in SCENARIO_SETS:
            raise ValueError(
                f"unknown scenario set {self.scenarios!r}; valid: {list(SCENARIO_SETS)}"
            )

    @property
    def twins(self) -> dict[str, Scenario]:
        """The tuning set it scores on (:data:`SCENARIO_SETS`)."""
        self.validate()
        return SCENARIO_SETS[self.scenarios]


def _gwo(
    kind: str,
    space: ParamSpace,
    budget: CoupledBudget,
    Ts: float,
    progress: bool,
    nthread: int,
    model: TSModel | None,
    ff_state: str = "inverse",
    belief: str = "truth",
    init: NDArray[np.float64] | None = None,
) -> dict[str, Any]:
    scorer = CoupledScorer(
        kind,
        budget.twins,
        n_agents=budget.agents,
        Ts=Ts,
        nthread=nthread,
        model=model,
        ff_state=ff_state,
        belief=belief,
    )
    t0, c0 = time.perf_counter(), time.process_time()
    res = grey_wolf(
        scorer,
        dim=space.dim,
        lower=space.lower,
        upper=space.upper,
        n_agents=budget.agents,
        n_iter=budget.iterations,
        seed=budget.seed,
        progress=progress,
        desc=f"GWO {kind}",
        leaders=budget.leaders,
        init=init,
    )
    wall = time.perf_counter() - t0
    return {
        "x": res.x,
        "cost": res.cost,
        "history": res.history.tolist(),
        "wall_s": wall,
        "cpu_s": time.process_time() - c0,  # this process's CPU (its batch threads included)
        "n_evals": res.n_evals,
        "params": space.as_dict(res.x),
        "ff_state": ff_state,
        "candidates_per_s": res.n_evals / wall,
    } | ({} if belief == "truth" else {"belief": belief})


def evaluate_controllers(
    controllers: dict[str, Callable[[TwinConfig], Any] | str],
    twins: dict[str, Scenario],
    Ts: float,
    belief: TwinConfig | None = None,
    calibrate: bool = False,
) -> dict[str, dict[str, dict[str, Any]]]:
    """Second-lap RMSE of every named controller on every twin (one at a time): a registry
    name (the registry's controller, told what the spec says) or a factory ``f(told_config)``.
    ``belief``: the twin every controller is told (None: each twin's truth); ``calibrate``:
    told instead the start-up calibration's estimate of each twin
    (:mod:`experiments.self_calibration`)."""
    ref = EllipseReference()
    period = 2 * math.pi / ref.omega
    out: dict[str, dict[str, dict[str, Any]]] = {}  # numbers, and "failed": why
    for cname, factory in controllers.items():
        out[cname] = {}
        for tname, v in twins.items():
            spec = scenario_spec(
                scenario_config(*v), kind="pdc", Ts=Ts, duration=2 * period, controller_twin=belief
            )
            if calibrate:
                spec = spec.replace(controller_twin=None, calibrate=True)
            builder = None
            if isinstance(factory, str):  # the registry's controller of that name
                spec = spec.replace(controller=factory)
            else:

                def builder(*, plant: Any, reference: Any, told: Any, f: Any = factory) -> Any:
                    return f(told)

            try:
                calibrate_specs(spec)  # calibrate: the start-up calibration, told to the spec
                rec = assemble(spec, controller=builder).run()
                q = rec["q_meas"].reshape(len(rec.t), 1, -1)
                r = second_lap_rmse(rec["q_ref"], q, rec.t, period)[0]
                out[cname][tname] = {
                    "q1": float(r[0]),
                    "q12": float(r[1]),
                    "peak_pwm": float(np.abs(rec["pwm"]).max()),
                }
            except SimulationError as exc:
                out[cname][tname] = {"q1": math.inf, "q12": math.inf, "failed": str(exc)}
    return out


def tuned_data(
    design: Design,
    result: dict[str, Any],
    *,
    Ts: float,
    budget: CoupledBudget,
    command: str,
    runs: list[dict[str, Any]] | None = None,
) -> dict[str, Any]:
    """The JSON document of a tuned design (``controllers/data/<design.file>``).

    ``result`` is the selected GWO run (``x``, ``cost``, ``seed``); ``runs`` every run of the
    design (seed and cost), recorded beside the budget."""
    x = np.asarray(result["x"], dtype=float)
    runs = [] if runs is None else runs
    common = {
        "Ts": Ts,
        "joint_names": ["q1", "q12"],
        "command": command,
        "design": design.name,
        "seed": int(result.get("seed", budget.seed)),
        "budget": {
            "iterations": budget.iterations,
            "agents": budget.agents,
            "leaders": budget.leaders,
            "runs": max(1, len(runs)),
            "seeds": [int(r["seed"]) for r in runs] or [int(budget.seed)],
            "evaluations_per_run": budget.iterations * budget.agents,
        },
        "space": {
            "dim": design.space.dim,
            "names": list(design.space.names),
            "lower": list(design.space.lower),
            "upper": list(design.space.upper),
        },
        "runs": [
            {
                "seed": int(r["seed"]),
                "cost_deg": float(r["cost"]),
                "wall_s": float(r.get("wall_s", math.nan)),
            }
            for r in runs
        ],
        "selected": "the run with the lowest tuning cost",
        "cost_deg": float(result["cost"]),
        "scenarios": {
            k: dict(
                zip(
                    ("payload_kg", "friction_factor", "deadzone", "preset", "counterweight"),
                    v,
                    strict=True,
                )
            )
            for k, v in budget.twins.items()
        },
        "scenario_set": budget.scenarios,
        "cost": "worst case over the scenarios of the larger joint RMSE, second ellipse lap",
        # the compensations below are for this twin; a controller on another twin scales them
        # by its dead zone and Coulomb friction over these (controllers.compensation)
        "compensation_reference": dict(COMPENSATION_REFERENCE),
    }
    if design.kind == "pdc":
        kw = pdc_kwargs(x, design.ff_state)  # no twin: the reference twin's compensations
        params = {
            "poles": np.asarray(kw["poles"]).tolist(),
            "ff_scale": [float(kw["ff_scale"][0])] * 2,
            "deadzone": [float(kw["deadzone"][0])] * 2,
            "coulomb": np.asarray(kw["coulomb"]).tolist(),
            "ff_state": design.ff_state,
            **PDC_FIXED,
        }
        return {"format": "rehabtwin.tuned_pdc/1", **common, "params": params}
    if design.kind == "pdc-lmi":
        lp = lmi_params(x)
        params = {
            "gains": lp["gains"].tolist(),
            **{k: lp[k] for k in ("decay", "z_ratio", "ff_scale", "deadzone", "coulomb")},
            "certificate": lp["certificate"],
            "ts_models": dict(ROBOT_TS_FILES),
            **{k: v for k, v in LMI_FIXED.items()},
        }
        return {"format": "rehabtwin.tuned_pdc_lmi/1", **common, "params": params}
    kw = pid_kwargs(x)
    params = {
        k: np.broadcast_to(kw[k], (2,)).astype(float).tolist() for k in (*_PID_KEYS, "deadzone")
    } | PID_FIXED
    return {"format": "rehabtwin.tuned_pid/1", **common, "params": params}


def _stored_runs(
    designs: tuple[str, ...],
    seeds: tuple[int, ...],
    budget: CoupledBudget,
    Ts: float,
    run_dir: Path | None,
    belief: str = "truth",
    warm: dict[str, dict[str, Any] | None] | None = None,
) -> tuple[dict[tuple[str, int], dict[str, Any]], list[tuple[str, int]]]:
    """The GWO runs ``run_dir`` holds already (written by the same design, seed, budget, Ts and
    warm start; None: none reused), by ``(design, seed)``, and the ``(design, seed)`` runs still
    to do."""
    results: dict[tuple[str, int], dict[str, Any]] = {}
    todo = []
    warm = {} if warm is None else warm
    for name in designs:
        for seed in seeds:
            key = _run_key(name, seed, budget, Ts, belief, warm.get(name))
            f = None if run_dir is None else run_dir / f"{name}_{seed}.json"
            if f is not None and f.exists():
                try:
                    old = json.loads(f.read_text(encoding="utf-8"))
                except (OSError, ValueError):
                    old = {}
                if old.get("key") == key:
                    results[(name, seed)] = old["result"]
                    continue
            todo.append((name, seed))
    return results, todo


def _run_gwo_jobs(
    todo: list[tuple[str, int]],
    budget: CoupledBudget,
    Ts: float,
    nthread: int,
    progress: bool,
    workers: int,
    keep: Callable[[dict[str, Any]], None],
    belief: str = "truth",
    warm: dict[str, dict[str, Any] | None] | None = None,
) -> None:
    """Run the GWO run of each ``(design, seed)`` of ``todo`` (``workers`` at a time, in
    processes), each result handed to ``keep`` as it finishes; ``warm`` the warm start of each
    design that has one."""
    warm = {} if warm is None else warm
    jobs = [
        (
            n,
            s,
            budget.iterations,
            budget.agents,
            budget.leaders,
            Ts,
            nthread,
            progress and workers == 1,
            belief,
            warm.get(n),
            budget.scenarios,
        )
        for n, s in todo
    ]
    for result in as_finished(_gwo_job, jobs, workers):
        keep(result)


def _selected_per_design(
    designs: tuple[str, ...],
    seeds: tuple[int, ...],
    results: dict[tuple[str, int], dict[str, Any]],
    Ts: float,
    budget: CoupledBudget,
    command: str,
) -> dict[str, dict[str, Any]]:
    """Per design: its runs, the one with the lowest tuning cost (``best``) and the tuned file's
    data (:func:`tuned_data`)."""
    per: dict[str, dict[str, Any]] = {}
    for name in designs:
        d = DESIGNS[name]
        runs = [results[(name, s)] for s in seeds]
        best = min(runs, key=lambda r: r["cost"])
        per[name] = {
            "design": d,
            "best": best,
            "runs": runs,
            "data": tuned_data(d, best, Ts=Ts, budget=budget, command=command, runs=runs),
        }
    return per


def _gwo_job(
    job: tuple[str, int, int, int, str, float, int, bool, str, dict[str, Any] | None, str],
) -> dict[str, Any]:
    """One GWO run of a design (a process-pool task): ``(design, seed, iterations, agents,
    leaders, Ts, nthread, progress, belief, warm, scenarios)``; ``warm`` the warm start of a
    design that has one (:func:`warm_start`), else None; ``scenarios`` the tuning set's name."""
    name, seed, iterations, agents, leaders, Ts, nthread, progress, belief, warm, sset = job
    d = DESIGNS[name]
    budget = CoupledBudget(
        iterations=iterations, agents=agents, seed=seed, leaders=leaders, scenarios=sset
    )
    init = None if warm is None else warm_pack(np.asarray(warm["x"]), d.space, agents, seed)
    res = _gwo(
        d.kind, d.space, budget, Ts, progress, nthread, TSModel.article(), d.ff_state, belief, init
    )
    return (
        res
        | {"design": name, "seed": int(seed), "x": np.asarray(res["x"]).tolist()}
        | ({} if warm is None else {"warm_start": warm})
    )


def warm_start(
    name: str, source_runs: dict[int, dict[str, Any]], where: str
) -> dict[str, Any] | None:
    """The warm start of design ``name`` (None if it has none): the source design's run with
    the lowest tuning cost (ties: the lower seed) among ``source_runs`` (``{seed: result}``),
    mapped into the design's space (:func:`rules_from_shared`).  ``where`` names where the runs
    came from (recorded)."""
    d = DESIGNS[name]
    if d.warm_from is None:
        return None
    if not source_runs:
        raise ValueError(
            f"design {name!r} starts from the best {d.warm_from!r} run and {where} holds none "
            "tuned with this budget, Ts and belief: tune "
            f"{d.warm_from!r} in the same call (--designs {d.warm_from} {name}) or name a folder "
            "that holds its runs (--warm-from DIR)"
        )
    seed = min(source_runs, key=lambda s: (float(source_runs[s]["cost"]), s))
    src = source_runs[seed]
    return {
        "design": d.warm_from,
        "seed": int(seed),
        "cost": float(src["cost"]),
        "from": where,
        "x_source": [float(v) for v in src["x"]],
        "x": rules_from_shared(np.asarray(src["x"])).tolist(),
    }


def stored_source_runs(
    folder: Path, design: str, budget: CoupledBudget, Ts: float, belief: str
) -> dict[int, dict[str, Any]]:
    """The GWO runs of ``design`` in ``folder/runs`` tuned with the same budget (iterations,
    agents, leader rule), Ts and tuning belief (any seed; the code that produced them is
    recorded in their key, not required to be this one's), by seed."""
    out: dict[int, dict[str, Any]] = {}
    run_dir = Path(folder) / "runs"
    if not run_dir.is_dir():
        raise ValueError(f"--warm-from {folder}: no runs/ folder there")
    for f in sorted(run_dir.glob(f"{design}_*.json")):
        try:
            doc = json.loads(f.read_text(encoding="utf-8"))
            key, res = doc["key"], doc["result"]
        except (OSError, ValueError, KeyError):
            continue
        if (
            key.get("design") == design
            and key.get("iterations") == budget.iterations
            and key.get("agents") == budget.agents
            and key.get("leaders") == budget.leaders
            and float(key.get("Ts", math.nan)) == float(Ts)
            and key.get("belief", "truth") == belief
        ):
            out[int(key["seed"])] = res
    return out


def _run_key(
    name: str,
    seed: int,
    budget: CoupledBudget,
    Ts: float,
    belief: str = "truth",
    warm: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """What a GWO run file was produced by; the tuning belief only when not ``truth`` (a told
    run's key, and so its stored files, as before); the warm start's source run for a design
    that has one."""
    return (
        {
            "design": name,
            "seed": int(seed),
            "iterations": budget.iterations,
            "agents": budget.agents,
            "leaders": budget.leaders,
            "Ts": float(Ts),
            "space": list(DESIGNS[name].space.names),
            "produced_by": produced_by(),  # a model or code edit tunes again
        }
        | ({} if belief == "truth" else {"belief": belief})
        | ({} if warm is None else {"warm_start": {k: warm[k] for k in ("design", "seed", "x")}})
        | ({} if budget.scenarios == "default" else {"scenarios": budget.scenarios})
    )


def held_out_worst(validation: dict[str, dict[str, float]]) -> tuple[float, str]:
    """The worst case of one controller over the held-out twins (rows named ``held-out: …``):
    the larger joint RMSE (deg) and the twin where it happens (``inf`` for a failed twin)."""
    worst, where = -math.inf, ""
    for twin, v in validation.items():
        if not twin.startswith("held-out"):
            continue
        w = max(float(v["q1"]), float(v["q12"]))
        if w > worst:
            worst, where = w, twin
    return worst, where


def _check_tuning(
    designs: tuple[str, ...], seeds: tuple[int, ...], belief: str, ship: bool
) -> None:
    """Refuse designs, seeds or a belief :func:`tune_coupled` cannot mean (naming the valid
    ones), and shipping a tuning that was not told the truth."""
    unknown = [d for d in designs if d not in DESIGNS]
    if unknown or not designs:
        raise ValueError(f"unknown design(s) {unknown}; valid: {list(DESIGNS)}")
    if not seeds or len(set(seeds)) != len(seeds):
        raise ValueError(f"seeds must be distinct and at least one, got {seeds}")
    if belief not in TUNING_BELIEFS:
        raise ValueError(f"unknown tuning belief {belief!r}; valid: {list(TUNING_BELIEFS)}")
    if ship and belief != "truth":
        raise ValueError(
            f"a tuning told {belief!r} is compared, not shipped (the shipped gains are tuned told)"
        )


def _validate_selected(
    per: dict[str, dict[str, Any]], Ts: float
) -> tuple[dict[str, Any], dict[str, tuple[float, str]], dict[str, str], str]:
    """Every selected candidate of ``per`` and the article's PDC on the nominal and held-out
    twins: ``(validation, held-out worst per controller, label per design, winner)``."""
    model = TSModel.article()
    ref = EllipseReference()

    def factory(d: Design, x: Any) -> Callable[[TwinConfig], Any]:
        return lambda cfg: make_controller(
            d.kind, np.asarray(x), Ts=Ts, reference=ref, model=model, ff_state=d.ff_state, twins=cfg
        )

    factories: dict[str, Any] = {
        f"{v['design'].doc} ({name})": factory(v["design"], v["best"]["x"])
        for name, v in per.items()
    }
    factories["article PDC (pdc-article)"] = "pdc-article"  # the registry's, via the assembly
    twins = {"nominal (1.5 kg)": SCENARIOS["nominal (1.5 kg)"]} | {
        f"held-out: {k}": v for k, v in HELD_OUT.items()
    }
    validation = evaluate_controllers(factories, twins, Ts)
    worst = {c: held_out_worst(v) for c, v in validation.items()}
    label = {name: f"{v['design'].doc} ({name})" for name, v in per.items()}
    winner = min(per, key=lambda n: worst[label[n]][0])
    return validation, worst, label, winner


def warm_sources(
    designs: tuple[str, ...],
    warm_from: Path | None,
    budget: CoupledBudget,
    Ts: float,
    belief: str,
) -> dict[str, dict[int, dict[str, Any]]]:
    """The source runs of each warm-started design of ``designs`` whose source is not tuned in
    this call (read from ``warm_from``), by design; a design without any is refused here,
    before any tuning (:func:`warm_start`; the CLI calls it before it writes anything)."""
    later = tuple(n for n in designs if DESIGNS[n].warm_from is not None)
    stored = {
        n: stored_source_runs(Path(warm_from), str(DESIGNS[n].warm_from), budget, Ts, belief)
        for n in later
        if warm_from is not None and DESIGNS[n].warm_from not in designs
    }
    where = "this call (its source not in --designs, no --warm-from)"
    if warm_from is not None:
        where = f"--warm-from {warm_from}"
    for n in later:
        if DESIGNS[n].warm_from not in designs:
            warm_start(n, stored.get(n, {}), where)  # or raises
    return stored


def tune_coupled(
    out: Path | None,
    *,
    Ts: float = ARTICLE_TS_ASSUMED_S,
    budget: CoupledBudget | None = None,
    seeds: tuple[int, ...] | None = None,
    designs: tuple[str, ...] = tuple(DESIGNS),
    ship: bool = False,
    progress: bool = False,
    nthread: int = 2,
    command: str = "rehabtwin tune coupled --ship",
    workers: int = 1,
    resume: bool = True,
    belief: str = "truth",
    warm_from: Path | None = None,
) -> dict[str, Any]:
    """Tune every design with the same GWO runs, validate on held-out twins, ship.

    Every design of ``designs`` (:data:`DESIGNS`) gets one GWO run per seed of ``seeds``, each
    with ``budget.agents`` agents and ``budget.iterations`` iterations, on the same scenario set
    (:data:`SCENARIOS`, batched coupled twins, :class:`CoupledScorer`).  Per design the run with
    the lowest tuning cost is selected (the held-out twins play no part in it); every selected
    candidate is then run on the nominal and the held-out twins (:data:`HELD_OUT`), and the
    design with the lowest held-out worst case is named the winner.

    Parameters
    ----------
    out : path, optional
        Folder for ``coupled.{md,json}``, the tuned JSON files and ``runs/`` (one JSON per GWO
        run, written when the run ends).
    Ts : float
        Control period (s).
    budget : CoupledBudget
        Iterations, agents, leader rule (and the seed when ``seeds`` is None).
    seeds : tuple of int, optional
        One GWO run per seed and design (default ``(budget.seed,)``).
    designs : tuple of str
        Names of :data:`DESIGNS`.
    ship : bool
        Also write each design's selected parameters into ``controllers/data/``.
    progress : bool
        GWO progress bars.
    nthread : int
        Threads of each batch.
    command : str
        The command line recorded in the tuned files.
    workers : int
        GWO runs at a time (processes); the results do not depend on it.
    resume : bool
        Reuse a run file of ``out/runs`` written by the same design, seed, budget and Ts.
    belief : str
        What the candidates are told while tuned (:class:`CoupledScorer`, :data:`TUNING_BELIEFS`);
        a ``nominal`` tuning is not shipped (the shipped gains are tuned told).
    warm_from : path, optional
        A folder whose ``runs/`` hold the source design's runs for a warm-started design
        (``pdc-rules-warm`` starts from the best ``pdc`` run, :func:`warm_start`), tuned with the
        same budget, Ts and belief; not needed when the source design is tuned in this call
        (its runs are then the source).

    Returns
    -------
    dict
        ``{"designs": {name: {...}}, "validation": ..., "winner": ..., "markdown": ...}``.
    """
    budget = CoupledBudget() if budget is None else budget
    seeds = (budget.seed,) if seeds is None else tuple(int(s) for s in seeds)
    _check_tuning(designs, seeds, belief, ship)
    budget.validate()  # an unknown scenario set is refused here, before any tuning
    if ship and budget.scenarios != "default":
        raise ValueError(
            f"a tuning on the {budget.scenarios!r} scenario set is compared, not shipped (the "
            "shipped gains are tuned on the default set)"
        )
    run_dir = None if out is None else Path(out) / "runs"
    later = tuple(n for n in designs if DESIGNS[n].warm_from is not None)
    first = tuple(n for n in designs if n not in later)
    stored_sources = warm_sources(designs, warm_from, budget, Ts, belief)
    stored = run_dir if resume else None
    results, todo = _stored_runs(first, seeds, budget, Ts, stored, belief)

    def keep(res: dict[str, Any]) -> None:
        name, seed = res["design"], int(res["seed"])
        results[(name, seed)] = res
        if run_dir is not None:
            run_dir.mkdir(parents=True, exist_ok=True)
            key = _run_key(name, seed, budget, Ts, belief, res.get("warm_start"))
            doc = {"key": key, "result": res}
            atomic_write_text(
                run_dir / f"{name}_{seed}.json", json.dumps(doc, indent=2, default=jsonable) + "\n"
            )

    _run_gwo_jobs(todo, budget, Ts, nthread, progress, workers, keep, belief)
    warm: dict[str, dict[str, Any] | None] = {}
    for n in later:  # the sources: this call's runs, or the folder's
        src = str(DESIGNS[n].warm_from)
        if src in designs:
            warm[n] = warm_start(n, {s: results[(src, s)] for s in seeds}, "this call")
        else:
            warm[n] = warm_start(n, stored_sources[n], f"--warm-from {warm_from}")
    more, todo = _stored_runs(later, seeds, budget, Ts, stored, belief, warm)
    results |= more
    _run_gwo_jobs(todo, budget, Ts, nthread, progress, workers, keep, belief, warm)
    per = _selected_per_design(designs, seeds, results, Ts, budget, command)
    if out is not None:  # the tuned parameters first: the validation below takes a while
        Path(out).mkdir(parents=True, exist_ok=True)
        for v in per.values():
            atomic_write_text(Path(out) / v["design"].file, json.dumps(v["data"], indent=2) + "\n")
    validation, worst, label, winner = _validate_selected(per, Ts)
    md = (
        budget_markdown(per, budget, seeds)
        + "\n"
        + validation_markdown(validation, Ts)
        + "\n"
        + worst_markdown(worst, label[winner])
    )
    data = {
        "Ts": Ts,
        "seeds": list(seeds),
        "budget": {
            "iterations": budget.iterations,
            "agents": budget.agents,
            "leaders": budget.leaders,
        },
        "designs": {
            n: v["data"] | {"gwo": v["best"], "all_runs": v["runs"]} for n, v in per.items()
        },
        "validation": validation,
        "held_out_worst": {c: {"deg": w, "twin": t} for c, (w, t) in worst.items()},
        "winner": winner,
        "markdown": md,
    }
    if out is not None:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        atomic_write_text(out / "coupled.md", md)
        atomic_write_text(out / "coupled.json", json.dumps(data, indent=2, default=jsonable))
    if ship:
        root = Path(str(resources.files("controllers"))) / "data"
        root.mkdir(exist_ok=True)
        for v in per.values():
            atomic_write_text(root / v["design"].file, json.dumps(v["data"], indent=2) + "\n")
    return data


def budget_markdown(
    per: dict[str, dict[str, Any]], budget: CoupledBudget, seeds: tuple[int, ...]
) -> str:
    """The search dimensions and budgets of every design, and each GWO run's tuning cost."""
    head = (
        "| design | search space | dim | GWO runs (seeds) | agents x iterations | "
        "evaluations per run | tuning worst case per run (deg) | selected |"
    )
    rows = [head, "|---|---|---|---|---|---|---|---|"]
    for name, v in per.items():
        d = v["design"]
        costs = ", ".join(f"{r['cost']:.4f}" for r in v["runs"])
        rows.append(
            f"| `{name}` | {d.doc} | {d.space.dim} | {len(seeds)} "
            f"({', '.join(str(s) for s in seeds)}) | {budget.agents} x {budget.iterations} | "
            f"{budget.agents * budget.iterations} | {costs} | seed {v['best']['seed']} "
            f"({v['best']['cost']:.4f}) |"
        )
    warm = [
        f"`{name}` starts from `{w['design']}` seed {w['seed']} ({w['cost']:.4f}, {w['from']}; "
        "that search's evaluations come on top of its own)"
        for name, v in per.items()
        if (w := v["best"].get("warm_start")) is not None
    ]
    return "\n".join(rows) + (
        f"\n\nLeader rule {budget.leaders}; cost = worst case over the {len(budget.twins)} "
        f"scenario twins ({budget.scenarios} set) of the larger joint RMSE over the second "
        "ellipse lap." + "".join(f" {w}." for w in warm) + "\n"
    )


def worst_markdown(worst: dict[str, tuple[float, str]], winner: str) -> str:
    """Held-out worst case per controller (deg) and the twin where it happens."""
    rows = ["| controller | held-out worst case (deg) | on |", "|---|---|---|"]
    for c, (w, t) in worst.items():
        mark = " **(winner)**" if c == winner else ""
        rows.append(f"| {c}{mark} | {w:.4f} | {t.removeprefix('held-out: ')} |")
    return "\n".join(rows) + "\n"


def validation_markdown(validation: dict[str, dict[str, dict[str, float]]], Ts: float) -> str:
    """README-ready table: controller × twin, second-lap RMSE q1 / q12 (deg)."""
    twins = list(next(iter(validation.values())))
    head = "| controller | " + " | ".join(twins) + " |"
    sep = "|---|" + "---|" * len(twins)
    rows = []
    for c, per in validation.items():
        cells = []
        for t in twins:
            v = per[t]
            cells.append("failed" if "failed" in v else f"{v['q1']:.3f} / {v['q12']:.3f}")
        rows.append(f"| {c} | " + " | ".join(cells) + " |")
    note = (
        f"\nSecond lap of the article's ellipse on the coupled twin, Ts = {Ts} s; "
        "joint RMSE q1 / q12 in degrees.\n"
    )
    return "\n".join([head, sep, *rows]) + "\n" + note


def jsonable(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    raise TypeError(f"not JSON-serialisable: {type(o).__name__}")


#: What the controllers of :func:`validate_shipped` are told: ``truth`` (each held-out twin as it
#: is) or ``nominal`` (the nominal twin the shipped compensations are stated for, whatever twin
#: they drive: a calibration that does not follow the robot).
BELIEFS: tuple[str, ...] = ("truth", "nominal", "calibrated")


def validate_shipped(
    out: Path | None, *, Ts: float = ARTICLE_TS_ASSUMED_S, beliefs: tuple[str, ...] = ("truth",)
) -> dict[str, Any]:
    """The SHIPPED ``pdc``, ``pdc-rules``, ``pdc-article`` and ``pid`` on the nominal and held-out
    twins, with each one's held-out worst case.

    Each shipped file (``controllers/data/tuned_*.json``) records the command that regenerates
    it; this evaluates what is shipped, whatever run produced it (second lap, coupled twin).
    ``beliefs`` (:data:`BELIEFS`): what the controllers are told, one table block each (with
    more than one, the rows say which: ``told`` = the truth, ``not told`` = the nominal twin).
    Writes ``validation.{md,json}`` into ``out`` when given.
    """
    for b in beliefs:
        if b not in BELIEFS:
            raise ValueError(f"unknown belief {b!r}; valid: {list(BELIEFS)}")
    factories: dict[str, Any] = {  # the registry's controllers, built by the assembly
        "tuned PDC, poles per joint (pdc)": "pdc",
        "tuned PDC, poles per rule (pdc-rules)": "pdc-rules",
        "article PDC (pdc-article)": "pdc-article",
        "strong PID (pid)": "pid",
    }
    if resources.files("controllers").joinpath(LMI_FILE).is_file():  # once shipped
        factories["LMI-designed PDC (pdc-lmi)"] = "pdc-lmi"
    twins = {"nominal (1.5 kg)": SCENARIOS["nominal (1.5 kg)"]} | {
        f"held-out: {k}": v for k, v in HELD_OUT.items()
    }
    nominal = scenario_config(*SCENARIOS["nominal (1.5 kg)"])
    validation: dict[str, dict[str, dict[str, float]]] = {}
    per_belief: dict[str, Any] = {}
    for b in beliefs:
        v = evaluate_controllers(
            factories,
            twins,
            Ts,
            belief=None if b == "truth" else nominal,
            calibrate=b == "calibrated",
        )
        per_belief[b] = v
        if len(beliefs) == 1:
            validation = v
        else:
            label = {"truth": "told", "nominal": "not told", "calibrated": "self-calibrated"}[b]
            validation |= {f"{c}, {label}": row for c, row in v.items()}
    worst = {c: held_out_worst(v) for c, v in validation.items()}
    winner = min(worst, key=lambda c: worst[c][0])
    md = validation_markdown(validation, Ts) + "\n" + worst_markdown(worst, winner)
    if beliefs != ("truth",):
        md += (
            "Told: each controller's compensations are scaled to the twin it drives (its true "
            "dead zone and Coulomb friction); not told: to the nominal twin (dead zone 6 "
            "counts, Coulomb 0.6 N m) whatever twin it drives.\n"
        )
    data = {
        "Ts": Ts,
        "beliefs": list(beliefs),
        "validation": validation,
        "by_belief": per_belief,
        "markdown": md,
        "winner": winner,
        "held_out_worst": {c: {"deg": w, "twin": t} for c, (w, t) in worst.items()},
    }
    if out is not None:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        atomic_write_text(out / "validation.md", md)
        atomic_write_text(out / "validation.json", json.dumps(data, indent=2, default=jsonable))
    return data
