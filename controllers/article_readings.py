"""Readings of the article's PDC law: every convention the printed numbers leave open, by name.

The article prints the PDC law as ``u(k) = −Σ h_i(z(k)) K_i x(k)`` (Eq. 29) and its gain blocks
as magnitudes (the extraction lost the minus signs; the signs of the TS consequents are
reconstructed in ``docs/ts_reconstruction.md``).  What it does not pin, and what a *reading* of
the law therefore has to choose (per tick ``k``, angles in deg, command in PWM counts):

``mount`` (per joint, ``M``)
    The actuator's mounting: ``+1`` the TS model's angle is the joint angle, ``−1`` the motor is
    mirrored, so the model's (motor) coordinate is ``θ_m = −q`` and a positive PWM turns the
    joint negatively.  The controller works in motor coordinates: ``θ_m = d·θ``, ``r_m = d·r``,
    and sends ``u_pwm = d·u_m`` to a twin whose driver and encoder have the default direction
    (+1, joint frame; see ``twin.config.DriverConfig.direction``): the mirror is the
    controller's, the shipped twin and the other controllers are unaffected.
``gain`` (per joint, ``K``)
    The sign of the joint's gain block: ``+1`` the reconstructed signed gains (``u = −K x`` places
    the printed poles on the reconstructed model), ``−1`` the block negated.
``error`` (``E``)
    ``+``: ``x = [θ(k) − r(k), θ(k−1) − r(k−1)]``; ``−``: ``x = [r(k) − θ(k), …]``.  With the
    rest of a reading equal, ``E−`` is the same law as ``E+`` with both gain signs flipped
    (:meth:`Reading.canonical`); both are listed because the article could mean either.
``premise`` (``u1`` / ``u0``)
    The premise ``z = (θ(k), θ(k−1), u)`` with ``u = u(k−1)`` (the last applied command) or
    ``u = u(k)`` resolved by 5 fixed-point iterations from ``u(k−1)``.
``affine`` (``A0`` / ``Ac`` / ``Ae`` / ``Af``)
    What the law does with the consequents' offsets ``c_i`` (the text is silent):
    ``A0`` ignores them (pure error feedback, Eq. 29 as printed);
    ``Ac`` cancels the blended offset, ``u_a = −Σ h c / Σ h b``;
    ``Ae`` adds the blended equilibrium input at the reference,
    ``u_a = (Σ h (1 − a₁ − a₂) r(k) − Σ h c) / Σ h b`` (the command that holds the model at rest
    at ``r``);
    ``Af`` adds the full one-step model inverse to ``r(k+1)``,
    ``u_a = (r(k+1) − Σ h (a₁ r(k) + a₂ r(k−1) + c)) / Σ h b``.
    ``Σ h b`` is floored at ``±b_min`` = 0.01 deg/count (it changes sign between the θ-Neg and
    θ-Pos rules).
``drive`` (``clip`` / ``free`` / ``dz<W>``)
    ``clip``: the controller saturates at ±255 and its premise memory holds the clipped command;
    ``free``: no controller clip (the plant's driver saturates), the memory holds the raw law;
    ``dz<W>``: ``clip`` after the exact inverse of a ``W``-count driver dead zone
    (:func:`controllers.compensation.deadzone_inverse`, blend width 1 count), ``0 ≤ W ≤``
    :data:`DZ_MAX` counts (``dz6``: the nominal twin's 6 counts; the reading study fits ``W``,
    ``experiments/readings.py``).  ``dz0`` is ``clip``.
``single`` (``t6`` / ``eq38``)
    The gains of a single actuator (§4.3, §4.4): Table 6's poles (the printed block labelled
    "gains for joint q1") or Eq. 38 as printed (matches no pole table; signs those of the
    Table 6 reconstruction rule by rule).  Two-joint runs use the printed per-joint blocks
    (q1: Table 6, q12: Table 8 q2).

``init`` (``ir`` / ``i0``; a protocol choice, not the law's)
    The run starts at rest on the reference (``ir``: θ(0) = θ(−1) = r(0)) or at rest at 0
    (``i0``: θ(0) = θ(−1) = 0, the controller's memory reset as always: θ(−1) = θ(0),
    r(−1) = r(0), u(−1) = 0).  §4.5 describes an initial jump and a q12 overshoot; the ellipse
    starts at (30.9°, 29.7°); the sine starts at 0, where both coincide.  Only the study kernel
    and a run's start can express it: :class:`ReadingPDC` refuses an ``i0`` reading.
``block12`` (``q8`` / ``q6``)
    The gains on q12 in two-joint runs: the printed q2 block (Table 8 q2's poles, ``q8``) or
    Table 6's block, the single actuator's (``q6``: "the above gains were obtained from
    trajectory tests with a single actuator. To deploy them on both actuators ...").
``state`` (``Sr`` / ``Sh``)
    The delayed error: ``θ(k−1) − r(k−1)`` (``Sr``, each sample's own reference) or
    ``θ(k−1) − r(k)`` (``Sh``, the reference held over the state's two samples).

A reading's name is the code of its choices, e.g. ``M++_K++_E+_u1_A0_clip_t6`` (the plain
reading: no mirrored motor, the reconstructed gain signs, a ±255 clip, Table 6's gains; the law of
``PDCController(law="article")``), followed by ``_i0``, ``_q6``, ``_Sh`` where those
(second-pass) families take their non-default choice (the defaults ``ir``, ``q8``, ``Sr`` are
never written, so every name of the first pass keeps its meaning).
:func:`parse_reading` / :attr:`Reading.name` round-trip it.
:class:`ReadingPDC` is the controller (batchable over twins); :func:`reading_rmse_batch` the
compiled simulation of many readings on the TS model (the reading study,
``experiments/readings.py``), the same law tick for tick (tested).
"""

from __future__ import annotations

import itertools
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from controllers.ackermann import rule_gains
from controllers.article import ARTICLE_POLES
from controllers.compensation import deadzone_inverse
from identification.reconstruction import load_printed
from identification.ts_model import TSModel
from twin.units import PWM_MAX, rad_to_deg

__all__ = [
    "AFFINES",
    "BEST_READING",
    "BEST_READING_RESIDUAL",
    "DRIVES",
    "PREMISES",
    "SINGLES",
    "Reading",
    "ReadingError",
    "ReadingPDC",
    "check_dz_width",
    "enumerate_readings",
    "eq38_gains",
    "parse_reading",
    "reading_gains",
    "reading_rmse_batch",
    "rule_loops",
]

AFFINES: tuple[str, ...] = ("A0", "Ac", "Ae", "Af")
#: Drive kinds (``dz`` takes a width: names ``dz<W>``).
DRIVES: tuple[str, ...] = ("clip", "free", "dz")
INITS: tuple[str, ...] = ("ir", "i0")
BLOCKS12: tuple[str, ...] = ("q8", "q6")
STATES: tuple[str, ...] = ("Sr", "Sh")
#: Largest dead-zone width (counts) a ``dz<W>`` drive may compensate: the range of the fit.
DZ_MAX: float = 10.0
PREMISES: tuple[str, ...] = ("u1", "u0")
SINGLES: tuple[str, ...] = ("t6", "eq38")
#: Floor on |Σ h b| in the affine terms (deg per count).
B_MIN: float = 0.01
#: Fixed-point iterations of the ``u0`` premise.
N_FIXED_POINT: int = 5
#: Dead zone (counts) the ``dz6`` drive compensates (the nominal twin's, ``twin.constants``).
DZ_COUNTS: float = 6.0
_DIVERGED = 1e6


class ReadingError(ValueError):
    """A reading name or choice that is not one of the enumerated conventions."""


def _sign(s: str) -> int:
    return 1 if s == "+" else -1


def format_width(w: float) -> str:
    """The canonical spelling of a dead-zone width in a name (``6``, ``4.5``)."""
    return f"{float(w):g}"


def check_dz_width(w: Any, what: str = "dead-zone width") -> float:
    """A dead-zone width (counts) in ``[0, DZ_MAX]``.

    Raises
    ------
    ReadingError
        For a value that is not a number in ``[0, 10]`` (the message names the value).
    """
    try:
        v = float(w)
    except (TypeError, ValueError):
        raise ReadingError(
            f"{what} must be a number of counts in [0, {DZ_MAX:g}], got {w!r}"
        ) from None
    if not (math.isfinite(v) and 0.0 <= v <= DZ_MAX):
        raise ReadingError(f"{what} must be in [0, {DZ_MAX:g}] counts, got {w!r}")
    return v


@dataclass(frozen=True)
class Reading:
    """One reading of the article's law (module docstring).

    Attributes
    ----------
    mount : tuple of int
        Per joint (q1, q12): +1 or −1.
    gain : tuple of int
        Per joint: sign of the gain block, +1 or −1.
    error : int
        +1: ``e = θ − r``; −1: ``e = r − θ``.
    premise, affine, single : str
        One of :data:`PREMISES`, :data:`AFFINES`, :data:`SINGLES`.
    drive : str
        ``"clip"``, ``"free"`` or ``"dz<W>"`` (``W`` in counts, 0 … :data:`DZ_MAX`; stored in its
        canonical spelling, :func:`format_width`).
    init, block12, state : str
        One of :data:`INITS`, :data:`BLOCKS12`, :data:`STATES` (the second-pass families).
    """

    mount: tuple[int, int] = (1, 1)
    gain: tuple[int, int] = (1, 1)
    error: int = 1
    premise: str = "u1"
    affine: str = "A0"
    drive: str = "clip"
    single: str = "t6"
    init: str = "ir"
    block12: str = "q8"
    state: str = "Sr"

    def __post_init__(self) -> None:
        for key in ("mount", "gain"):
            v = tuple(int(x) for x in getattr(self, key))
            if len(v) != 2 or any(x not in (1, -1) for x in v):
                raise ReadingError(
                    f"reading.{key} must be two signs (+1/-1) for (q1, q12), got {v}"
                )
            object.__setattr__(self, key, v)
        if self.error not in (1, -1):
            raise ReadingError(f"reading.error must be +1 or -1, got {self.error!r}")
        for key, valid in (("premise", PREMISES), ("affine", AFFINES), ("single", SINGLES),
                           ("init", INITS), ("block12", BLOCKS12),
                           ("state", STATES)):  # fmt: skip
            if getattr(self, key) not in valid:
                raise ReadingError(
                    f"reading.{key} must be one of {list(valid)}, got {getattr(self, key)!r}"
                )
        d = str(self.drive)
        if d not in ("clip", "free"):
            if not d.startswith("dz"):
                raise ReadingError(
                    f"reading.drive must be 'clip', 'free' or 'dz<W>' (W in [0, {DZ_MAX:g}] "
                    f"counts), got {self.drive!r}"
                )
            w = check_dz_width(d[2:], f"reading.drive {d!r}: the dead-zone width")
            object.__setattr__(self, "drive", f"dz{format_width(w)}")

    @property
    def drive_kind(self) -> str:
        """``"clip"``, ``"free"`` or ``"dz"``."""
        return "dz" if self.drive.startswith("dz") else self.drive

    @property
    def dz_width(self) -> float:
        """The compensated dead zone (counts); 0 for ``clip`` and ``free``."""
        return float(self.drive[2:]) if self.drive_kind == "dz" else 0.0

    @property
    def name(self) -> str:
        """The reading's stable name, e.g. ``M++_K++_E+_u1_A0_clip_t6`` (+ ``_i0_q6_Sh``)."""

        def s(v: int) -> str:
            return "+" if v > 0 else "-"

        signs = f"M{s(self.mount[0])}{s(self.mount[1])}_K{s(self.gain[0])}{s(self.gain[1])}"
        base = f"{signs}_E{s(self.error)}_{self.premise}_{self.affine}_{self.drive}_{self.single}"
        for key in ("init", "block12", "state"):
            v = getattr(self, key)
            if v != type(self).__dataclass_fields__[key].default:
                base += f"_{v}"
        return base

    def canonical(self) -> Reading:
        """The same law written with ``E+`` (``E−`` = ``E+`` with both gain signs flipped)."""
        if self.error == 1:
            return self
        return replace(self, gain=(-self.gain[0], -self.gain[1]), error=1)

    def law(self) -> Reading:
        """The reading without its protocol choice (``init`` back to ``ir``): the controller's."""
        return replace(self, init="ir")

    def feedback_sign(self, joint: int) -> int:
        """``σ`` of ``u_fb = −σ Σ h K (θ − r)`` for joint index ``joint`` (gain × error)."""
        return self.gain[joint] * self.error

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready fields and the name."""
        return {"name": self.name, "mount": list(self.mount), "gain": list(self.gain),
                "error": self.error, "premise": self.premise, "affine": self.affine,
                "drive": self.drive, "dz_width": self.dz_width, "single": self.single,
                "init": self.init, "block12": self.block12,
                "state": self.state}  # fmt: skip


_NAME = re.compile(
    r"^M([+-])([+-])_K([+-])([+-])_E([+-])_(u1|u0)_(A0|Ac|Ae|Af)_(clip|free|dz[0-9.]+)_(t6|eq38)"
    r"(_i0)?(_q6)?(_Sh)?$"
)


def parse_reading(name: str | Reading) -> Reading:
    """The :class:`Reading` of a name.

    The form is ``M±±_K±±_E±_{u1,u0}_{A0,Ac,Ae,Af}_{clip,free,dz<W>}_{t6,eq38}`` followed by
    ``_i0``, ``_q6``, ``_Sh`` (in that order) where they apply.

    Raises
    ------
    ReadingError
        For a name not of that form (the message gives the form and an example), or a dead-zone
        width outside ``[0, 10]`` counts.
    """
    if isinstance(name, Reading):
        return name
    m = _NAME.match(str(name))
    if m is None:
        raise ReadingError(
            f"unknown reading {name!r}; a reading is named "
            "M<q1><q12>_K<q1><q12>_E<sign>_<u1|u0>_<A0|Ac|Ae|Af>_<clip|free|dz<W>>_<t6|eq38>"
            "[_i0][_q6][_Sh] with signs + or - and W in [0, 10] counts, e.g. "
            "M++_K++_E+_u1_A0_clip_t6 (controllers/article_readings.py)"
        )
    g = m.groups()
    return Reading(
        mount=(_sign(g[0]), _sign(g[1])), gain=(_sign(g[2]), _sign(g[3])), error=_sign(g[4]),
        premise=g[5], affine=g[6], drive=g[7], single=g[8], init="i0" if g[9] else "ir",
        block12="q6" if g[10] else "q8", state="Sh" if g[11] else "Sr",
    )  # fmt: skip


def enumerate_readings(
    *, second_pass: bool = False, dz_widths: Sequence[float] = (DZ_COUNTS,)
) -> list[Reading]:
    """Every reading of a family grid.

    The first pass (default): 4 mounts × 4 gain signs × 2 error signs × 2 premises × 4 affine
    handlings × 3 drives (``clip``, ``free``, ``dz6``) × 2 single-actuator gain sets = 1536
    (768 distinct laws).  ``second_pass``: also × 2 initial conditions × 2 q12 blocks × 2 delayed
    states, with the dead-zone drive at every width of ``dz_widths`` (counts, each in [0, 10]).
    """
    signs = ((1, 1), (1, -1), (-1, 1), (-1, -1))
    drives = ["clip", "free", *[f"dz{format_width(check_dz_width(w))}" for w in dz_widths]]
    extra = (itertools.product(INITS, BLOCKS12, STATES) if second_pass
             else [("ir", "q8", "Sr")])  # fmt: skip
    out = []
    for mount, gain, err, prem, aff, drive, single, (ini, blk, st) in itertools.product(
        signs, signs, (1, -1), PREMISES, AFFINES, drives, SINGLES, list(extra)
    ):
        out.append(Reading(mount=mount, gain=gain, error=err, premise=prem, affine=aff,
                           drive=drive, single=single, init=ini, block12=blk,
                           state=st))  # fmt: skip
    return out


# ------------------------------------------------------------------------------ gains
def reading_gains(
    joint_names: Sequence[str],
    *,
    single: str = "t6",
    model: TSModel | None = None,
    block12: str = "q8",
) -> NDArray[np.float64]:
    """Signed per-rule gains (counts per deg) of each joint, shape (n_joints, 8, 2).

    Two joints: the printed blocks (q1: Table 6's poles, q12: Table 8 q2's, or Table 6's with
    ``block12="q6"``).  One joint: q12 gets its block; q1 gets Table 6's block
    (``single="t6"``) or Eq. 38 (``"eq38"``; its magnitudes with the signs of the Table 6 gains,
    rule by rule).
    """

    if single not in SINGLES:
        raise ReadingError(f"reading.single must be one of {list(SINGLES)}, got {single!r}")
    m = TSModel.article() if model is None else model
    A, B, _ = m.local_models()
    printed = load_printed()
    out = []
    for j in joint_names:
        if j not in ARTICLE_POLES:
            raise ReadingError(f"no article gains for joint {j!r}; valid: {sorted(ARTICLE_POLES)}")
        if block12 not in BLOCKS12:
            raise ReadingError(f"reading.block12 must be one of {list(BLOCKS12)}, got {block12!r}")
        key = "table6" if (j == "q12" and block12 == "q6") else ARTICLE_POLES[j]
        K = rule_gains(A, B, np.asarray(printed["poles"][key], dtype=float))
        if j == "q1" and single == "eq38" and len(joint_names) == 1:
            mag = np.asarray(printed["gain_blocks"]["eq38"], dtype=float).reshape(-1, 2)
            K = mag * np.sign(K)
        out.append(K)
    return np.stack(out)


def eq38_gains(model: TSModel | None = None) -> NDArray[np.float64]:
    """Eq. 38 with the signs of the Table 6 reconstruction, shape (8, 2)."""
    return reading_gains(("q1",), single="eq38", model=model)[0]


# ------------------------------------------------------------------------------ controller
class ReadingPDC:
    """The article's PDC under one reading, for one or more joints; batchable over twins.

    Parameters
    ----------
    reading : Reading or str
        The reading (or its name).
    Ts : float
        Control period (s); the TS model's period when it states one.
    joint_names : sequence of str
        Joints controlled, a subset of ``("q1", "q12")`` (their mount / gain signs are taken by
        name).
    reference : object with ``joint(t)`` (rad), optional
        Preview for ``r(k+1)`` (affine ``Af``); without it ``r(k+1) = 2 r(k) − r(k−1)``.
    model : TSModel, optional
        Default :meth:`TSModel.article`.
    joint : sequence of int, optional
        Columns of the preview reference that are this controller's joints.
    pwm_limit : float
        Saturation (counts).
    """

    def __init__(
        self,
        reading: Reading | str,
        *,
        Ts: float,
        joint_names: Sequence[str] = ("q1", "q12"),
        reference: Any = None,
        model: TSModel | None = None,
        joint: Sequence[int] | None = None,
        pwm_limit: float = PWM_MAX,
    ) -> None:
        from controllers.ts_inverse import TSMap

        self.reading = parse_reading(reading)
        if self.reading.init != "ir":
            raise ReadingError(
                f"reading {self.reading.name!r}: its initial condition 'i0' (at rest at 0) is "
                "the run's start, not the law's; the controller takes the law "
                f"{self.reading.law().name!r}"
            )
        if not (math.isfinite(Ts) and Ts > 0):
            raise ValueError(f"Ts must be a positive number of seconds, got {Ts}")
        m = TSModel.article() if model is None else model
        if m.Ts is not None and abs(m.Ts - Ts) > 1e-9 * Ts:
            raise ValueError(
                f"the TS model {m.name!r} was identified at Ts = {m.Ts} s but the controller "
                f"runs at Ts = {Ts} s: its per-sample coefficients do not apply"
            )
        if not (math.isfinite(pwm_limit) and pwm_limit > 0):
            raise ValueError(f"pwm_limit must be positive, got {pwm_limit}")
        names = tuple(joint_names)
        idx = {"q1": 0, "q12": 1}
        if any(j not in idx for j in names):
            raise ValueError(f"joints must be among ('q1', 'q12'), got {names}")
        self.joint_names = names
        self.n_joints = len(names)
        self.Ts = float(Ts)
        self.tsmap = TSMap(m, n_joints=self.n_joints)
        self.K = reading_gains(
            names, single=self.reading.single, model=m, block12=self.reading.block12
        )  # (nj, r, 2); fmt: skip
        r = self.reading
        self.mount = np.array([r.mount[idx[j]] for j in names], dtype=float)
        #: The TS-model mounting this reading assumes per joint (``experiments.assemble`` mounts a
        #: ``ts`` plant this way: the model is the actuator in its own frame).
        self.ts_mount: dict[str, int] = {j: r.mount[idx[j]] for j in names}
        self.sigma = np.array([r.feedback_sign(idx[j]) for j in names], dtype=float)
        self.pwm_limit = float(pwm_limit)
        self.reference = reference
        self.joint = None if joint is None else np.asarray(joint, dtype=int)
        self.reset()

    def reset(self) -> None:
        """Forget the past: ``θ(k−1) = θ(k)``, ``r(k−1) = r(k)``, ``u(k−1) = 0``."""
        self._th1: NDArray[np.float64] | None = None
        self._r1: NDArray[np.float64] | None = None
        self._u1: NDArray[np.float64] | None = None
        self.last_firing: NDArray[np.float64] | None = None

    def _rnext(self, t: float, r: NDArray, r1: NDArray) -> NDArray:
        if self.reference is None:
            return 2.0 * r - r1
        q = rad_to_deg(np.asarray(self.reference.joint(np.array([t + self.Ts])), dtype=float))[0]
        if self.joint is not None:
            q = q[self.joint]
        return np.broadcast_to(q * self.mount, r.shape)

    def law(
        self,
        h: NDArray[np.float64],
        e: NDArray[np.float64],
        e1: NDArray[np.float64],
        r: NDArray[np.float64],
        r1: NDArray[np.float64],
        rn: NDArray[np.float64],
    ) -> NDArray[np.float64]:
        """The reading's command (motor frame, counts) before the drive, from the firing ``h``
        ``(..., nj, r)`` and the (motor-frame, E+) errors and references (deg)."""
        K = np.broadcast_to(self.K, (*h.shape, 2))
        kb = np.einsum("...r,...rn->...n", h, K)
        u = -self.sigma * (kb[..., 0] * e + kb[..., 1] * e1)
        aff = self.reading.affine
        if aff != "A0":
            a1, a2, b, c = (self.tsmap.coef[..., i] for i in range(4))
            bbar = np.sum(h * b, -1)
            bbar = np.where(np.abs(bbar) < B_MIN, np.where(bbar < 0, -B_MIN, B_MIN), bbar)
            cbar = np.sum(h * c, -1)
            if aff == "Ac":
                u = u - cbar / bbar
            elif aff == "Ae":
                u = u + (np.sum(h * (1.0 - a1 - a2), -1) * r - cbar) / bbar
            else:  # Af
                u = (
                    u
                    + (rn - np.sum(h * (a1 * r[..., None] + a2 * r1[..., None]), -1) - cbar) / bbar
                )
        return u

    def drive(self, u: NDArray[np.float64]) -> NDArray[np.float64]:
        """The reading's drive stage: dead-zone inverse (``dz<W>``) and clip (not ``free``)."""
        if self.reading.drive_kind == "dz":
            u = deadzone_inverse(u, self.reading.dz_width, 1.0, self.pwm_limit)
        if self.reading.drive != "free":
            u = np.clip(u, -self.pwm_limit, self.pwm_limit)
        return u

    def compute(
        self, t: float, measurement: NDArray[np.float64], reference: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """PWM counts (joint frame), shape of ``measurement`` (``(..., n_joints)``, rad)."""
        th = rad_to_deg(np.asarray(measurement, dtype=float)) * self.mount
        if th.shape[-1] != self.n_joints:
            raise ValueError(f"measurement must end with {self.n_joints} joints, got {th.shape}")
        r = np.broadcast_to(rad_to_deg(np.asarray(reference, dtype=float)) * self.mount, th.shape)
        th1 = th if self._th1 is None else self._th1
        r1 = r if self._r1 is None else self._r1
        u1 = np.zeros_like(th) if self._u1 is None else self._u1
        rn = self._rnext(t, r, r1)
        e, e1 = th - r, (th1 - r) if self.reading.state == "Sh" else (th1 - r1)
        n = N_FIXED_POINT if self.reading.premise == "u0" else 1
        u = u1
        for _ in range(n):
            h = self.tsmap.firing(th, th1, u)
            u = self.drive(self.law(h, e, e1, r, r1, rn))
        self.last_firing = h
        self._th1, self._r1, self._u1 = th.copy(), np.array(r), np.array(u)
        return u * self.mount


# ------------------------------------------------------------------------------ kernel
@numba.njit(cache=True)
def _run(
    cen, sig, rules, coef, K, ref, rn, mnt, sgn, aff, prem, drive, umax, dz, init, hold
):  # pragma: no cover
    """One run on the TS model in motor coordinates; returns the RMSE (deg), inf if diverged.

    ``init`` 0: at rest on the reference, 1: at rest at 0; ``hold`` 1: the delayed error uses
    r(k) (state ``Sh``); ``dz``: the run's dead-zone width (counts, ``drive == 2``)."""
    nr = rules.shape[0]
    h = np.empty(nr)
    n = ref.shape[0] - 1
    th = mnt * ref[0] if init == 0 else 0.0
    th1 = th
    r1 = mnt * ref[0]
    u_prev = 0.0
    sse = 0.0
    n_it = 5 if prem == 1 else 1
    for k in range(n):
        r = mnt * ref[k]
        e0 = th - r
        e1 = th1 - (r if hold == 1 else r1)
        u = u_prev
        for _ in range(n_it):
            # firing at (th, th1, u)
            s = 0.0
            lmax = -np.inf
            for i in range(nr):
                lw = 0.0
                for v in range(3):
                    x = th if v == 0 else (th1 if v == 1 else u)
                    z = (x - cen[v, rules[i, v]]) / sig[v, rules[i, v]]
                    lw -= 0.5 * z * z
                h[i] = lw
                if lw > lmax:
                    lmax = lw
            for i in range(nr):
                h[i] = math.exp(h[i] - lmax)
                s += h[i]
            k0 = 0.0
            k1 = 0.0
            bb = 0.0
            cb = 0.0
            ab = 0.0
            pr = 0.0
            for i in range(nr):
                h[i] /= s
                k0 += h[i] * K[i, 0]
                k1 += h[i] * K[i, 1]
                bb += h[i] * coef[i, 2]
                cb += h[i] * coef[i, 3]
                ab += h[i] * (1.0 - coef[i, 0] - coef[i, 1])
                pr += h[i] * (coef[i, 0] * r + coef[i, 1] * r1)
            v_ = -sgn * (k0 * e0 + k1 * e1)
            if aff != 0:
                if abs(bb) < 0.01:
                    bb = 0.01 if bb >= 0.0 else -0.01
                if aff == 1:
                    v_ -= cb / bb
                elif aff == 2:
                    v_ += (ab * r - cb) / bb
                else:
                    v_ += (mnt * rn[k] - pr - cb) / bb
            if drive == 2:  # dead-zone inverse, width 1 count
                cl = v_ if abs(v_) < 1.0 else (1.0 if v_ > 0 else -1.0)
                v_ = v_ * (1.0 - dz / umax) + dz * cl
            if drive != 1:
                if v_ > umax:
                    v_ = umax
                elif v_ < -umax:
                    v_ = -umax
            u = v_
        ua = u if abs(u) <= umax else (umax if u > 0 else -umax)  # the plant saturates
        # plant: the TS prediction with the applied command in its premise
        s = 0.0
        lmax = -np.inf
        for i in range(nr):
            lw = 0.0
            for v in range(3):
                x = th if v == 0 else (th1 if v == 1 else ua)
                z = (x - cen[v, rules[i, v]]) / sig[v, rules[i, v]]
                lw -= 0.5 * z * z
            h[i] = lw
            if lw > lmax:
                lmax = lw
        y = 0.0
        for i in range(nr):
            h[i] = math.exp(h[i] - lmax)
            s += h[i]
        for i in range(nr):
            y += h[i] / s * (coef[i, 0] * th + coef[i, 1] * th1 + coef[i, 2] * ua + coef[i, 3])
        d = th - r
        sse += d * d
        th1 = th
        th = y
        r1 = r
        u_prev = u
        if not (abs(th) < 1e6):
            return np.inf
    return math.sqrt(sse / n)


@numba.njit(cache=True, parallel=True)
def _batch(
    cen, sig, rules, coef, K, refs, rns, rid, mnt, sgn, aff, prem, drive, umax, dz, init, hold
):  # pragma: no cover
    out = np.empty(K.shape[0])
    for i in numba.prange(K.shape[0]):
        out[i] = _run(cen, sig, rules, coef, K[i], refs[rid[i]], rns[rid[i]], mnt[i], sgn[i],
                      aff[i], prem[i], drive[i], umax, dz[i], init[i], hold[i])  # fmt: skip
    return out


def reading_rmse_batch(
    readings: Sequence[Reading],
    joints: Sequence[int],
    gains: ArrayLike,
    ref_deg: ArrayLike,
    *,
    model: TSModel | None = None,
) -> NDArray[np.float64]:
    """RMSE (deg, Eq. 39 over ticks 0 … N−1) of each reading on the TS model.

    Row ``i`` runs ``readings[i]`` for joint index ``joints[i]`` (0 = q1, 1 = q12: its mount and
    feedback sign) with gains ``gains[i]`` (8, 2) on the reference ``ref_deg`` (N + 1 samples in
    joint coordinates, deg; a (n_refs, N + 1) array with ``joints`` selecting row ``joint``
    when several).  The TS model is the plant in the actuator's (motor) coordinates: it tracks
    ``mount · r``.  The start is the reading's ``init`` (at rest on the reference or at 0),
    ``u(−1) = 0``; its ``state``, drive and dead-zone width are the reading's.  Diverged runs:
    ``inf``.
    """
    from controllers.ts_inverse import TSMap

    m = TSModel.article() if model is None else model
    tm = TSMap(m)
    cen = np.ascontiguousarray(tm.centers[0])
    sig = np.ascontiguousarray(1.0 / np.sqrt(tm.inv_var[0]))
    rules = np.ascontiguousarray(tm.rules[0]).astype(np.int64)
    coef = np.ascontiguousarray(tm.coef[0])
    R = np.atleast_2d(np.asarray(ref_deg, dtype=float))
    jj = np.asarray(joints, dtype=np.int64)
    rid = jj if R.shape[0] > 1 else np.zeros_like(jj)
    mount = np.array([r.mount[j] for r, j in zip(readings, jj, strict=True)], dtype=float)
    refs = np.ascontiguousarray(R)
    rns = np.ascontiguousarray(np.concatenate([R[:, 1:], 2 * R[:, -1:] - R[:, -2:-1]], axis=1))
    sgn = np.array([r.feedback_sign(j) for r, j in zip(readings, jj, strict=True)], dtype=float)
    aff = np.array([AFFINES.index(r.affine) for r in readings], dtype=np.int64)
    prem = np.array([PREMISES.index(r.premise) for r in readings], dtype=np.int64)
    drv = np.array([DRIVES.index(r.drive_kind) for r in readings], dtype=np.int64)
    dz = np.array([r.dz_width for r in readings], dtype=float)
    ini = np.array([INITS.index(r.init) for r in readings], dtype=np.int64)
    hold = np.array([STATES.index(r.state) for r in readings], dtype=np.int64)
    K = np.ascontiguousarray(
        np.broadcast_to(np.asarray(gains, dtype=float), (len(readings), coef.shape[0], 2))
    )
    return _batch(cen, sig, rules, coef, K, refs, rns, rid, mount, sgn, aff, prem, drv,
                  float(PWM_MAX), dz, ini, hold)  # fmt: skip


def rule_loops(reading: Reading | str, joint: str, *, two_joint: bool = True,
               model: TSModel | None = None) -> list[dict[str, Any]]:  # fmt: skip
    """Each rule's own closed loop under a reading: spectral radius, poles, and whether they
    are the printed poles the gains were computed for.

    Rule ``i`` alone (``h_i = 1``) is the companion model ``θ(k+1) = a1 θ(k) + a2 θ(k−1) + b u``
    (its offset ``c_i`` shifts, not moves, the loop); with ``u = −σ K_i x`` the error's transition
    matrix is ``[[a1 − σ b k0, a2 − σ b k1], [1, 0]]``.  The mount does not change it (both sides
    flip); the drive's clip and dead-zone inverse (slope ``1 − W/255`` outside ±1 count) are not in
    it.  ``σ = +1`` places the poles of the block's table by construction (Ackermann).

    Parameters
    ----------
    reading : Reading or str
    joint : {"q1", "q12"}
    two_joint : bool
        The gains of a two-joint run (printed blocks) or of a single actuator (q1: ``single``).

    Returns
    -------
    list of dict
        Per rule: ``rule`` (1-based), ``rho`` (spectral radius), ``poles`` (complex pairs as
        ``[re, im]``), ``table`` (the pole table of the block), ``places`` (bool: the loop's poles
        are that table's, to 1e-6).
    """

    rd = parse_reading(reading)
    if joint not in ("q1", "q12"):
        raise ReadingError(f"joint must be 'q1' or 'q12', got {joint!r}")
    j = ("q1", "q12").index(joint)
    m = TSModel.article() if model is None else model
    names = ("q1", "q12") if two_joint else (joint,)
    K = reading_gains(names, single=rd.single, model=m, block12=rd.block12)[names.index(joint)]
    if joint == "q12" and rd.block12 == "q6":
        table = "table6"
    elif joint == "q1" and not two_joint and rd.single == "eq38":
        table = "eq38 (no pole table)"
    else:
        table = ARTICLE_POLES[joint]
    printed = load_printed()["poles"]
    target = np.asarray(printed[table], dtype=float) if table in printed else None
    sig_ = rd.feedback_sign(j)
    out = []
    A, B, _ = m.local_models()
    for i in range(A.shape[0]):
        Acl = A[i] - sig_ * B[i] @ K[i][None, :]
        ev = np.linalg.eigvals(Acl)
        places = False
        if target is not None:
            want = np.sort_complex(target[i].astype(complex))
            places = bool(np.allclose(np.sort_complex(ev), want, atol=1e-6))
        out.append({"rule": i + 1, "rho": float(np.max(np.abs(ev))),
                    "poles": [[float(e.real), float(e.imag)] for e in np.sort_complex(ev)],
                    "table": table, "places": places})  # fmt: skip
    return out


#: THE reading of the printed numbers (the default of ``pdc-article``): the second-pass study's
#: winner under the TS hypothesis at the assumed Ts = 0.025 s (``rehabtwin readings``,
#: ``docs/readings.md``), and the best reading a controller can be (started on the reference)
#: under the SIMU hypothesis too: q1's actuator mirrored, no gain block negated, error θ − r,
#: premise u(k), offsets ignored, a 4-count dead-zone inverse (fitted) before the ±255 clip,
#: Eq. 38's gains on a single actuator, Table 6's block on q12 — every two-joint rule loop
#: places its printed poles.  It ties on the TS runs with two other laws (the §4.5 q12 term is
#: constant between the two printed numbers); the twin runs break the tie.  The former default
#: ``M+-_K+-_E+_u1_A0_dz6_t6`` (the first pass's winner at 0.02 s, whose q12 rule loops are all
#: unstable) ranks 8th under ``ts`` at 0.025 s.
BEST_READING: str = "M-+_K++_E+_u0_A0_dz4_eq38_q6"
#: Its residual in the second-pass study under the TS hypothesis (each distinct run once, the
#: physical article twin, Ts = 0.025 s): 0.2499 (0.3011 under the SIMU hypothesis, rank 6).
BEST_READING_RESIDUAL: float = 0.2499
