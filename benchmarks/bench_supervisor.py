"""Benchmark: the safety supervisor's cost per control tick against the main job's loop.

Run: ``python benchmarks/bench_supervisor.py [--repeats 5] [--duration S]`` (default the main
job's own duration, two laps: 4 pi s, 502 ticks).

The main job (``RunSpec(controller="pdc")``, the coupled twin with 1.5 kg, its sensing stages)
is run these ways, interleaved in this process so machine load hits them alike: without the
supervisor (the best alternative: nothing watching; fused ticks, :mod:`twin.fused`, the loop's
fastest), with the default supervisor (5 ms period: 5 instants per 25 ms tick, compiled inside
the tick's stepping; its own encoder read at every instant, the one-instant runaway check, the
cause-aware reaction), with the one-channel supervisor (``own_encoder_counts`` 0,
``runaway_persist`` None: the controller's encoder only); then the Python ticks
(``REHABTWIN_FUSED=0``: the loop's segments and the supervisor's ``on_interrupt`` called from
Python at each instant) without and with the supervisor, and with a stage that does nothing at
the supervisor's instants (its per-tick and per-instant methods replaced by no-ops: the floor of
any supervisor called from Python); and
the cause-aware one with a patient at the handle (the relaxed arm: the grip's force sensor is
read in Python, so its instants are Python's; its own baseline is the same patient run without
supervisor).  Medians over ``--repeats`` of the process CPU time (user + sys: the fairer figure
on a shared machine) and of the wall time, after one untimed run of each (the compiled kernels'
first call).  The supervisor's cost per tick is ``(with - without) / ticks`` against the fused
loop without it; the aim is <= 5 % of the main job's loop per tick; the verdict is printed
(exit 0 either way: ``make bench`` runs every benchmark to the end).  Then the parts of one
Python instant and of one tick, each timed alone on the finished run's plant (medians of
``--calls`` calls): the plant's read-outs, the supervisor's current sensing, the compiled
checks, the whole instant, the tick's command and read-outs (CPU time per call).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from experiments.assemble import assemble
from experiments.spec import RunSpec
from twin.supervisor import Supervisor

TICK_S = 0.025  # twin.constants.ARTICLE_TS_ASSUMED_S


def _supervisor(loop: Any) -> Supervisor:
    (sup,) = [st for st in loop.stages if isinstance(st, Supervisor)]
    return sup


def _idle(loop: Any) -> Any:
    """The loop with its supervisor's work replaced by no-ops (its instants kept)."""
    sup = _supervisor(loop)
    sup.command = lambda k, t, y, u: u  # type: ignore[method-assign]
    sup.on_interrupt = lambda k, j, plant: None  # type: ignore[method-assign]
    sup.readouts = lambda k: {}  # type: ignore[method-assign]
    return loop


def run_once(spec: RunSpec, idle: bool = False, fused: bool = True) -> tuple[float, float, Any]:
    """CPU s and wall s of one run (built before the clocks start), and its loop; ``fused``
    False: every tick the Python way (``REHABTWIN_FUSED=0``, read at the loop's reset)."""
    loop = assemble(spec)
    if idle:
        _idle(loop)
    before = os.environ.get("REHABTWIN_FUSED")
    os.environ["REHABTWIN_FUSED"] = "1" if fused else "0"
    try:
        c0, t0 = time.process_time(), time.perf_counter()
        loop.run()
        return time.process_time() - c0, time.perf_counter() - t0, loop
    finally:
        if before is None:
            del os.environ["REHABTWIN_FUSED"]
        else:
            os.environ["REHABTWIN_FUSED"] = before


def per_call(fn: Callable[[], Any], calls: int) -> float:
    """Median CPU µs of one call of ``fn`` over ``calls`` calls (timed in 5 batches; CPU time:
    a batch descheduled on a loaded machine does not count the other processes' time)."""
    batches = []
    n = max(1, calls // 5)
    for _ in range(5):
        t0 = time.process_time()
        for _ in range(n):
            fn()
        batches.append((time.process_time() - t0) / n)
    return 1e6 * statistics.median(batches)


def parts(loop: Any, calls: int) -> dict[str, float]:
    """µs per call of each part of a supervisor instant and tick, on the finished run."""
    sup, plant = _supervisor(loop), loop.plant
    k = loop.n - 1
    t = k * sup.Ts
    y, i, bus = sup._read(plant, t)
    kn = sup._kernel
    out = {
        "plant.measure": per_call(plant.measure, calls),
        "plant.drive_signals": per_call(plant.drive_signals, calls),
        "current sensing": per_call(lambda: sup.current_sensing.read(i), calls),
        "supervisor reads (all three)": per_call(lambda: sup._read(plant, t), calls),
    }
    own = sup.own_encoder
    if own is not None:  # the second channel: its read and the comparison with the first
        out["own encoder read"] = per_call(lambda: own.read(sup._2d(plant.joint_state()[0])), calls)
        out["encoder_disagreement"] = per_call(lambda: sup._check_disagreement(y, y), calls)
    force = kn.no_force
    if sup.has_force:
        out["grip force sensor"] = per_call(plant.interaction_force_sensor, calls)
        force = sup._2d(plant.interaction_force_sensor())
    q_path = loop.q_ref[k]
    out["compiled checks (one call)"] = per_call(
        lambda: kn.instant(t, y, i, bus, sup.u, q_path, force, sup.state), calls
    )
    out["whole instant (on_interrupt)"] = per_call(lambda: sup.on_interrupt(k, 0, plant), calls)
    u = sup.u.copy()
    out["tick: command"] = per_call(lambda: sup.command(k, t, y, u), calls)
    out["tick: readouts"] = per_call(lambda: sup.readouts(k), calls)
    return out


def kernel_parts(loop: Any, repeats: int, ticks: int = 50) -> dict[str, float]:
    """The compiled tick alone (both of its calls, on the finished fused run's state, zero
    command), CPU µs per tick over ``repeats`` batches of ``ticks``: without instants (the
    stepping split at the same substeps; the median), and the extra of the tick's program as
    the run has it (the supervisor's instants at t_k and every 5 ms) and of its instant at t_k
    only (the median of each batch's difference to the batch without, run just before)."""
    ft = loop._fused
    sup, kn = ft.supervisor, ft.kn
    ops = next(v[2] for v in loop._segment_cache.values() if v[2] is not None).ops
    inst = ops[:, 1:] == kn.OP_INSTANT
    variants = {"none": ops.copy(), "at t_k only": ops.copy(), "every 5 ms (the run's)": ops}
    variants["none"][:, 1:][inst] = 0
    variants["at t_k only"][1:, 1:][inst[1:]] = 0
    u = np.zeros(ft._shape)
    times: dict[str, list[float]] = {k: [] for k in variants}
    for _ in range(repeats):
        for name, o in variants.items():
            hi = o.shape[0]
            t0 = time.process_time()
            for _ in range(ticks):
                sup.fused_ready(5)  # its noise drawn (every variant alike)
                ft.ip[ft._i_inst] = 0
                a = ft._run(ft.tab, ft.fp, ft.ip, o, 1, hi, True, u, u)
                b = ft._run(ft.tab, ft.fp, ft.ip, o, 0, 1, False, u, u)
                if a % 8 or b % 8:
                    raise RuntimeError(f"the compiled tick did not run ({a}, {b})")
            times[name].append(1e6 * (time.process_time() - t0) / ticks)
    none = times["none"]  # paired: each batch against the batch without instants just before
    return {
        k: statistics.median(none)
        if k == "none"
        else statistics.median([t - b for t, b in zip(v, none, strict=True)])
        for k, v in times.items()
    }


def measure(
    variants: dict[str, tuple[RunSpec, bool, bool]],
    pairs: tuple[tuple[str, str], ...],
    repeats: int,
) -> tuple[dict[str, list[float]], dict[str, list[float]], dict[tuple[str, str], list[float]]]:
    """CPU and wall s of every run per variant, and per pair the ratios of its runs (each pair
    run back to back, its baseline first: a load change hits both alike)."""
    cpu: dict[str, list[float]] = {k: [] for k in variants}
    wall: dict[str, list[float]] = {k: [] for k in variants}
    ratio: dict[tuple[str, str], list[float]] = {p: [] for p in pairs}
    for _ in range(repeats):
        for b, s in pairs:
            for name in (b, s):
                c, w, _ = run_once(*variants[name])
                cpu[name].append(c)
                wall[name].append(w)
            ratio[(b, s)].append(cpu[s][-1] / cpu[b][-1])
    return cpu, wall, ratio


def report_parts(
    variants: dict[str, tuple[RunSpec, bool, bool]], loops: dict[str, Any], repeats: int, calls: int
) -> None:
    """Print the compiled tick's instants alone (:func:`kernel_parts`) and the parts of the
    Python instants and ticks (:func:`parts`) of the finished runs."""
    kt = kernel_parts(loops["main job, supervisor (default)"], repeats)
    print("main job, supervisor (default), its compiled tick alone (median CPU µs per tick):")
    for part, us in kt.items():
        print(f"  instants {part:31s} {'' if part == 'none' else '+'}{us:.1f} µs")
    for name in [
        k for k in variants if ("supervisor (" in k and "Python" in k) or "patient, s" in k
    ]:
        print(f"{name}, its parts timed alone (median CPU µs per call of {calls}):")
        for part, us in parts(loops[name], calls).items():
            print(f"  {part:40s} {us:8.2f} µs")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument(
        "--duration",
        type=float,
        default=RunSpec().duration,
        help="s (default: the main job's own, two laps of the ellipse, 4 pi s)",
    )
    ap.add_argument("--calls", type=int, default=2000, help="calls per part timed alone")
    args = ap.parse_args(argv)
    twin = {"payload": {"mass": 1.5}}
    patient = {"payload": {"mass": 1.5}, "patient": {"profile": "relaxed"}}
    d = args.duration
    base = RunSpec(controller="pdc", duration=d, twin=twin)
    sup = RunSpec(controller="pdc", duration=d, twin=twin, supervisor={})
    one = {"own_encoder_counts": 0.0, "runaway_persist": None}
    variants: dict[str, tuple[RunSpec, bool, bool]] = {
        "main job, no supervisor": (base, False, True),
        "main job, supervisor (default)": (sup, False, True),
        "main job, supervisor (one channel)": (
            RunSpec(controller="pdc", duration=d, twin=twin, supervisor=one),
            False,
            True,
        ),
        "main job, no supervisor, Python ticks": (base, False, False),
        "main job, supervisor (default), Python ticks": (sup, False, False),
        "main job, no-op stage at the supervisor's instants, Python ticks": (sup, True, False),
        "with patient, no supervisor": (
            RunSpec(controller="pdc", duration=d, twin=patient),
            False,
            True,
        ),
        "with patient, supervisor (cause-aware, force)": (
            RunSpec(controller="pdc", duration=d, twin=patient, supervisor={}),
            False,
            True,
        ),
    }
    loops = {}
    for name, (spec, idle, fused) in variants.items():  # warm-up: the kernels' first call
        loops[name] = run_once(spec, idle, fused)[2]
    best = "main job, no supervisor"  # the fastest loop without one (fused ticks)
    pairs = (
        (best, "main job, supervisor (default)"),
        (best, "main job, supervisor (one channel)"),
        (best, "main job, supervisor (default), Python ticks"),
        (best, "main job, no-op stage at the supervisor's instants, Python ticks"),
        ("with patient, no supervisor", "with patient, supervisor (cause-aware, force)"),
        (best, "main job, no supervisor, Python ticks"),
    )
    cpu, wall, ratio = measure(variants, pairs, args.repeats)
    mc = {k: statistics.median(v) for k, v in cpu.items()}
    mw = {k: statistics.median(v) for k, v in wall.items()}
    ticks = round(d / TICK_S)
    print(f"{ticks} ticks of 25 ms, medians of {args.repeats} (CPU s per run, ms/tick; wall s):")
    for name in variants:
        print(
            f"  {name:52s} {mc[name]:7.3f} s  {1e3 * mc[name] / ticks:7.3f} ms/tick"
            f"   wall {mw[name]:7.3f} s"
        )
    print("paired with its baseline run just before it (the median of the repeats' ratios):")
    for b, s in pairs[:-1]:
        r = statistics.median(ratio[(b, s)])
        q1, _, q3 = statistics.quantiles(ratio[(b, s)], n=4)
        cost = (r - 1.0) * mc[b] / ticks
        verdict = "within" if r <= 1.05 else "ABOVE"
        print(
            f"{s}: {r:.3f}x the loop (quartiles {q1:.3f}-{q3:.3f}; {1e3 * cost:.3f} ms/tick = "
            f"{100 * (r - 1.0):.1f} %): {verdict} the 5 % aim"
        )
    py = "main job, no supervisor, Python ticks"
    r = statistics.median(ratio[(best, py)])
    print(f"the loop without supervisor, Python ticks / fused ticks: {r:.3f}x CPU (paired)")
    report_parts(variants, loops, args.repeats, args.calls)
    return 0


if __name__ == "__main__":
    sys.exit(main())
