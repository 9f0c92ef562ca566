"""Benchmark: GWO candidates per second on batched coupled twins vs one twin at a time.

One GWO "cost call" scores a pack of candidates on every scenario twin of
:data:`experiments.tuning.coupled.SCENARIOS` (7 coupled twins per candidate, two ellipse laps).
Timed in the same run, on the same pack:

* **batched** — :class:`experiments.tuning.coupled.CoupledScorer`: one
  :class:`twin.batch.BatchedPlant` of ``agents × scenarios`` twins and one controller with
  per-twin parameters through the one loop (build excluded: the scorer is built once per GWO);
* **one at a time** — :func:`experiments.tuning.coupled.score_one_at_a_time`: a
  plant of one twin (a batch of one) and a scalar controller per (candidate, scenario), the same
  loop (build included: that path builds a plant per run).

Prints the median candidates/s of each over ``--repeats`` and the ratio; the two costs must agree
(same controller, same twins; MuJoCo's batch is bit-identical to single runs).

Run: ``.venv/bin/python benchmarks/bench_tune_coupled.py [--agents 3] [--repeats 2] [--kind pdc]``
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from experiments.tuning.coupled import (
    PDC_SPACE,
    PID_SPACE,
    SCENARIOS,
    CoupledScorer,
    score_one_at_a_time,
)
from identification.ts_model import TSModel
from twin.constants import ARTICLE_TS_ASSUMED_S


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--agents", type=int, default=3, help="candidates per pack (default 3)")
    ap.add_argument("--repeats", type=int, default=2, help="timed pack evaluations (median)")
    ap.add_argument("--kind", choices=("pdc", "pid"), default="pdc")
    ap.add_argument("--Ts", type=float, default=ARTICLE_TS_ASSUMED_S, help="control period (s)")
    ap.add_argument("--threads", type=int, default=2, help="threads of the batch")
    args = ap.parse_args()

    model = TSModel.article()
    space = PDC_SPACE if args.kind == "pdc" else PID_SPACE
    rng = np.random.default_rng(0)
    lo, hi = np.array(space.lower), np.array(space.upper)
    # candidates near the middle of the box (a GWO pack mid-run), all stable on the twin
    X = lo + (hi - lo) * rng.uniform(0.35, 0.65, (args.agents, space.dim))
    t0 = time.perf_counter()
    scorer = CoupledScorer(
        args.kind, SCENARIOS, n_agents=args.agents, Ts=args.Ts, model=model, nthread=args.threads
    )
    t_build = time.perf_counter() - t0
    tb, ts, fb, fs = [], [], None, None
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        fb = scorer(X)
        tb.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        fs = score_one_at_a_time(args.kind, X, SCENARIOS, Ts=args.Ts, model=model)
        ts.append(time.perf_counter() - t0)
    n = args.agents
    cb, cs = n / statistics.median(tb), n / statistics.median(ts)
    print(
        f"{args.kind}: {n} candidates x {len(SCENARIOS)} scenario twins, 2 ellipse laps, "
        f"Ts = {args.Ts} s (batch build {t_build:.2f} s, once per GWO)"
    )
    print(f"  batched twins ({n * len(SCENARIOS)} in one batch): {cb:6.3f} candidates/s")
    print(f"  one twin at a time:                  {cs:6.3f} candidates/s")
    print(f"  ratio batched / one at a time: {cb / cs:.2f}x")
    print(f"  worst-case costs (deg): batched {np.round(fb, 4)}, one at a time {np.round(fs, 4)}")
    if not np.allclose(fb, fs, rtol=1e-9, atol=1e-12):
        raise SystemExit("batched and one-at-a-time costs differ")


if __name__ == "__main__":
    main()
