"""Identification campaigns: the article's Table 3 re-run on the twin, and calibration of the twin.

``run_table3``: a 1 275-sample PWM staircase (§4.1, Fig. 12) drives a plant (the bench twin by
default, or the article's own TS model); the 8 ANFIS configurations of Table 3 are trained on the
NARX regressors (Gaussian MFs, linear consequents, 10 000 epochs as in the article) and their
training RMSE (the number MATLAB's Neuro-Fuzzy Designer reports, in deg) is tabulated beside the
article's.  A second staircase (another seed) gives checking RMSE and free-run fit %.

``run_calibration``: fit the bench twin's motor, friction and driver parameters to a CSV log or to
the article's TS model driven by the same kind of staircase (the only record of the real actuator);
report values with 95 % intervals and fit %, and write the calibrated config.
"""

from __future__ import annotations

import csv
import io
import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from experiments import plots
from experiments.reports import markdown_table
from identification.anfis import AnfisOptions, train_anfis
from identification.arx import fit_percent, identify_arx, narx_k_step, narx_regressors, rmse
from identification.calibration import DEFAULT_FIT, calibrate, simulate_bench
from identification.data_io import IOData, load_io_csv, save_io_csv
from identification.excitation import staircase
from identification.ts_model import TSModel
from twin.constants import ARTICLE_TS_ASSUMED_S
from twin.errors import ConfigError
from twin.record import atomic_write_text


@dataclass(frozen=True)
class Table3Row:
    """One configuration of the article's Table 3."""

    inputs: tuple[str, ...]
    n_mf: tuple[int, ...]
    article_rmse: float

    @property
    def label(self) -> str:
        """Article-style label of the learning data."""
        names = {"theta_k": "θ(k)", "theta_km1": "θ(k−1)", "u_k": "u(k)"}
        return ", ".join(names[n] for n in self.inputs)


#: Horizon (samples) of the k-step-ahead fit reported beside the one-step RMSE (1 s at 0.05 s).
K_STEP = 20
TWO = ("theta_k", "u_k")
THREE = ("theta_k", "theta_km1", "u_k")
#: Table 3 of the article (Gaussian MFs, linear outputs, 10 000 epochs, 1 275 points).
TABLE3: tuple[Table3Row, ...] = (
    Table3Row(TWO, (3, 3), 1.6801),
    Table3Row(TWO, (3, 2), 1.7007),
    Table3Row(TWO, (2, 3), 1.729),
    Table3Row(TWO, (2, 2), 1.7414),
    Table3Row(THREE, (3, 3, 3), 0.26446),
    Table3Row(THREE, (3, 3, 2), 0.28177),
    Table3Row(THREE, (3, 2, 2), 0.31008),
    Table3Row(THREE, (2, 2, 2), 0.31842),
)


def excite(plant: str, u: np.ndarray, Ts: float, seed_name: str) -> IOData:
    """Drive ``plant`` ("bench" twin or "article" TS model) open loop with ``u``."""
    if plant == "bench":
        return simulate_bench(u, Ts, name=f"bench:{seed_name}")
    if plant == "article":
        theta = TSModel.article().simulate(u, 0.0)[:-1]  # theta(k) before u(k)
        return IOData.from_article_units(np.arange(u.size) * Ts, u, theta, f"article:{seed_name}")
    raise ConfigError(f"unknown plant {plant!r}; valid: 'bench', 'article'")


def _regressors(data: IOData, inputs: tuple[str, ...]):
    ny = 2 if "theta_km1" in inputs else 1
    X, y, names = narx_regressors(data.y_deg, data.u, ny=ny, nu=1)
    assert names == inputs, (names, inputs)
    return X, y


def run_table3(
    out: Path,
    *,
    plant: str = "bench",
    epochs: int = 10_000,
    n: int = 1275,
    Ts: float = ARTICLE_TS_ASSUMED_S,
    seed: int = 0,
    plots: bool = True,
    log: Any = print,
) -> dict[str, Any]:
    """Re-run Table 3 on ``plant``; write the table, models, data and figures into ``out``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    u_trn = staircase(n, Ts, seed=seed)
    u_chk = staircase(n, Ts, seed=seed + 1)
    trn = excite(plant, u_trn, Ts, f"seed{seed}")
    chk = excite(plant, u_chk, Ts, f"seed{seed + 1}")
    save_io_csv(out / "excitation_training.csv", trn)
    save_io_csv(out / "excitation_checking.csv", chk)
    rows = []
    models: dict[str, TSModel] = {}
    for row in TABLE3:
        key, m, rec = _table3_model(out, row, trn, chk, plant=plant, epochs=epochs, Ts=Ts)
        models[key] = m
        rows.append(rec)
        log(
            f"  {row.label:<22} MF {rec['mf_per_input']:<8} rules {m.n_rules:>2}  "
            f"RMSE {rec['rmse_train_deg']:.4f} deg (article {row.article_rmse})  "
            f"check {rec['rmse_check_deg']:.4f}  {K_STEP}-step fit "
            f"{percent_text(rec[f'fit_{K_STEP}step_check_pct'])}  "
            f"free run {percent_text(rec['free_run_fit_check_pct'])}  [{rec['train_s']:.1f} s]"
        )
    summary = {
        "plant": plant,
        "arx_baseline": _arx_baseline(trn, chk, log),
        "Ts": Ts,
        "n_samples": n,
        "epochs": epochs,
        "seed": seed,
        "rows": rows,
        "note": "rmse_train_deg is the training RMSE of the best epoch (what MATLAB reports); "
        "check = one-step RMSE on a second staircase; k-step fit = NRMSE fit % of the "
        "k-step-ahead prediction (MATLAB compare(data, model, k)); free-run fit = the same for "
        "the model run on its own outputs over the whole checking staircase.",
    }
    atomic_write_text(out / "table3.json", json.dumps(summary, indent=2) + "\n")
    atomic_write_text(out / "table3.md", table3_markdown(summary))
    atomic_write_text(out / "table3.csv", table3_csv(rows))
    if plots:
        import matplotlib.pyplot as plt

        for fig in _plot_table3(out, trn, models["3in_2x2x2"]):
            plt.close(fig)
    return summary


def _table3_model(
    out: Path,
    row: Table3Row,
    trn: IOData,
    chk: IOData,
    *,
    plant: str,
    epochs: int,
    Ts: float,
) -> tuple[str, TSModel, dict[str, Any]]:
    """Train one row's ANFIS model on the training staircase, score it on the checking one
    (one-step RMSE, deg; k-step and free-run NRMSE fits, %) and write ``model_<key>.json``.

    Returns
    -------
    key : str
        The model's key, e.g. ``"3in_2x2x2"``.
    model : TSModel
        The trained model.
    rec : dict
        The table's row.
    """
    X, y = _regressors(trn, row.inputs)
    Xc, yc = _regressors(chk, row.inputs)
    t0 = time.perf_counter()
    res = train_anfis(
        X,
        y,
        row.n_mf,
        options=AnfisOptions(epochs=epochs),
        input_names=row.inputs,
        output_name="theta_kp1",
        Ts=Ts,
    )
    wall = time.perf_counter() - t0
    m = res.model
    m.name = f"anfis_{plant}_{'_'.join(map(str, row.n_mf))}"
    m.mf_names = tuple(("Neg", "Pos") if k == 2 else ("Neg", "Zero", "Pos") for k in row.n_mf)
    key = f"{len(row.inputs)}in_" + "x".join(map(str, row.n_mf))
    m.to_json(out / f"model_{key}.json")
    chk_rmse = rmse(yc, m.predict(Xc))
    ny = m.output_order
    sim = m.simulate(chk.u[ny - 1 : -1], chk.y_deg[:ny])
    free_fit = fit_percent(chk.y_deg[ny - 1 :], sim) if np.isfinite(sim).all() else None
    pk = narx_k_step(m, chk.y_deg, chk.u, K_STEP)
    ok = np.isfinite(pk)
    k_fit = fit_percent(chk.y_deg[ok], pk[ok])
    rec = {
        "learning_data": row.label,
        "mf_per_input": ", ".join(map(str, row.n_mf)),
        "rules": m.n_rules,
        "rmse_train_deg": float(res.train_rmse[res.best_epoch]),
        "article_rmse_deg": row.article_rmse,
        "rmse_check_deg": chk_rmse,
        f"fit_{K_STEP}step_check_pct": k_fit,
        "free_run_fit_check_pct": free_fit,
        "best_epoch": res.best_epoch,
        "epochs": len(res.train_rmse),
        "train_s": wall,
        "model_file": f"model_{key}.json",
    }
    return key, m, rec


def _arx_baseline(trn: IOData, chk: IOData, log: Any) -> dict[str, Any]:
    """The linear baseline (Eq. 25): ARX(na=2, nb=1, nk=1), y(k+1) responding to u(k),
    identified on the training staircase, scored on the checking one (RMSE deg, fit %)."""
    arx = identify_arx(trn, chk, 2, 1, 1)
    arx_row = {
        "model": "ARX(na=2, nb=1, nk=1)",
        "a": arx.model.a.tolist(),
        "b": arx.model.b.tolist(),
        "rmse_check_deg": arx.rmse_prediction,
        "fit_check_pct": arx.fit_prediction,
        "free_run_fit_check_pct": arx.fit_simulation,
    }
    log(
        f"  linear ARX(2,1,1): one-step RMSE {arx.rmse_prediction:.4f} deg on the checking data, "
        f"free-run fit {arx.fit_simulation:.1f} %"
    )
    return arx_row


def table3_markdown(summary: dict[str, Any]) -> str:
    """Table 3 beside the article's, as Markdown."""
    header = [
        "learning data",
        "MF/input",
        "rules",
        "RMSE (deg)",
        "article RMSE",
        "checking RMSE",
        f"{K_STEP}-step fit (checking)",
        "free-run fit (checking)",
    ]
    rows = [
        [
            r["learning_data"],
            r["mf_per_input"],
            r["rules"],
            f"{r['rmse_train_deg']:.4f}",
            r["article_rmse_deg"],
            f"{r['rmse_check_deg']:.4f}",
            percent_text(r[f"fit_{K_STEP}step_check_pct"]),
            percent_text(r["free_run_fit_check_pct"]),
        ]
        for r in summary["rows"]
    ]
    lines = [
        f"Table 3 on the {summary['plant']} plant: {summary['n_samples']} samples at "
        f"Ts = {summary['Ts']} s, {summary['epochs']} epochs, Gaussian MFs, linear outputs.",
        "",
        markdown_table(header, rows).rstrip("\n"),
    ]
    arx = summary.get("arx_baseline")
    if arx:
        lines += [
            "",
            f"Linear baseline {arx['model']} (Eq. 25) on the same data: one-step checking RMSE "
            f"{arx['rmse_check_deg']:.4f} deg, free-run fit "
            f"{percent_text(arx['free_run_fit_check_pct'])}.",
        ]
    return "\n".join(lines) + "\n"


def percent_text(v: float | None) -> str:
    if v is None:
        return "diverged"
    return "< −100 %" if v < -100 else f"{v:.1f} %"


def table3_csv(rows: list[dict[str, Any]]) -> str:
    """Table 3 rows as CSV (quoted)."""

    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(rows[0]), quoting=csv.QUOTE_NONNUMERIC)
    w.writeheader()
    w.writerows(rows)
    return buf.getvalue()


def _plot_table3(out: Path, trn: IOData, model: TSModel) -> list[Any]:
    """Fig. 12 (learning data), the memberships (Table 4) and Fig. 14 (surfaces) of ``model``,
    written as PNG; returns the three figures (the caller closes them)."""
    return [
        plots.plot_learning_data(trn, out / "fig12_learning_data.png"),
        plots.plot_memberships(
            model,
            out / "membership_functions.png",
            data=trn,
            title="ANFIS memberships, 3 inputs × 2 MFs (cf. Table 4)",
        ),
        plots.plot_surfaces(
            model,
            trn,
            out / "fig14_surfaces.png",
            title="ANFIS surfaces, 3 inputs × 2 MFs (cf. Fig. 14)",
        ),
    ]


def run_calibration(
    out: Path,
    *,
    csv: Path | None = None,
    from_article: bool = False,
    n: int = 1275,
    Ts: float | None = None,
    ts_bounds: tuple[float, float] | None = None,
    fit: tuple[str, ...] = DEFAULT_FIT,
    seed: int = 0,
    max_iters: int = 30,
    chunk: int | None = 20,
    log: Any = print,
) -> dict[str, Any]:
    """Calibrate the bench twin to a CSV log or to the article's TS model; write the report."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if (csv is None) == (not from_article):
        raise ConfigError("give exactly one of a CSV log or from_article=True")
    if csv is not None:
        data = load_io_csv(csv)
        source = str(csv)
    else:
        ts_nominal = ARTICLE_TS_ASSUMED_S
        u = staircase(n, ts_nominal, seed=seed)
        data = excite("article", u, ts_nominal, f"seed{seed}")
        source = "article TS model (Section 4.1) driven by the staircase"
        if Ts is None and ts_bounds is None:
            Ts = ARTICLE_TS_ASSUMED_S  # the settled estimate (docs/sampling_period.md)
    save_io_csv(out / "calibration_record.csv", data)
    t0 = time.perf_counter()
    res = calibrate(
        data, fit=fit, Ts=Ts, ts_bounds=ts_bounds, max_iters=max_iters, chunk=chunk, log=log
    )
    wall = time.perf_counter() - t0
    res.save_config(out / "calibrated_config.json")
    report = res.to_dict()
    report.update({"source": source, "wall_s": wall})
    atomic_write_text(out / "calibration.json", json.dumps(report, indent=2) + "\n")
    md = calibration_markdown(report)
    atomic_write_text(out / "calibration.md", md)
    log(md)
    _plot_calibration(out, data, res)
    return report


def calibration_markdown(report: dict[str, Any]) -> str:
    """The calibration report as Markdown."""
    units = {
        "motor.motor_constant": "N·m/A (motor shaft)",
        "motor.resistance": "ohm",
        "motor.rotor_inertia": "kg·m²",
        "friction.coulomb": "N·m (output)",
        "friction.viscous": "N·m·s/rad (output)",
        "driver.deadzone": "PWM counts",
    }
    header = ["parameter", "unit", "nominal", "fitted", "95 % half-width"]
    rows = [
        [
            k,
            units.get(k, ""),
            f"{report['nominal'][k]:.5g}",
            f"{v:.5g}",
            f"±{report['ci95'][k]:.2g}",
        ]
        for k, v in report["values"].items()
    ]
    lines = [
        f"Calibration of the bench twin to: {report['source']}",
        "",
        markdown_table(header, rows).rstrip("\n"),
        "",
        f"Ts = {report['Ts']:.4g} s"
        + (" (searched)" if report["ts_search"] else " (from the record)"),
        f"fit over {report['chunk']}-tick windows started from the record: "
        f"{report['fit_percent_windows']:.2f} % (RMSE {report['rmse_deg_windows']:.3f} deg)",
        f"free run over the whole record: {report['fit_percent']:.2f} % "
        f"(RMSE {report['rmse_deg']:.3f} deg); uncalibrated twin: "
        f"{report['fit_percent_nominal']:.2f} % (RMSE {report['rmse_deg_nominal']:.3f} deg)",
    ]
    if report["ts_search"]:
        lines += [
            "",
            "Ts search (s, cost in deg²): "
            + ", ".join(f"{t:.4g}: {c:.4g}" for t, c in report["ts_search"]),
        ]
    return "\n".join(lines) + "\n"


def _plot_calibration(out: Path, data: IOData, res: Any) -> None:
    plots.plot_calibration_fit(
        data, res.y_fit_deg, out / "calibration_fit.png", fit_percent=res.fit_percent, Ts=res.Ts
    )
