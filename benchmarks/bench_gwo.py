"""Benchmark: the GWO's internal-model cost (Table 5, E1) — compiled kernel vs numpy over agents.

Compares, in the same run and on the same packs,

* **kernel** — :func:`controllers.pdc_kernel.pdc_rmse_batch` (numba, ``prange`` over agents);
* **numpy** — the best alternative without a compiler: the same closed loop (PDC law, premise
  with ``u(k−1)``, saturation, TS model as plant) vectorised over the agents with numpy, one
  array step per tick (:func:`numpy_rmse_batch`).

Both score the same packs of 100 agents (Table 5 setting 5's pack size) at the protocol's Ts and
horizon (200 s); medians over ``--repeats`` pack evaluations.  Agreement is checked robustly: the
two implementations round differently, and a saturated agent of this model can be chaotic
(round-off grows), so the check asks the MEDIAN relative difference over finite agents to be
below 1e-9 and reports the largest one, instead of demanding equality on every agent.  Then one
full Table 5 setting-5 GWO (100 iterations × 100 agents) runs on the kernel, and its time is set
against the numpy per-pack time × 100.

Run: ``.venv/bin/python benchmarks/bench_gwo.py [--repeats 3] [--iterations 100]``
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from controllers.ackermann import acker_gain_2x2
from controllers.gwo import grey_wolf
from controllers.pdc import TSArrays, ts_arrays
from controllers.pdc_kernel import pdc_rmse_batch
from experiments.tuning import TuningProtocol, e1_cost
from identification.ts_model import TSModel


def numpy_rmse_batch(
    ts: TSArrays,
    K: np.ndarray,
    ref: np.ndarray,
    *,
    law: str = "article",
    b_min: float = 1e-2,
    umax: float = 255.0,
) -> np.ndarray:
    """RMSE (deg) of the PDC on its TS model for a pack ``K (S, r, 2)``, numpy over agents.

    The same recursion as :func:`controllers.pdc_kernel.pdc_rmse_batch` (premise ``u(k−1)``,
    ``r(k+1)`` = the next reference sample for the feed-forward law).
    """
    S = K.shape[0]
    n = ref.size - 1
    cen, sig, rules = ts.centers, ts.sigmas, ts.rules
    th = np.full(S, ref[0])
    th1 = th.copy()
    u_prev = np.zeros(S)
    r1 = ref[0]
    sse = np.zeros(S)

    def logm(i: int, x: np.ndarray) -> np.ndarray:  # (S, n_mf), max-normalised like the kernel
        z = (x[:, None] - cen[i]) / sig[i]
        lm = -0.5 * z * z
        return lm - lm.max(axis=1, keepdims=True)

    with np.errstate(over="ignore", invalid="ignore"):
        for k in range(n):
            r = ref[k]
            e0, e1 = th - r, th1 - r1
            m0, m1 = logm(0, th), logm(1, th1)
            lw01 = m0[:, rules[:, 0]] + m1[:, rules[:, 1]]
            w = np.exp(lw01 + logm(2, u_prev)[:, rules[:, 2]])
            h = w / w.sum(axis=1, keepdims=True)
            u = -(
                np.einsum("sr,sr->s", h, K[:, :, 0]) * e0
                + np.einsum("sr,sr->s", h, K[:, :, 1]) * e1
            )
            if law == "feedforward":
                bbar = h @ ts.b
                bbar = np.where(np.abs(bbar) < b_min, np.where(bbar >= 0, b_min, -b_min), bbar)
                u = u + (ref[k + 1] - h @ (ts.a1 * r + ts.a2 * r1 + ts.c)) / bbar
            u = np.clip(u, -umax, umax)
            w = np.exp(lw01 + logm(2, u)[:, rules[:, 2]])
            h = w / w.sum(axis=1, keepdims=True)
            y = np.einsum(
                "sr,sr->s", h, ts.a1 * th[:, None] + ts.a2 * th1[:, None] + ts.b * u[:, None] + ts.c
            )
            sse += (th - r) ** 2
            th1, th, r1, u_prev = th, y, r, u
    out = np.sqrt(sse / n)
    return np.where(np.isfinite(out) & (np.abs(th) < 1e6), out, np.inf)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=3, help="pack evaluations timed (median)")
    ap.add_argument("--iterations", type=int, default=100, help="GWO iterations of the full run")
    args = ap.parse_args()

    model = TSModel.article()
    protocol = TuningProtocol()
    ts = ts_arrays(model)
    ref = protocol.samples_deg(protocol.e1_reference(), protocol.n_e1)[:, 0]
    ref = np.ascontiguousarray(ref)
    agents = 100
    rng = np.random.default_rng(0)
    packs = [rng.uniform(*protocol.bounds, (agents, 8, 2)) for _ in range(args.repeats)]
    gains = [acker_gain_2x2(ts.A[None], ts.B[None], P) for P in packs]
    pdc_rmse_batch(ts, gains[0][:3], ref[:10], theta0_deg=float(ref[0]))  # JIT outside timing

    t_k, t_n, diffs = [], [], []
    for K in gains:
        t0 = time.perf_counter()
        fk = pdc_rmse_batch(ts, K, ref, theta0_deg=float(ref[0]), law=protocol.law)
        t_k.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        fn = numpy_rmse_batch(ts, K, ref, law=protocol.law)
        t_n.append(time.perf_counter() - t0)
        ok = np.isfinite(fk) & np.isfinite(fn)
        diffs.append(np.abs(fk[ok] - fn[ok]) / np.maximum(1.0, np.abs(fk[ok])))
    d = np.concatenate(diffs)
    med_k, med_n = statistics.median(t_k), statistics.median(t_n)
    print(f"E1 cost at Ts = {protocol.Ts} s, {protocol.n_e1} ticks, packs of {agents} agents")
    print(f"  kernel (numba prange):       median {med_k * 1e3:9.1f} ms per pack")
    print(f"  numpy vectorised over agents: median {med_n * 1e3:9.1f} ms per pack")
    print(f"  ratio numpy / kernel: {med_n / med_k:.1f}x")
    print(
        f"  agreement: median rel. diff {np.median(d):.1e}, max {d.max():.1e} "
        f"({d.size} finite agents; saturated agents may be chaotic)"
    )
    if not np.median(d) < 1e-9:
        raise SystemExit("kernel and numpy costs disagree in the median: a bug, not round-off")

    cost = e1_cost(model, protocol)
    t0 = time.perf_counter()
    res = grey_wolf(
        cost,
        dim=16,
        lower=protocol.bounds[0],
        upper=protocol.bounds[1],
        n_agents=agents,
        n_iter=args.iterations,
        seed=protocol.seed + 5,
    )
    t_gwo = time.perf_counter() - t0
    print(
        f"\nTable 5 setting 5 GWO ({args.iterations} it x {agents} agents) on the kernel: "
        f"{t_gwo:.1f} s (best RMS1_GWO {res.cost:.4f}); numpy would take about "
        f"{med_n * args.iterations:.0f} s"
    )


if __name__ == "__main__":
    main()
