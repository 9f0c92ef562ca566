"""Benchmark: the safety supervisor's cost per control tick against the main job's loop.

Run: ``python benchmarks/bench_supervisor.py [--repeats 5] [--duration 6.6]``.

The main job (``RunSpec(controller="pdc")``, the coupled twin with 1.5 kg, its sensing stages)
is run three ways, interleaved in this process so machine load hits them alike: without the
supervisor (the best alternative: nothing watching), with the default supervisor (the category
reaction, 5 ms period: 4 instants per 20 ms tick) and with the cause-aware one and a patient at
the handle (the relaxed arm, so the grip's force sensor and the current-force cross-check run;
its own baseline is the same patient run without supervisor).  Medians over ``--repeats``,
after one untimed run of each (the compiled kernels' first call).
The supervisor's cost per tick is ``(with - without) / ticks``; the aim is <= 5 % of the main
job's loop per tick; the verdict is printed (exit 0 either way: ``make bench`` runs every
benchmark to the end).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

from experiments.assemble import assemble
from experiments.spec import RunSpec


def wall(spec: RunSpec) -> float:
    """Wall s of one run (built before the clock starts)."""
    loop = assemble(spec)
    t0 = time.perf_counter()
    loop.run()
    return time.perf_counter() - t0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--duration", type=float, default=6.6)
    args = ap.parse_args(argv)
    twin = {"payload": {"mass": 1.5}}
    patient = {"payload": {"mass": 1.5}, "patient": {"profile": "relaxed"}}
    variants = {
        "main job, no supervisor": RunSpec(controller="pdc", duration=args.duration, twin=twin),
        "main job, supervisor (category)": RunSpec(
            controller="pdc", duration=args.duration, twin=twin, supervisor={}
        ),
        "with patient, no supervisor": RunSpec(
            controller="pdc", duration=args.duration, twin=patient
        ),
        "with patient, supervisor (cause-aware, force)": RunSpec(
            controller="pdc", duration=args.duration, twin=patient, supervisor={"reaction": "cause"}
        ),
    }
    for spec in variants.values():  # warm-up: the compiled kernels' first call is not timed
        wall(spec)
    times: dict[str, list[float]] = {k: [] for k in variants}
    for _ in range(args.repeats):
        for name, spec in variants.items():
            times[name].append(wall(spec))
    med = {k: statistics.median(v) for k, v in times.items()}
    ticks = round(args.duration / 0.025)  # twin.constants.ARTICLE_TS_ASSUMED_S
    print(f"{ticks} ticks of 25 ms, medians of {args.repeats} (s per run, ms per tick):")
    for name, t in med.items():
        print(f"  {name:48s} {t:8.3f} s  {1e3 * t / ticks:7.3f} ms/tick")
    for base, sup in (
        ("main job, no supervisor", "main job, supervisor (category)"),
        ("with patient, no supervisor", "with patient, supervisor (cause-aware, force)"),
    ):
        cost = (med[sup] - med[base]) / ticks
        share = (med[sup] - med[base]) / med[base]
        verdict = "within" if share <= 0.05 else "ABOVE"
        print(
            f"supervisor cost: {1e3 * cost:.3f} ms/tick = {100 * share:.1f} % of the loop "
            f"({sup} / {base} = {med[sup] / med[base]:.3f}x): {verdict} the 5 % aim"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
