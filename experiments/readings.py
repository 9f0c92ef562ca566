"""The reading study (second pass): which reading of the article's PDC law reproduces its
printed numbers, under each hypothesis of what the printed numbers are.

Readings
--------
Every canonical (``E+``) reading of :mod:`controllers.article_readings` with the second-pass
families: mounting and gain sign per joint, premise, affine terms, drive (``clip``, ``free``, a
dead-zone inverse whose width is FITTED on :data:`DZ_GRID`, 1 … 10 counts; ``clip`` is width
0), single-actuator gains, the initial condition (``ir`` on the reference / ``i0`` at rest at
0), the q12 block (``q8`` Table 8 q2 / ``q6`` Table 6) and the delayed state (``Sr`` / ``Sh``
reference held): 4 · 4 · 2 · 4 · 3 · 2 · 2 · 2 · 2 = 6144 families.

Printed claims and distinct runs
--------------------------------
The printed numbers (:data:`CLAIMS`) are claims about runs.  A *run* (:data:`RUNS`) is one
simulation: plant, reference, joint, gains.  Several claims may be about the same run (§4.3 and
Table 5 RMS1_GWO under the TS hypothesis, for Table 6 gains; §4.5 q12 and Table 7 RMS2_GWO);
**a run counts once**: its term is the mean over its claims of ``|ln(ours / printed)|`` (nearest
row of a five-row column, :data:`DIVERGED_DISTANCE` for a diverged run) and the distance of a
reading is the mean of its run terms.  Which run a claim is about is the hypothesis
(:data:`HYPOTHESES`):

``ts``
    §4.3 / §4.5 are TS-model runs (the GWO columns of Tables 5 / 7 are the same runs with the
    table's poles); the SIMU columns and §4.4's hardware are complete-system runs (the twin).
``simu``
    §4.3 / §4.5 are the complete-system "SIMU" runs of Tables 5 / 7 (0.7578 is Table 5's test-4
    RMS1_SIMU, 0.7579; 5.1978 lies in Table 7's RMS2_SIMU column, 5.1954–5.5522); only the GWO
    columns are TS-model runs.

The complete system is the project's twin with the article preset: the bench twin (q1) on the
sine, the coupled twin on the ellipse.  Stage 1 ranks every family by its TS-model runs (the
dead-zone width fitted per hypothesis on them); stage 2 runs the twin for the best
:data:`TWIN_TOP` twin-distinct laws of each hypothesis and ranks those by all their runs.
Table 7's RMS1_SIMU (the coupled twin with Table 8's q1 poles on q1) is not run: ``pdc-article``
has no such gain set; the claim is listed and left out.
"""

from __future__ import annotations

import csv
import io
import json
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from controllers.ackermann import rule_gains
from experiments.assemble import assemble
from experiments.execute import execute
from experiments.plots import new_figure, plot_style, save_figure
from experiments.reports import markdown_table
from experiments.scoring import drive
from experiments.spec import RunSpec
from identification.reconstruction import load_printed
from identification.ts_model import TSModel
from twin import constants as C
from twin.presets import load
from twin.record import atomic_write_text
from twin.references import EllipseReference, SinusoidReference
from twin.units import rad_to_deg

__all__ = [
    "CLAIMS",
    "DIVERGED_DISTANCE",
    "DZ_GRID",
    "HYPOTHESES",
    "RUNS",
    "TS_GRID",
    "TWIN_TOP",
    "distance_of",
    "run_readings",
    "run_terms",
    "ts_model_runs",
]

#: Printed claims: key -> (label, printed values (deg)).  A tuple of five is a table column
#: (the nearest row counts: the highlighted row of Tables 5 and 7 is lost in the extraction).
CLAIMS: dict[str, tuple[str, tuple[float, ...]]] = {
    "s43": ("§4.3 sine", (0.7578,)),
    "t5": ("Table 5 RMS1_GWO", (0.8117, 0.7971, 0.7601, 0.7562, 0.7546)),
    "t5s": ("Table 5 RMS1_SIMU", (0.8302, 0.7995, 0.8008, 0.7579, 0.7729)),
    "s44": ("§4.4 hardware", (0.3979,)),
    "e45q1": ("§4.5 ellipse q1", (2.7817,)),
    "e45q12": ("§4.5 ellipse q12", (5.1978,)),
    "t7q1": ("Table 7 RMS1_GWO", (2.5306, 2.5225, 2.5197, 2.7841, 2.5137)),
    "t7q2": ("Table 7 RMS2_GWO", (2.6178, 2.5692, 2.5609, 2.5384, 2.5317)),
    "t7s2": ("Table 7 RMS2_SIMU", (5.2355, 5.2414, 5.1954, 5.5211, 5.5522)),
}
#: Runs: key -> (description, plant).  ``ts_sine6`` IS ``ts_sine`` for Table 6 single gains.
RUNS: dict[str, tuple[str, str]] = {
    "ts_sine": ("TS model, sine 45° / 0.005 Hz, 200 s, single-actuator gains", "ts"),
    "ts_sine6": ("TS model, sine, Table 6 gains (eq38 readings only; else = ts_sine)", "ts"),
    "ts_ell1": ("TS model, ellipse q1, printed q1 block (Table 6 poles)", "ts"),
    "ts_ell1_t8": ("TS model, ellipse q1, Table 8 q1 poles", "ts"),
    "ts_ell12": ("TS model, ellipse q12, the reading's q12 block", "ts"),
    "tw_sine": ("bench twin (preset), sine, single-actuator gains", "twin"),
    "tw_ell1": ("coupled twin (preset), ellipse, q1", "twin"),
    "tw_ell12": ("coupled twin (preset), ellipse, q12", "twin"),
}
#: The TS-model runs (every law runs them), in :data:`RUNS` order.
_TS_RUNS: tuple[str, ...] = tuple(k for k, v in RUNS.items() if v[1] == "ts")
#: Hypothesis -> claim -> run.  ``t5s`` needs Table 6 single gains (eq38 readings: left out).
HYPOTHESES: dict[str, dict[str, str]] = {
    "ts": {
        "s43": "ts_sine",
        "t5": "ts_sine6",
        "e45q1": "ts_ell1",
        "e45q12": "ts_ell12",
        "t7q1": "ts_ell1_t8",
        "t7q2": "ts_ell12",
        "s44": "tw_sine",
        "t5s": "tw_sine",
        "t7s2": "tw_ell12",
    },
    "simu": {
        "t5": "ts_sine6",
        "t7q1": "ts_ell1_t8",
        "t7q2": "ts_ell12",
        "s43": "tw_sine",
        "t5s": "tw_sine",
        "s44": "tw_sine",
        "e45q1": "tw_ell1",
        "e45q12": "tw_ell12",
        "t7s2": "tw_ell12",
    },
}
HYPOTHESIS_LABEL = {
    "ts": "§4.x are TS-model runs (= the GWO columns)",
    "simu": "§4.x are complete-system runs (= the SIMU columns)",
}
#: Distance of a diverged or failed run (|ln ratio| of 100×).
DIVERGED_DISTANCE: float = math.log(100.0)
#: Dead-zone widths (counts) the fit tries on every family; ``clip`` is width 0.
DZ_GRID: tuple[float, ...] = tuple(float(k) for k in range(1, 11))
#: Families (per hypothesis, best of stage 1) whose fitted width is refined by ±0.5 count.
REFINE_TOP: int = 60
#: Ts grid (s) of the sensitivity (docs/sampling_period.md).
TS_GRID: tuple[float, ...] = (0.013, 0.0165, 0.02, 0.023, 0.025, 0.026, 0.0345, 0.044, 0.05)
#: Twin-distinct laws of stage 1 that get twin runs (stage 2), per hypothesis.
TWIN_TOP: int = 3
#: TS-run distances this close count as a tie (the twin runs break it), and at most this many
#: tied laws a controller can be get twin runs, per hypothesis.
TIE_TOL: float = 1e-9
TIE_MAX: int = 6
#: Readings shown in the Ts sensitivity, per hypothesis.
TS_TOP: int = 4
PLAIN = "M++_K++_E+_u1_A0_clip_t6"


def _claim_distance(value: float, printed: tuple[float, ...]) -> float:
    if not (math.isfinite(value) and value > 0):
        return DIVERGED_DISTANCE
    return min(DIVERGED_DISTANCE, min(abs(math.log(value / p)) for p in printed))


def _run_of(claim: str, hyp: str, reading: Any) -> str | None:
    """The run a claim is about under ``hyp`` for ``reading`` (merged where the same run)."""
    run = HYPOTHESES[hyp].get(claim)
    if run is None:
        return None
    if run == "ts_sine6" and reading.single == "t6":
        return "ts_sine"  # the same gains: the same run
    if claim == "t5s" and reading.single != "t6":
        return None  # Table 5's SIMU column is Table 6's gains on the twin: not run
    return run


def run_terms(values: dict[str, float], hyp: str, reading: Any) -> dict[str, float]:
    """One term per distinct run: the mean over the claims about it of |ln(ours / printed)|.

    Parameters
    ----------
    values : dict
        RMSE (deg) per run key of :data:`RUNS`; runs missing here are left out.
    hyp : {"ts", "simu"}
    reading : Reading

    Returns
    -------
    dict
        run key -> term (runs with a value and at least one claim).
    """
    by_run: dict[str, list[float]] = {}
    for claim, (_label, printed) in CLAIMS.items():
        run = _run_of(claim, hyp, reading)
        if run is None or run not in values:
            continue
        by_run.setdefault(run, []).append(_claim_distance(values[run], printed))
    return {r: float(np.mean(v)) for r, v in by_run.items()}


def distance_of(terms: dict[str, float]) -> float:
    """The distance: the mean of the run terms (each distinct run once)."""
    return float(np.mean(list(terms.values()))) if terms else float("nan")


def claim_values(values: dict[str, float], hyp: str, reading: Any) -> dict[str, float]:
    """The value each claim is compared with under ``hyp`` (its run's RMSE)."""
    out = {}
    for claim in CLAIMS:
        run = _run_of(claim, hyp, reading)
        if run is not None and run in values:
            out[claim] = values[run]
    return out


# ----------------------------------------------------------------------------- TS-model runs
def _sine_ellipse(Ts: float, sine_s: float, ellipse_s: float) -> tuple[np.ndarray, np.ndarray]:

    n1, n2 = round(sine_s / Ts), round(ellipse_s / Ts)
    sine = rad_to_deg(SinusoidReference().joint(np.arange(n1 + 1) * Ts))[:, 0]
    ell = rad_to_deg(EllipseReference().joint(np.arange(n2 + 1) * Ts)).T  # (2, n2 + 1)
    return sine, ell


def ts_model_runs(
    readings: Sequence[Any], Ts: float, *, sine_s: float = 200.0, ellipse_s: float = 4 * math.pi
) -> dict[str, np.ndarray]:
    """The TS-model RMSE (deg) of every reading for the TS runs of :data:`RUNS` at ``Ts``.

    Each distinct simulation (what a run depends on: the joint's mount and feedback sign, premise,
    affine, drive and width, initial condition, state, gains) is computed once, in one call of
    the compiled kernel :func:`controllers.article_readings.reading_rmse_batch`.

    Returns
    -------
    dict
        run key -> array over ``readings`` (``ts_sine6`` is NaN where it is ``ts_sine``).
    """
    from controllers.article_readings import eq38_gains, reading_rmse_batch

    m = TSModel.article()
    A, B, _ = m.local_models()
    poles = load_printed()["poles"]
    gains = {
        k: rule_gains(A, B, np.asarray(poles[p], dtype=float))
        for k, p in (("t6", "table6"), ("t81", "table8_q1"), ("t82", "table8_q2"))
    }
    gains["eq38"] = eq38_gains(m)
    sine, ell = _sine_ellipse(Ts, sine_s, ellipse_s)
    sine_at_rest = abs(float(sine[0])) < 1e-12  # i0 = ir on a sine that starts at 0

    def q1_key(r: Any, init: bool = True) -> tuple:
        return (
            r.mount[0],
            r.feedback_sign(0),
            r.premise,
            r.affine,
            r.drive,
            r.init if init else "ir",
            r.state,
        )

    def q12_key(r: Any) -> tuple:
        return (r.mount[1], r.feedback_sign(1), r.premise, r.affine, r.drive, r.init, r.state)

    jobs: dict[tuple, tuple[Any, int, str, str]] = {}  # key -> (reading, joint, gains, ref)
    plan: dict[str, list[tuple | None]] = {k: [] for k in RUNS if RUNS[k][1] == "ts"}
    for r in readings:
        ks = q1_key(r, init=not sine_at_rest)
        k_s = ("sine", r.single, *ks)
        jobs.setdefault(k_s, (r, 0, r.single, "sine"))
        plan["ts_sine"].append(k_s)
        if r.single == "t6":
            plan["ts_sine6"].append(None)
        else:
            k6 = ("sine", "t6", *ks)
            jobs.setdefault(k6, (r, 0, "t6", "sine"))
            plan["ts_sine6"].append(k6)
        for run, g in (("ts_ell1", "t6"), ("ts_ell1_t8", "t81")):
            k = ("ell", g, *q1_key(r))
            jobs.setdefault(k, (r, 0, g, "ell"))
            plan[run].append(k)
        g12 = "t6" if r.block12 == "q6" else "t82"
        k = ("ell12", g12, *q12_key(r))
        jobs.setdefault(k, (r, 1, g12, "ell"))
        plan["ts_ell12"].append(k)
    keys = list(jobs)
    out_of: dict[tuple, float] = {}
    for ref_name, R in (("sine", sine[None, :]), ("ell", ell)):
        sel = [k for k in keys if jobs[k][3] == ref_name]
        if not sel:
            continue
        rd = [jobs[k][0] for k in sel]
        jj = [jobs[k][1] for k in sel]
        K = np.stack([gains[jobs[k][2]] for k in sel])
        vals = reading_rmse_batch(rd, jj, K, R, model=m)
        out_of.update(zip(sel, (float(v) for v in vals), strict=True))
    return {
        run: np.array([np.nan if k is None else out_of[k] for k in ks]) for run, ks in plan.items()
    }


# ------------------------------------------------------------------------------ twin runs
def twin_runs(
    readings: Sequence[Any],
    *,
    Ts: float,
    sine_s: float,
    preset: str,
    workers: int,
    ellipse_s: float = 4 * math.pi,
) -> dict[str, dict[str, float]]:
    """The twin runs of each reading (name -> run key -> RMSE, NaN when it failed).

    The sine on the bench twin (joint q1, the single-actuator law) and the ellipse on the coupled
    twin (two laps, both joints; the reading's law, started as its ``init`` says: at rest at 0
    for ``i0``), preset ``preset``, through :class:`experiments.spec.RunSpec`.
    """

    twin = load(preset).to_dict()
    jobs: dict[str, tuple[RunSpec, list[tuple[str, str, str]]]] = {}  # hash -> spec, targets

    def add(spec: RunSpec, name: str, run: str, joint: str) -> None:
        jobs.setdefault(spec.hash, (spec, []))[1].append((name, run, joint))

    out: dict[str, dict[str, float]] = {r.name: {} for r in readings}
    late = []
    for r in readings:
        law = {"reading": r.law().name}
        add(
            RunSpec(
                plant="bench",
                joint="q1",
                twin=twin,
                reference={"kind": "sine"},
                controller="pdc-article",
                controller_params=law,
                Ts=Ts,
                duration=sine_s,
                score_start=0.0,
            ),
            r.name,
            "tw_sine",
            "q1",
        )
        if r.init == "i0":
            late.append(r)  # a start the spec cannot state: run inline below
        else:
            spec = RunSpec(
                plant="coupled",
                twin=twin,
                controller="pdc-article",
                controller_params=law,
                Ts=Ts,
                duration=ellipse_s,
                score_start=0.0,
            )
            add(spec, r.name, "tw_ell1", "q1")
            add(spec, r.name, "tw_ell12", "q12")
    uniq = [v[0] for v in jobs.values()]
    backend = "processes" if workers > 1 and len(uniq) > 1 else "inline"
    for res in execute(uniq, backend=backend, workers=workers):
        e = (res.metrics or {}).get("joint_rmse_deg", {}) if res.status == "ok" else {}
        for name, run, joint in jobs[res.spec.hash][1]:
            out[name][run] = float(e.get(joint, float("nan")))
    for r in late:
        q1, q12 = _coupled_ellipse(r, Ts=Ts, twin=twin, duration=ellipse_s)
        out[r.name]["tw_ell1"], out[r.name]["tw_ell12"] = q1, q12
    return out


def _coupled_ellipse(
    r: Any, *, Ts: float, twin: dict[str, Any], duration: float = 4 * math.pi
) -> tuple[float, float]:
    """The coupled twin's RMSE (deg) of q1 and q12 over ``duration`` (two laps) under ``r``."""

    spec = RunSpec(
        plant="coupled",
        twin=twin,
        controller="pdc-article",
        controller_params={"reading": r.law().name},
        Ts=Ts,
        duration=duration,
        score_start=0.0,
    )
    loop = assemble(spec)
    if r.init == "i0":
        loop.q0 = np.zeros(2)  # at rest at 0 (the spec has no start state; ClosedLoop has)
    res = drive(spec, loop, time.perf_counter())  # scored with every physics/safety check
    if res.status != "ok":
        return float("nan"), float("nan")
    e = (res.metrics or {}).get("joint_rmse_deg", {})
    return float(e.get("q1", float("nan"))), float(e.get("q12", float("nan")))


# ------------------------------------------------------------------------------ the study
def _family_key(r: Any) -> tuple:
    """A reading without its dead-zone width (the family the width is fitted within)."""
    return (
        r.mount,
        r.gain,
        r.premise,
        r.affine,
        r.drive_kind,
        r.single,
        r.init,
        r.block12,
        r.state,
    )


def _twin_key(r: Any) -> tuple:
    """What the twin runs of a reading depend on (the law, its start, both joints)."""
    return (r.law().name, r.init)


def _step(grid: Sequence[float]) -> float:
    return float(grid[1] - grid[0]) if len(grid) > 1 else 0.0


def _fmt(v: Any, nd: int = 4) -> str:
    return (
        "—"
        if v is None or not isinstance(v, (int, float)) or not math.isfinite(v)
        else f"{v:.{nd}f}"
    )


def rule_stability(name: str) -> dict[str, Any]:
    """Per joint, the rule loops of a reading (:func:`controllers.article_readings.rule_loops`):
    two-joint blocks for q1 and q12, and the single-actuator q1 gains."""
    from controllers.article_readings import rule_loops

    out = {}
    for label, joint, two in (("q1", "q1", True), ("q12", "q12", True), ("q1 single", "q1", False)):
        loops = rule_loops(name, joint, two_joint=two)
        out[label] = {
            "rho": [x["rho"] for x in loops],
            "places": all(x["places"] for x in loops),
            "table": loops[0]["table"],
            "stable": all(x["rho"] < 1.0 for x in loops),
        }
    return out


def _refine_widths(
    rows: list[dict[str, Any]],
    hyp: str,
    Ts: float,
    sine_s: float,
    ellipse_s: float,
    grid: tuple[float, ...],
) -> None:
    """Refine the fitted width of the dead-zone families in ``rows`` by ±half the grid step
    (in place; the grid's best stays when no neighbour is closer)."""
    from controllers.article_readings import DZ_MAX, format_width

    step = (grid[1] - grid[0]) / 2 if len(grid) > 1 else 0.0
    if step <= 0:
        return
    alts, owner = [], []
    for row in rows:
        r = row["reading"]
        if r.drive_kind != "dz":
            continue
        for dw in (-step, step):
            w = r.dz_width + dw
            if 0.0 < w <= DZ_MAX:
                alts.append(replace(r, drive=f"dz{format_width(w)}"))
                owner.append(row)
    if not alts:
        return
    rr = ts_model_runs(alts, Ts, sine_s=sine_s, ellipse_s=ellipse_s)
    for i, (alt, row) in enumerate(zip(alts, owner, strict=True)):
        v = {k: float(rr[k][i]) for k in rr if not (k == "ts_sine6" and alt.single == "t6")}
        t = run_terms(v, hyp, alt)
        d = distance_of(t)
        if d < row["d_ts"] - 1e-12:
            row.update(reading=alt, values=v, terms=t, d_ts=d)


def _controller_can_be(r: Any) -> bool:
    """Whether ``pdc-article`` can be reading ``r``: its run starts on the reference (``ir``);
    an ``i0`` reading is a protocol (the run's start), which :class:`ReadingPDC` refuses."""
    return bool(r.init == "ir")


def _places_printed(r: Any) -> bool:
    """Every rule loop of the reading's gains places its printed poles (σ = +1, printed
    tables only: Eq. 38 places no pole table)."""
    return r.feedback_sign(0) == 1 and r.feedback_sign(1) == 1 and r.single == "t6"


def run_readings(
    out: str | Path | None,
    *,
    Ts: float = C.ARTICLE_TS_ASSUMED_S,
    ts_grid: tuple[float, ...] = TS_GRID,
    twin_top: int = TWIN_TOP,
    bench_duration: float = 100.0,
    preset: str = "article",
    workers: int = 2,
    sine_s: float = 200.0,
    ellipse_s: float = 4 * math.pi,
    dz_grid: tuple[float, ...] = DZ_GRID,
    log: Callable[[str], None] = print,
) -> dict[str, Any]:
    """Run the reading study; with ``out`` write ``readings.{csv,md,json}``,
    ``readings_ts.csv`` and ``readings.png`` there (atomically).

    Parameters
    ----------
    out : path or None
    Ts : float
        The period of the ranking (s; default the assumed 0.02).
    ts_grid : tuple of float
        Periods of the sensitivity (s).
    twin_top : int
        Twin-distinct readings (best of stage 1, per hypothesis) run on the twin (0: none).
    bench_duration : float
        Horizon (s) of the bench-twin sine (half of §4.3's 200 s period, for time: the bench
        twin's error is periodic after the first seconds).
    preset : str
        Twin preset of the twin runs.
    workers : int
        Processes for the bench runs.
    sine_s, ellipse_s : float
        TS-model horizons (s): one sine period and two ellipse laps.
    dz_grid : tuple of float
        Dead-zone widths (counts, each in [0, 10]) the fit tries.

    Returns
    -------
    dict
        ``hyp`` (per hypothesis: ``rows`` ranked, ``best``, ``best_placing``), ``ts``,
        ``shipped_name``, ``wall_s``, ...
    """
    from controllers.article_readings import BEST_READING, parse_reading

    t0 = time.perf_counter()
    grid, readings = _laws(dz_grid)
    res = ts_model_runs(readings, Ts, sine_s=sine_s, ellipse_s=ellipse_s)
    log(
        f"[readings] {len(readings)} laws (with every dead-zone width) on the TS model at "
        f"Ts = {Ts} s [{time.perf_counter() - t0:.1f} s]"
    )
    values = [_ts_values(res, i, r) for i, r in enumerate(readings)]
    result: dict[str, Any] = {
        "Ts": Ts,
        "preset": preset,
        "sine_s": sine_s,
        "ellipse_s": ellipse_s,
        "bench_duration_s": bench_duration,
        "dz_grid": list(grid),
        "shipped_name": BEST_READING,
        "n_laws": len(readings),
        "hyp": {},
    }
    shipped = parse_reading(BEST_READING)
    shipped_values = values[next(i for i, r in enumerate(readings) if r.name == shipped.name)]
    stage1: dict[str, list[dict[str, Any]]] = {}
    pick: dict[tuple, Any] = {}
    for hyp in HYPOTHESES:
        rows = _stage1_rows(readings, values, hyp, Ts, sine_s, ellipse_s, grid)
        _append_shipped(rows, hyp, shipped, shipped_values)
        stage1[hyp] = rows
        for key, rd in _twin_candidates(rows, twin_top, shipped.name).items():
            pick.setdefault(key, rd)
    twin_cache: dict[tuple, dict[str, float]] = {}
    if twin_top > 0 and pick:
        tw = twin_runs(
            list(pick.values()),
            Ts=Ts,
            sine_s=bench_duration,
            preset=preset,
            workers=workers,
            ellipse_s=ellipse_s,
        )
        twin_cache = {_twin_key(parse_reading(n)): v for n, v in tw.items()}
        log(
            f"[readings] {len(tw)} readings on the twin (bench sine, coupled ellipse) "
            f"[{time.perf_counter() - t0:.1f} s]"
        )
    for hyp, rows in stage1.items():
        _add_twin_values(rows, hyp, twin_cache)
        result["hyp"][hyp] = _hypothesis_ranking(rows, hyp, shipped.name)
    _add_headline(result)
    result["ts"] = _ts_sensitivity(result, shipped, ts_grid, sine_s, ellipse_s)
    result["ts_grid"] = list(ts_grid)
    log(f"[readings] Ts sensitivity over {len(ts_grid)} periods [{time.perf_counter() - t0:.1f} s]")
    result["wall_s"] = time.perf_counter() - t0
    if out is not None:
        _write(Path(out), result)
    _log_winners(result, log)
    return result


def _laws(dz_grid: tuple[float, ...]) -> tuple[tuple[float, ...], list[Any]]:
    """The dead-zone widths of the fit (checked) and the laws of the study: every reading with
    error sign +1 at every width, and the shipped reading (its width may be off the grid)."""
    from controllers.article_readings import (
        BEST_READING,
        check_dz_width,
        enumerate_readings,
        parse_reading,
    )

    grid = tuple(check_dz_width(w, "a dead-zone width of the fit") for w in dz_grid)
    readings = [r for r in enumerate_readings(second_pass=True, dz_widths=grid) if r.error == 1]
    if not any(r.name == BEST_READING for r in readings):  # its width is not on this grid
        readings.append(parse_reading(BEST_READING))
    return grid, readings


def _ts_values(res: Mapping[str, Any], i: int, reading: Any) -> dict[str, float]:
    """Law ``i``'s values of the TS-model runs (``res``: :func:`ts_model_runs`; the Eq. 38
    single-gain law has no ``ts_sine6``)."""
    return {
        k: float(res[k][i]) for k in _TS_RUNS if not (k == "ts_sine6" and reading.single == "t6")
    }


def _stage1_rows(
    readings: Sequence[Any],
    values: Sequence[dict[str, float]],
    hyp: str,
    Ts: float,
    sine_s: float,
    ellipse_s: float,
    grid: tuple[float, ...],
) -> list[dict[str, Any]]:
    """Stage 1 under hypothesis ``hyp``: the TS-model terms of every law, the best width of
    each family (the top ones refined), ranked by the TS-model distance."""
    fam: dict[tuple, dict[str, Any]] = {}
    for r, v in zip(readings, values, strict=True):
        terms = run_terms(v, hyp, r)
        d = distance_of(terms)
        k = _family_key(r)
        cur = fam.get(k)
        if cur is None or d < cur["d_ts"] - 1e-12:
            fam[k] = {"reading": r, "values": v, "terms": terms, "d_ts": d}
    rows = sorted(fam.values(), key=lambda x: (x["d_ts"], x["reading"].name))
    _refine_widths(rows[:REFINE_TOP], hyp, Ts, sine_s, ellipse_s, grid)
    rows.sort(key=lambda x: (x["d_ts"], x["reading"].name))
    for row in rows:
        row["name"] = row["reading"].name
        row["fitted"] = row["reading"].drive_kind == "dz"
    return rows


def _append_shipped(
    rows: list[dict[str, Any]], hyp: str, shipped: Any, values: dict[str, float]
) -> None:
    """The shipped reading as it ships (its width not refitted), appended to ``rows`` when the
    fit moved it."""
    if any(x["name"] == shipped.name for x in rows):
        return
    t = run_terms(values, hyp, shipped)
    rows.append(
        {
            "reading": shipped,
            "values": dict(values),
            "terms": t,
            "d_ts": distance_of(t),
            "name": shipped.name,
            "fitted": False,
        }
    )


def _twin_candidates(
    rows: Sequence[dict[str, Any]], twin_top: int, shipped_name: str
) -> dict[tuple, Any]:
    """Stage 2's candidates of one hypothesis, by twin key: the best ``twin_top`` twin-distinct
    laws, and the shipped, the plain, the best whose rules place the printed poles and the best
    a controller can be (init ``ir``)."""
    mine: dict[tuple, Any] = {}
    for row in rows:
        if len(mine) >= twin_top:
            break
        mine.setdefault(_twin_key(row["reading"]), row["reading"])
    extra: list[dict[str, Any] | None] = [
        next((x for x in rows if _places_printed(x["reading"])), None),
    ]
    # the best a controller can be, with every law tied with it on the TS runs (a run whose
    # value lies between two printed numbers of one claim has a constant term): the twin
    # runs break the tie
    ir = [x for x in rows if _controller_can_be(x["reading"])]
    extra += [x for x in ir if x["d_ts"] <= ir[0]["d_ts"] + TIE_TOL][:TIE_MAX] if ir else []
    extra += [next((x for x in rows if x["name"] == n), None) for n in (shipped_name, PLAIN)]
    for xrow in extra:
        if xrow is not None:
            mine.setdefault(_twin_key(xrow["reading"]), xrow["reading"])
    return mine


def _add_twin_values(
    rows: Sequence[dict[str, Any]], hyp: str, twin_cache: Mapping[tuple, dict[str, float]]
) -> None:
    """Each row with its twin runs' values (where stage 2 ran it): the terms and the distance
    over every run (``d_all``, None without twin values), and the claims' values."""
    for row in rows:
        tw_v = twin_cache.get(_twin_key(row["reading"]))
        if tw_v is not None:
            allv = {**row["values"], **tw_v}
            row["values"] = allv
            row["terms"] = run_terms(allv, hyp, row["reading"])
            row["d_all"] = distance_of(row["terms"])
        else:
            row["d_all"] = None
        row["claims"] = claim_values(row["values"], hyp, row["reading"])


def _hypothesis_ranking(
    rows: Sequence[dict[str, Any]], hyp: str, shipped_name: str
) -> dict[str, Any]:
    """One hypothesis's section of the result: its rows ranked (by the distance over every run,
    then the TS-model one), the best, the best placing the printed poles, the best controller,
    their rule loops' stability, the shipped reading and the twin terms' spread."""
    ranked = sorted(
        rows, key=lambda x: (x["d_all"] is None, x["d_all"] or 0.0, x["d_ts"], x["name"])
    )
    for rank, row in enumerate(ranked, start=1):
        row["rank"] = rank
    best = ranked[0]
    placing = next(x for x in ranked if _places_printed(x["reading"]))
    controller = next((x for x in ranked if _controller_can_be(x["reading"])), None)
    with_twin = [x for x in ranked if x["d_all"] is not None]
    spread: dict[str, list[float]] = {}
    for run in ("tw_sine", "tw_ell1", "tw_ell12"):
        tv = [x["terms"][run] for x in with_twin if run in x["terms"]]
        if tv:
            spread[run] = [float(min(tv)), float(max(tv))]
    ship_row = next((x for x in ranked if x["name"] == shipped_name), None)
    return {
        "label": HYPOTHESIS_LABEL[hyp],
        "rows": [_row_json(x) for x in ranked],
        "best": _row_json(best),
        "best_placing": _row_json(placing),
        "best_stability": rule_stability(best["name"]),
        "placing_stability": rule_stability(placing["name"]),
        "best_controller": None if controller is None else _row_json(controller),
        "controller_stability": None if controller is None else rule_stability(controller["name"]),
        "shipped": None if ship_row is None else _row_json(ship_row),
        "twin_term_spread": spread,
    }


def _add_headline(result: dict[str, Any]) -> None:
    """The paper's summary: the shipped reading's rule stability, the first hypothesis's winner
    and the plain reading with their claims as values."""
    from controllers.article_readings import BEST_READING

    result["shipped_stability"] = rule_stability(BEST_READING)
    b = result["hyp"]["ts"]["best"]
    result["best"] = {**b, "values": b["claims"]}
    plain = next(x for x in result["hyp"]["ts"]["rows"] if x["name"] == PLAIN)
    result["former"] = {**plain, "values": plain["claims"]}
    result["closest"] = {}


def _ts_sensitivity(
    result: Mapping[str, Any],
    shipped: Any,
    ts_grid: tuple[float, ...],
    sine_s: float,
    ellipse_s: float,
) -> list[dict[str, Any]]:
    """The Ts sensitivity of the winners: each hypothesis's top :data:`TS_TOP`, the shipped and
    the plain reading, their TS-model distance under every hypothesis at every period."""
    from controllers.article_readings import BEST_READING, parse_reading

    top: dict[str, Any] = {}
    for h in result["hyp"].values():
        for row in h["rows"][:TS_TOP]:
            top.setdefault(row["name"], parse_reading(row["name"]))
    top.setdefault(BEST_READING, shipped)
    top.setdefault(PLAIN, parse_reading(PLAIN))
    sens = []
    names = list(top)
    for T in ts_grid:
        rr = ts_model_runs([top[n] for n in names], T, sine_s=sine_s, ellipse_s=ellipse_s)
        for i, n in enumerate(names):
            v = _ts_values(rr, i, top[n])
            sens.append(
                {
                    "Ts": T,
                    "name": n,
                    **{f"d_{hyp}": distance_of(run_terms(v, hyp, top[n])) for hyp in HYPOTHESES},
                }
            )
    return sens


def _log_winners(result: Mapping[str, Any], log: Callable[[str], None]) -> None:
    """Log each hypothesis's best reading and best placing the printed poles."""
    for hyp, h in result["hyp"].items():
        b = h["best"]
        log(
            f"[readings] {hyp}: best {b['name']} (distance {_fmt(b['d_all'] or b['d_ts'])}); "
            f"rule loops: {_stability_line(h['best_stability'])}"
        )
        p = h["best_placing"]
        log(
            f"[readings] {hyp}: best placing the printed poles {p['name']} (distance "
            f"{_fmt(p['d_all'] or p['d_ts'])})"
        )


def _row_json(row: dict[str, Any]) -> dict[str, Any]:
    return {k: (v.to_dict() if k == "reading" else v) for k, v in row.items()}


CONVENTIONS = [
    "mount_q1",
    "mount_q12",
    "gain_q1",
    "gain_q12",
    "premise",
    "affine",
    "drive",
    "single",
    "init",
    "block12",
    "state",
]


def _conventions(r: dict[str, Any]) -> dict[str, Any]:
    return {
        "mount_q1": r["mount"][0],
        "mount_q12": r["mount"][1],
        "gain_q1": r["gain"][0],
        "gain_q12": r["gain"][1],
        "premise": r["premise"],
        "affine": r["affine"],
        "drive": r["drive"].rstrip("0123456789.") or r["drive"],
        "single": r["single"],
        "init": r["init"],
        "block12": r["block12"],
        "state": r["state"],
    }


def _csv(rows: list[dict[str, Any]], cols: list[str]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)
    for r in rows:
        w.writerow([r.get(c, "") for c in cols])
    return buf.getvalue()


def csv_rows(result: dict[str, Any]) -> tuple[list[dict[str, Any]], list[str]]:
    """One row per family (a reading without its dead-zone width): one column per convention,
    then per hypothesis the fitted width, the name, every run's RMSE, the distances, the rank."""
    runs = list(RUNS)
    cols = [*CONVENTIONS]
    for hyp in HYPOTHESES:
        cols += [
            f"{hyp}_name",
            f"{hyp}_dz_width",
            f"{hyp}_rank",
            f"{hyp}_distance",
            f"{hyp}_distance_ts_runs",
            *[f"{hyp}_{k}" for k in runs],
        ]
    fam: dict[tuple, dict[str, Any]] = {}
    for hyp, h in result["hyp"].items():
        for row in h["rows"]:
            rd = row["reading"]
            conv = _conventions(rd)
            if not row.get("fitted", True) and rd["drive"].startswith("dz"):
                conv["drive"] = rd["drive"]  # the shipped width, not refitted: its own row
            key = tuple(conv[c] for c in CONVENTIONS)
            d = fam.setdefault(key, dict(conv))
            d.update(
                {
                    f"{hyp}_name": row["name"],
                    f"{hyp}_dz_width": rd["dz_width"],
                    f"{hyp}_rank": row["rank"],
                    f"{hyp}_distance": "" if row["d_all"] is None else row["d_all"],
                    f"{hyp}_distance_ts_runs": row["d_ts"],
                    **{f"{hyp}_{k}": row["values"].get(k, "") for k in runs},
                }
            )
    first = next(iter(HYPOTHESES))
    return sorted(fam.values(), key=lambda x: x.get(f"{first}_rank", 0)), cols


def _write(out: Path, result: dict[str, Any]) -> None:
    out.mkdir(parents=True, exist_ok=True)
    rows, cols = csv_rows(result)
    atomic_write_text(out / "readings.csv", _csv(rows, cols))
    ts_cols = ["Ts", "name", *[f"d_{h}" for h in HYPOTHESES]]
    atomic_write_text(out / "readings_ts.csv", _csv(result["ts"], ts_cols))
    atomic_write_text(out / "readings.json", json.dumps(result, indent=1, default=float) + "\n")
    atomic_write_text(out / "readings.md", report_markdown(result))
    plot_distances(result, out / "readings.png")
    plot_ts(result, out / "readings_ts.png")


def _stability_line(st: dict[str, Any]) -> str:
    parts = []
    for label, s in st.items():
        rho = ", ".join(f"{x:.3g}" for x in s["rho"])
        parts.append(
            f"{label} ({s['table']}): ρ = [{rho}] — "
            + ("places the printed poles" if s["places"] else "does NOT place them")
            + ("" if s["stable"] else "; UNSTABLE rule loops")
        )
    return "; ".join(parts)


def markdown(result: dict[str, Any], hyp: str, n: int = 15) -> str:
    """The ranked table of one hypothesis (top ``n``, the plain reading and the shipped one)."""

    h = result["hyp"][hyp]
    claims = [c for c in CLAIMS if c in HYPOTHESES[hyp]]
    head = [
        "rank",
        "reading",
        *[f"{c} ({CLAIMS[c][1][0]}{'…' if len(CLAIMS[c][1]) > 1 else ''})" for c in claims],
        "distance",
        "distance (TS runs)",
    ]
    rows = h["rows"]
    show = rows[:n] + [
        r
        for r in rows[n:]
        if r["name"] in (PLAIN, result["shipped_name"]) or r["name"] == h["best_placing"]["name"]
    ]
    body = [
        [
            r["rank"],
            f"`{r['name']}`",
            *[_fmt(r["claims"].get(c)) for c in claims],
            _fmt(r["d_all"]),
            _fmt(r["d_ts"]),
        ]
        for r in show
    ]
    return markdown_table(head, body)


def _hypothesis_markdown(result: dict[str, Any], hyp: str, h: dict[str, Any]) -> list[str]:
    """One hypothesis's section of :func:`report_markdown`: its winners, terms and table."""
    b, p, c = h["best"], h["best_placing"], h["best_controller"]
    lines = [
        f"## Hypothesis `{hyp}`: {h['label']}",
        "",
        f"**Winner: `{b['name']}`**, distance {_fmt(b['d_all'])} (TS runs only "
        f"{_fmt(b['d_ts'])}). Its rule loops: {_stability_line(h['best_stability'])}.",
        "",
        f"Best reading whose rules place the printed poles: `{p['name']}` (rank {p['rank']}), "
        f"distance {_fmt(p['d_all'])} (TS runs {_fmt(p['d_ts'])}). Its rule loops: "
        f"{_stability_line(h['placing_stability'])}.",
        "",
        "Best reading a controller can be (started on the reference, `ir`; the candidates "
        "for `pdc-article`'s default): "
        + (
            "none among these readings"
            if c is None
            else f"`{c['name']}` (rank {c['rank']}), distance {_fmt(c['d_all'])} (TS runs "
            f"{_fmt(c['d_ts'])}). Its rule loops: {_stability_line(h['controller_stability'])}"
        )
        + ".",
        "",
        "Run terms of the winner: "
        + ", ".join(f"{k} {_fmt(v, 3)}" for k, v in b["terms"].items())
        + ".",
        "",
    ]
    if h["twin_term_spread"]:
        spread = ", ".join(
            f"{k} {lo:.3f}–{hi:.3f}" for k, (lo, hi) in h["twin_term_spread"].items()
        )
        lines += [
            "Spread of each twin run's term over the readings run on the twin "
            "(a term that hardly varies separates no reading; it only shifts the "
            f"distance): {spread}.",
            "",
        ]
    lines += [markdown(result, hyp).rstrip("\n"), ""]
    return lines


def report_markdown(result: dict[str, Any], *, figures: bool = True) -> str:
    """The study as Markdown: claims, runs, both hypotheses' winners and tables, Ts sensitivity."""

    lines = [
        "# Readings of the article's PDC law (second pass)",
        "",
        f"{result['n_laws']} laws ({len(result['hyp']['ts']['rows'])} families, the dead-zone "
        f"width fitted on {result['dz_grid'][0]:g}–{result['dz_grid'][-1]:g} counts in steps of "
        f"{_step(result['dz_grid']):g}, the best {REFINE_TOP} families of each hypothesis "
        f"refined by ±{_step(result['dz_grid']) / 2:g}; `clip` is width 0) on the article's "
        f"TS model at Ts = {result['Ts']} s; the best twin-distinct laws of each hypothesis also "
        f"on the twin (preset `{result['preset']}`: the bench twin on the "
        f"{result['bench_duration_s']:g} s sine, the coupled twin on the ellipse). Each distinct "
        "run counts once: its term is the mean |ln(ours / printed)| over the printed numbers "
        "about it (nearest row of a table column); the distance is the mean of the terms.",
        "",
        markdown_table(
            ["claim", "printed (deg)", *[f"run under `{h}`" for h in HYPOTHESES]],
            [
                [
                    CLAIMS[c][0],
                    " / ".join(map(str, CLAIMS[c][1])),
                    *[HYPOTHESES[h].get(c, "—") for h in HYPOTHESES],
                ]
                for c in CLAIMS
            ],
        ).rstrip("\n"),
        "",
        "Runs: " + "; ".join(f"`{k}` {v[0]}" for k, v in RUNS.items()) + ". Table 7's RMS1_SIMU "
        "(2.78–2.91; the coupled twin with Table 8's q1 poles on q1) is not run: `pdc-article` "
        "has no such gain set.",
        "",
    ]
    for hyp, h in result["hyp"].items():
        lines += _hypothesis_markdown(result, hyp, h)
    lines += [
        f"Shipped default of `pdc-article`: `{result['shipped_name']}`; its rule loops: "
        f"{_stability_line(result['shipped_stability'])}.",
        "",
        "## Sensitivity to Ts (TS-run distance per hypothesis)",
        "",
    ]
    grid = result["ts_grid"]
    names = list(dict.fromkeys(s["name"] for s in result["ts"]))
    d = {(s["name"], s["Ts"]): s for s in result["ts"]}
    body = [
        [f"`{n}`", *[" / ".join(_fmt(d[(n, T)][f"d_{h}"], 3) for h in HYPOTHESES) for T in grid]]
        for n in names
    ]
    lines += [
        markdown_table(["reading (ts / simu)", *[f"{T:g} s" for T in grid]], body).rstrip("\n"),
        "",
    ]
    if figures:
        lines += [
            "![distance per reading](readings.png)",
            "",
            "![Ts sensitivity](readings_ts.png)",
            "",
        ]
    return "\n".join(lines) + "\n"


def plot_distances(result: dict[str, Any], path: Path, n: int = 30) -> None:
    """Distance of the best ``n`` families of each hypothesis (TS runs: bars; with the twin:
    dots), saved atomically."""

    with plot_style():
        fig = new_figure((12, 0.2 * n + 1.8))
        for i, (hyp, h) in enumerate(result["hyp"].items()):
            ax = fig.add_subplot(1, len(result["hyp"]), i + 1)
            rows = sorted(h["rows"], key=lambda r: (r["d_ts"], r["name"]))[:n]
            y = np.arange(len(rows))[::-1]
            colors = ["C1" if r["name"] == result["shipped_name"] else "C0" for r in rows]
            ax.barh(y, [r["d_ts"] for r in rows], color=colors, label="TS-model runs")
            pts = [
                (yy, r["d_all"]) for yy, r in zip(y, rows, strict=True) if r["d_all"] is not None
            ]
            if pts:
                ax.plot(
                    [q[1] for q in pts],
                    [q[0] for q in pts],
                    "ko",
                    ms=3,
                    label="all runs (with the twin)",
                )
            ax.set_yticks(y, [r["name"] for r in rows], fontsize=5)
            ax.set_xlabel("distance, mean |ln(ours / printed)| per run")
            ax.set_title(f"hypothesis {hyp}", fontsize=9)
            ax.legend(fontsize=6, loc="lower right")
        save_figure(fig, path)


def plot_ts(result: dict[str, Any], path: Path) -> None:
    """TS-run distance vs Ts of the sensitivity's readings, one panel per hypothesis, saved
    atomically."""

    names = list(dict.fromkeys(s["name"] for s in result["ts"]))
    with plot_style():
        fig = new_figure((11, 4.5))
        for i, hyp in enumerate(HYPOTHESES):
            ax = fig.add_subplot(1, len(HYPOTHESES), i + 1)
            for n in names:
                pts = [(s["Ts"], s[f"d_{hyp}"]) for s in result["ts"] if s["name"] == n]
                ax.plot(*zip(*pts, strict=True), marker="o", label=n)
            ax.axvline(C.ARTICLE_TS_ASSUMED_S, color="k", lw=0.8, ls="--")
            ax.set_xlabel("Ts (s)")
            ax.set_ylabel(f"TS-run distance, hypothesis {hyp}")
            ax.legend(fontsize=5)
        save_figure(fig, path)
