"""Benchmark: what the exported C controllers need on the target, against the Python controllers.

Run: ``.venv/bin/python benchmarks/bench_export.py [--repeats 20]``.  For ``pdc``, ``pid`` and
``pdc-article`` (shipped tunings, nominal calibration twin):

1. one ellipse lap (2 pi s at Ts = ``twin.constants.ARTICLE_TS_ASSUMED_S``) of the Python
   controller on the coupled twin, with the spec's sensing stages, records what the controller
   saw each tick;
2. per-tick cost on this CPU, medians, all measured in this process on those same inputs:
   the Python controller's ``compute`` (``perf_counter_ns`` around each call), the compiled C
   ``step`` in a C harness (``clock_gettime`` around each call, ``-O2 -ffp-contract=off``, the
   SIL build's flags) and the C through ctypes (the SIL controller's ``compute``); the ratio
   Python / C.  For ``pdc`` also the worst case: the same lap with ``r(k+1)`` moved 500 deg away,
   so that every tick takes the TS inverse's no-root fallback (grid + 40 golden-section steps);
3. operations per tick from the counting build (``-D<PREFIX>_COUNT_OPS``): ``expf`` calls,
   divisions, other float operations (each block of the source counts its own), TS-firing
   evaluations — median and max over the lap;
4. code and constant data of the object file (``size -A``: ``.text``, ``.rodata``) and the
   worst-case stack of ``step`` (gcc ``-fstack-usage`` / ``-fcallgraph-info=su``), host x86-64;
5. measured on the targets (processor in the loop, :mod:`controllers.export.pil`), the same
   lap's inputs replayed into the firmware of each export: cycles per tick (median / max)
   on an ATmega2560 at 16 MHz (simavr, exact cycles) and a Cortex-M4F (QEMU instruction
   counts times the stated CPI, at 72 MHz), the worst case (every tick in the no-root
   fallback), the share of Ts, where the time goes (``expf``: the firmware's expf
   probe times the counting build's calls per tick; the TS inverse: cycles regressed on the
   TS-firing evaluations per tick), the duty against the Python controller on every tick, and
   the emulator's wall time per simulated second; and, for the AVR, cheaper PDC variants
   (``--expf table``, a reduced inverse) with their accuracy cost in the twin (SIL, two laps).
   ``--no-pil`` skips 5 (no toolchains).
6. ``--supervisor-only``: the safety supervisor's C unit (``rehabtwin export --supervisor``) on
   both targets: the Python supervisor records what it reads on one lap of ``pdc`` (armed: every
   check every instant) and on a patient's spasm (the defaults: cause-aware, the grip sensor,
   the yield, the stop); its inputs are replayed into each target's firmware; cycles per instant
   (median / max) and per tick's command, their share of the supervisor's period and of Ts (the
   instants of one tick plus its command), the trips against the Python supervisor's, sizes.
"""

from __future__ import annotations

import argparse
import ctypes  # noqa: F401  (the SIL controller's transport, timed below)
import json
import math
import statistics
import subprocess
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from controllers.export.sil import SIL_FLAGS, SILController
from experiments.exporting import export_controller
from experiments.running import build_parts, build_stages, run_spec
from experiments.spec import RunSpec
from twin.constants import ARTICLE_TS_ASSUMED_S
from twin.loop import run_closed_loop

CONTROLLERS = ("pdc", "pid", "pdc-article")
LAP_S = 2 * math.pi
#: Controllers of the target table (name, fixed point).
TARGET_CASES = (
    ("pdc", False),
    ("pdc-rules", False),
    ("pid", False),
    ("pid", True),
    ("pdc-article", False),
)
#: Cheaper PDC variants offered for the AVR (export options: expf, inverse).
AVR_VARIANTS: tuple[tuple[str, dict[str, Any]], ...] = (
    ("expf table", {"expf": "table"}),
    ("inverse: no bisection, 3 Newton", {"inverse": {"n_bisect": 0, "n_newton": 3}}),
    ("both", {"expf": "table", "inverse": {"n_bisect": 0, "n_newton": 3}}),
    (
        "both, 17-point grid",
        {"expf": "table", "inverse": {"n_grid": 17, "n_bisect": 0, "n_newton": 3}},
    ),
)
TS_S = ARTICLE_TS_ASSUMED_S

_HARNESS = r"""
#define _POSIX_C_SOURCE 199309L
#include "@P@.h"
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

static int cmp(const void *a, const void *b)
{
    const double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

int main(int argc, char **argv)
{
    FILE *f = fopen(argv[1], "rb");
    int n = 0, reps = atoi(argv[2]), k, i, nj = @PU@_NJ;
    int32_t *enc;
    @REF_T@ *rp, *r, *rn;
    double *dt;
    long sink = 0;
    @P@_state s;
    @P@_command c;
    if (f == NULL || fread(&n, sizeof n, 1, f) != 1) return 1;
    enc = malloc(sizeof *enc * n * nj);
    rp = malloc(sizeof *rp * n * nj);
    r = malloc(sizeof *r * n * nj);
    rn = malloc(sizeof *rn * n * nj);
    dt = malloc(sizeof *dt * n * reps);
    if (fread(enc, sizeof *enc, n * nj, f) != (size_t)(n * nj)) return 1;
    if (fread(rp, sizeof *rp, n * nj, f) != (size_t)(n * nj)) return 1;
    if (fread(r, sizeof *r, n * nj, f) != (size_t)(n * nj)) return 1;
    if (fread(rn, sizeof *rn, n * nj, f) != (size_t)(n * nj)) return 1;
    fclose(f);
    for (i = 0; i < reps; ++i) {
        @P@_init(&s);
        for (k = 0; k < n; ++k) {
            struct timespec a, b;
            clock_gettime(CLOCK_MONOTONIC, &a);
            @P@_step(&s, enc + k * nj, rp + k * nj, r + k * nj, rn + k * nj, &c);
            clock_gettime(CLOCK_MONOTONIC, &b);
            dt[i * n + k] = (b.tv_sec - a.tv_sec) * 1e9 + (b.tv_nsec - a.tv_nsec);
            sink += c.pwm[0];
        }
    }
    qsort(dt, (size_t)n * reps, sizeof *dt, cmp);
    printf("%.1f %.1f %.1f %ld\n", dt[(size_t)n * reps / 2], dt[(size_t)n * reps * 99 / 100],
           dt[(size_t)n * reps - 1], sink);
    return 0;
}
"""


class _Log:
    """Wraps a controller and keeps what it saw each tick."""

    def __init__(self, inner: Any) -> None:
        self.inner = inner
        self.seen: list[Any] = []

    def reset(self) -> None:
        self.inner.reset()
        self.seen = []

    def compute(self, t, y, r):
        self.seen.append((t, np.array(y), np.array(r)))
        return self.inner.compute(t, y, r)


def _inputs(seen, sil: SILController, reference: Any, shift_next_deg: float = 0.0):
    """Encoder counts and float32 reference samples (deg) of every tick, as the SIL forms them."""
    deg = 180.0 / np.pi
    enc, rp, r, rn = [], [], [], []
    for t, y, rk in seen:
        q = np.asarray(reference.joint(np.array([t - sil.Ts, t + sil.Ts])), dtype=float)
        enc.append(sil.counts(y))
        rp.append(q[0] * deg)
        r.append(rk * deg)
        rn.append(q[1] * deg + shift_next_deg)
    return (np.array(enc, dtype=np.int32), *(sil.ref_samples(np.array(a)) for a in (rp, r, rn)))


def _harness(export_dir: Path, prefix: str, tmp: Path, ref_t: str = "float") -> Path:
    src = tmp / f"bench_{prefix}.c"
    text = _HARNESS.replace("@PU@", prefix.upper()).replace("@P@", prefix)
    src.write_text(text.replace("@REF_T@", ref_t))
    exe = tmp / f"bench_{prefix}"
    flags = [f for f in SIL_FLAGS if f not in ("-fPIC", "-shared", "-pedantic", "-Werror")]
    cmd = [
        "gcc",
        *flags,
        f"-I{export_dir}",
        str(src),
        str(export_dir / f"{prefix}.c"),
        "-o",
        str(exe),
        "-lm",
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)}:\n{proc.stderr}")
    return exe


def _c_ns(exe: Path, data: tuple[np.ndarray, ...], tmp: Path, repeats: int) -> list[float]:
    f = tmp / "inputs.bin"
    with f.open("wb") as fh:
        fh.write(np.int32(len(data[0])).tobytes())
        for a in data:
            fh.write(np.ascontiguousarray(a).tobytes())
    out = subprocess.run(
        [str(exe), str(f), str(repeats)], check=True, capture_output=True, text=True
    ).stdout.split()
    return [float(x) for x in out[:3]]


def bench(name: str, repeats: int, tmp: Path, fixed_point: bool = False) -> dict[str, Any]:
    spec = RunSpec(controller=name, duration=LAP_S)
    plant, ctrl, ref = build_parts(spec)
    log = _Log(ctrl)
    run_closed_loop(plant, log, ref, duration=spec.duration, Ts=spec.Ts, stages=build_stages(spec))
    seen = log.seen
    label = name + (" (fixed point)" if fixed_point else "")
    res = export_controller(name, tmp / (name + "_fx" * fixed_point), fixed_point=fixed_point)
    import json

    manifest = json.loads(res.manifest.read_text())
    sil = SILController(res.directory, reference=ref, Ts=spec.Ts)
    # Python and ctypes per tick, interleaved repeats on the same inputs
    py_ns: list[int] = []
    sil_ns: list[int] = []
    _, py, _ = build_parts(spec)
    for _ in range(max(1, repeats // 4)):
        for ctl, sink in ((py, py_ns), (sil, sil_ns)):
            ctl.reset()
            for t, y, r in seen:
                t0 = time.perf_counter_ns()
                ctl.compute(t, y, r)
                sink.append(time.perf_counter_ns() - t0)
    exe = _harness(res.directory, res.prefix, tmp, "int32_t" if fixed_point else "float")
    c_med, c_p99, c_max = _c_ns(exe, _inputs(seen, sil, ref), tmp, repeats)
    out: dict[str, Any] = {
        "name": label,
        "ticks": len(seen),
        "python_ns": statistics.median(py_ns),
        "ctypes_ns": statistics.median(sil_ns),
        "c_ns": c_med,
        "c_p99_ns": c_p99,
        "c_max_ns": c_max,
    }
    # operation counts (counting build)
    counting = SILController(
        res.directory, reference=ref, Ts=spec.Ts, extra_flags=(f"-D{res.prefix.upper()}_COUNT_OPS",)
    )
    counting.op_counts(reset=True)
    per_tick = []
    for t, y, r in seen:
        counting.compute(t, y, r)
        per_tick.append(counting.op_counts(reset=True))
    if not per_tick[0]:  # the fixed-point variant has no float operations to count
        per_tick = [{"expf": 0, "div": 0, "flop": 0, "map": 0}]
    out["ops_median"] = {k: statistics.median(d[k] for d in per_tick) for k in per_tick[0]}
    out["ops_max"] = {k: max(d[k] for d in per_tick) for k in per_tick[0]}
    out["fallback_ticks"] = counting.fallback
    if manifest["kind"] == "pdc" and manifest["parameters"]["ff_state"] != "none":
        far = _inputs(seen, sil, ref, shift_next_deg=500.0)
        out["c_fallback_ns"] = _c_ns(exe, far, tmp, repeats)[0]

        class _Far:
            joint_names = ref.joint_names

            def joint(self, t):
                q = np.asarray(ref.joint(t), dtype=float)
                q[1:] += np.radians(500.0)
                return q

        worst = SILController(
            res.directory,
            reference=_Far(),
            Ts=spec.Ts,
            extra_flags=(f"-D{res.prefix.upper()}_COUNT_OPS",),
        )
        worst.op_counts(reset=True)
        wt = []
        for t, y, r in seen[:20]:
            worst.compute(t, y, r)
            wt.append(worst.op_counts(reset=True))
        out["ops_worst"] = {k: max(d[k] for d in wt) for k in wt[0]}
        out["worst_fallback_ticks"] = worst.fallback
    hm = manifest["host_measurement"] or {}
    out["sizes"] = {
        opt: {k: hm[opt][k] for k in ("text", "rodata", "stack_step_bytes")}
        for opt in ("-O2", "-Os")
        if opt in hm
    }
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=20, help="passes over the lap (C harness)")
    ap.add_argument("--no-pil", action="store_true", help="skip the target measurements")
    ap.add_argument("--pil-only", action="store_true", help="only the target measurements")
    ap.add_argument(
        "--supervisor-only",
        action="store_true",
        help="only the supervisor's C unit on the targets (item 6)",
    )
    args = ap.parse_args()
    if args.supervisor_only:
        supervisor_table()
        return
    if args.pil_only:
        pil_tables(args)
        return
    rows = []
    with tempfile.TemporaryDirectory(prefix="bench_export_") as tmp:
        for name in CONTROLLERS:
            rows.append(bench(name, args.repeats, Path(tmp)))
        rows.append(bench("pid", args.repeats, Path(tmp), fixed_point=True))
    print("per-tick cost on this CPU (median over one lap x repeats, same inputs):")
    print(
        "| controller | Python compute (ns) | C step (ns) | C p99 / max (ns) | Python / C | "
        "C via ctypes (ns) | C worst case, no-root fallback (ns) |"
    )
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        fb = f"{r['c_fallback_ns']:.0f}" if "c_fallback_ns" in r else "—"
        print(
            f"| {r['name']} | {r['python_ns']:.0f} | {r['c_ns']:.0f} | {r['c_p99_ns']:.0f} / "
            f"{r['c_max_ns']:.0f} | {r['python_ns'] / r['c_ns']:.0f}x | {r['ctypes_ns']:.0f} | "
            f"{fb} |"
        )
    print(
        "\noperations per tick (counting build; both joints), median / max over the lap "
        "[worst case: every tick in the no-root fallback]:"
    )
    print("| controller | expf | div | other float ops | TS firings | fallback ticks |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        m, x = r["ops_median"], r["ops_max"]
        w = r.get("ops_worst")
        cell = {k: f"{m[k]:.0f} / {x[k]:.0f}" + (f" [{w[k]:.0f}]" if w else "") for k in m}
        print(
            f"| {r['name']} | {cell['expf']} | {cell['div']} | {cell['flop']} | {cell['map']} "
            f"| {r['fallback_ticks']} |"
        )
    print("\nobject file (host x86-64, gcc, strict flags): code / constants / worst stack of step:")
    print(
        "| controller | -O2 .text (B) | -O2 .rodata (B) | -O2 stack (B) | -Os .text (B) | "
        "-Os .rodata (B) | -Os stack (B) |"
    )
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        s2, ss = r["sizes"].get("-O2", {}), r["sizes"].get("-Os", {})
        print(
            f"| {r['name']} | {s2.get('text')} | {s2.get('rodata')} | "
            f"{s2.get('stack_step_bytes')} | {ss.get('text')} | {ss.get('rodata')} | "
            f"{ss.get('stack_step_bytes')} |"
        )
    if not args.no_pil:
        pil_tables(args)


def _lap_inputs(name: str, duration: float = LAP_S) -> tuple[Any, list[Any], Any]:
    """One lap of the Python controller on the coupled twin (spec sensing stages): the spec,
    what the controller saw each tick, the reference."""
    spec = RunSpec(controller=name, duration=duration)
    plant, ctrl, ref = build_parts(spec)
    log = _Log(ctrl)
    run_closed_loop(plant, log, ref, duration=spec.duration, Ts=spec.Ts, stages=build_stages(spec))
    return spec, log.seen, ref


class _Far:
    """The reference with r(k+1) moved 500 deg away: every tick in the no-root fallback."""

    def __init__(self, ref: Any) -> None:
        self.ref, self.joint_names = ref, ref.joint_names

    def joint(self, t):
        q = np.asarray(self.ref.joint(t), dtype=float)
        q[1:] += np.radians(500.0)
        return q


def _replay(pil: Any, seen: list[Any], py: Any = None) -> dict[str, Any]:
    """Feed the logged ticks to a PIL controller (and the Python one, for the duty)."""
    pil.reset()
    if py is not None:
        py.reset()
    dd = []
    for t, y, r in seen:
        out = pil.compute(t, y, r)
        if py is not None:
            u = np.clip(py.compute(t, y, r), -255, 255)
            dd.append(float(np.max(np.abs(out - np.rint(u)))))
    st = pil.statistics()
    st["duty_max_diff"] = max(dd) if dd else None
    st["cycles"] = list(pil.cycles)
    return st


def _counts(directory: Path, ref: Any, seen: list[Any], prefix: str) -> list[dict[str, int]]:
    c = SILController(
        directory, reference=ref, Ts=TS_S, extra_flags=(f"-D{prefix.upper()}_COUNT_OPS",)
    )
    c.op_counts(reset=True)
    out = []
    for t, y, r in seen:
        c.compute(t, y, r)
        out.append(c.op_counts(reset=True))
    return out


def _where(st: dict[str, Any], ops: list[dict[str, int]], expf_cycles: float, nj: int) -> str:
    """Shares of the median tick: expf (probe x calls) and the TS inverse (regression)."""
    cyc = np.asarray(st["cycles"], dtype=float)
    if not ops or not ops[0]:
        return "—"
    n_exp = np.array([o["expf"] for o in ops], dtype=float)
    share_exp = float(np.median(n_exp * expf_cycles / cyc))
    n_map = np.array([o["map"] for o in ops], dtype=float)
    text = f"expf (every call) {100 * share_exp:.0f} %"
    if np.ptp(n_map) > 0:
        b = float(np.polyfit(n_map, cyc, 1)[0])  # cycles per TS-firing evaluation
        inv = float(np.median(b * (n_map - nj) / cyc))
        text += (
            f"; TS inverse (its firing evaluations, their expf included) {100 * inv:.0f} % "
            f"({b:.0f} cycles per evaluation)"
        )
    return text


def _twin_rmse(directory: Path, name: str) -> tuple[float, float]:
    """Second-lap joint RMSE (deg) of the SIL export over two laps (default stages)."""
    spec = RunSpec(controller=name, sil=str(directory), duration=2 * LAP_S)
    res = run_spec(spec)
    if not res.ok:
        raise SystemExit(f"SIL run of {directory} failed: {res.reason}")
    assert res.metrics is not None
    v = res.metrics["joint_rmse_deg"]
    return float(v["q1"]), float(v["q12"])


def pil_tables(args: argparse.Namespace) -> None:
    """Item 5 of the module docstring: measured cycles on both targets."""
    from controllers.export.targets import TARGETS, install_hint, require

    for t in TARGETS.values():
        try:
            require(t.name, pil=True)
        except Exception as exc:
            raise SystemExit(f"{exc}\n(install: {install_hint(t)}; or run with --no-pil)") from None
    with tempfile.TemporaryDirectory(prefix="bench_pil_") as tmp:
        root = Path(tmp)
        laps: dict[str, Any] = {}
        rows = _target_rows(root, laps)
        base, variants, seen = _avr_variants(root, laps)
    _print_target_rows(rows, seen)
    _print_variants(base, variants)


def _target_rows(root: Path, laps: dict[str, Any]) -> list[dict[str, Any]]:
    """Every controller of TARGET_CASES on every target: cycles, probes, sizes."""
    from controllers.export.pil import PILController
    from controllers.export.targets import TARGETS

    rows: list[dict[str, Any]] = []
    for name, fx in TARGET_CASES:
        if name not in laps:
            laps[name] = _lap_inputs(name)
        spec, seen, ref = laps[name]
        label = name + (" (fixed point)" if fx else "")
        for target in TARGETS:
            d = root / f"{target}_{name}_{int(fx)}"
            res = export_controller(name, d, fixed_point=fx, measure=False, target=target)
            _, py, _ = build_parts(spec)
            pil = PILController(res.directory, reference=ref, Ts=spec.Ts)
            expf_cycles = pil.probe("expf")
            st = _replay(pil, seen, py)
            ops = _counts(res.directory, ref, seen, res.prefix) if not fx else []
            row: dict[str, Any] = {
                "name": label,
                "target": target,
                "stats": st,
                "expf": expf_cycles,
                "where": _where(st, ops, expf_cycles, 2),
            }
            m = json.loads(res.manifest.read_text())
            if m["kind"] == "pdc" and m["parameters"]["ff_state"] != "none":
                far = PILController(res.directory, reference=_Far(ref), Ts=spec.Ts)
                row["worst"] = _replay(far, seen[:10])
                far.close()
            row["sizes"] = m["target_measurement"]
            pil.close()
            rows.append(row)
            print(f"  measured {label} on {target}", flush=True)
    return rows


def _avr_variants(root: Path, laps: dict[str, Any]) -> tuple[Any, list[Any], list[Any]]:
    """Cheaper PDC variants for the AVR, with their accuracy cost in the twin."""
    from controllers.export.pil import PILController

    spec, seen, ref = laps["pdc"]
    base_dir = root / "host_pdc"
    export_controller("pdc", base_dir, measure=False)
    base = _twin_rmse(base_dir, "pdc")
    variants: list[tuple[str, dict[str, Any], tuple[float, float]]] = []
    for label, opts in AVR_VARIANTS:
        d = root / f"avr_{len(variants)}"
        res = export_controller("pdc", d, measure=False, target="atmega2560", **opts)
        _, py, _ = build_parts(spec)
        pil = PILController(res.directory, reference=ref, Ts=spec.Ts)
        st = _replay(pil, seen, py)
        pil.close()
        hd = root / f"host_{len(variants)}"
        export_controller("pdc", hd, measure=False, **opts)
        variants.append((label, st, _twin_rmse(hd, "pdc")))
    return base, variants, seen


def _print_target_rows(rows: list[dict[str, Any]], seen: list[Any]) -> None:
    """The target tables: cycles and fit, the expf probe, sizes."""
    from controllers.export.pil import M4F_CPI, M4F_CPI_RANGE
    from controllers.export.targets import TARGETS

    print(
        f"\nmeasured on the targets (PIL; one lap of {len(seen)} ticks replayed; "
        f"Ts = {1e3 * TS_S:g} ms; AVR: simavr, exact cycles at 16 MHz; M4F: QEMU instructions "
        f"x CPI {M4F_CPI:g} (interval {M4F_CPI_RANGE[0]:g}-{M4F_CPI_RANGE[1]:g}) at 72 MHz):"
    )
    print(
        "| controller | target | cycles / tick, median / max | time, median / max | "
        f"% of Ts, max | worst case (no-root fallback) | fits {1e3 * TS_S:g} ms? | where the "
        "time goes (median tick) | duty vs Python, max | PIL wall s per simulated s |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        st, hz = r["stats"], r["stats"]["clock_hz"]
        w = r.get("worst")
        top = st["cycles_max"] * (
            M4F_CPI_RANGE[1] / M4F_CPI if r["target"] != "atmega2560" else 1.0
        )
        worst = "—"
        if w:
            worst = f"{w['cycles_max']:,.0f} ({100 * w['cycles_max'] / hz / TS_S:.1f} %)"
        fits = "yes" if top / hz < TS_S else "**no**"
        if fits == "yes":
            fits += f", {100 * (1 - top / hz / TS_S):.0f} % margin"
        print(
            f"| {r['name']} | {r['target']} | {st['cycles_median']:,.0f} / "
            f"{st['cycles_max']:,.0f} | {1e3 * st['time_median_s']:.3f} / "
            f"{1e3 * st['time_max_s']:.3f} ms | {100 * st['share_of_Ts_max']:.2f} % | {worst} | "
            f"{fits} | {r['where']} | {st['duty_max_diff']:g} | "
            f"{st['emulator_wall_s_per_simulated_s']:.2f} |"
        )
    print(
        "\nexpf, one call (firmware probe, mean of 64 on [-16, 0)): "
        + "; ".join(
            f"{t}: {r['expf']:.0f} cycles" for t in TARGETS for r in rows[:2] if r["target"] == t
        )
    )
    print(
        "\nsizes on the targets (object of the controller; firmware = PIL main + controller + "
        "libm):"
    )
    print(
        "| controller | target | code (B) | const (B) | stack of step (B) | PIL stack "
        "high-water (B) | firmware flash (B) |"
    )
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        z = r["sizes"]
        print(
            f"| {r['name']} | {r['target']} | {z['object']['text']} | {z['object']['rodata']} "
            f"| {z['stack_step_bytes']} | {r['stats']['stack_high_water_bytes']} | "
            f"{z['firmware']['flash_bytes']} |"
        )


def _print_variants(base: tuple[float, float], variants: list[Any]) -> None:
    """The AVR variants' table."""
    print(
        f"\ncheaper PDC variants on the ATmega2560 (16 MHz), accuracy in the twin (SIL, two "
        f"laps, second-lap joint RMSE; the full export: q1 {base[0]:.4f}, q12 {base[1]:.4f} "
        "deg):"
    )
    print(
        f"| variant | cycles / tick, median / max | % of Ts, max | fits {1e3 * TS_S:g} ms? | duty "
        "vs the Python law, max (counts) | joint RMSE q1 / q12 (deg) | ΔRMSE q1 / q12 (deg) |"
    )
    print("|---|---|---|---|---|---|---|")
    for label, st, (q1, q12) in variants:
        fits = "yes" if st["share_of_Ts_max"] < 1 else "**no**"
        print(
            f"| {label} | {st['cycles_median']:,.0f} / {st['cycles_max']:,.0f} | "
            f"{100 * st['share_of_Ts_max']:.1f} % | {fits} | {st['duty_max_diff']:g} | "
            f"{q1:.4f} / {q12:.4f} | {q1 - base[0]:+.4f} / {q12 - base[1]:+.4f} |"
        )


#: The supervisor's recorded runs: (label, spec fields).  The spasm at 0.6 s: at Ts = 0.025 s one
#: at 0.5 s trips emf_plausibility first (a sensor cause: shorted stop, no yield).
SUPERVISOR_CASES: tuple[tuple[str, dict[str, Any]], ...] = (
    ("one lap, armed (no fault)", {"supervisor": {}, "duration": LAP_S}),
    (
        "patient spasm, the default supervisor (cause-aware: yield, stop)",
        {
            "supervisor": {},
            "duration": 2.5,
            "faults": [
                {
                    "kind": "patient_spasm",
                    "start": 0.6,
                    "joint": "all",
                    "muscles": "flexors",
                    "level": 0.5,
                }
            ],
            "patient": True,
        },
    ),
)


def _supervisor_recording(fields: dict[str, Any]) -> tuple[RunSpec, Any]:
    """Run the Python supervisor recording (controllers.export.sil_supervisor) on a case."""
    from controllers.export.sil_supervisor import RecordingSupervisor
    from experiments.fault_campaign import with_patient
    from twin.supervisor import Supervisor

    f = dict(fields)
    twin: dict[str, Any] = {"payload": {"mass": 1.5}}
    if f.pop("patient", False):
        twin = with_patient(twin, "relaxed")
    spec = RunSpec(controller="pdc", twin=twin, seed=7, **f)
    plant, ctrl, ref = build_parts(spec)
    stages = [
        RecordingSupervisor.like(s) if type(s) is Supervisor else s for s in build_stages(spec)
    ]
    run_closed_loop(plant, ctrl, ref, duration=spec.duration, Ts=spec.Ts, stages=stages)
    rec = next(s for s in stages if isinstance(s, RecordingSupervisor))
    return spec, rec


def _same_trips(events: list[Any], outs: list[dict[str, Any]]) -> int:
    """Calls where the C unit's state, reason, cause or override differ from Python's."""
    return sum(
        1
        for e, o in zip(events, outs, strict=True)
        if e.kind == "instant"
        and any(int(e.outputs[k]) != int(o[k]) for k in ("state", "reason", "cause", "override"))
    )


def supervisor_table() -> None:
    """Item 6 of the module docstring: the supervisor's C unit on both targets."""
    from controllers.export.pil_supervisor import PILSupervisor
    from controllers.export.sil_supervisor import replay
    from controllers.export.supervisor import export_supervisor
    from controllers.export.targets import TARGETS, install_hint, require
    from twin.supervisor import SupervisorConfig

    for t in TARGETS.values():
        try:
            require(t.name, pil=True)
        except Exception as exc:
            raise SystemExit(f"{exc}\n(install: {install_hint(t)})") from None
    rows: list[Any] = []
    with tempfile.TemporaryDirectory(prefix="bench_sv_") as tmp:
        for label, fields in SUPERVISOR_CASES:
            spec, rec = _supervisor_recording(fields)
            for target in TARGETS:
                d = Path(tmp) / f"{target}_{len(rows)}"
                cfg = SupervisorConfig.from_dict(dict(fields["supervisor"]))
                export_supervisor(cfg, d, Ts=spec.Ts, measure=False, target=target)
                pil = PILSupervisor(d)
                t0 = time.perf_counter()
                outs = replay(rec.events, pil)
                wall = time.perf_counter() - t0
                st = pil.statistics()
                pil.close()
                m = json.loads((d / "manifest.json").read_text())
                rows.append((label, target, st, _same_trips(rec.events, outs), wall, spec, m))
                print(f"  measured the supervisor ({label}) on {target}", flush=True)
    _print_supervisor_table(rows)


def _print_supervisor_table(rows: list[Any]) -> None:
    from controllers.export.pil import M4F_CPI, M4F_CPI_RANGE

    print(
        f"\nthe supervisor's C unit on the targets (PIL; the Python supervisor's inputs "
        f"replayed; Ts = {1e3 * TS_S:g} ms; AVR: simavr, exact cycles at 16 MHz; M4F: QEMU "
        f"instructions x CPI {M4F_CPI:g}, % at the interval's top {M4F_CPI_RANGE[1]:g}):"
    )
    print(
        "| case | target | cycles / instant, median / max | time / instant, max | % of its "
        "period, max | command, cycles max | % of Ts per tick, max | fits? | calls unlike "
        "Python | PIL wall (s) |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for label, target, st, diff, wall, spec, _m in rows:
        per_tick = max(1, round(spec.Ts / st["period_s"]))
        top = 1.0 if target == "atmega2560" else M4F_CPI_RANGE[1] / M4F_CPI
        tick = (per_tick * st["cycles_max"] + (st["command_cycles_max"] or 0.0)) * top
        share = tick / st["clock_hz"] / TS_S
        share_p = st["cycles_max"] * top / st["clock_hz"] / st["period_s"]
        fits = "yes" if share_p < 1 else "**no**"
        print(
            f"| {label} | {target} | {st['cycles_median']:,.0f} / {st['cycles_max']:,.0f} | "
            f"{1e3 * st['time_max_s']:.3f} ms | {100 * share_p:.2f} % | "
            f"{st['command_cycles_max']:,.0f} | {100 * share:.2f} % | {fits} | {diff} | "
            f"{wall:.2f} |"
        )
    print("\nsizes of the supervisor unit on the targets:")
    print(
        "| target | code (B) | const (B) | stack of instant (B) | PIL stack high-water (B) | "
        "firmware flash / RAM (B) |"
    )
    print("|---|---|---|---|---|---|")
    seen = set()
    for _label, target, st, _d, _w, _s, m in rows:
        if target in seen:
            continue
        seen.add(target)
        z = m["target_measurement"]
        print(
            f"| {target} | {z['object']['text']} | {z['object']['rodata']} | "
            f"{z['stack_step_bytes']} | {st['stack_high_water_bytes']} | "
            f"{z['firmware']['flash_bytes']} / {z['firmware']['ram_bytes']} |"
        )


if __name__ == "__main__":
    main()
