"""Sweep definitions: a grid over dotted parameters, Monte-Carlo draws, controllers and plants,
expanded into run specs (one per case).

Dimensions
----------
``section.key``
    Any twin parameter (:class:`twin.config.TwinConfig`, SI units), e.g. ``payload.mass``,
    ``friction.coulomb``, ``driver.deadzone``, ``motor.motor_constant``,
    ``encoder.counts_per_rev``.
``Ts``
    The control period (s).
``omega`` (or ``reference.omega``) and ``reference.a|b|xc|yc``
    The ellipse's angular rate (rad/s, the trajectory speed) and shape (m).

Monte-Carlo draws (``--mc N --seed S --draw KEY=DIST:P1,P2``), one value per draw and key from
``numpy.random.default_rng(S)`` in the order the draws are given:
``uniform:LOW,HIGH`` (uniform on [LOW, HIGH)), ``normal:MEAN,SD`` (Gaussian),
``lognormal:MU,SIGMA`` (exp of a Gaussian of mean MU and standard deviation SIGMA: the
parameters of the underlying normal, numpy's convention).

Cases are the product grid x draws x plants x joints (single-joint plants) x controllers.

What the controller is told
---------------------------
The plant of a case is the swept twin (the truth).  The controller is told (``controller_twin``
of the case's :class:`~experiments.spec.RunSpec`) the base twin with the KNOWN swept values
applied: grid values are known unless named in ``unknown`` (``--unknown KEY``), drawn values are
unknown unless named in ``known`` (``--known KEY``) — a Monte-Carlo draw is the robot's
uncertainty, which the controller's calibration does not follow.  A case with no unknown value
is told the truth (``controller_twin`` None).  Every case says which values its controller did
not know: column ``unknown`` (sorted keys joined by ``,``; ``none`` when told the truth).  Only
twin parameters (``section.key``) can be unknown: the controller is always given Ts and the
reference.
"""

from __future__ import annotations

import itertools
import math
import tomllib
from collections.abc import Iterable, Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from experiments.cli import apply_overrides
from experiments.registry import JOINTS, PLANTS, make_controller
from experiments.spec import RunSpec, SpecError
from twin.config import ConfigError, TwinConfig
from twin.errors import RehabTwinError

__all__ = [
    "DISTRIBUTIONS",
    "SweepDefinition",
    "draw_values",
    "parse_distribution",
    "parse_grid",
    "parse_value",
]

#: Distributions of the Monte-Carlo draws and their two parameters.
DISTRIBUTIONS: dict[str, tuple[str, str]] = {
    "uniform": ("low", "high"),
    "normal": ("mean", "sd"),
    "lognormal": ("mu", "sigma"),
}
_REFERENCE_KEYS = ("a", "b", "xc", "yc", "omega")


def parse_value(text: str) -> Any:
    """A command-line value as JSON-like data: a bool (``true`` / ``false``), an int, a
    float, else the stripped text."""
    text = text.strip()
    low = text.lower()
    if low in ("true", "false"):
        return low == "true"
    try:
        return int(text)
    except ValueError:
        pass
    try:
        v = float(text)
    except ValueError:
        return text
    return v


def parse_grid(text: str) -> tuple[str, list[Any]]:
    """``"payload.mass=0,1.5,3"`` -> ``("payload.mass", [0, 1.5, 3])``."""
    key, sep, raw = text.partition("=")
    values = [parse_value(v) for v in raw.split(",") if v.strip()]
    if not sep or not key.strip() or not values:
        raise SpecError(
            f"a grid dimension is KEY=V1,V2,... (e.g. payload.mass=0,1.5,3), got {text!r}"
        )
    return key.strip(), values


def parse_distribution(key: str, text: Any) -> dict[str, Any]:
    """``"normal:0.0267,0.001"`` (or a mapping ``{"dist", p1, p2}``) -> a checked mapping."""
    if isinstance(text, Mapping):
        data = dict(text)
        dist = data.pop("dist", None)
        if dist not in DISTRIBUTIONS:
            raise SpecError(
                f"draw {key}: dist must be one of {sorted(DISTRIBUTIONS)}, got {dist!r}"
            )
        names = DISTRIBUTIONS[dist]
        if set(data) != set(names):
            raise SpecError(f"draw {key}: a {dist} draw takes {list(names)}, got {sorted(data)}")
        params = [data[n] for n in names]
    else:
        dist, sep, raw = str(text).partition(":")
        if dist not in DISTRIBUTIONS or not sep:
            raise SpecError(
                f"draw {key}: expected DIST:P1,P2 with DIST one of {sorted(DISTRIBUTIONS)} "
                f"(e.g. normal:0.0267,0.001), got {text!r}"
            )
        names = DISTRIBUTIONS[dist]
        parts = raw.split(",")
        if len(parts) != 2:
            raise SpecError(f"draw {key}: a {dist} draw takes two numbers {list(names)}")
        try:
            params = [float(p) for p in parts]
        except ValueError:
            raise SpecError(f"draw {key}: parameters must be numbers, got {raw!r}") from None
    for n, p in zip(names, params, strict=True):
        if isinstance(p, bool) or not isinstance(p, int | float) or not math.isfinite(p):
            raise SpecError(f"draw {key}: {n} must be a finite number, got {p!r}")
    a, b = (float(p) for p in params)
    if dist == "uniform" and not b > a:
        raise SpecError(f"draw {key}: uniform needs high > low, got [{a}, {b}]")
    if dist in ("normal", "lognormal") and not b > 0:
        raise SpecError(f"draw {key}: {names[1]} must be > 0, got {b}")
    return {"dist": dist, names[0]: a, names[1]: b}


def draw_values(
    draws: Mapping[str, Mapping[str, Any]], n: int, seed: int
) -> list[dict[str, float]]:
    """``n`` Monte-Carlo draws: one dict of values per draw (module docstring)."""
    columns = _draw_columns(draws, n, seed)
    return [{k: float(v[i]) for k, v in columns.items()} for i in range(n)]


def _draw_columns(
    draws: Mapping[str, Mapping[str, Any]], n: int, seed: int
) -> dict[str, np.ndarray]:
    """The values of :func:`draw_values` as one array per drawn key (8 bytes per value)."""
    rng = np.random.default_rng(seed)
    columns = {}
    for key, d in draws.items():
        if d["dist"] == "uniform":
            columns[key] = rng.uniform(d["low"], d["high"], size=n)
        elif d["dist"] == "normal":
            columns[key] = rng.normal(d["mean"], d["sd"], size=n)
        else:
            columns[key] = rng.lognormal(d["mu"], d["sigma"], size=n)
    return columns


def _split(params: Mapping[str, Any]) -> tuple[dict[str, Any], dict[str, Any], float | None]:
    """Case parameters -> (twin overrides, reference overrides, Ts)."""
    twin, ref, Ts = {}, {}, None
    for key, value in params.items():
        if key == "Ts":
            Ts = value
        elif key == "omega" or key.startswith("reference."):
            name = key.split(".", 1)[1] if "." in key else key
            if name not in _REFERENCE_KEYS:
                raise SpecError(
                    f"unknown reference dimension {key!r}; valid: "
                    f"{['reference.' + k for k in _REFERENCE_KEYS]} (omega = reference.omega)"
                )
            ref[name] = value
        elif "." in key:
            twin[key] = value
        else:
            raise SpecError(
                f"unknown sweep dimension {key!r}; valid: twin parameters as section.key (e.g. "
                "payload.mass), Ts, omega, reference.a|b|xc|yc"
            )
    return twin, ref, Ts


class SweepDefinition:
    """What a sweep runs (JSON: :meth:`to_dict`, written to ``sweep.json``).

    Parameters
    ----------
    grid : mapping of str to list
        Dimension -> values (module docstring).
    controllers, plants : sequence of str
        Registry names.
    joints : sequence of str
        Joints the single-joint plants track (each is a case).
    mc : int
        Number of Monte-Carlo draws (0: none).
    seed : int
        Seed of the draws.
    draws : mapping of str to distribution
        Dimension -> ``"dist:p1,p2"`` or mapping.
    twin : mapping
        Base twin config (full nested dict) every case starts from.
    reference : mapping
        Base reference of every case.
    Ts, duration : float
        Base control period and run length (s).
    unknown : sequence of str
        Grid dimensions (twin parameters) the controllers are NOT told (module docstring).
    known : sequence of str
        Drawn dimensions (twin parameters) the controllers ARE told.
    controller_params : mapping of str to mapping, optional
        Factory parameters per controller name (``RunSpec.controller_params``), e.g.
        ``{"pdc-article": {"reading": NAME}}``.
    sil : str, optional
        Software in the loop: the export directory every case's controller is run from
        (:attr:`experiments.spec.RunSpec.sil`; the sweep's controllers must be its controller).
    pil : str, optional
        Processor in the loop: the export built for a target every case's controller runs on
        (:attr:`experiments.spec.RunSpec.pil`; one emulator per case, inline).
    """

    def __init__(
        self,
        *,
        grid: Mapping[str, list[Any]] | None = None,
        controllers: list[str] | tuple[str, ...] = ("pid",),
        plants: list[str] | tuple[str, ...] = ("coupled",),
        joints: list[str] | tuple[str, ...] = JOINTS,
        mc: int = 0,
        seed: int = 0,
        draws: Mapping[str, Any] | None = None,
        twin: Mapping[str, Any] | None = None,
        reference: Mapping[str, Any] | None = None,
        Ts: float = 0.05,
        duration: float = 4 * math.pi,
        unknown: list[str] | tuple[str, ...] = (),
        known: list[str] | tuple[str, ...] = (),
        controller_params: Mapping[str, Mapping[str, Any]] | None = None,
        sil: str | None = None,
        pil: str | None = None,
        calibrate: bool = False,
    ) -> None:
        self.calibrate = bool(calibrate)  # every case's controller told its start-up calibration
        self.controller_params = {str(k): dict(v) for k, v in (controller_params or {}).items()}
        self.grid = {str(k): list(v) for k, v in (grid or {}).items()}
        for k, v in self.grid.items():
            if not v:
                raise SpecError(f"grid dimension {k!r} has no values")
        # one name is one name, not its letters (a TOML ``controllers = "pid"``)
        self.controllers = [controllers] if isinstance(controllers, str) else list(controllers)
        self.plants = [plants] if isinstance(plants, str) else list(plants)
        self.joints = [joints] if isinstance(joints, str) else list(joints)
        if not self.controllers or not self.plants:
            raise SpecError("a sweep needs at least one controller and one plant")
        extra = sorted(set(self.controller_params) - set(self.controllers))
        if extra:
            raise SpecError(f"controller_params for {extra}, which the sweep does not run")
        for j in self.joints:
            if j not in JOINTS:
                raise SpecError(f"unknown joint {j!r}; valid joints: {list(JOINTS)}")
        if isinstance(mc, bool) or not isinstance(mc, int) or mc < 0:
            raise SpecError(f"mc (number of draws) must be an integer >= 0, got {mc!r}")
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise SpecError(f"seed must be an integer >= 0 (numpy's SeedSequence), got {seed!r}")
        self.mc = int(mc)
        self.seed = int(seed)
        self.draws = {k: parse_distribution(k, v) for k, v in (draws or {}).items()}
        if self.draws and self.mc == 0:
            raise SpecError("--draw needs --mc N (the number of draws)")
        if self.mc and not self.draws:
            raise SpecError("--mc N needs at least one --draw KEY=DIST:P1,P2")
        both = sorted(set(self.draws) & set(self.grid))
        if both:
            raise SpecError(f"{both} is both a grid dimension and a draw")
        if isinstance(unknown, str) or isinstance(known, str):
            raise SpecError("unknown and known are lists of dimension names, not one string")
        self.unknown = sorted(dict.fromkeys(str(k) for k in unknown))
        self.known = sorted(dict.fromkeys(str(k) for k in known))
        for names, where, pool in (
            (self.unknown, "unknown", self.grid),
            (self.known, "known", self.draws),
        ):
            for k in names:
                if k not in pool:
                    what = "grid dimension" if where == "unknown" else "drawn dimension"
                    raise SpecError(
                        f"{where} {k!r} is not a {what} of this sweep; valid: {sorted(pool)}"
                    )
        for k in [*self.unknown, *(d for d in self.draws if d not in self.known)]:
            if "." not in k or k.startswith("reference."):
                raise SpecError(
                    f"{k!r} cannot be unknown to the controller: only twin parameters "
                    "(section.key) can; the controller is always given Ts and the reference "
                    f"(name it in known, or do not list it in unknown)"
                )
        self.twin = dict(twin) if twin is not None else TwinConfig().to_dict()
        self.reference = dict(reference or {"kind": "ellipse"})
        self.Ts = Ts
        self.duration = duration
        self.sil = None if sil is None else str(sil)
        self.pil = None if pil is None else str(pil)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready definition (``unknown`` / ``known`` / ``controller_params`` only when
        given)."""
        return (
            {
                "grid": self.grid,
                "controllers": self.controllers,
                "plants": self.plants,
                "joints": self.joints,
                "mc": self.mc,
                "seed": self.seed,
                "draws": self.draws,
                "twin": self.twin,
                "reference": self.reference,
                "Ts": self.Ts,
                "duration": self.duration,
            }
            | {  # only when given: the definition of an older sweep folder reads the same
                k: v
                for k, v in (
                    ("unknown", self.unknown),
                    ("known", self.known),
                    ("controller_params", self.controller_params),
                )
                if v
            }
            | ({"sil": self.sil} if self.sil is not None else {})
            | ({"pil": self.pil} if self.pil is not None else {})
        )

    @property
    def parameters(self) -> list[str]:
        """The swept dimensions, grid first, then the drawn ones."""
        return [*self.grid, *self.draws]

    @property
    def patient(self) -> str | None:
        """The patient profile of every case (the base twin's ``patient.profile``, e.g. from
        ``--patient NAME``) when it is not swept, else None (no arm, or a swept profile)."""
        profile = str(dict(self.twin.get("patient", {})).get("profile", "none"))
        if profile == "none" or "patient.profile" in self.grid or "patient.profile" in self.draws:
            return None
        return profile

    @property
    def summary_parameters(self) -> list[str]:
        """The leading columns of the summary: :attr:`parameters`, and ``patient`` when every
        case carries one patient's arm (:attr:`patient`)."""
        return [*self.parameters, *(["patient"] if self.patient is not None else [])]

    def check_controllers(self, cases: Iterable[tuple[dict[str, Any], RunSpec]]) -> None:
        """Refuse up front a controller that cannot run a case's period or plant (e.g. ``pid`` /
        ``pdc`` at a Ts other than the 0.025 s they were tuned at): one controller is built per
        distinct (controller, plant, joint, Ts), and the refusal names the case's Ts and the
        command that regenerates the controller there.

        Raises
        ------
        SpecError
        """

        seen: set[tuple[Any, ...]] = set()
        for _case, spec in cases:
            key = (spec.controller, spec.plant, spec.joint, spec.Ts)
            if key in seen:
                continue
            seen.add(key)
            joints = (spec.joint,) if spec.joint is not None else JOINTS
            try:
                make_controller(
                    spec.controller, Ts=spec.Ts, joint_names=tuple(joints), plant=spec.plant
                )
            except (RehabTwinError, ValueError) as exc:
                where = f"Ts = {spec.Ts:g} s, plant {spec.plant}"
                raise SpecError(f"sweep case with {where}: {exc}") from exc

    def hidden(self, params: Mapping[str, Any]) -> list[str]:
        """The twin parameters of a case the controller is not told (sorted)."""
        return sorted(
            k
            for k in params
            if (k in self.grid and k in self.unknown) or (k in self.draws and k not in self.known)
        )

    def cases(self) -> list[tuple[dict[str, Any], RunSpec]]:
        """``(case, spec)`` per case; every spec validated (a bad one raises, naming its case).
        A list of every case: a large sweep reads :meth:`iter_cases` instead."""
        return list(self.iter_cases())

    def iter_cases(self) -> Iterator[tuple[dict[str, Any], RunSpec]]:
        """``(case, spec)`` per case, built one at a time (the same cases, in the same order, as
        :meth:`cases`: what a sweep holds does not grow with the number of cases); every spec
        validated as it is built (a bad one raises, naming its case)."""

        keys = list(self.grid)
        columns = _draw_columns(self.draws, self.mc, self.seed) if self.mc else None
        patient = self.patient

        def draws() -> Iterator[dict[str, float] | None]:  # one draw's values at a time
            if columns is None:
                yield None
                return
            for i in range(self.mc):
                yield {k: float(v[i]) for k, v in columns.items()}

        for combo in itertools.product(*(self.grid[k] for k in keys)):
            for d, drawn in enumerate(draws()):
                params = dict(zip(keys, combo, strict=True)) | (drawn or {})
                twin_over, ref_over, Ts = _split(params)
                hidden = self.hidden(params)
                told_over = {k: v for k, v in twin_over.items() if k not in hidden}
                for plant in self.plants:
                    entry = PLANTS.get(plant)
                    joints = self.joints if entry is not None and entry.single_joint else [None]
                    for joint in joints:
                        for ctrl in self.controllers:
                            case = dict(params)
                            if drawn is not None:
                                case["draw"] = d
                            if patient is not None:
                                case["patient"] = patient
                            case |= {"controller": ctrl, "plant": plant, "joint": joint}
                            case["unknown"] = (
                                "calibrated" if self.calibrate else ",".join(hidden) or "none"
                            )
                            if entry is not None and not entry.uses_twin_config and twin_over:
                                raise SpecError(
                                    f"plant {plant!r} (the identified TS model) has no twin "
                                    f"parameters to sweep, got {sorted(twin_over)}"
                                )
                            uses_twin = entry is None or entry.uses_twin_config
                            try:
                                spec = RunSpec(
                                    plant=plant,
                                    twin=apply_overrides(self.twin, twin_over) if uses_twin else {},
                                    controller_twin=apply_overrides(self.twin, told_over)
                                    if hidden and uses_twin and not self.calibrate
                                    else None,
                                    calibrate=self.calibrate,
                                    reference=self.reference | ref_over,
                                    controller=ctrl,
                                    controller_params=self.controller_params.get(ctrl, {}),
                                    Ts=self.Ts if Ts is None else Ts,
                                    duration=self.duration,
                                    joint=joint,
                                    seed=self.seed,
                                    sil=self.sil,
                                    pil=self.pil,
                                )
                            except ConfigError as exc:
                                raise SpecError(f"case {case}: {exc}") from exc
                            yield case, spec


#: Keys of a sweep file and of its ``[mc]`` table.
FILE_KEYS: tuple[str, ...] = (
    "grid",
    "controllers",
    "plants",
    "joints",
    "mc",
    "set",
    "reference",
    "Ts",
    "duration",
    "config",
    "backend",
    "scheduler",
    "records",
    "unknown",
    "known",
    "sil",
    "pil",
)
MC_KEYS: tuple[str, ...] = ("n", "seed", "draw")


def _names(path: Path, key: str, value: Any) -> list[str]:
    """A list of names from a sweep file: a list of strings, or one string (one name)."""
    if isinstance(value, str):
        return [value]
    empty_ok = key in ("unknown", "known")  # no dimension named: an empty list means none
    if isinstance(value, list) and (value or empty_ok) and all(isinstance(v, str) for v in value):
        return list(value)
    raise SpecError(
        f'{path}: {key} must be a name or a list of names (e.g. {key} = ["pid", "pdc"]), '
        f"got {value!r}"
    )


def _number(path: Path, key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise SpecError(f"{path}: {key} must be a finite number (s), got {value!r}")
    if not value > 0:
        raise SpecError(f"{path}: {key} must be > 0 (s), got {value!r}")
    return float(value)


def _integer(path: Path, key: str, value: Any, *, low: int | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or (low is not None and value < low):
        bound = f" >= {low}" if low is not None else ""
        raise SpecError(f"{path}: {key} must be an integer{bound}, got {value!r}")
    return value


def _table(path: Path, key: str, value: Any) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise SpecError(f"{path}: [{key}] must be a table (section), got {value!r}")
    return value


def check_sweep_file(path: Path, data: dict[str, Any]) -> dict[str, Any]:
    """The sweep file's values, type-checked (names become lists); the errors name the key."""
    unknown = sorted(set(data) - set(FILE_KEYS))
    if unknown:
        raise SpecError(f"{path}: unknown key(s) {unknown}; valid keys: {sorted(FILE_KEYS)}")
    out = dict(data)
    for key in ("controllers", "plants", "joints", "unknown", "known"):
        if key in out:
            out[key] = _names(path, key, out[key])
    for key in ("Ts", "duration"):
        if key in out:
            out[key] = _number(path, key, out[key])
    for key in ("config", "backend", "scheduler", "sil", "pil"):
        if key in out and not isinstance(out[key], str):
            raise SpecError(f"{path}: {key} must be a string, got {out[key]!r}")
    if "records" in out and not isinstance(out["records"], bool):
        raise SpecError(f"{path}: records must be true or false, got {out['records']!r}")
    for key in ("grid", "set", "reference", "mc"):
        if key in out:
            _table(path, key, out[key])
    for key, values in out.get("grid", {}).items():
        vals = values if isinstance(values, list) else [values]
        if not vals or any(isinstance(v, list | dict) for v in vals):
            raise SpecError(
                f"{path}: grid.{key} must be a value or a non-empty list of values, got {values!r}"
            )
    mc = out.get("mc", {})
    bad = sorted(set(mc) - set(MC_KEYS))
    if bad:
        raise SpecError(f"{path}: unknown key(s) {bad} in [mc]; valid keys: {list(MC_KEYS)}")
    if "n" in mc:
        _integer(path, "mc.n (the number of draws)", mc["n"], low=0)
    if "seed" in mc:
        _integer(path, "mc.seed", mc["seed"])
    if "draw" in mc:
        _table(path, "mc.draw", mc["draw"])
    return out


def load_sweep_file(path: Path) -> dict[str, Any]:
    """Read a sweep TOML file (see ``rehabtwin sweep --help``), type-checked
    (:func:`check_sweep_file`)."""

    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(f"{path}: not valid TOML: {exc}") from None
    return check_sweep_file(path, data)
