"""Can any gain set of a design bring its tail draws within a target? Each tail draw tuned alone.

::

    python -m experiments.verdict_oracle --verdict reports/verdict_nt5 --design pdc-rules \\
        --belief "not told" --top 12 --target 0.10 --out reports/oracle_pdc_rules.json

Reads one Monte-Carlo file of a ``rehabtwin tune verdict`` folder (``mc/<design>_<seed>_<belief>
.json``: the selected gains and the per-draw second-lap RMSE), takes its ``--top`` worst draws and
runs, on each of them alone, a Grey Wolf search of the design's whole box (:data:`experiments.
tuning.coupled.DESIGNS`), warm-started from the selected gains (:func:`experiments.tuning.
coupled.warm_pack`: the selected gains are the first wolf, so a search never ends above them),
under the same belief as the file (the same spec, told the same twin; the controller's
compensation knobs are in the box, so a search may also learn the draw's dead zone and
friction).  The first wolf's RMSE is checked equal to the file's (the same run).

What it tells: a gain set tuned for one draw alone is the best that draw can get from the design
(to the search's reach: a heuristic with ``agents × (iterations + 1)`` evaluations, not a proof),
so a single gain set for all draws does no better on it.  The p99 of ``n`` draws
(:func:`numpy.percentile`, linear) is at least the ``m``-th largest value with
``m = n − floor(0.99 (n − 1))`` (11 of 1 000): when ``m`` of the tail draws stay above the target
tuned alone, no gain set of the box the search found brings the p99 to the target (fewer than
``m`` above it does not make it reachable: each draw was tuned alone).

Prints a Markdown table (per draw: its drawn payload, Coulomb friction and dead zone, the RMSE of
the selected gains, the RMSE tuned alone and the joint that decides it) and the count above the
target; ``--out`` writes the same as JSON (atomically; an existing file is refused unless it is
one this module wrote).  Exit 0, or 2 on bad input.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from controllers.gwo import grey_wolf
from experiments.assemble import assemble, build_plant
from experiments.scoring import FAILURES
from experiments.self_calibration import calibrate_specs
from experiments.spec import RunSpec
from experiments.tuning.coupled import DESIGNS, make_controller, second_lap_rmse, warm_pack
from experiments.verdict_runs import believing, calibration_beliefs, preset_specs
from experiments.verdict_tail import mc_file
from identification.ts_model import TSModel
from twin.record import atomic_write_text

__all__ = [
    "DrawScorer",
    "check_record_out",
    "oracle_report",
    "p99_rank",
    "tune_draw",
    "write_record",
]

#: The ``kind`` of the JSON this module writes (an ``--out`` file of another kind is refused).
KIND = "verdict-oracle"


def p99_rank(n: int) -> int:
    """How many of ``n`` values are at or above the p99 of :func:`numpy.percentile` (linear
    interpolation): ``n − floor(0.99 (n − 1))``; the p99 is at least the ``m``-th largest."""
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    return n - math.floor(0.99 * (n - 1))


class DrawScorer:
    """GWO cost of a pack of the design's candidates on one or more draws: the worst over draws
    and joints of the second-lap RMSE (deg), +inf for a run that fails.

    Parameters
    ----------
    design : str
        A name of :data:`experiments.tuning.coupled.DESIGNS`.
    specs : RunSpec or sequence of RunSpec
        The draws' specs, told what the Monte-Carlo file told them (one batch structure).
    """

    def __init__(self, design: str, specs: RunSpec | Sequence[RunSpec]) -> None:
        self.design = DESIGNS[design]
        given = [specs] if isinstance(specs, RunSpec) else list(specs)
        if not given:
            raise ValueError("no draw to score on")
        self.specs = [s.replace(controller=self.design.controller) for s in given]
        calibrate_specs(self.specs)  # a self-calibrated spec: its start-up estimate
        self.Ts = self.specs[0].Ts
        self.period = self.specs[0].duration / 2.0
        self.model = TSModel.article()
        self._plants: dict[int, Any] = {}

    def rmse(self, X: NDArray[np.float64]) -> NDArray[np.float64]:
        """Per candidate, draw and joint, ``(S, n_draws, n_joints)`` (deg); a failed pack is
        scored row by row, a failing row +inf."""
        X = np.atleast_2d(np.asarray(X, dtype=float))
        try:
            return self._run(X)
        except FAILURES:  # a twin's failure, an LMI design no gain meets (LMIInfeasible)
            if len(X) == 1:
                return np.full((1, len(self.specs), 2), np.inf)
            return np.concatenate([self.rmse(X[i : i + 1]) for i in range(len(X))])

    def _run(self, X: NDArray[np.float64]) -> NDArray[np.float64]:
        S, T = len(X), len(self.specs)
        specs = self.specs * S  # twin index = candidate * T + draw
        if S not in self._plants:
            self._plants[S] = build_plant(specs, nthread=1)
        d, model, Xt = self.design, self.model, np.repeat(X, T, axis=0)

        def build(*, plant: Any, reference: Any, told: Any) -> Any:
            return make_controller(
                d.kind,
                Xt,
                Ts=self.Ts,
                reference=reference,
                model=model,
                ff_state=d.ff_state,
                twins=told,
            )

        rec = assemble(specs, plant=self._plants[S], nthread=1, controller=build).run()
        q = np.asarray(rec["q_meas"])
        if q.ndim == 2:  # one twin
            q = q[:, None, :]
        r = second_lap_rmse(np.asarray(rec["q_ref"]), q, np.asarray(rec.t), self.period)
        return np.where(np.isfinite(r), r, np.inf).reshape(S, T, -1)

    def __call__(self, X: NDArray[np.float64]) -> NDArray[np.float64]:
        """The worst RMSE over draws and joints per candidate (deg)."""
        return self.rmse(X).max(axis=(1, 2))


def tune_draw(task: dict[str, Any]) -> dict[str, Any]:
    """One draw tuned alone (a process-pool task): ``task`` holds the design, the selected
    gains ``x``, the draw's spec (as a dict), its index, the file's RMSE and the budget."""
    c0 = time.process_time()
    design = DESIGNS[task["design"]]
    scorer = DrawScorer(task["design"], RunSpec.from_dict(task["spec"]))
    x0 = np.asarray(task["x"], dtype=float)
    first = scorer.rmse(x0[None, :])[0, 0]
    if not np.isclose(first.max(), task["file_rmse"], rtol=1e-9, atol=1e-12):
        raise RuntimeError(
            f"draw {task['draw']}: the selected gains re-run at {first.max()} deg, not the "
            f"Monte-Carlo file's {task['file_rmse']} deg"
        )
    space = design.space
    res = grey_wolf(
        scorer,
        dim=space.dim,
        lower=space.lower,
        upper=space.upper,
        n_agents=int(task["agents"]),
        n_iter=int(task["iterations"]),
        seed=int(task["seed"]),
        init=warm_pack(x0, space, int(task["agents"]), int(task["seed"])),
    )
    best = scorer.rmse(np.asarray(res.x)[None, :])[0, 0]
    return {
        "draw": int(task["draw"]),
        "selected_rmse": first.tolist(),
        "tuned_rmse": best.tolist(),
        "tuned_cost": float(res.cost),
        "x": [float(v) for v in res.x],
        "n_evals": int(res.n_evals),
        "cpu_s": time.process_time() - c0,
    }


def _tasks(folder: Path, design: str, belief: str, top: int, budget: dict[str, int]) -> Any:
    """The Monte-Carlo file's key, per-draw worse-joint RMSE, the tail draws' specs and tasks."""
    doc = json.loads(mc_file(folder, design, belief).read_text(encoding="utf-8"))
    key = doc["key"]
    r = np.max(np.asarray(doc["rmse"], dtype=float), axis=1)
    if not 1 <= top <= len(r):
        raise ValueError(f"--top must be 1..{len(r)} (the file's draws), got {top}")
    specs = preset_specs(int(key["of"]))[: int(key["n"])]
    tail = [int(i) for i in np.argsort(-r, kind="stable")[:top]]
    picked = [specs[i] for i in tail]
    cal = None
    if belief == "self-calibrated":  # the folder's calibrations read, never written
        cal, _ = calibration_beliefs(picked, None, also=[folder / "calibration.json"])
    told = believing(picked, belief, cal)
    tasks = [
        {"design": design, "x": key["x"], "spec": s.to_dict(), "draw": i, "file_rmse": r[i]}
        | budget
        for i, s in zip(tail, told, strict=True)
    ]
    return key, r, told, tasks


def oracle_report(
    folder: Path,
    design: str,
    belief: str,
    *,
    top: int = 12,
    target: float = 0.10,
    agents: int = 10,
    iterations: int = 14,
    seed: int = 2026,
    workers: int = 1,
) -> dict[str, Any]:
    """Tune each of the ``top`` worst draws alone (module docstring); the results as a dict
    (``rows`` per draw, worst first, and the summary)."""
    if target <= 0 or not math.isfinite(target):
        raise ValueError(f"--target must be a positive RMSE in deg, got {target}")
    budget = {"agents": int(agents), "iterations": int(iterations), "seed": int(seed)}
    key, r, told, tasks = _tasks(folder, design, belief, top, budget)
    t0 = time.perf_counter()
    if workers > 1:
        with ProcessPoolExecutor(workers, mp_context=get_context("spawn")) as pool:
            rows = list(pool.map(tune_draw, tasks))
    else:
        rows = [tune_draw(t) for t in tasks]
    for row, s in zip(rows, told, strict=True):
        tw = s.twin
        row["drawn"] = {
            "payload": tw["payload"]["mass"],
            "coulomb": tw["friction"]["coulomb"],
            "deadzone": tw["driver"]["deadzone"],
        }
    m = p99_rank(len(r))
    above = sum(max(row["tuned_rmse"]) > target for row in rows)
    return {
        "kind": KIND,
        "verdict": str(folder),
        "design": design,
        "seed": key["seed"],
        "belief": belief,
        "draws": len(r),
        "p99": float(np.percentile(r, 99)),
        "p99_rank": m,
        "target": target,
        "budget": budget,
        "above_target_tuned_alone": int(above),
        "p99_ruled_out": bool(above >= m),
        "wall_s": time.perf_counter() - t0,
        "cpu_s": sum(row["cpu_s"] for row in rows),
        "rows": rows,
    }


def markdown(rep: dict[str, Any]) -> str:
    """The report as Markdown (module docstring)."""
    b = rep["budget"]
    lines = [
        f"`{rep['design']}` (seed {rep['seed']}), {rep['belief']}, the {len(rep['rows'])} worst "
        f"of {rep['draws']} draws (p99 {rep['p99']:.3f} deg, at least the {rep['p99_rank']}-th "
        f"largest), each tuned alone: GWO {b['agents']} agents × {b['iterations']} iterations "
        f"from the selected gains, seed {b['seed']}",
        "",
        "| draw | payload (kg) | Coulomb (N·m) | dead zone (counts) | selected gains, q1 / q12 "
        "(deg) | tuned alone, q1 / q12 (deg) | tuned alone / selected |",
        "|---|---|---|---|---|---|---|",
    ]
    for row in rep["rows"]:
        d, a, t = row["drawn"], row["selected_rmse"], row["tuned_rmse"]
        lines.append(
            f"| #{row['draw']} | {d['payload']:.2f} | {d['coulomb']:.3f} | {d['deadzone']:.1f} | "
            f"{a[0]:.3f} / {a[1]:.3f} | {t[0]:.3f} / {t[1]:.3f} | {max(t) / max(a):.2f} |"
        )
    if rep["p99_ruled_out"]:
        verdict = "out of reach of every gain set the searches found"
    elif len(rep["rows"]) < rep["p99_rank"]:
        verdict = f"not ruled out (fewer than {rep['p99_rank']} draws tuned)"
    else:
        verdict = "not ruled out (each draw alone; one gain set for all is another matter)"
    lines += [
        "",
        f"{rep['above_target_tuned_alone']} of {len(rep['rows'])} draws stay above "
        f"{rep['target']:g} deg tuned alone ({rep['p99_rank']} would keep the p99 above it): "
        f"the target at p99 is {verdict}. {rep['cpu_s']:.0f} CPU-s, {rep['wall_s']:.0f} s wall.",
    ]
    return "\n".join(lines) + "\n"


def check_record_out(path: Path | None, kind: str) -> None:
    """Refuse an ``--out`` that holds a file other than a JSON record of ``kind`` (checked
    before the study runs; the file untouched)."""
    if path is None or not path.exists():
        return
    try:
        ours = json.loads(path.read_text(encoding="utf-8")).get("kind") == kind
    except (OSError, ValueError, AttributeError):
        ours = False
    if not ours:
        raise ValueError(f"--out {path} exists and is not a file this module wrote (untouched)")


def write_record(path: Path, rep: dict[str, Any]) -> None:
    """Write a study's record as JSON, atomically (after :func:`check_record_out`)."""
    check_record_out(path, str(rep["kind"]))
    atomic_write_text(path, json.dumps(rep, indent=1) + "\n")


def main(argv: list[str] | None = None) -> int:
    """Print the report (module docstring); ``--out`` also writes it as JSON."""
    ap = argparse.ArgumentParser(prog="python -m experiments.verdict_oracle", description=__doc__)
    ap.add_argument("--verdict", required=True, help="a rehabtwin tune verdict --out folder")
    ap.add_argument("--design", required=True, help="a design of that folder, e.g. pdc-rules")
    ap.add_argument("--belief", default="not told", help='"not told", told or self-calibrated')
    ap.add_argument("--top", type=int, default=12, help="the worst draws tuned alone")
    ap.add_argument("--target", type=float, default=0.10, help="the target RMSE (deg)")
    ap.add_argument("--agents", type=int, default=10)
    ap.add_argument("--iterations", type=int, default=14)
    ap.add_argument("--seed", type=int, default=2026, help="the searches' seed")
    ap.add_argument("--workers", type=int, default=1, help="processes (one draw each)")
    ap.add_argument("--out", type=Path, default=None, help="also write the report as JSON")
    a = ap.parse_args(argv)
    if a.design not in DESIGNS:
        print(f"unknown design {a.design!r}; valid: {sorted(DESIGNS)}", file=sys.stderr)
        return 2
    try:
        check_record_out(a.out, KIND)
        rep = oracle_report(
            Path(a.verdict),
            a.design,
            a.belief,
            top=a.top,
            target=a.target,
            agents=a.agents,
            iterations=a.iterations,
            seed=a.seed,
            workers=a.workers,
        )
        if a.out is not None:
            write_record(a.out, rep)
    except (ValueError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(markdown(rep), end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
