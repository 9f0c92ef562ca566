"""The validation the article deferred: its controller (best reading) decoupled vs coupled.

The article ran each actuator on its own (the TS model; the hardware bench) and left the coupled
robot for "future coupled-validation stages" (§3.9).  This study runs the article's PDC under
its best reading (``pdc-article``, :data:`controllers.article_readings.BEST_READING`), the tuned
``pdc`` and the strong ``pid`` at four levels along the article's ellipse (two laps, scored on
the second):

* ``ts``: the TS model, each joint on its own (the article's simulation);
* ``bench`` / ``coupled``: the bench twin of each joint (its effective inertia) and the
  closed-chain twin, nominal (``twin.presets`` ``"nominal"``);
* ``bench-article`` / ``coupled-article``: the same, calibrated to the article's model
  (``"article"``): coupled vs decoupled on one twin;

over conditions (:data:`CONDITIONS`): payload 0 / 1.5 / 3 kg, trajectory speed ×0.5 / ×1 / ×2
(the ellipse's ω), the counterweight off / on (on: :func:`twin.config.balancing_mass` at
0.1 m for the run's payload, which cancels the inertial coupling d12).  The default varies one
factor at a time around 1.5 kg, ×1, off; ``full=True`` runs the factorial.  Every run is a
:class:`experiments.spec.RunSpec` through :func:`experiments.execute.execute` with
``backend="batch"``.  Per run: joint RMSE (deg), handle RMSE (mm; coupled only) and the RMS of
the coupling torque (N·m: what each joint needs beyond its own bench, channel
``coupling_torque``).
"""

from __future__ import annotations

import csv
import io
import itertools
import json
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from experiments.execute import execute
from experiments.plots import (
    controller_color,
    new_figure,
    plot_coupled_vs_decoupled,
    plot_style,
    save_figure,
)
from experiments.reports import markdown_table
from experiments.spec import RunSpec
from twin.config import balancing_mass, off_diagonal_coefficient
from twin.constants import ARTICLE_TS_ASSUMED_S, COUNTERWEIGHT_DISTANCE_M
from twin.metrics import coupling_parts, reference_coupling_rms
from twin.presets import describe, load
from twin.record import RunRecord, atomic_write_text

__all__ = ["CONDITIONS", "CONTROLLERS", "LEVELS", "conditions", "run_deferred"]

CONTROLLERS: tuple[str, ...] = ("pdc-article", "pdc", "pid")
LEVELS: tuple[str, ...] = ("ts", "bench", "coupled", "bench-article", "coupled-article")
#: The twin preset of each MuJoCo level, and the bench level each coupled level is compared with.
PRESET: dict[str, str] = {
    "bench": "nominal",
    "coupled": "nominal",
    "bench-article": "article",
    "coupled-article": "article",
}
BENCH_OF: dict[str, str] = {"coupled": "bench", "coupled-article": "bench-article"}
#: Factor levels: payload (kg), speed factor (× the article's ω = 1 rad/s), counterweight.
CONDITIONS: dict[str, tuple[Any, ...]] = {
    "payload": (0.0, 1.5, 3.0),
    "speed": (0.5, 1.0, 2.0),
    "counterweight": (False, True),
}
NOMINAL: dict[str, Any] = {"payload": 1.5, "speed": 1.0, "counterweight": False}
#: Column infix -> part of the coupling torque (:func:`twin.metrics.coupling_parts`): ``tau_c_*``
#: the RMS of the whole, ``tau_c_inertial_*`` of ``−d12 q̈``, ``tau_c_velocity_*`` of the
#: velocity products, ``tau_c_ref_*`` of the coupling torque along the reference itself (what a
#: perfect tracker would feel: :func:`twin.metrics.reference_coupling_rms`) (N·m, scoring window).
TAU_PARTS: dict[str, str] = {
    "": "total",
    "_inertial": "inertial",
    "_velocity": "velocity",
    "_ref": "reference",
}


def conditions(full: bool = False) -> list[dict[str, Any]]:
    """The conditions run: one factor at a time around :data:`NOMINAL`, or the factorial."""
    if full:
        return [
            dict(zip(CONDITIONS, v, strict=True)) for v in itertools.product(*CONDITIONS.values())
        ]
    out = [dict(NOMINAL)]
    for key, values in CONDITIONS.items():
        out += [NOMINAL | {key: v} for v in values if v != NOMINAL[key]]
    return out


def _label(c: dict[str, Any]) -> str:
    return f"{c['payload']:g} kg, ×{c['speed']:g}, cw {'on' if c['counterweight'] else 'off'}"


def _twin(preset: str, c: dict[str, Any]) -> dict[str, Any]:

    cfg = load(preset).to_dict()
    cfg["payload"]["mass"] = float(c["payload"])
    if c["counterweight"]:
        cfg["counterweight"]["mass"] = balancing_mass(
            COUNTERWEIGHT_DISTANCE_M, payload=float(c["payload"])
        )
        cfg["counterweight"]["distance"] = COUNTERWEIGHT_DISTANCE_M
    return cfg


def _specs(
    conds: list[dict[str, Any]], Ts: float, laps: float = 2.0, matched: str = "article"
) -> dict[tuple, Any]:
    """``(controller, condition index, level, joint) -> RunSpec``; ``matched``: the twin preset
    of the ``bench-article`` / ``coupled-article`` levels."""
    presets = PRESET | {"bench-article": matched, "coupled-article": matched}

    out: dict[tuple, Any] = {}
    for ctrl, (i, c) in itertools.product(CONTROLLERS, enumerate(conds)):
        om = float(c["speed"])
        ref = {"kind": "ellipse", "omega": om}
        dur = laps * 2 * math.pi / om  # two laps: the default window scores the second
        for level in LEVELS:
            if level == "ts":
                # the TS model has no payload or counterweight: one run per speed
                for j in ("q1", "q12"):
                    out[(ctrl, i, level, j)] = RunSpec(
                        plant="ts", joint=j, reference=ref, controller=ctrl, Ts=Ts, duration=dur
                    )
            elif level.startswith("bench"):
                for j in ("q1", "q12"):
                    out[(ctrl, i, level, j)] = RunSpec(
                        plant="bench",
                        joint=j,
                        twin=_twin(presets[level], c),
                        reference=ref,
                        controller=ctrl,
                        Ts=Ts,
                        duration=dur,
                    )
            else:
                preset = presets[level]
                out[(ctrl, i, level, None)] = RunSpec(
                    plant="coupled",
                    twin=_twin(preset, c),
                    reference=ref,
                    controller=ctrl,
                    Ts=Ts,
                    duration=dur,
                )
    return out


def _coupling_k(c: dict[str, Any]) -> float:
    """``k`` of ``d12 = k sin(q12 − q1)`` (kg·m²) for condition ``c`` (its payload and
    counterweight; the presets change no link mass)."""

    cw = _twin("nominal", c)["counterweight"]
    return off_diagonal_coefficient(
        payload=float(c["payload"]), counterweight=cw["mass"], distance=cw["distance"]
    )


def _coupling_rms(res: Any, k: float) -> dict[str, dict[str, float]] | None:
    """RMS of the coupling torque and of its inertial / velocity-product parts over the scoring
    window (:func:`twin.metrics.coupling_parts`), or None for a failed run."""

    rec = res.record
    if res.status != "ok" or rec is None or "coupling_torque" not in rec.channels:
        return None
    lo, hi = res.window
    return coupling_parts(rec, k, start=lo, stop=hi) | {
        "reference": reference_coupling_rms(rec, k, start=lo, stop=hi)
    }


def run_deferred(
    out: str | Path | None,
    *,
    full: bool = False,
    Ts: float = ARTICLE_TS_ASSUMED_S,
    nthread: int = 0,
    figures: bool = True,
    laps: float = 2.0,
    only: list[dict[str, Any]] | None = None,
    matched: str = "article",
    log: Callable[[str], None] = print,
) -> dict[str, Any]:
    """Run the study; with ``out`` write ``deferred.{md,csv,json}`` and figures (atomically).

    ``laps``: ellipse laps per run (2: the second is scored; shorter runs score their second
    half); ``only``: these conditions instead of :func:`conditions` (tests); ``matched``: the
    twin preset of the second pair of levels (default ``"article"``, the article-matched twin;
    ``rehabtwin deferred --twin-preset NAME``).

    Returns
    -------
    dict
        ``rows`` (one per controller × condition × level), ``conditions``, ``wall_s``.
    """

    describe(matched)  # an unknown preset is refused before any run (ConfigError)
    t0 = time.perf_counter()
    conds = conditions(full) if only is None else [dict(c) for c in only]
    specs = _specs(conds, Ts, laps, matched)
    # the TS level depends on the speed only: run each distinct spec once
    unique = {s.hash: s for s in specs.values()}
    results = {}
    for k, res in enumerate(execute(list(unique.values()), backend="batch", nthread=nthread), 1):
        results[res.spec.hash] = res
        if k % 20 == 0:
            log(f"[deferred] {k}/{len(unique)} runs [{time.perf_counter() - t0:.1f} s]")
    rows = []
    for ctrl, (i, c) in itertools.product(CONTROLLERS, enumerate(conds)):
        for level in LEVELS:
            single = level == "ts" or level.startswith("bench")
            if single:
                parts = {j: results[specs[(ctrl, i, level, j)].hash] for j in ("q1", "q12")}
                rmse = {
                    j: (r.metrics or {}).get("joint_rmse_deg", {}).get(j) for j, r in parts.items()
                }
                status = ",".join(sorted({r.status for r in parts.values()}))
                tau = None
                hmm = None
                recs: dict[str, RunRecord | None] | RunRecord | None = {
                    j: r.record for j, r in parts.items()
                }
            else:
                r = results[specs[(ctrl, i, level, None)].hash]
                m = r.metrics or {}
                rmse = {j: m.get("joint_rmse_deg", {}).get(j) for j in ("q1", "q12")}
                status = r.status
                tau = _coupling_rms(r, _coupling_k(c))
                hmm = m.get("handle_error_mm", {}).get("rms_mm")
                recs = r.record
            flags = sorted(
                {
                    v["name"]
                    for p in (parts.values() if single else [r])
                    for v in ((p.safety or {}).get("violations") or [])
                }
            )
            rows.append(
                {
                    "controller": ctrl,
                    "condition": _label(c),
                    **c,
                    "level": level,
                    "q1_deg": rmse["q1"],
                    "q12_deg": rmse["q12"],
                    "handle_mm": hmm,
                    **{
                        f"tau_c{part}_{j}": None if tau is None else tau[key][j]
                        for part, key in TAU_PARTS.items()
                        for j in ("q1", "q12")
                    },
                    "status": status,
                    "flags": flags,
                    "_records": recs,
                }
            )
    add_ratios(rows)
    result = {
        "conditions": conds,
        "Ts": Ts,
        "full": full,
        "laps": laps,
        "rows": rows,
        "matched_preset": matched,
        "n_runs": len(unique),
        "wall_s": time.perf_counter() - t0,
    }
    log(f"[deferred] {len(unique)} runs in {result['wall_s']:.1f} s")
    if out is not None:
        _write(Path(out), result, figures=figures)
    for row in rows:
        row.pop("_records", None)
    return result


def _f(v: Any, nd: int = 3) -> str:
    return "—" if v is None or not math.isfinite(float(v)) else f"{float(v):.{nd}f}"


def matched_label(result: dict[str, Any]) -> str:
    """How the tables name the second twin: "article-matched" for the ``article`` preset, else
    "preset NAME"."""
    name = result.get("matched_preset", "article")
    return "article-matched" if name == "article" else f"preset {name}"


def markdown(result: dict[str, Any]) -> str:
    """The coupled-vs-decoupled table: per controller and condition, every level."""

    am = matched_label(result)
    head = [
        "controller",
        "condition",
        "TS model q1 / q12 (deg)",
        "bench nominal q1 / q12",
        "coupled nominal q1 / q12",
        "handle (mm)",
        "τc RMS q1 / q12 (N·m)",
        f"bench {am} q1 / q12",
        f"coupled {am} q1 / q12",
        "handle (mm)",
        "τc RMS q1 / q12 (N·m)",
        "flags",
    ]
    by = {(r["controller"], r["condition"], r["level"]): r for r in result["rows"]}
    body = []
    for ctrl in CONTROLLERS:
        for c in result["conditions"]:
            lab = _label(c)
            cells = [f"`{ctrl}`", lab]
            flags: set[str] = set()
            for level in LEVELS:
                r = by[(ctrl, lab, level)]
                flags |= {f"{level}: {f}" for f in r["flags"]}
                cells.append(
                    f"{_f(r['q1_deg'])} / {_f(r['q12_deg'])}"
                    + ("" if r["status"] == "ok" else f" ({r['status']})")
                )
                if level.startswith("coupled"):
                    cells += [_f(r["handle_mm"], 2), f"{_f(r['tau_c_q1'])} / {_f(r['tau_c_q12'])}"]
            cells.append(", ".join(sorted(flags)) or "—")
            body.append(cells)
    return markdown_table(head, body)


COLS = [
    "controller",
    "condition",
    "payload",
    "speed",
    "counterweight",
    "level",
    "q1_deg",
    "q12_deg",
    "handle_mm",
    "tau_c_q1",
    "tau_c_q12",
    "tau_c_inertial_q1",
    "tau_c_inertial_q12",
    "tau_c_velocity_q1",
    "tau_c_velocity_q12",
    "tau_c_ref_q1",
    "tau_c_ref_q12",
    "ratio_q1",
    "ratio_q12",
    "status",
    "flags",
]


def add_ratios(rows: list[dict[str, Any]]) -> None:
    """Set ``ratio_q1`` / ``ratio_q12`` of every coupled row: its joint RMSE over the RMSE of the
    bench of the same twin preset, controller and condition (the benches carry the payload's
    and the counterweight's inertia, so the ratio is the cross-coupling's effect alone); None
    elsewhere or where either run failed."""
    by = {(r["controller"], r["condition"], r["level"]): r for r in rows}
    for r in rows:
        for j in ("q1", "q12"):
            r[f"ratio_{j}"] = None
        if r["level"] not in BENCH_OF:
            continue
        b = by[(r["controller"], r["condition"], BENCH_OF[r["level"]])]
        for j in ("q1", "q12"):
            num, den = r[f"{j}_deg"], b[f"{j}_deg"]
            ok = r["status"] == "ok" and b["status"] == "ok"
            if ok and num is not None and den is not None and den > 0:
                r[f"ratio_{j}"] = float(num) / float(den)


def coupling_markdown(result: dict[str, Any]) -> str:
    """Coupling alone: coupled / bench RMSE (same twin, same payload and counterweight) and the
    coupling torque's RMS split into its inertial and velocity-product parts, per coupled level."""

    head = [
        "controller",
        "condition",
        "twin",
        "coupled / bench q1",
        "coupled / bench q12",
        "τc RMS q1 / q12 (N·m)",
        "inertial −d12 q̈ q1 / q12",
        "velocity products q1 / q12",
        "τc along the reference q1 / q12",
    ]
    body = []
    for r in result["rows"]:
        if r["level"] not in BENCH_OF:
            continue
        twin = "nominal" if r["level"] == "coupled" else matched_label(result)
        taus = [f"{_f(r[f'tau_c{p}_q1'])} / {_f(r[f'tau_c{p}_q12'])}" for p in TAU_PARTS]
        body.append(
            [
                f"`{r['controller']}`",
                r["condition"],
                twin,
                _f(r["ratio_q1"]),
                _f(r["ratio_q12"]),
                *taus,
            ]
        )
    return markdown_table(head, body)


def _write(out: Path, result: dict[str, Any], *, figures: bool) -> None:
    out.mkdir(parents=True, exist_ok=True)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(COLS)
    for r in result["rows"]:
        w.writerow(
            ["" if r.get(k) is None else (";".join(r[k]) if k == "flags" else r[k]) for k in COLS]
        )
    atomic_write_text(out / "deferred.csv", buf.getvalue())
    slim = {**result, "rows": [{k: r[k] for k in COLS} for r in result["rows"]]}
    atomic_write_text(out / "deferred.json", json.dumps(slim, indent=1, default=float) + "\n")
    figs = []
    if figures:
        figs = _figures(out, result)
    md = [
        "# The deferred validation: the article's controller coupled vs decoupled",
        "",
        "Ellipse of Eq. 40 (two laps at the condition's speed, second lap scored; RMSE in deg, "
        "handle RMSE in mm); `pdc-article` is the article's PDC under its best reading "
        "(`controllers.article_readings.BEST_READING`). τc: RMS coupling torque (what each "
        "joint needs beyond its own bench). Counterweight on: the balancing mass at "
        f"{COUNTERWEIGHT_DISTANCE_M} m for the run's payload. TS model and bench: each joint on "
        "its own actuator; each bench is the same twin preset as the coupled column after it.",
        "",
        markdown(result).rstrip("\n"),
        "",
        "## Coupling alone",
        "",
        "Each bench carries the coupled robot's d11 / d22 with the run's payload and "
        "counterweight, so coupled / bench (joint RMSE, same twin preset) is the cross-coupling's "
        "effect alone. τc split (`twin.metrics.coupling_parts`): inertial = −d12 q̈ of the other "
        "joint (with what the loop's compliance adds), velocity products = "
        "−k cos(q12 − q1) (q̇12², −q̇1²); τc along the reference: the coupling torque of the "
        "reference motion itself (what a perfect tracker would feel; τc above it comes from the "
        "controller's own motion about the reference); RMS over the scored lap, N·m.",
        "",
        coupling_markdown(result).rstrip("\n"),
        "",
        *[f"![{p.stem}]({p.name})" for p in figs],
        "",
    ]
    atomic_write_text(out / "deferred.md", "\n".join(md))


def _figures(out: Path, result: dict[str, Any]) -> list[Path]:

    am = matched_label(result)
    paths = []
    nominal = _label(NOMINAL)
    rows = result["rows"]
    for ctrl in CONTROLLERS:
        levels: dict[str, Any] = {}
        for r in rows:
            if r["controller"] != ctrl or r["condition"] != nominal or r["_records"] is None:
                continue
            if r["level"] in ("ts", "bench-article"):
                if all(v is not None for v in r["_records"].values()):
                    levels[r["level"]] = r["_records"]
            elif r["level"] == "coupled-article":
                levels["coupled"] = r["_records"]
        if "coupled" in levels:
            if "bench-article" in levels:
                levels["bench"] = levels.pop("bench-article")
            p = out / f"deferred_levels_{ctrl}.png"
            plot_coupled_vs_decoupled(
                levels, p, title=f"coupled vs decoupled, {ctrl} ({nominal}, {am} twin)"
            )
            paths.append(p)
    # coupling torque against the coupled error: where coupling degrades the controller
    with plot_style():
        fig = new_figure((11, 4.5))
        for j, joint in enumerate(("q1", "q12")):
            ax = fig.add_subplot(1, 2, j + 1)
            for ctrl in CONTROLLERS:
                tk, ek = f"tau_c_{joint}", f"{joint}_deg"
                for level, marker in (("coupled", "o"), ("coupled-article", "^")):
                    bl = BENCH_OF[level]
                    bench = {
                        b["condition"]: b[ek]
                        for b in rows
                        if b["controller"] == ctrl and b["level"] == bl
                    }
                    pts = [
                        (r[tk], r[ek], bench.get(r["condition"]))
                        for r in rows
                        if r["controller"] == ctrl
                        and r["level"] == level
                        and r[tk] is not None
                        and r[ek] is not None
                    ]
                    if not pts:
                        continue
                    x = [p[0] for p in pts]
                    y = [p[1] / p[2] if p[2] else np.nan for p in pts]
                    lab = f"{ctrl}, {'nominal' if level == 'coupled' else am}"
                    ax.scatter(x, y, label=lab, color=controller_color(ctrl), marker=marker, s=20)
            ax.axhline(1.0, color="k", lw=0.8, ls="--")
            xs = [r[f"tau_c_{joint}"] for r in rows if r.get(f"tau_c_{joint}") is not None]
            if xs:
                ax.set_xlim(0.0, 1.08 * max(xs))
            ax.set_yscale("log")
            ax.set_xlabel(f"coupling torque RMS on {joint} (N·m)")
            ax.set_ylabel(f"coupled / bench RMSE, {joint} (same twin)")
            ax.legend(fontsize=7)
        fig.suptitle(
            "coupling alone (benches carry the payload and the counterweight): it "
            "degrades a controller where its coupled error exceeds its bench error "
            "(above 1)",
            fontsize=9,
        )
        p = out / "deferred_coupling.png"
        save_figure(fig, p)
        paths.append(p)
    return paths
