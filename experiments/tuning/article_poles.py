"""The article's own poles (Tables 6 and 8): gains vs the printed blocks, stability, runs."""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from controllers.ackermann import rule_gains
from controllers.pdc import ts_arrays
from controllers.stability import common_lyapunov, pair_eigenvalues, pdc_synthesis
from experiments.reports import csv_table, jsonable, markdown_table
from experiments.tuning.costs import e1_cost, e2_cost
from experiments.tuning.pool import run_twin_jobs, worker_count
from experiments.tuning.protocol import TuningProtocol
from experiments.tuning.report import format_number, protocol_text, simulation_text
from identification.reconstruction import load_printed
from identification.ts_model import TSModel
from twin.record import atomic_write_text

# ---------------------------------------------------------------------------- article poles
#: A printed block "matches" a pole set when every |gain| is within this of the printed value
#: (the printed gains have 3 decimals; the consequents' 4-digit rounding moves gains by < 0.01).
BLOCK_MATCH_TOL: float = 0.01
#: Pole sets of Tables 6 and 8 and the scene each was used on.
POLE_SETS: dict[str, str] = {"table6": "bench", "table8_q1": "coupled", "table8_q2": "coupled"}


def run_article_poles(
    out: Path | None,
    protocol: TuningProtocol | None = None,
    *,
    model: TSModel | None = None,
    workers: int | None = None,
) -> dict[str, Any]:
    """Gains of the article's pole tables, matched to the printed gain blocks, checked and run.

    For each pole set (Table 6, Table 8 q1, Table 8 q2): Ackermann gains (closed form, checked
    against ``control.acker``), the printed block whose magnitudes they match (max abs
    difference), the pair-eigenvalue radius and the common-Lyapunov LMI verdict.  Then runs:
    Table 6 on the TS model and the bench twin (E1 protocol), Table 8 (q1 and q12 gains) on the
    TS models of the two joints and on the coupled twin (E2 protocol), with both PDC laws.
    """
    protocol = TuningProtocol() if protocol is None else protocol
    model = TSModel.article() if model is None else model
    workers = worker_count(workers)
    ts = ts_arrays(model)
    printed = load_printed()
    poles = {k: np.asarray(printed["poles"][k], dtype=float) for k in POLE_SETS}
    blocks = {
        k: np.asarray(v, dtype=float).reshape(-1, 2) for k, v in printed["gain_blocks"].items()
    }
    gain_rows, gdetail = _gain_table(ts, poles, blocks)
    run_rows, rdetail = _pole_runs(model, ts, poles, protocol, workers)
    synth_rows, sdetail = _synthesis_table(ts)
    gh = [
        "Pole set",
        "Matching printed block",
        "max abs diff",
        "closed form vs control.acker",
        "max radius G_ii",
        "max radius G_ij",
        "Tanaka-Wang LMIs (sufficient)",
    ]
    rh = [
        "Poles",
        "Law",
        "RMS1 on TS model",
        "RMS1 on twin",
        "RMS2 on TS model",
        "RMS2 on twin",
        "article",
    ]
    sh = ["PDC LMI synthesis on", "solver status", "gains passing Tanaka-Wang exist"]
    data = {"protocol": asdict(protocol), "gains": gdetail, "runs": rdetail, "synthesis": sdetail}
    md = (
        markdown_table(gh, gain_rows)
        + "\n"
        + markdown_table(rh, run_rows)
        + "\n"
        + markdown_table(sh, synth_rows)
    )
    if out is not None:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        atomic_write_text(out / "article_poles_gains.csv", csv_table(gh, gain_rows))
        atomic_write_text(out / "article_poles_runs.csv", csv_table(rh, run_rows))
        atomic_write_text(out / "article_poles.md", protocol_text(protocol) + "\n" + md)
        atomic_write_text(out / "article_poles.json", json.dumps(data, indent=2, default=jsonable))
    data["markdown"] = md
    return data


def _gain_table(
    ts: Any, poles: dict[str, NDArray[np.float64]], blocks: dict[str, NDArray[np.float64]]
) -> tuple[list[list[str]], dict[str, Any]]:
    """Per pole set: its Ackermann gains (closed form vs ``control.acker``), the printed block
    they match, the pair-eigenvalue radii and the common-Lyapunov verdict (rows, detail)."""
    gain_rows, gdetail = [], {}
    for name, p in poles.items():
        K = rule_gains(ts.A, ts.B, p)
        K_ctrl = rule_gains(ts.A, ts.B, p, method="control")
        diffs = {b: float(np.abs(np.abs(K) - blk).max()) for b, blk in blocks.items()}
        best = min(diffs, key=diffs.__getitem__)
        lyap = common_lyapunov(ts.A, ts.B, K)
        eig = pair_eigenvalues(ts.A, ts.B, K)
        gain_rows.append(
            [
                name,
                best if diffs[best] < BLOCK_MATCH_TOL else f"none (closest: {best})",
                f"{diffs[best]:.4f}",
                f"{float(np.abs(K - K_ctrl).max()):.1e}",
                f"{lyap.diag_radius:.4f}",
                f"{lyap.max_pair_radius:.2f}",
                "proven" if lyap.proven else f"not proven ({lyap.status})",
            ]
        )
        gdetail[name] = {
            "poles": p,
            "gains": K,
            "block_max_abs_diff": diffs,
            "best_block": best,
            "lyapunov": {"proven": lyap.proven, "status": lyap.status, "messages": lyap.messages},
            "pair_spectral_radius": np.abs(eig).max(axis=-1),
        }
    return gain_rows, gdetail


def _pole_runs(
    model: TSModel,
    ts: Any,
    poles: dict[str, NDArray[np.float64]],
    protocol: TuningProtocol,
    workers: int,
) -> tuple[list[list[str]], list[dict[str, Any]]]:
    """The printed poles run with both PDC laws: Table 6 on the TS model and the bench twin
    (E1), the two readings of Table 8's two-actuator gains on the TS models and the coupled
    twin (E2); RMS, deg (rows, detail)."""
    K6 = rule_gains(ts.A, ts.B, poles["table6"])
    # two readings of the two-actuator gains: Table 8's two columns, or the two printed blocks
    # after Table 8 ("gains for joint q1" = Table 6's poles, "for joint q2" = Table 8 q2)
    e2_sets = {
        "Table 8 q1 + q2 (E2)": ("table8_q1", "table8_q2"),
        "printed blocks: Table 6 + Table 8 q2 (E2)": ("table6", "table8_q2"),
    }
    K2 = {
        k: np.stack([rule_gains(ts.A, ts.B, poles[a]), rule_gains(ts.A, ts.B, poles[b])])
        for k, (a, b) in e2_sets.items()
    }
    run_rows, rdetail = [], []
    laws = ("article", "feedforward")
    jobs: list[tuple[str, Any, TuningProtocol, str | None]] = []
    for law in laws:
        jobs.append(("bench", K6, protocol, law))
        jobs.extend(("coupled", K2[k], protocol, law) for k in e2_sets)
    sims = iter(run_twin_jobs(jobs, workers))
    for law in laws:
        lp = TuningProtocol(**{**asdict(protocol), "law": law})
        x6 = poles["table6"].reshape(1, -1)
        gwo6 = float(e1_cost(model, lp)(x6)[0])
        s6 = next(sims)
        run_rows.append(
            [
                "Table 6 (E1)",
                law,
                format_number(gwo6),
                simulation_text(s6, "q1"),
                "",
                "",
                "0.7578 (sim.) / 0.3979 (hardware)",
            ]
        )
        entry: dict[str, Any] = {"law": law, "table6": {"rms_gwo": gwo6, "simu": s6}}
        for label, (a, b) in e2_sets.items():
            x2 = np.concatenate([poles[a].ravel(), poles[b].ravel()])[None]
            g1, g2 = e2_cost(model, lp, per_joint=True)(x2)[0]
            s2 = next(sims)
            run_rows.append(
                [
                    label,
                    law,
                    format_number(g1),
                    simulation_text(s2, "q1"),
                    format_number(g2),
                    simulation_text(s2, "q12"),
                    "2.7817 / 5.1978",
                ]
            )
            entry[label] = {"poles": [a, b], "rms1_gwo": g1, "rms2_gwo": g2, "simu": s2}
        rdetail.append(entry)
    return run_rows, rdetail


def _synthesis_table(ts: Any) -> tuple[list[list[str]], dict[str, Any]]:
    """Can ANY PDC gain set be certified on this model?  LMI synthesis on the model and on
    subsets of its rules (rows, detail)."""
    synth_rows, sdetail = [], {}
    subsets = (
        ("all 8 rules", list(range(ts.n_rules))),
        ("rules 1-4 (theta Neg)", [0, 1, 2, 3]),
        ("rules 5-8 (theta Pos)", [4, 5, 6, 7]),
        ("rules 1, 2", [0, 1]),
    )
    for label, idx in subsets:
        if max(idx) >= ts.n_rules:
            continue
        status, Ks = pdc_synthesis(ts.A[idx], ts.B[idx])
        synth_rows.append([label, status, "yes" if Ks is not None else "no"])
        sdetail[label] = {"status": status, "gains": Ks}
    return synth_rows, sdetail
