"""The fair verdict of issue 26 (item 4): every design's GWO runs per seed, each seed held out,
and the selected seed of each design over Monte-Carlo draws of the robustness preset, told / not
told / self-calibrated, with a paired bootstrap interval on the p99 difference to ``pid``.

::

    rehabtwin tune coupled --Ts 0.025 --iterations 14 --agents 10 --seeds 2025 2026 2027 2028 \\
        2029 --designs pdc pdc-rules pid --out reports/fair5            # the runs (no --ship)
    rehabtwin tune verdict --runs reports/fair5 reports/fair_lmi --out reports/verdict \\
        --mc 1000 --mc-calibrated 300 --workers 2

What it reads: the GWO run files ``RUNS/runs/<design>_<seed>.json`` that ``tune coupled`` writes
(one per design and seed, whether or not the run was shipped), never ``controllers/data/``
except to check that a re-run reproduces a shipped one (the determinism check).

What it does, in order (each step's files are written when it ends; a re-run reuses them when
their key matches):

1. **Per seed**: the tuning cost (the GWO objective: worst case over the 11 scenario twins of the
   larger joint RMSE, second lap), the run's wall time, and the held-out worst case, told
   (:data:`experiments.tuning.coupled.HELD_OUT`, the same twins and runs as ``tune validate``,
   here on each seed's own gains).  ``seeds.md`` / ``seeds.json``.
2. **Selection**: per design the seed with the lowest TUNING cost, as a user would select it (the
   held-out twins and the Monte-Carlo draws play no part in it).
3. **Monte-Carlo**: the selected gains of every design on the same draws of
   ``experiments/sweeps/robustness.toml`` (its seed and ranges, the cases ``rehabtwin sweep
   --preset robustness --mc N`` builds), two laps, the worse joint's RMSE over the second lap:
   *told* (the controller's compensations scaled to the draw's true dead zone and Coulomb
   friction), *not told* (to the nominal twin, the preset's default), *self-calibrated* (to the
   start-up calibration's estimate of the draw, :func:`experiments.self_calibration.
   calibrate_twin`).  The calibration depends on the draw only, not on the design: each draw is
   calibrated once (``calibration.json``, keyed by the draw's twin, seed and Ts, the key of
   :func:`experiments.self_calibration.calibrated`) and its estimate told to every design.
   ``mc/<design>_<seed>_<belief>.json``.
4. **Verdict**: p50 / p95 / p99 per design × belief and the paired bootstrap interval of each
   design's p99 minus ``pid``'s (:func:`experiments.verdict.paired_bootstrap`): ``verdict.md``,
   ``verdict.json``.

A draw whose twin refuses to run (MuJoCo warning, non-finite state) scores ``+inf`` and is
counted as failed.  The batched draws are run in chunks; a failing chunk is re-run draw by draw.
"""

from __future__ import annotations

import hashlib
import json
import math
import time
import tomllib
from collections.abc import Callable, Sequence
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from experiments.assemble import assemble
from experiments.cli import DEFAULT_DURATION_S
from experiments.scoring import FAILURES
from experiments.self_calibration import ESTIMATOR_VERSION, calibrate_specs, calibrate_twin
from experiments.spec import RunSpec
from experiments.sweep_def import SweepDefinition
from experiments.tuning.coupled import (
    DESIGNS,
    HELD_OUT,
    SCENARIOS,
    CoupledBudget,
    evaluate_controllers,
    held_out_worst,
    jsonable,
    make_controller,
    second_lap_rmse,
    tuned_data,
    tuning_told,
)
from experiments.tuning.pool import as_finished
from experiments.verdict import percentile_table
from identification.ts_model import TSModel
from twin.errors import ConfigError
from twin.record import atomic_write_text
from twin.references import EllipseReference

__all__ = [
    "BELIEFS",
    "calibration_beliefs",
    "controller_builder",
    "held_out_per_seed",
    "load_runs",
    "mc_rmse",
    "preset_specs",
    "run_verdict",
    "selected_seeds",
    "shipped_check",
    "tuning_belief",
]

#: What a Monte-Carlo controller is told, by the verdict's name for it.
BELIEFS: tuple[str, ...] = ("told", "not told", "self-calibrated")
#: The tuning beliefs a run file may carry (``tune coupled --belief``), by the verdict's words.
TUNED: dict[str, str] = {"truth": "tuned told", "nominal": "tuned not told (to the nominal twin)"}
#: The order designs are reported in (the baseline last but one: the table reads as in the README).
DESIGN_ORDER: tuple[str, ...] = ("pdc", "pdc-rules", "pdc-rules-warm", "pdc-lmi", "pid")
#: The shipped Monte-Carlo definition the draws come from.
PRESET = "robustness"


# ------------------------------------------------------------------------------ GWO run files
def load_runs(folders: Sequence[Path]) -> dict[str, dict[int, dict[str, Any]]]:
    """The GWO runs of ``FOLDER/runs/<design>_<seed>.json`` (``tune coupled``'s run files) of
    every folder: ``{design: {seed: result}}``, each result with its ``key`` (budget, Ts, code)
    and ``file``.  The same design and seed in two folders is refused."""
    out: dict[str, dict[int, dict[str, Any]]] = {}
    for folder in folders:
        files = sorted((Path(folder) / "runs").glob("*.json"))
        if not files:
            raise ConfigError(f"--runs {folder}: no GWO run files in {Path(folder) / 'runs'}")
        for f in files:
            try:
                doc = json.loads(f.read_text(encoding="utf-8"))
                res, key = dict(doc["result"]), dict(doc["key"])
            except (OSError, ValueError, KeyError, TypeError) as exc:
                raise ConfigError(f"{f}: not a tune coupled run file ({exc})") from None
            name, seed = str(res["design"]), int(res["seed"])
            if key.get("belief", "truth") not in TUNED:
                raise ConfigError(
                    f"{f}: tuned told {key['belief']!r}; valid tuning beliefs: {list(TUNED)}"
                )
            if name not in DESIGNS:
                raise ConfigError(f"{f}: unknown design {name!r}; valid: {list(DESIGNS)}")
            if seed in out.get(name, {}):
                raise ConfigError(f"{name} seed {seed} is in two run folders ({f})")
            out.setdefault(name, {})[seed] = res | {"key": key, "file": str(f)}
    return out


def tuning_belief(runs: dict[str, dict[int, dict[str, Any]]]) -> str:
    """What every run was told while tuned (``tune coupled --belief``: ``truth``, each scenario
    twin's, or ``nominal``, the nominal twin's); runs tuned under different beliefs in one
    verdict are refused (each is compared with the ``pid`` tuned as it was)."""
    seen = sorted(
        {str(r["key"].get("belief", "truth")) for per in runs.values() for r in per.values()}
    )
    if len(seen) != 1:
        where = {
            b: sorted(
                f"{n} {s}"
                for n, per in runs.items()
                for s, r in per.items()
                if r["key"].get("belief", "truth") == b
            )
            for b in seen
        }
        raise ConfigError(
            f"the runs were tuned under different beliefs {where}: run one verdict per tuning "
            "belief (--runs folders of one tune coupled --belief)"
        )
    return seen[0]


def _budget(runs: dict[str, dict[int, dict[str, Any]]]) -> tuple[int, int, str, float]:
    """The one budget (iterations, agents, leaders, Ts, tuning scenario set) of every run;
    another one is refused.  Returns ``(iterations, agents, leaders, Ts)``."""
    seen = {
        (
            int(r["key"]["iterations"]),
            int(r["key"]["agents"]),
            str(r["key"]["leaders"]),
            float(r["key"]["Ts"]),
            str(r["key"].get("scenarios", "default")),
        )
        for per in runs.values()
        for r in per.values()
    }
    if len(seen) != 1:
        raise ConfigError(
            "the runs have different budgets (iterations, agents, leaders, Ts, scenario set): "
            f"{seen}"
        )
    it, ag, lead, Ts, _ = next(iter(seen))
    return it, ag, lead, Ts


def selected_seeds(runs: dict[str, dict[int, dict[str, Any]]]) -> dict[str, int]:
    """Per design the seed with the lowest tuning cost (ties: the lower seed)."""
    return {d: min(per, key=lambda s: (float(per[s]["cost"]), s)) for d, per in runs.items()}


def _flat(v: Any) -> list[Any]:
    if isinstance(v, dict):
        return [x for k in sorted(v) for x in [k, *_flat(v[k])]]
    if isinstance(v, list | tuple):
        return [x for e in v for x in _flat(e)]
    return [v]


def shipped_check(runs: dict[str, dict[int, dict[str, Any]]]) -> list[dict[str, Any]]:
    """The determinism check: every run whose design and seed the shipped file
    (``controllers/data/<design's file>``) records, its tuning cost against the recorded one, and
    for the shipped seed the parameters the run would ship against the shipped ones (largest
    absolute difference over every number; 0 = bit-identical)."""
    it, ag, lead, Ts = _budget(runs)
    budget = CoupledBudget(iterations=it, agents=ag, leaders=lead)
    out: list[dict[str, Any]] = []
    if tuning_belief(runs) != "truth":  # the shipped gains are tuned told: nothing to reproduce
        return out
    for name, per in runs.items():
        f = resources.files("controllers").joinpath("data", DESIGNS[name].file)
        if not f.is_file():
            continue
        shipped = json.loads(f.read_text(encoding="utf-8"))
        for rec in shipped.get("runs", []):
            s = int(rec["seed"])
            if s not in per:
                continue
            row: dict[str, Any] = {
                "design": name,
                "seed": s,
                "shipped_cost": float(rec["cost_deg"]),
                "rerun_cost": float(per[s]["cost"]),
            }
            if s == int(shipped["seed"]):
                mine = tuned_data(DESIGNS[name], per[s], Ts=Ts, budget=budget, command="")
                a, b = _flat(mine["params"]), _flat(shipped["params"])
                if len(a) != len(b) or any(
                    isinstance(x, str) and x != y for x, y in zip(a, b, strict=False)
                ):
                    row["params_max_abs_diff"] = math.inf
                else:
                    row["params_max_abs_diff"] = max(
                        (
                            abs(float(x) - float(y))
                            for x, y in zip(a, b, strict=True)
                            if not isinstance(x, str)
                        ),
                        default=0.0,
                    )
            out.append(row)
    return out


def held_out_per_seed(
    runs: dict[str, dict[int, dict[str, Any]]], *, Ts: float
) -> dict[str, dict[int, dict[str, Any]]]:
    """Each run's own gains on the nominal and the held-out twins (``tune validate``'s twins and
    runs), told as they were tuned (:func:`tuning_belief`: each twin's truth, or the nominal
    twin): ``{design: {seed: {"validation": {twin: {q1, q12}}, "worst_deg", "worst_twin",
    "cpu_s"}}}``."""
    belief = tuning_told(tuning_belief(runs))
    model = TSModel.article()
    ref = EllipseReference()
    twins = {"nominal (1.5 kg)": SCENARIOS["nominal (1.5 kg)"]} | {
        f"held-out: {k}": v for k, v in HELD_OUT.items()
    }
    out: dict[str, dict[int, dict[str, Any]]] = {}
    for name, per in runs.items():
        d = DESIGNS[name]
        for seed, res in sorted(per.items()):
            x = np.asarray(res["x"], dtype=float)

            def factory(cfg: Any, d: Any = d, x: Any = x) -> Any:
                return make_controller(
                    d.kind, x, Ts=Ts, reference=ref, model=model, ff_state=d.ff_state, twins=cfg
                )

            c0 = time.process_time()
            v = evaluate_controllers({name: factory}, twins, Ts, belief=belief)[name]
            worst, where = held_out_worst(v)
            out.setdefault(name, {})[seed] = {
                "validation": v,
                "worst_deg": worst,
                "worst_twin": where.removeprefix("held-out: "),
                "cpu_s": time.process_time() - c0,
            }
    return out


# ------------------------------------------------------------------------------ Monte-Carlo
def _preset() -> tuple[dict[str, Any], str]:
    path = Path(__file__).parent / "sweeps" / f"{PRESET}.toml"
    text = path.read_text(encoding="utf-8")
    return tomllib.loads(text), hashlib.sha256(text.encode()).hexdigest()[:16]


def preset_seed() -> int:
    """The robustness preset's own Monte-Carlo seed (its draws are the verdict's)."""
    return int(_preset()[0]["mc"]["seed"])


def preset_specs(n: int, seed: int | None = None) -> list[RunSpec]:
    """The ``n`` draws of the robustness preset, NOT told (the sweep's cases of
    ``rehabtwin sweep --preset robustness --mc n``: its seed, draws, Ts, two laps), one spec per
    draw.  The draws depend on ``n`` (each parameter's column is drawn ``n`` long): a subset of
    them is ``preset_specs(n)[:m]``, not ``preset_specs(m)``.  ``seed``: another draw of the same
    distribution (default the preset's own seed, the verdict's draws)."""
    data, _ = _preset()
    mc = data["mc"]
    if n < 1:
        raise ConfigError(f"--mc must be >= 1 draws, got {n}")
    definition = SweepDefinition(
        controllers=["pid"],
        plants=list(data.get("plants", ["coupled"])),
        mc=int(n),
        seed=int(mc["seed"]) if seed is None else int(seed),
        draws=dict(mc["draw"]),
        Ts=float(data["Ts"]),
        duration=float(data.get("duration", DEFAULT_DURATION_S)),
    )
    return [spec for _, spec in definition.iter_cases()]


def _calibration_key(spec: RunSpec) -> str:
    """The key of :func:`experiments.self_calibration.calibrated` (twin, seed, Ts) and the
    estimator's version (:data:`experiments.self_calibration.ESTIMATOR_VERSION`: a cache of
    another estimator is not read), hashed."""
    key = json.dumps(
        [spec.twin_config().to_dict(), int(spec.seed), float(spec.Ts), ESTIMATOR_VERSION],
        sort_keys=True,
        default=str,
    )
    return hashlib.sha256(key.encode()).hexdigest()


def _calibrate_chunk(specs: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Calibrate each spec's twin (a process-pool task): ``[{"key", "belief", "estimate",
    "fallback", "cpu_s"}]``."""
    out = []
    for d in specs:
        spec = RunSpec.from_dict(d)
        c0 = time.process_time()
        cal = calibrate_twin(spec.twin_config(), Ts=spec.Ts, seed=int(spec.seed))
        out.append(
            {
                "key": _calibration_key(spec),
                "belief": cal.belief.to_dict(),
                "estimate": dict(cal.estimate),
                "fallback": dict(cal.fallback),
                "cpu_s": time.process_time() - c0,
            }
        )
    return out


def calibration_beliefs(
    specs: Sequence[RunSpec],
    cache: Path | None,
    *,
    workers: int = 1,
    chunk: int = 25,
    also: Sequence[Path] = (),
) -> tuple[list[dict[str, Any]], float]:
    """Each draw's start-up calibration belief (a twin config dict), computed once per draw and
    kept in ``cache`` (JSON keyed by :func:`_calibration_key`; ``also``: other such caches, read
    only), with the CPU seconds this call spent calibrating (0 when every draw was cached)."""
    store: dict[str, dict[str, Any]] = {}
    for f in (*also, *(() if cache is None else (cache,))):
        if f.exists():
            store |= json.loads(f.read_text(encoding="utf-8"))
    keys = [_calibration_key(s) for s in specs]
    todo = [s.to_dict() for s, k in zip(specs, keys, strict=True) if k not in store]
    cpu = 0.0
    parts = [todo[i : i + chunk] for i in range(0, len(todo), chunk)]

    def keep(rows: list[dict[str, Any]]) -> None:
        nonlocal cpu
        for r in rows:
            store[r.pop("key")] = r
            cpu += float(r["cpu_s"])
        if cache is not None:
            atomic_write_text(cache, json.dumps(store, default=jsonable) + "\n")

    for rows in as_finished(_calibrate_chunk, parts, workers):
        keep(rows)
    return [store[k] for k in keys], cpu


def believing(specs: Sequence[RunSpec], belief: str, calibrated: Sequence[dict] | None = None):
    """The specs told ``belief`` (:data:`BELIEFS`): the truth, the nominal twin (as drawn), or
    each draw's calibration estimate (``calibrated``, one per spec)."""
    if belief == "not told":
        return list(specs)
    if belief == "told":
        return [s.replace(controller_twin=None) for s in specs]
    if belief == "self-calibrated":
        if calibrated is None or len(calibrated) < len(specs):
            raise ValueError("self-calibrated needs one calibration belief per draw")
        return [
            s.replace(controller_twin=c["belief"]) for s, c in zip(specs, calibrated, strict=False)
        ]
    raise ValueError(f"unknown belief {belief!r}; valid: {list(BELIEFS)}")


def controller_builder(
    design: str, x: NDArray[np.float64], n: int, Ts: float
) -> Callable[..., Any]:
    """The controller factory of :func:`experiments.assemble.assemble` for ``n`` twins driven by
    the design's gains ``x`` at the period ``Ts`` (s), told what each spec tells them."""
    d = DESIGNS[design]
    X = np.repeat(np.asarray(x, dtype=float)[None, :], n, axis=0)
    model = TSModel.article()

    def build(*, plant: Any, reference: Any, told: Any) -> Any:
        return make_controller(
            d.kind, X, Ts=Ts, reference=reference, model=model, ff_state=d.ff_state, twins=told
        )

    return build


def mc_rmse(
    design: str, x: Sequence[float], specs: Sequence[RunSpec], *, chunk: int = 125, nthread: int = 1
) -> tuple[NDArray[np.float64], list[str]]:
    """Second-lap RMSE (deg) per draw and joint, ``(n, 2)``, of the design's gains ``x`` on the
    specs (batched ``chunk`` draws at a time; a failing chunk is re-run draw by draw, a failing
    draw scores ``+inf``), and the failures' messages."""
    specs = [s.replace(controller=DESIGNS[design].controller) for s in specs]
    out = np.empty((len(specs), 2))
    failed: list[str] = []
    xa = np.asarray(x, dtype=float)
    for start in range(0, len(specs), chunk):
        part = specs[start : start + chunk]
        try:
            out[start : start + len(part)] = _rmse(design, xa, part, nthread)
        except FAILURES:
            for i, s in enumerate(part):
                try:
                    out[start + i] = _rmse(design, xa, [s], nthread)[0]
                except FAILURES as exc:
                    out[start + i] = math.inf
                    failed.append(f"draw {start + i}: {exc}")
    return out, failed


def _rmse(design: str, x: NDArray[np.float64], specs: list[RunSpec], nthread: int) -> NDArray:
    s0 = specs[0]
    period = s0.duration / 2.0
    calibrate_specs(specs)  # calibrate specs: their start-up calibrations, told to them
    loop = assemble(
        specs, nthread=nthread, controller=controller_builder(design, x, len(specs), s0.Ts)
    )
    rec = loop.run()
    q = np.asarray(rec["q_meas"])
    if q.ndim == 2:  # one twin
        q = q[:, None, :]
    r = second_lap_rmse(np.asarray(rec["q_ref"]), q, np.asarray(rec.t), period)
    return np.where(np.isfinite(r), r, np.inf)


def _mc_task(task: dict[str, Any]) -> dict[str, Any]:
    """One design × belief over the draws (a process-pool task)."""
    c0, t0 = time.process_time(), time.perf_counter()
    specs = preset_specs(int(task["of"]))[: int(task["n"])]  # the first n of the same draws
    cal = task.get("calibrated")
    specs = believing(specs, task["belief"], cal)
    r, failed = mc_rmse(task["design"], task["x"], specs)
    return task | {
        "calibrated": None,
        "rmse": r.tolist(),
        "failed": failed,
        "cpu_s": time.process_time() - c0,
        "wall_s": time.perf_counter() - t0,
    }


# ------------------------------------------------------------------------------ the verdict
def _stored(f: Path, key: dict[str, Any], reuse: Sequence[Path]) -> dict[str, Any] | None:
    """The Monte-Carlo result of ``key`` in ``f`` or in the same name under ``DIR/mc`` of a
    ``reuse`` folder (read only), else None."""
    for g in (f, *(Path(d) / "mc" / f.name for d in reuse)):
        if g.exists():
            old = json.loads(g.read_text(encoding="utf-8"))
            if old.get("key") == key:
                return dict(old)
    return None


def _seed_table(
    runs: dict[str, dict[int, dict[str, Any]]],
    held: dict[str, dict[int, dict[str, Any]]],
    chosen: dict[str, int],
) -> str:
    told = "told" if tuning_belief(runs) == "truth" else "not told"
    rows = [
        "| design | seed | tuning cost (deg) | GWO wall (s) | GWO CPU (s) | held-out worst, "
        f"{told} (deg) | on | selected |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name in _order(runs):
        for seed, r in sorted(runs[name].items()):
            h = held[name][seed]
            mark = "**selected**" if chosen[name] == seed else ""
            cpu = f"{float(r['cpu_s']):.0f}" if "cpu_s" in r else "—"  # older run files: none
            rows.append(
                f"| `{name}` | {seed} | {float(r['cost']):.4f} | {float(r['wall_s']):.0f} | "
                f"{cpu} | {h['worst_deg']:.4f} | {h['worst_twin']} | {mark} |"
            )
    return "\n".join(rows) + "\n"


def _order(names: Any) -> list[str]:
    return [d for d in DESIGN_ORDER if d in names] + sorted(set(names) - set(DESIGN_ORDER))


def _mc_key(
    design: str,
    seed: int,
    x: Any,
    belief: str,
    n: int,
    of: int,
    calibrated: Sequence[dict[str, Any]] | None = None,
    tuned: str = "truth",
) -> dict[str, Any]:
    """What a Monte-Carlo file holds: the design's gains, the belief, the first ``n`` of ``of``
    draws (the preset draws its columns for ``of`` draws at once: another ``of``, other draws),
    the tuning belief when not ``truth`` (:data:`TUNED`) and, self-calibrated, the hash of the
    beliefs the calibrations told (another estimator's result is not reused)."""
    _, preset_hash = _preset()
    key: dict[str, Any] = {
        "design": design,
        "seed": int(seed),
        "x": [float(v) for v in x],
        "belief": belief,
        "n": int(n),
        "of": int(of),
        "preset": preset_hash,
    }
    if tuned != "truth":
        key["tuned"] = tuned
    if belief == "self-calibrated":
        told = json.dumps([c["belief"] for c in calibrated or ()], sort_keys=True, default=str)
        key["calibration"] = hashlib.sha256(told.encode()).hexdigest()
    return key


def run_verdict(
    out: Path,
    *,
    folders: Sequence[Path],
    n_mc: int = 1000,
    n_calibrated: int | None = None,
    workers: int = 1,
    resamples: int = 2000,
    boot_seed: int = 2026,
    baseline: str = "pid",
    progress: Callable[[str], None] = print,
    reuse: Sequence[Path] = (),
    beliefs: Sequence[str] = BELIEFS,
) -> dict[str, Any]:
    """The verdict (module docstring) into ``out``; returns its JSON document.

    Parameters
    ----------
    out : Path
        Output folder (``seeds.*``, ``calibration.json``, ``mc/``, ``verdict.*``).
    folders : sequence of Path
        ``tune coupled`` output folders whose ``runs/`` hold the GWO runs (same budget).
    n_mc : int
        Draws of the robustness preset, told and not told.
    n_calibrated : int, optional
        Draws self-calibrated (the first ones of the same draws; default ``n_mc``, 0: none).
    workers : int
        Processes for the calibrations and the Monte-Carlo tasks (the numbers do not depend on
        it).
    resamples, boot_seed : int
        Paired bootstrap resamples and seed.
    baseline : str
        The design the p99 differences are to.
    reuse : sequence of Path
        Other verdict folders whose Monte-Carlo results (``mc/``, same key: same gains, belief
        and draws) are taken instead of running them again (e.g. designs run in parallel).
    beliefs : sequence of str
        The beliefs run (:data:`BELIEFS`, default all; e.g. only ``self-calibrated`` after a
        change of the calibration: the others do not read it).
    progress : callable
        Called with a line of progress text.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    bad = [b for b in beliefs if b not in BELIEFS]
    if bad or not beliefs:
        raise ConfigError(f"unknown belief(s) {bad}; valid: {list(BELIEFS)}")
    n_cal = n_mc if n_calibrated is None else int(n_calibrated)
    if "self-calibrated" not in beliefs:
        n_cal = 0
    if not 0 <= n_cal <= n_mc:
        raise ConfigError(f"--mc-calibrated must be in [0, --mc = {n_mc}], got {n_cal}")
    runs = load_runs(folders)
    tuned = tuning_belief(runs)
    if baseline not in runs:  # the percentiles still mean something; the differences wait
        progress(f"the baseline {baseline!r} has no runs yet: no differences to it")
    chosen = selected_seeds(runs)
    seeds_doc, seed_md = _seed_step(out, runs, chosen, progress)
    specs = preset_specs(n_mc)
    others = [Path(d) / "calibration.json" for d in reuse]
    cal, cal_cpu = calibration_beliefs(
        specs[:n_cal], out / "calibration.json", workers=workers, also=others
    )
    progress(f"calibrations: {n_cal} draws ({cal_cpu:.0f} CPU-s this call)")
    results = _mc_step(out, runs, chosen, n_mc, cal, workers, progress, reuse, beliefs, tuned)
    values = {
        name: {
            b: np.max(np.asarray(results[(name, b)]["rmse"], dtype=float), axis=1)
            for b in BELIEFS
            if (name, b) in results
        }
        for name in _order(runs)
    }
    table, numbers = percentile_table(
        values, baseline=baseline, resamples=resamples, seed=boot_seed
    )
    cpu = {f"{n} {b}": float(r["cpu_s"]) for (n, b), r in sorted(results.items())}
    cpu |= {
        "calibrations": float(sum(c["cpu_s"] for c in cal)),
        "held_out": float(seeds_doc["held_out_cpu_s"]),
    }
    md = (
        f"Every design {TUNED[tuned]}.\n\n## Per seed\n\n"
        + seed_md
        + "\n## Monte-Carlo, selected seeds (by tuning cost)\n\n"
        + table
        + f"\nWorse joint RMSE of the second lap (deg) over the draws of the {PRESET} preset; "
        f"the p99 difference to `{baseline}` is paired by draw, {resamples} bootstrap "
        f"resamples (seed {boot_seed}), percentile 95 % interval; a failed draw is +inf.\n"
    )
    doc = {
        "Ts": _budget(runs)[3],
        "tuned": tuned,
        "selected": chosen,
        "n_mc": n_mc,
        "n_calibrated": n_cal,
        "beliefs": list(beliefs),
        "percentiles": numbers,
        "cpu_s": cpu,
        "determinism": seeds_doc["determinism"],
        "markdown": md,
    }
    atomic_write_text(out / "verdict.md", md)
    atomic_write_text(out / "verdict.json", json.dumps(doc, indent=2, default=jsonable) + "\n")
    return doc


def _seed_step(
    out: Path,
    runs: dict[str, dict[int, dict[str, Any]]],
    chosen: dict[str, int],
    progress: Callable[[str], None],
) -> tuple[dict[str, Any], str]:
    """Step 1: every run's held-out worst case (reused from ``seeds.json`` for unchanged gains),
    the determinism check; writes ``seeds.{md,json}``."""
    seeds_json = out / "seeds.json"
    c0 = time.process_time()
    held: dict[str, dict[int, dict[str, Any]]] = {}
    old_cpu = 0.0
    if seeds_json.exists():
        old = json.loads(seeds_json.read_text(encoding="utf-8"))
        old_cpu = float(old.get("held_out_cpu_s", 0.0))
        for name, per in old.get("held_out", {}).items():
            for s, v in per.items():
                if name in runs and int(s) in runs[name] and v.get("x") == runs[name][int(s)]["x"]:
                    held.setdefault(name, {})[int(s)] = v
    todo = {
        n: {s: r for s, r in per.items() if s not in held.get(n, {})} for n, per in runs.items()
    }
    todo = {n: per for n, per in todo.items() if per}
    if todo:
        progress(f"held-out twins: {sum(map(len, todo.values()))} runs' gains")
        for name, per in held_out_per_seed(todo, Ts=_budget(runs)[3]).items():
            for s, v in per.items():
                held.setdefault(name, {})[s] = v | {"x": runs[name][s]["x"]}
    seed_md = _seed_table(runs, held, chosen)
    doc = {
        "runs": {n: {s: _run_summary(r) for s, r in per.items()} for n, per in runs.items()},
        "held_out": held,
        "selected": chosen,
        "selected_by": "lowest tuning cost (the held-out twins and the draws play no part)",
        "determinism": shipped_check(runs),
        "held_out_cpu_s": old_cpu + time.process_time() - c0,
    }
    atomic_write_text(seeds_json, json.dumps(doc, indent=2, default=jsonable) + "\n")
    atomic_write_text(out / "seeds.md", seed_md)
    progress(seed_md)
    return doc, seed_md


def _mc_step(
    out: Path,
    runs: dict[str, dict[int, dict[str, Any]]],
    chosen: dict[str, int],
    n_mc: int,
    cal: list[dict[str, Any]],
    workers: int,
    progress: Callable[[str], None],
    reuse: Sequence[Path] = (),
    beliefs: Sequence[str] = BELIEFS,
    tuned: str = "truth",
) -> dict[tuple[str, str], dict[str, Any]]:
    """Step 3: every design's selected gains × belief over the draws (files of ``out/mc`` or of
    another verdict folder's ``mc/`` of ``reuse`` reused when their key matches):
    ``{(design, belief): {"rmse", "failed", "cpu_s", "wall_s", "key"}}``."""
    mc_dir = out / "mc"
    mc_dir.mkdir(exist_ok=True)
    results: dict[tuple[str, str], dict[str, Any]] = {}
    tasks = []
    for belief in beliefs:
        n = len(cal) if belief == "self-calibrated" else n_mc
        for name in _order(runs) if n else ():
            seed = chosen[name]
            key = _mc_key(name, seed, runs[name][seed]["x"], belief, n, n_mc, cal[:n], tuned)
            tag = "" if tuned == "truth" else f"tuned-{tuned}_"
            f = mc_dir / f"{name}_{seed}_{tag}{belief.replace(' ', '-')}.json"
            old = _stored(f, key, reuse)
            if old is not None:
                results[(name, belief)] = old
                if not f.exists():  # a result of another verdict folder: kept here too
                    atomic_write_text(f, json.dumps(old, default=jsonable) + "\n")
                continue
            calibrated = cal[:n] if belief == "self-calibrated" else None
            tasks.append(key | {"file": str(f), "calibrated": calibrated})

    def keep(res: dict[str, Any]) -> None:
        key = {
            k: res[k]
            for k in ("design", "seed", "x", "belief", "n", "of", "preset", "tuned", "calibration")
            if k in res
        }
        doc = {"key": key} | {k: res[k] for k in ("rmse", "failed", "cpu_s", "wall_s")}
        atomic_write_text(Path(res["file"]), json.dumps(doc, default=jsonable) + "\n")
        results[(res["design"], res["belief"])] = doc
        progress(
            f"MC {res['design']} {res['belief']}: {res['n']} draws, "
            f"{res['cpu_s']:.0f} CPU-s, {len(res['failed'])} failed"
        )

    for res in as_finished(_mc_task, tasks, workers):
        keep(res)
    return results


def _run_summary(r: dict[str, Any]) -> dict[str, Any]:
    return {
        "cost_deg": float(r["cost"]),
        "wall_s": float(r["wall_s"]),
        "cpu_s": float(r["cpu_s"]) if "cpu_s" in r else None,
        "n_evals": int(r["n_evals"]),
        "file": r["file"],
        "code": r["key"].get("produced_by", {}),
    }
