"""The article twin: the bench twin calibrated to the article with physical friction and dead zone.

The article gives two kinds of evidence about its actuator: the TS model (§4.1, a record of the
real motor's response, here replayed with the 1275-sample staircase) and one hardware number,
§4.4's 0.3979° RMSE of its law on the sine.  A free calibration to the TS model alone drives the
gearbox friction and the dead zone to zero (the model drifts at zero PWM, which friction would
stop), an actuator no 30:1 gearmotor is.  Here:

1. The Coulomb friction and the dead zone are held on a grid inside their physical bounds
   (:data:`identification.calibration.PHYSICAL_BOUNDS`, sourced there); at every grid point the
   motor constant, viscous friction (also physically bounded) and rotor inertia are fitted to the
   TS-model record with ``mujoco.sysid`` (20-tick windows, :func:`identification.calibration.
   calibrate`), and the article's law (``pdc-article``'s default reading) runs §4.4's sine on
   the fitted twin.
2. Each point has two errors: the TS fit's window RMSE ``e_TS`` and ``|ln(s44 / 0.3979)|``.
   The front is the set of points no other beats on both.  **Selection rule**: the point that
   minimises ``|ln(e_TS / min e_TS)| + |ln(s44 / 0.3979)|`` (both as log ratios, equal weight, the
   reading study's measure).
3. Identifiability.  Coulomb friction and dead zone: the profile of the TS cost over the grid
   (each value's best over the other), as a likelihood ratio ``N ln(SSE / SSE_min)`` against
   χ²₁(0.95) = 3.84, residuals read as i.i.d. Gaussian with variance ``SSE_min / N`` (model
   mismatch, not noise: the intervals are optimistic).  A value is identifiable from the TS record
   when the profile's 95 % set is a strict part of the physical range.  The fitted parameters:
   the Wald 95 % half-widths at the chosen point (``mujoco.sysid.calculate_intervals``); one whose
   half-width exceeds its value, or which sits on a bound, is **not identifiable**: it is held (at
   the bound it sits on, else at its nominal) and the rest re-fitted; it is not quoted as a value.
   Each re-fitted (identifiable) parameter also gets its profile-likelihood 95 % interval, the
   same likelihood ratio on a continuous profile
   (:func:`identification.calibration.profile_likelihood`, the other re-fitted parameters
   re-fitted at each value).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from experiments.reports import markdown_table
from experiments.running import run_spec
from experiments.spec import RunSpec
from identification.data_io import IOData
from identification.excitation import staircase
from twin.config import TwinConfig
from twin.constants import ARTICLE_TS_ASSUMED_S
from twin.errors import ConfigError
from twin.presets import FORMAT
from twin.record import atomic_write_text

__all__ = [
    "CHI2_95",
    "COULOMB_GRID",
    "DEADZONE_GRID",
    "FIT",
    "HARDWARE_RMSE_DEG",
    "calibrate_article_twin",
    "identifiability",
    "select",
]

#: Coulomb friction grid (N·m, output) inside ``PHYSICAL_BOUNDS["friction.coulomb"]``.
COULOMB_GRID: tuple[float, ...] = (0.1, 0.5, 2.0)
#: Dead-zone grid (PWM counts) inside ``PHYSICAL_BOUNDS["driver.deadzone"]``.
DEADZONE_GRID: tuple[float, ...] = (1.0, 5.0, 10.0)
#: Fitted at every grid point.
FIT: tuple[str, ...] = ("motor.motor_constant", "friction.viscous", "motor.rotor_inertia")
#: §4.4: the article's law on the hardware, RMSE (deg) on the 45° / 0.005 Hz sine.
HARDWARE_RMSE_DEG: float = 0.3979
#: χ²₁ 95 % quantile.
CHI2_95: float = 3.841
#: Horizon (s) of the §4.4 runs (half the sine's period, as the reading study's bench runs).
S44_DURATION_S: float = 100.0


def _n_residuals(n: int, chunk: int) -> int:
    from identification.calibration import tick_windows

    w = tick_windows(n, chunk)
    burn = 1 if len(w) > 1 else 0
    return sum(s1 - s0 - 1 - burn for s0, s1 in w)


def _s44(config: dict[str, Any], Ts: float) -> float:
    """The article's law (``pdc-article``'s default) on the bench twin, §4.4's sine (deg)."""

    spec = RunSpec(
        plant="bench",
        joint="q1",
        twin=config,
        reference={"kind": "sine"},
        controller="pdc-article",
        Ts=Ts,
        duration=S44_DURATION_S,
        score_start=0.0,
    )
    res = run_spec(spec)
    if res.status != "ok" or res.metrics is None:
        return float("nan")
    return float(res.metrics["joint_rmse_deg"]["q1"])


def _fit_point(job: dict[str, Any]) -> dict[str, Any]:
    """One grid point: fit ``job["fit"]`` with the rest held, then §4.4 on the result."""
    from identification.calibration import PHYSICAL_BOUNDS, calibrate, config_with

    data = IOData(np.asarray(job["t"]), np.asarray(job["u"]), np.asarray(job["y"]), "article")
    base = config_with(TwinConfig(), job["held"])
    t0 = time.perf_counter()
    res = calibrate(
        data,
        base_config=base,
        fit=tuple(job["fit"]),
        Ts=job["Ts"],
        chunk=job["chunk"],
        max_iters=job["max_iters"],
        bounds={k: v for k, v in PHYSICAL_BOUNDS.items() if k in job["fit"]},
    )
    cfg = res.config.to_dict()
    return {
        "held": job["held"],
        "values": res.values,
        "ci95": res.ci95,
        "rmse_w": res.rmse_deg_windows,
        "fit_w": res.fit_percent_windows,
        "s44": _s44(cfg, job["Ts"]),
        "config": cfg,
        "wall_s": time.perf_counter() - t0,
    }


def select(points: list[dict[str, Any]]) -> tuple[int, list[bool]]:
    """The chosen point (index) by the stated rule and the front (Pareto) flags.

    Each point needs ``rmse_w`` (deg) and ``s44`` (deg).  Rule: minimise
    ``|ln(rmse_w / min rmse_w)| + |ln(s44 / 0.3979)|``; a point whose §4.4 run failed is never
    chosen.
    """
    e = np.array([p["rmse_w"] for p in points], dtype=float)
    h = np.array(
        [abs(math.log(p["s44"] / HARDWARE_RMSE_DEG)) if p["s44"] > 0 else math.inf for p in points]
    )
    ok = np.isfinite(e) & np.isfinite(h)
    if not ok.any():
        raise ConfigError("no grid point of the article twin gave a finite fit and §4.4 run")
    score = np.where(ok, np.abs(np.log(e / np.min(e[ok]))) + h, np.inf)
    front = [
        bool(
            ok[i]
            and not any(
                ok[j] and e[j] <= e[i] and h[j] <= h[i] and (e[j] < e[i] or h[j] < h[i])
                for j in range(len(e))
            )
        )
        for i in range(len(e))
    ]
    return int(np.argmin(score)), front


def identifiability(
    points: list[dict[str, Any]], n_res: int, grids: dict[str, tuple[float, ...]]
) -> dict[str, dict[str, Any]]:
    """Profile-likelihood sets of the grid parameters from the TS cost.

    Parameters
    ----------
    points : list of dict
        ``held`` (the grid values) and ``rmse_w`` (deg) per point.
    n_res : int
        Residuals per fit (the likelihood's N).
    grids : dict
        Parameter -> its grid.

    Returns
    -------
    dict
        Parameter -> ``profile`` (grid value -> LR), ``set95`` (values with LR ≤ 3.84),
        ``identifiable`` (bool: the set is a strict part of the grid).
    """
    sse = {
        tuple(sorted(p["held"].items())): n_res * p["rmse_w"] ** 2
        for p in points
        if math.isfinite(p["rmse_w"])
    }
    smin = min(sse.values())
    out = {}
    for name, grid in grids.items():
        prof = {}
        for g in grid:
            vals = [v for k, v in sse.items() if dict(k)[name] == g]
            prof[g] = n_res * math.log(min(vals) / smin) if vals else math.inf
        s95 = [g for g, lr in prof.items() if lr <= CHI2_95]
        out[name] = {"profile": prof, "set95": s95, "identifiable": 0 < len(s95) < len(grid)}
    return out


def calibrate_article_twin(
    out: str | Path,
    *,
    n: int = 640,
    seed: int = 0,
    Ts: float = ARTICLE_TS_ASSUMED_S,
    chunk: int = 20,
    max_iters: int = 10,
    coulomb_grid: tuple[float, ...] = COULOMB_GRID,
    deadzone_grid: tuple[float, ...] = DEADZONE_GRID,
    workers: int = 2,
    log: Callable[[str], None] = print,
) -> dict[str, Any]:
    """Calibrate the article twin (module docstring); write ``article_twin.{md,json}`` and
    ``front.csv`` into ``out``.

    Parameters
    ----------
    out : path
    n, seed : int
        Staircase length and seed (the record: the article's TS model driven by it).
    Ts : float
        Sampling period (s).
    chunk, max_iters : int
        Window (ticks) and evaluation budget of each fit.
    coulomb_grid, deadzone_grid : tuple of float
        Grid values (N·m, counts), each inside the physical bounds.
    workers : int
        Processes for the grid.

    Returns
    -------
    dict
        ``points``, ``chosen`` (index), ``front``, ``identifiability``, ``final`` (the twin:
        values, held, intervals, §4.4), ``preset_config``.
    """
    from experiments.identification_runs import excite
    from identification.calibration import PHYSICAL_BOUNDS

    _check_grids(coulomb_grid, deadzone_grid)
    t0 = time.perf_counter()
    out = Path(out)
    u = staircase(n, Ts, seed=seed)
    data = excite("article", u, Ts, f"seed{seed}")
    base_job = {
        "t": data.t.tolist(),
        "u": data.u.tolist(),
        "y": data.y.tolist(),
        "Ts": Ts,
        "chunk": chunk,
        "max_iters": max_iters,
        "fit": list(FIT),
    }
    points = _grid_fits(base_job, coulomb_grid, deadzone_grid, workers)
    log(f"[article twin] {len(points)} grid fits [{time.perf_counter() - t0:.0f} s]")
    k, front = select(points)
    n_res = _n_residuals(len(data), chunk)
    ident = identifiability(
        points, n_res, {"friction.coulomb": coulomb_grid, "driver.deadzone": deadzone_grid}
    )
    chosen = points[k]
    # the fitted parameters at the chosen point: Wald intervals; unidentifiable ones held
    status, held, refit = _wald_status(chosen)
    final = chosen
    if len(refit) < len(FIT):
        final = _refit_with_held(chosen, base_job, held, refit, Ts)
        log(
            f"[article twin] re-fitted {refit} with {sorted(set(held) - set(chosen['held']))} "
            f"held [{time.perf_counter() - t0:.0f} s]"
        )
    for name in refit:
        status[name].update(value=final["values"][name], ci95=final["ci95"][name])
    if refit:
        _add_profile_intervals(status, data, final, held, refit, Ts, chunk, max_iters)
        log(f"[article twin] profile intervals of {refit} [{time.perf_counter() - t0:.0f} s]")
    for name in ("friction.coulomb", "driver.deadzone"):
        p = ident[name]
        status[name] = {
            "identifiable": p["identifiable"],
            "held": chosen["held"][name],
            "set95": p["set95"],
            "grid": list(p["profile"]),
            "why": "selected by the rule on the grid",
        }
    result = {
        "Ts": Ts,
        "n": n,
        "seed": seed,
        "chunk": chunk,
        "max_iters": max_iters,
        "n_residuals": n_res,
        "points": points,
        "front": front,
        "chosen": k,
        "identifiability": ident,
        "status": status,
        "final": final,
        "rule": "minimise |ln(e_TS / min e_TS)| + |ln(s44 / 0.3979)|",
        "bounds": {k2: list(v2) for k2, v2 in PHYSICAL_BOUNDS.items()},
        "wall_s": time.perf_counter() - t0,
    }
    _write_article_twin(out, result, log)
    return result


def _check_grids(coulomb_grid: tuple[float, ...], deadzone_grid: tuple[float, ...]) -> None:
    """Each grid is non-empty and inside its parameter's physical bounds.

    Raises
    ------
    ConfigError
        Naming the first value outside (or an empty grid) and the bounds.
    """
    from identification.calibration import PHYSICAL_BOUNDS

    for name, grid in (("friction.coulomb", coulomb_grid), ("driver.deadzone", deadzone_grid)):
        lo, hi = PHYSICAL_BOUNDS[name]
        bad = [g for g in grid if not (lo <= g <= hi)]
        if bad or not grid:
            raise ConfigError(
                f"{name} grid value {bad[0] if bad else 'none'} is outside its "
                f"physical bounds [{lo:g}, {hi:g}]"
            )


def _grid_fits(
    base_job: dict[str, Any],
    coulomb_grid: tuple[float, ...],
    deadzone_grid: tuple[float, ...],
    workers: int,
) -> list[dict[str, Any]]:
    """One fit (:func:`_fit_point`) per grid point (Coulomb friction N·m x dead zone counts
    held), on ``workers`` processes (1: in this one)."""
    jobs = [
        {**base_job, "held": {"friction.coulomb": c, "driver.deadzone": d}}
        for c in coulomb_grid
        for d in deadzone_grid
    ]
    if workers > 1:
        with ProcessPoolExecutor(max_workers=workers) as ex:
            return list(ex.map(_fit_point, jobs))
    return [_fit_point(j) for j in jobs]


def _wald_status(
    chosen: dict[str, Any],
) -> tuple[dict[str, dict[str, Any]], dict[str, float], list[str]]:
    """Which fitted parameters of the chosen point are identifiable (Wald interval narrower
    than the value, not at a bound): ``(status per parameter, held values, parameters to
    re-fit)``; an unidentifiable one is held at its bound, or at the nominal twin's value."""
    from identification.calibration import FITTABLE, PHYSICAL_BOUNDS

    nominal = TwinConfig()
    status: dict[str, dict[str, Any]] = {}
    held = dict(chosen["held"])
    refit = []
    for name in FIT:
        v, ci = chosen["values"][name], chosen["ci95"][name]
        lo, hi = PHYSICAL_BOUNDS.get(name, FITTABLE[name])
        at_bound = min(abs(v - lo), abs(v - hi)) <= 1e-3 * (hi - lo)
        if at_bound or not (math.isfinite(ci) and ci < abs(v)):
            sec, fld = name.split(".")
            nom = float(getattr(getattr(nominal, sec), fld))
            hold = (lo if abs(v - lo) < abs(v - hi) else hi) if at_bound else nom
            held[name] = hold
            status[name] = {
                "identifiable": False,
                "fitted": v,
                "ci95": ci,
                "held": hold,
                "why": "at its bound" if at_bound else "interval wider than value",
            }
        else:
            refit.append(name)
            status[name] = {"identifiable": True}
    return status, held, refit


def _refit_with_held(
    chosen: dict[str, Any],
    base_job: dict[str, Any],
    held: dict[str, float],
    refit: list[str],
    Ts: float,
) -> dict[str, Any]:
    """The twin's point with the unidentifiable parameters held: the identifiable ones
    re-fitted, or (none left) the held values themselves with their §4.4 replay."""
    if refit:
        return _fit_point({**base_job, "held": held, "fit": refit})
    from identification.calibration import config_with

    cfg = config_with(TwinConfig(), held).to_dict()
    return {
        "held": held,
        "values": {},
        "ci95": {},
        "rmse_w": float("nan"),
        "fit_w": float("nan"),
        "s44": _s44(cfg, Ts),
        "config": cfg,
    }


def _add_profile_intervals(
    status: dict[str, dict[str, Any]],
    data: Any,
    final: dict[str, Any],
    held: dict[str, float],
    refit: list[str],
    Ts: float,
    chunk: int,
    max_iters: int,
) -> None:
    """The identifiable fitted parameters' profile-likelihood 95 % intervals (the others of
    the re-fit re-fitted at each value; the Wald half-width is the first step), into
    ``status[name]["profile95"]``."""
    from identification.calibration import PHYSICAL_BOUNDS, config_with, profile_likelihood

    at = config_with(config_with(TwinConfig(), held), final["values"])
    for name in refit:
        v, ci = final["values"][name], final["ci95"][name]
        prof = profile_likelihood(
            data,
            name,
            v,
            base_config=at,
            fit=tuple(refit),
            Ts=Ts,
            chunk=chunk,
            bounds={k2: b for k2, b in PHYSICAL_BOUNDS.items() if k2 in refit},
            scale=ci if math.isfinite(ci) and ci > 0 else 0.01 * abs(v),
            max_iters=max_iters,
        )
        status[name]["profile95"] = list(prof["interval"])


def _write_article_twin(out: Path, result: dict[str, Any], log: Callable[[str], None]) -> None:
    """``article_twin.json``, ``front.csv`` and ``article_twin.md`` into ``out`` (atomically),
    the Markdown logged too."""
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "article_twin.json", json.dumps(result, indent=1, default=float) + "\n")
    atomic_write_text(
        out / "front.csv", _front_csv(result["points"], result["front"], result["chosen"])
    )
    md = article_twin_markdown(result)
    atomic_write_text(out / "article_twin.md", md)
    log(md)


def _front_csv(points: list[dict[str, Any]], front: list[bool], k: int) -> str:
    cols = [
        "friction.coulomb",
        "driver.deadzone",
        *FIT,
        *[f"ci95:{f}" for f in FIT],
        "rmse_windows_deg",
        "fit_windows_percent",
        "s44_deg",
        "on_front",
        "chosen",
    ]
    lines = [",".join(cols)]
    for i, p in enumerate(points):
        row = [
            p["held"]["friction.coulomb"],
            p["held"]["driver.deadzone"],
            *[p["values"].get(f, "") for f in FIT],
            *[p["ci95"].get(f, "") for f in FIT],
            p["rmse_w"],
            p["fit_w"],
            p["s44"],
            int(front[i]),
            int(i == k),
        ]
        lines.append(",".join(f"{v:.6g}" if isinstance(v, float) else str(v) for v in row))
    return "\n".join(lines) + "\n"


UNITS = {
    "friction.coulomb": "N·m (output)",
    "driver.deadzone": "PWM counts",
    "motor.motor_constant": "N·m/A (motor shaft)",
    "friction.viscous": "N·m·s/rad (output)",
    "motor.rotor_inertia": "kg·m²",
}


def identifiability_table(result: dict[str, Any]) -> str:
    """The identifiability table as Markdown (values only where identifiable)."""

    rows = []
    for name, st in result["status"].items():
        if name in ("friction.coulomb", "driver.deadzone"):
            set95 = st["set95"]
            how = f"profile 95 % set {set95} of grid {st['grid']}" if set95 else "profile: none"
            lo, hi = result["bounds"][name]
            if set95 and set95[0] == lo and len(set95) < len(st["grid"]):
                verdict = (
                    "**at its physical lower bound**: the TS record asks for less (the "
                    "profile rises away from it); held at bound, not a measured value"
                )
            elif set95 and set95[-1] == hi and len(set95) < len(st["grid"]):
                verdict = (
                    "**at its physical upper bound**: the TS record asks for more; held "
                    "at bound, not a measured value"
                )
            elif st["identifiable"]:
                verdict = "identified within the set (TS record)"
            else:
                verdict = "**not identifiable** from the TS record (the whole range fits)"
            rows.append(
                [f"`{name}`", UNITS[name], f"{st['held']:g} (chosen by the rule)", how, verdict]
            )
        elif st["identifiable"]:
            pr = st.get("profile95")
            how = (
                f"profile 95 % [{pr[0]:.4g}, {pr[1]:.4g}] (Wald ± {st['ci95']:.2g})"
                if pr
                else f"± {st['ci95']:.2g} (Wald 95 %)"
            )
            rows.append([f"`{name}`", UNITS[name], f"{st['value']:.4g}", how, "identifiable"])
        else:
            rows.append(
                [
                    f"`{name}`",
                    UNITS[name],
                    f"held at {st['held']:.4g}",
                    f"fit {st['fitted']:.3g} ± {st['ci95']:.2g}",
                    f"**not identifiable** ({st['why']}), held at "
                    + ("bound" if st["why"] == "at its bound" else "nominal"),
                ]
            )
    return markdown_table(["parameter", "unit", "twin value", "interval", "verdict"], rows)


def article_twin_markdown(result: dict[str, Any]) -> str:
    """The front, the rule, the chosen twin and the identifiability table."""

    pts, front, k = result["points"], result["front"], result["chosen"]
    body = [
        [
            f"{p['held']['friction.coulomb']:g}",
            f"{p['held']['driver.deadzone']:g}",
            *[f"{p['values'][f]:.3g}" for f in FIT],
            f"{p['rmse_w']:.3f}",
            f"{p['s44']:.4f}",
            "●" if front[i] else "",
            "**chosen**" if i == k else "",
        ]
        for i, p in enumerate(pts)
    ]
    fin = result["final"]
    lines = [
        "# The article twin: physical friction and dead zone, the TS model and §4.4 together",
        "",
        f"Record: the article's TS model driven by the {result['n']}-sample staircase (seed "
        f"{result['seed']}) at Ts = {result['Ts']} s; fits over {result['chunk']}-tick windows "
        f"({result['n_residuals']} residuals). Bounds: "
        + ", ".join(f"`{k2}` {v2[0]:g}–{v2[1]:g}" for k2, v2 in result["bounds"].items())
        + " (sources: `identification.calibration.PHYSICAL_BOUNDS`).",
        "",
        markdown_table(
            [
                "Coulomb (N·m)",
                "dead zone (counts)",
                *[f"`{f}`" for f in FIT],
                "e_TS (deg)",
                "§4.4 (deg; printed 0.3979)",
                "front",
                "",
            ],
            body,
        ).rstrip("\n"),
        "",
        f"Rule: {result['rule']}. Chosen: Coulomb {pts[k]['held']['friction.coulomb']:g} N·m, "
        f"dead zone {pts[k]['held']['driver.deadzone']:g} counts. The twin (after holding the "
        f"unidentifiable): e_TS {fin['rmse_w']:.3f}° ({fin['fit_w']:.1f} % fit), §4.4 "
        f"{fin['s44']:.4f}° against 0.3979°.",
        "",
        identifiability_table(result).rstrip("\n"),
        "",
    ]
    return "\n".join(lines) + "\n"


def preset_dict(result: dict[str, Any], command: str) -> dict[str, Any]:
    """The preset file content (``twin/presets`` format) of the calibrated article twin."""

    cfg = result["final"]["config"]

    default = TwinConfig().to_dict()
    changed: dict[str, dict[str, Any]] = {}
    for sec, values in cfg.items():
        for key, v in values.items():
            if v != default[sec][key]:
                changed.setdefault(sec, {})[key] = v
    st = result["status"]
    return {
        "format": FORMAT,
        "name": "article",
        "description": "Bench twin calibrated to the article: Coulomb friction and dead zone on "
        "a grid inside physical bounds for a 30:1 24 V gearmotor, motor constant / viscous "
        "friction / rotor inertia fitted to the TS model (Section 4.1, staircase) with "
        "mujoco.sysid, the point picked by the rule " + result["rule"] + " against Section "
        "4.4's 0.3979 deg; unidentifiable parameters held at bound / nominal "
        "(experiments/article_twin.py).",
        "command": command,
        "fit": {
            "Ts": result["Ts"],
            "chunk": result["chunk"],
            "rule": result["rule"],
            "e_ts_deg": result["final"]["rmse_w"],
            "s44_deg": result["final"]["s44"],
            "identifiability": st,
        },
        "config": changed,
    }
