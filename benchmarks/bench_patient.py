"""Benchmark: cost of a closed-loop tick with the patient's arm vs without, and batched arms.

Run: ``.venv/bin/python benchmarks/bench_patient.py [--repeats 5] [--nsim 16]``.

Variants, all ``pid`` on the coupled twin along the article's ellipse at the assumed Ts
(``twin.constants.ARTICLE_TS_ASSUMED_S`` = 0.025 s) with the twin's sensing stages, the closed
loop alone timed (plant and controller built before), in this process, interleaved, medians
over the repeats:

* ``no arm``: the main job's loop (no patient);
* ``arm, relaxed``: the arm attached, the muscle drive stage at its default 1 ms period (25
  substep interrupts per tick at Ts = 0.025 s);
* ``arm, drive at Ts/2``: the arm with ``patient.drive_period = Ts / 2`` (two updates per tick;
  the drive period is at most 0.02 s), which separates the arm's physics from the interrupt
  segmentation;
* ``arm, spastic + admittance``: the full therapy mode (reflex drive, force sensing, admittance);
* batched: ``nsim`` arms of mixed profiles as ONE :class:`twin.batch.BatchedPlant` vs the same
  ``nsim`` runs inline, stiff and in the compliant mode (admittance K = 600 N/m from the force
  sensor), with the rows checked equal (every record channel bit for bit, and the metrics).

Prints per-tick times (ms) and the ratios to ``no arm`` (and batch / inline).
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import numpy as np

from experiments.assemble import assemble
from experiments.execute import execute
from experiments.running import run_spec
from experiments.spec import RunSpec
from twin.constants import ARTICLE_TS_ASSUMED_S as TS

DURATION = 2.0


def _spec(twin: dict, compliance: dict | None = None) -> RunSpec:
    return RunSpec(twin=twin, controller="pid", Ts=TS, duration=DURATION, compliance=compliance)


VARIANTS: dict[str, RunSpec] = {
    "no arm": _spec({}),
    "arm, relaxed": _spec({"patient": {"profile": "relaxed"}}),
    "arm, drive at Ts/2": _spec({"patient": {"profile": "relaxed", "drive_period": TS / 2}}),
    "arm, spastic + admittance": _spec(
        {"patient": {"profile": "spastic"}}, {"stiffness": 600.0, "damping": 60.0}
    ),
}


#: The clock: wall (perf_counter, the default) or this process's CPU time (process_time,
#: ``--cpu``: on a shared, overloaded machine the wall clock also counts the time other processes
#: hold the cores; the process is single-threaded, so its CPU time is its own work).
CLOCK = time.perf_counter


def _time(spec: RunSpec) -> float:
    """Seconds per tick of the closed loop alone (assembled first; no build, no scoring)."""
    loop = assemble(spec)
    t0 = CLOCK()
    loop.run()
    dt = CLOCK() - t0
    return dt / round(spec.duration / spec.Ts)


def load() -> str:
    """The load average (1, 5, 15 min), printed beside the timings."""
    return ", ".join(f"{x:.2f}" for x in os.getloadavg())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--nsim", type=int, default=16)
    parser.add_argument("--skip-batch", action="store_true", help="only the per-tick variants")
    parser.add_argument("--cpu", action="store_true", help="time the ticks in process CPU time")
    args = parser.parse_args()
    global CLOCK
    if args.cpu:
        CLOCK = time.process_time
    times: dict[str, list[float]] = {k: [] for k in VARIANTS}
    for spec in VARIANTS.values():  # warm-up: imports, compiled templates
        run_spec(spec)
    for _ in range(args.repeats):
        for name, spec in VARIANTS.items():
            times[name].append(_time(spec))
    base = statistics.median(times["no arm"])
    clock = "process CPU time" if args.cpu else "wall clock"
    print(
        f"closed-loop tick ({clock}), pid, coupled, Ts {TS:g} s ({args.repeats} repeats, median; "
        "the"
    )
    print("paired ratio is the median over the repeats of each repeat's own ratio, robust to the")
    print("machine's load changing between repeats); load average (1, 5, 15 min) " + load() + ":")
    for name, ts in times.items():
        med = statistics.median(ts)
        paired = statistics.median(a / b for a, b in zip(ts, times["no arm"], strict=True))
        print(
            f"  {name:28s} {med * 1e3:7.3f} ms/tick   x{med / base:5.2f} vs no arm   "
            f"paired x{paired:5.2f}"
        )
    if args.skip_batch:
        return

    profiles = ["relaxed", "spastic", "rigid", "weak", "assist", "resist", "tremor"]
    for label, comp in (
        ("stiff", None),
        ("admittance K 600 N/m", {"stiffness": 600.0, "damping": 300.0}),
    ):
        specs = [
            _spec({"patient": {"profile": profiles[i % len(profiles)], "seed": i}}, comp)
            for i in range(args.nsim)
        ]
        inline_t, batch_t = [], []
        for _ in range(max(1, args.repeats // 2)):
            t0 = time.perf_counter()
            inline = {r.spec.hash: r for r in execute(specs, backend="inline")}
            inline_t.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            batch = {r.spec.hash: r for r in execute(specs, backend="batch")}
            batch_t.append(time.perf_counter() - t0)
        equal = all(_rows_equal(inline[h], batch[h]) for h in inline)
        ti, tb = statistics.median(inline_t), statistics.median(batch_t)
        print(
            f"{args.nsim} arms (mixed profiles), {label}, {DURATION} s each, build + run + scoring:"
        )
        print(f"  inline {ti:7.2f} s   batch {tb:7.2f} s   batch / inline x{tb / ti:5.2f}")
        print(f"  rows equal (every record channel, metrics): {equal}")


def _rows_equal(a: object, b: object) -> bool:
    """Two results of one spec: the same status, metrics and every record channel (bits)."""
    ra, rb = a.record, b.record  # type: ignore[attr-defined]
    return (
        a.status == b.status  # type: ignore[attr-defined]
        and a.metrics == b.metrics  # type: ignore[attr-defined]
        and set(ra.channels) == set(rb.channels)
        and np.array_equal(ra.t, rb.t)
        and all(np.array_equal(ra[c], rb[c]) for c in ra.channels)
    )


if __name__ == "__main__":
    main()
