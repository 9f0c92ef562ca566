"""GWO campaigns of the article: Table 5 (E1) and Table 7 (E2), alone or overlapped."""

from __future__ import annotations

import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from controllers.ackermann import rule_gains
from controllers.gwo import grey_wolf
from controllers.pdc import ts_arrays
from controllers.stability import common_lyapunov
from experiments.plots import plot_convergence
from experiments.tuning.costs import e1_cost, e2_cost
from experiments.tuning.pool import TwinRunner, worker_count
from experiments.tuning.protocol import ARTICLE_TABLE5, ARTICLE_TABLE7, TuningProtocol
from experiments.tuning.report import (
    article_row,
    format_number,
    lyap_detail,
    lyap_text,
    protocol_text,
    simulation_text,
    write_table,
)
from identification.ts_model import TSModel
from twin.record import atomic_write_text


# ---------------------------------------------------------------------------- campaigns
def _gwo_runs(cost, dim: int, protocol: TuningProtocol, progress: bool, tag: str, on_result):
    results = []
    for i, (iters, agents) in enumerate(protocol.settings, start=1):
        t0 = time.perf_counter()
        res = grey_wolf(
            cost,
            dim=dim,
            lower=protocol.bounds[0],
            upper=protocol.bounds[1],
            n_agents=agents,
            n_iter=iters,
            seed=protocol.seed + i,
            progress=progress,
            desc=f"{tag} test {i} ({iters} it x {agents} ag)",
        )
        results.append((i, iters, agents, res, time.perf_counter() - t0, on_result(res)))
    return results


def run_table5(
    out: Path | None,
    protocol: TuningProtocol | None = None,
    *,
    model: TSModel | None = None,
    progress: bool = False,
    workers: int | None = None,
) -> dict[str, Any]:
    """E1: GWO over 16 shared poles for the five settings, then RMS_SIMU on the bench twin.

    Returns the rows (and writes ``table5.{md,csv,json}`` into ``out`` when given).
    """
    with TwinRunner(worker_count(workers)) as runner:
        return _table5(out, protocol, model, progress, runner)()


def _table5(out, protocol, model, progress, runner: TwinRunner):
    """Run E1's GWO, submitting each twin run as its gains appear; return ``finish()``."""
    protocol = TuningProtocol() if protocol is None else protocol
    model = TSModel.article() if model is None else model
    t_all = time.perf_counter()
    ts = ts_arrays(model)
    runs = _gwo_runs(
        e1_cost(model, protocol),
        2 * ts.n_rules,
        protocol,
        progress,
        "E1",
        lambda r: runner.submit(("bench", rule_gains(ts.A, ts.B, r.x), protocol, None)),
    )
    t_gwo = time.perf_counter() - t_all
    return lambda: _table5_finish(out, protocol, ts, runs, t_all, t_gwo)


def _table5_finish(out, protocol, ts, runs, t_all, t_gwo) -> dict[str, Any]:
    sims = [r[-1]() for r in runs]
    header = [
        "Test",
        "Iterations",
        "Agents",
        "Bounds",
        "RMS1_GWO",
        "RMS1_SIMU",
        "article RMS1_GWO",
        "article RMS1_SIMU",
        "Tanaka-Wang LMIs",
    ]
    rows, detail = [], []
    for (i, iters, agents, res, wall, _), sim in zip(runs, sims, strict=True):
        art = article_row(ARTICLE_TABLE5, i, 2)
        simu = sim["rmse_deg"]["q1"]
        K = rule_gains(ts.A, ts.B, res.x)
        lyap = common_lyapunov(ts.A, ts.B, K)
        rows.append(
            [
                i,
                iters,
                agents,
                f"[{protocol.bounds[0]}, {protocol.bounds[1]}]",
                format_number(res.cost),
                simulation_text(sim, "q1"),
                format_number(art[0]),
                format_number(art[1]),
                lyap_text(lyap),
            ]
        )
        detail.append(
            {
                "lyapunov": lyap_detail(lyap),
                "test": i,
                "iterations": iters,
                "agents": agents,
                "seed": res.seed,
                "rms_gwo": res.cost,
                "rms_simu": simu,
                "simu": sim,
                "gwo_wall_s": wall,
                "poles": res.x.reshape(-1, 2),
                "gains": K,
                "history": res.history,
                "n_evals": res.n_evals,
            }
        )
    return _campaign_output(
        out,
        "table5",
        protocol,
        header,
        rows,
        detail,
        t_all,
        t_gwo,
        title=f"E1 (Table 5), law {protocol.law}",
    )


def _campaign_output(out, stem, protocol, header, rows, detail, t_all, t_gwo, *, title):
    """A campaign's data; into ``out`` (when given) its table, convergence plot and protocol."""
    data = {
        "protocol": asdict(protocol),
        "rows": detail,
        "gwo_wall_s": t_gwo,
        "total_wall_s": time.perf_counter() - t_all,
    }
    md = write_table(out, stem, header, rows, data)
    if out is not None:
        plot_convergence(detail, Path(out) / f"{stem}_convergence.png", title=title)
        atomic_write_text(Path(out) / f"{stem}_protocol.txt", protocol_text(protocol))
    data["markdown"] = md
    return data


def run_table7(
    out: Path | None,
    protocol: TuningProtocol | None = None,
    *,
    model: TSModel | None = None,
    progress: bool = False,
    workers: int | None = None,
) -> dict[str, Any]:
    """E2: GWO over 32 per-actuator poles, then RMS_SIMU on the coupled twin (Table 7)."""
    with TwinRunner(worker_count(workers)) as runner:
        return _table7(out, protocol, model, progress, runner)()


def _table7(out, protocol, model, progress, runner: TwinRunner):
    """Run E2's GWO, submitting each twin run as its gains appear; return ``finish()``."""
    protocol = TuningProtocol() if protocol is None else protocol
    model = TSModel.article() if model is None else model
    t_all = time.perf_counter()
    ts = ts_arrays(model)
    d = 2 * ts.n_rules

    def gains(x: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.stack([rule_gains(ts.A, ts.B, x[:d]), rule_gains(ts.A, ts.B, x[d:])])

    runs = _gwo_runs(
        e2_cost(model, protocol),
        2 * d,
        protocol,
        progress,
        "E2",
        lambda r: runner.submit(("coupled", gains(r.x), protocol, None)),
    )
    t_gwo = time.perf_counter() - t_all
    return lambda: _table7_finish(out, protocol, model, ts, gains, runs, t_all, t_gwo)


def _table7_finish(out, protocol, model, ts, gains, runs, t_all, t_gwo) -> dict[str, Any]:
    d = 2 * ts.n_rules
    per_joint = e2_cost(model, protocol, per_joint=True)
    sims = [r[-1]() for r in runs]
    header = [
        "Test",
        "Iterations",
        "Agents",
        "Bounds",
        "RMS1_GWO",
        "RMS1_SIMU",
        "RMS2_GWO",
        "RMS2_SIMU",
        "article RMS1_GWO",
        "article RMS1_SIMU",
        "article RMS2_GWO",
        "article RMS2_SIMU",
        "Tanaka-Wang LMIs (q1; q12)",
    ]
    rows, detail = [], []
    for (i, iters, agents, res, wall, _), sim in zip(runs, sims, strict=True):
        art = article_row(ARTICLE_TABLE7, i, 4)
        g1, g2 = per_joint(res.x[None])[0]
        s1, s2 = sim["rmse_deg"]["q1"], sim["rmse_deg"]["q12"]
        G = gains(res.x)
        lyaps = [common_lyapunov(ts.A, ts.B, G[j]) for j in range(2)]
        rows.append(
            [
                i,
                iters,
                agents,
                f"[{protocol.bounds[0]}, {protocol.bounds[1]}]",
                format_number(g1),
                simulation_text(sim, "q1"),
                format_number(g2),
                simulation_text(sim, "q12"),
                *map(format_number, art),
                "; ".join(lyap_text(x) for x in lyaps),
            ]
        )
        detail.append(
            {
                "lyapunov": [lyap_detail(x) for x in lyaps],
                "test": i,
                "iterations": iters,
                "agents": agents,
                "seed": res.seed,
                "rms1_gwo": g1,
                "rms2_gwo": g2,
                "rms1_simu": s1,
                "rms2_simu": s2,
                "simu": sim,
                "gwo_wall_s": wall,
                "poles_q1": res.x[:d].reshape(-1, 2),
                "poles_q12": res.x[d:].reshape(-1, 2),
                "gains": G,
                "history": res.history,
                "n_evals": res.n_evals,
            }
        )
    return _campaign_output(
        out,
        "table7",
        protocol,
        header,
        rows,
        detail,
        t_all,
        t_gwo,
        title=f"E2 (Table 7), law {protocol.law}, RMS1 + RMS2",
    )


def run_campaign(
    out: Path | None,
    protocol: TuningProtocol | None = None,
    *,
    model: TSModel | None = None,
    progress: bool = False,
    workers: int | None = None,
) -> dict[str, Any]:
    """Tables 5 and 7 together, sharing one process pool: the twin runs of each setting start as
    soon as its GWO has finished and overlap the remaining GWO work.

    Returns ``{"table5": ..., "table7": ..., "wall_s": ...}``.
    """
    t0 = time.perf_counter()
    with TwinRunner(worker_count(workers)) as runner:
        f5 = _table5(out, protocol, model, progress, runner)
        f7 = _table7(out, protocol, model, progress, runner)
        d5, d7 = f5(), f7()
    return {"table5": d5, "table7": d7, "wall_s": time.perf_counter() - t0}
