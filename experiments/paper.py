"""The article's numeric results regenerated beside the printed values: ``rehabtwin paper``.

Sections (each a function of one :class:`PaperContext`, each writing its own
``sections/<name>.json`` so a re-run skips what is finished):

``table3``
    Table 3 (ANFIS configurations) through :func:`experiments.identification_runs.run_table3`.
``tables5_7``
    Tables 5 and 7 (GWO campaigns E1 and E2) through :func:`experiments.tuning.run_campaign`.
``gains6_8``
    The Ackermann gains of Tables 6 and 8's poles against the printed gain blocks
    (:func:`experiments.tuning.run_article_poles`), rule by rule.
``sine``
    §4.3: the 45°, 0.005 Hz sinusoid on the article's TS model and on the bench twin, every
    registered controller, as :class:`experiments.spec.RunSpec` runs.
``ellipse``
    §4.5: the ellipse of Eq. 40 through inverse kinematics, each joint on its own actuator (the TS
    model, and the bench twin), as the article ran it.
``coupled``
    The validation the article deferred: the same controllers on the coupled closed-chain twin.
``readings``
    The readings of the article's PDC law ranked against its printed numbers
    (:func:`experiments.readings.run_readings`; bench-twin runs for the best 2 single-actuator
    laws, 6 with ``--full``).

The article's printed values are taken from where the project already transcribed them
(:data:`experiments.identification_runs.TABLE3`, :data:`experiments.tuning.ARTICLE_TABLE5` /
``ARTICLE_TABLE7``, ``identification/data/article_printed.json``); the four RMSE values of the
text (§4.3, §4.4, §4.5) are the constants below.
"""

from __future__ import annotations

import json
import math
import time
import traceback
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from experiments.execute import execute
from experiments.plots import plot_coupled_vs_decoupled, plot_levels
from experiments.provenance import produced_by
from experiments.readings import TWIN_TOP, report_markdown, run_readings
from experiments.registry import CONTROLLERS
from experiments.reports import jsonable, markdown_table
from experiments.spec import RunSpec
from experiments.store import ResultStore
from experiments.tuning.protocol import E1_DURATION_S, E2_DURATION_S, SETTINGS
from identification.reconstruction import load_printed
from twin import constants as C
from twin import presets
from twin.errors import ConfigError
from twin.metrics import joint_rmse_deg
from twin.presets import describe, load
from twin.record import RunRecord, atomic_write_text

__all__ = [
    "ARTICLE_ELLIPSE_RMSE_DEG",
    "ARTICLE_HARDWARE_RMSE_DEG",
    "ARTICLE_SINE_RMSE_DEG",
    "FULL",
    "QUICK",
    "SECTIONS",
    "Budget",
    "PaperContext",
    "run_paper",
]

#: §4.3: RMSE (deg) of the fuzzy PDC on the TS model along the sinusoid ("0.7578").
ARTICLE_SINE_RMSE_DEG: float = 0.7578
#: §4.4: RMSE (deg) of the same PDC on the physical actuator ("0.3979").
ARTICLE_HARDWARE_RMSE_DEG: float = 0.3979
#: §4.5: RMSE (deg) per joint of the PDC along the ellipse ("2.7817 for q1 and 5.1978 for q12").
ARTICLE_ELLIPSE_RMSE_DEG: dict[str, float] = {"q1": 2.7817, "q12": 5.1978}
#: The registered controller that is the article's own (printed gains, the article's law).
ARTICLE_CONTROLLER: str = "pdc-article"


# ------------------------------------------------------------------------------ budget
@dataclass(frozen=True, kw_only=True)
class Budget:
    """How much work each section does.

    Attributes
    ----------
    name : str
        ``"quick"``, ``"full"`` (the article's budgets) or ``"custom"``.
    anfis_epochs : int
        ANFIS training epochs of Table 3 (article: 10 000).
    gwo_settings : tuple of (iterations, agents)
        GWO settings of Tables 5 and 7 (article: the five of
        :data:`experiments.tuning.SETTINGS`).
    sine_duration_s : float
        Horizon (s) of the sinusoid: the §4.3 runs and the E1 protocol of Tables 5/6 (article:
        one period, 200 s).
    ellipse_duration_s : float
        Horizon (s) of the ellipse: §4.5, the coupled runs and the E2 protocol of Tables 7/8
        (two laps, 4 pi s).
    """

    name: str
    anfis_epochs: int
    gwo_settings: tuple[tuple[int, int], ...]
    sine_duration_s: float
    ellipse_duration_s: float

    def __post_init__(self) -> None:

        if int(self.anfis_epochs) != self.anfis_epochs or self.anfis_epochs < 1:
            raise ConfigError(f"ANFIS epochs must be a positive integer, got {self.anfis_epochs}")
        if not self.gwo_settings:
            raise ConfigError("at least one GWO setting (iterations x agents) is needed")
        for it, ag in self.gwo_settings:
            if it < 1 or ag < 3:
                raise ConfigError(f"GWO setting {it}x{ag}: needs iterations >= 1 and agents >= 3")
        for key in ("sine_duration_s", "ellipse_duration_s"):
            v = getattr(self, key)
            if not (math.isfinite(v) and v >= 0.1):
                raise ConfigError(f"{key} must be a finite number of seconds >= 0.1, got {v}")

    def reduced(self) -> list[str]:
        """What this budget cuts against the article's (empty for the full budget)."""
        out = []
        if self.anfis_epochs != FULL.anfis_epochs:
            out.append(f"ANFIS {self.anfis_epochs} epochs (article {FULL.anfis_epochs})")
        if tuple(self.gwo_settings) != FULL.gwo_settings:
            s = ", ".join(f"{i}×{a}" for i, a in self.gwo_settings)
            out.append(f"GWO settings {s} (article 5×10 … 100×100, five settings)")
        if self.sine_duration_s != FULL.sine_duration_s:
            out.append(
                f"sinusoid horizon {self.sine_duration_s:g} s (article one period, "
                f"{FULL.sine_duration_s:g} s)"
            )
        if self.ellipse_duration_s != FULL.ellipse_duration_s:
            out.append(
                f"ellipse horizon {self.ellipse_duration_s:g} s (two laps, "
                f"{FULL.ellipse_duration_s:.4g} s)"
            )
        return out


def _full() -> Budget:
    return Budget(
        name="full",
        anfis_epochs=10_000,
        gwo_settings=SETTINGS,
        sine_duration_s=E1_DURATION_S,
        ellipse_duration_s=E2_DURATION_S,
    )


#: The article's budgets (about 2 min on 2 cores, measured: 10 000 ANFIS epochs 58 s, GWO 28 s).
FULL: Budget = _full()
#: The default: about 30 s on 2 cores (measured).  500 ANFIS epochs, the article's first three GWO
#: settings, half a period of the sinusoid, the full ellipse.
QUICK: Budget = Budget(
    name="quick",
    anfis_epochs=500,
    gwo_settings=FULL.gwo_settings[:3],
    sine_duration_s=FULL.sine_duration_s / 2,
    ellipse_duration_s=FULL.ellipse_duration_s,
)


# ------------------------------------------------------------------------------ context
@dataclass(kw_only=True)
class PaperContext:
    """Everything a section needs: output folder, budget, twin preset, seed, workers, log."""

    out: Path
    budget: Budget
    preset: str
    seed: int = 0
    workers: int = 1
    progress: bool = True
    log: Callable[[str], None] = print
    Ts: float = C.ARTICLE_TS_ASSUMED_S
    # filled while running: results of earlier sections (for the summary table)
    results: dict[str, dict[str, Any]] = field(default_factory=dict)

    def protocol(self) -> Any:
        """The :class:`experiments.tuning.TuningProtocol` at this budget."""
        from experiments.tuning import TuningProtocol

        return TuningProtocol(
            Ts=self.Ts,
            e1_duration=self.budget.sine_duration_s,
            e2_duration=self.budget.ellipse_duration_s,
            settings=tuple(self.budget.gwo_settings),
            twin_preset=self.preset,
        )

    def twin_dict(self) -> dict[str, Any]:
        """The twin preset as a full config dict (the ``twin`` of every run spec)."""

        return load(self.preset).to_dict()

    def inputs(self) -> dict[str, Any]:
        """What a section's numbers depend on (a stored section is reused only when equal)."""
        data = {
            "budget": asdict(self.budget) | {"name": None},
            "preset": self.preset,
            "seed": self.seed,
            "Ts": self.Ts,
            "produced_by": produced_by(),  # the model files and the code
        }
        return json.loads(json.dumps(data))  # tuples as lists, as stored


def _f(v: Any, nd: int = 4) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "—"
    return f"{float(v):.{nd}f}"


def _rel(ctx: PaperContext, path: Path) -> str:
    return Path(path).relative_to(ctx.out).as_posix()


# ------------------------------------------------------------------------------ table 3
def section_table3(ctx: PaperContext) -> dict[str, Any]:
    """Table 3 on the bench twin (the article's own actuator is not available)."""
    from experiments.identification_runs import K_STEP, percent_text, run_table3

    folder = ctx.out / "table3"
    summary = run_table3(
        folder,
        plant="bench",
        epochs=ctx.budget.anfis_epochs,
        Ts=ctx.Ts,
        seed=ctx.seed,
        log=ctx.log if ctx.progress else _quiet,
    )
    header = [
        "learning data",
        "MF/input",
        "rules",
        "article RMSE (deg)",
        "ours: training RMSE",
        "ours: checking RMSE",
        f"{K_STEP}-step fit (checking)",
    ]
    rows = [
        [
            r["learning_data"],
            r["mf_per_input"],
            r["rules"],
            r["article_rmse_deg"],
            _f(r["rmse_train_deg"]),
            _f(r["rmse_check_deg"]),
            percent_text(r[f"fit_{K_STEP}step_check_pct"]),
        ]
        for r in summary["rows"]
    ]
    arx = summary["arx_baseline"]
    figs = ["fig12_learning_data.png", "membership_functions.png", "fig14_surfaces.png"]
    md = [
        f"ANFIS (Gaussian MFs, linear consequents, {summary['epochs']} epochs) on "
        f"{summary['n_samples']}-sample PWM staircases (§4.1, Fig. 12) applied to the bench twin "
        f"(seed {summary['seed']} for training, {summary['seed'] + 1} for checking). The "
        "article identified the real actuator, so the ordering of the configurations is what "
        "compares, not the values.",
        "",
        markdown_table(header, rows).rstrip("\n"),
        "",
        f"Linear baseline {arx['model']} (Eq. 25) on the same data: one-step checking RMSE "
        f"{arx['rmse_check_deg']:.4f}°.",
        "",
        *[f"![{f}]({_rel(ctx, folder / f)})" for f in figs if (folder / f).exists()],
    ]
    return {"markdown": "\n".join(md), "data": summary}


def _quiet(*_: Any) -> None:
    return None


# ------------------------------------------------------------------------------ tables 5, 7
def section_tables5_7(ctx: PaperContext) -> dict[str, Any]:
    """GWO campaigns E1 (Table 5) and E2 (Table 7) at the budget's settings."""
    from experiments.tuning import run_campaign

    folder = ctx.out / "tuning"
    protocol = ctx.protocol()
    data = run_campaign(folder, protocol, progress=ctx.progress, workers=ctx.workers)
    md = [
        "RMS_GWO: the PDC (the article's law, premise u(k−1)) on the article's TS model inside "
        "GWO; RMS_SIMU: the same gains on the twin (E1: the bench twin along the sinusoid; "
        "E2: the coupled twin along the ellipse), RMSE (Eq. 39) in degrees over the whole "
        "horizon. Settings not run at this budget are not listed.",
        "",
        "**Table 5 (E1, 16 shared poles)**",
        "",
        data["table5"]["markdown"].rstrip("\n"),
        "",
        f"![E1 convergence]({_rel(ctx, folder / 'table5_convergence.png')})",
        "",
        "**Table 7 (E2, 32 poles, 16 per actuator)**",
        "",
        data["table7"]["markdown"].rstrip("\n"),
        "",
        f"![E2 convergence]({_rel(ctx, folder / 'table7_convergence.png')})",
    ]
    keep = {
        k: {
            "rows": [
                {kk: vv for kk, vv in r.items() if kk not in ("history", "simu")}
                for r in data[k]["rows"]
            ],
            "gwo_wall_s": data[k]["gwo_wall_s"],
        }
        for k in ("table5", "table7")
    }
    return {"markdown": "\n".join(md), "data": keep}


# ------------------------------------------------------------------------------ gains 6, 8
def section_gains6_8(ctx: PaperContext) -> dict[str, Any]:
    """Ackermann gains of the article's poles vs the printed gain blocks, rule by rule."""
    from experiments.tuning import BLOCK_MATCH_TOL, run_article_poles

    data = run_article_poles(ctx.out / "tuning", ctx.protocol(), workers=ctx.workers)
    blocks = load_printed()["gain_blocks"]
    md = [
        "Gains K_i = [k_i1, k_i2] of rule i by Ackermann's formula from each pole pair of "
        "Tables 6 and 8 on the article's TS model (§4.1 consequents with the reconstructed signs, "
        "docs/ts_reconstruction.md), beside the printed block they match (the extraction lost "
        "the minus signs, so magnitudes are compared; a match is every gain magnitude within "
        f"{BLOCK_MATCH_TOL}).",
        "",
    ]
    summary = {}
    for name, g in data["gains"].items():
        K = np.asarray(g["gains"], dtype=float)
        best = g["best_block"]
        diff = g["block_max_abs_diff"][best]
        printed = np.asarray(blocks[best], dtype=float).reshape(-1, 2)
        matched = diff < BLOCK_MATCH_TOL
        summary[name] = {"block": best, "max_abs_diff": diff, "matched": matched}
        label = {"table6": "Table 6", "table8_q1": "Table 8, q1", "table8_q2": "Table 8, q2"}[name]
        if matched:
            verdict = f"matches printed block `{best}` (max abs Δ {diff:.4f})"
        else:
            verdict = f"matches NO printed block (closest `{best}`, max abs Δ {diff:.3f})"
        md += [f"**{label} poles**: {verdict}", ""]
        rows = [
            [i + 1, _f(K[i, 0]), _f(printed[i, 0], 3), _f(K[i, 1]), _f(printed[i, 1], 3)]
            for i in range(K.shape[0])
        ]
        md += [
            markdown_table(
                [
                    "rule",
                    "k_i1 ours",
                    "k_i1 printed (magnitude)",
                    "k_i2 ours",
                    "k_i2 printed (magnitude)",
                ],
                rows,
            ).rstrip("\n"),
            "",
        ]
    md += [
        "Stability and the runs of these gains on the tuning protocol:",
        "",
        data["markdown"].rstrip("\n"),
    ]
    keep = {"gains": data["gains"], "summary": summary, "runs": data["runs"]}
    return {"markdown": "\n".join(md), "data": keep}


# ------------------------------------------------------------------------------ runs
def _controllers(plants: tuple[str, ...]) -> list[str]:

    return [n for n, e in CONTROLLERS.items() if all(p in e.plants for p in plants)]


def _run_specs(ctx: PaperContext, specs: list[Any], tag: str) -> list[dict[str, Any]]:
    """Run the specs not yet in the section's results store; rows in ``specs`` order."""

    store = ResultStore(ctx.out / "runs", records=True)
    todo = [s for s in specs if s.hash not in store]
    backend = "processes" if ctx.workers > 1 and len(todo) > 1 else "inline"
    t0 = time.perf_counter()
    for k, res in enumerate(execute(todo, backend=backend, workers=ctx.workers), start=1):
        store.add(res)
        if ctx.progress:
            s = res.spec
            where = s.plant + (f"/{s.joint}" if s.joint else "")
            ctx.log(
                f"  {tag} {k}/{len(todo)}: {s.controller} on {where}: {res.status} "
                f"[{time.perf_counter() - t0:.1f} s]"
            )
    return store.rows([s.hash for s in specs])


def _record(ctx: PaperContext, row: Mapping[str, Any]) -> Any:

    return RunRecord.load(ctx.out / "runs" / row["record"]) if row.get("record") else None


def _rmse(row: Mapping[str, Any], joint: str | None = None) -> float | None:
    if row["status"] != "ok" or not row.get("metrics"):
        return None
    r = row["metrics"]["joint_rmse_deg"]
    return r[joint] if joint else next(iter(r.values()))


def _status(row: Mapping[str, Any]) -> str:
    if row["status"] != "ok":
        return f"{row['status']}: {(row.get('error') or '').split(chr(10))[0][:80]}"
    v = (row.get("safety") or {}).get("violations") or []
    return "ok" if not v else "ok, flags: " + ", ".join(sorted({x["name"] for x in v}))


def _second_lap_rmse(ctx: PaperContext, row: Mapping[str, Any], period: float) -> dict:

    rec = _record(ctx, row)
    if rec is None or row["status"] != "ok" or len(rec) * rec.Ts < 1.5 * period:
        return {}
    return joint_rmse_deg(rec, start=period)


def _twin_of(plant: str, twin: dict[str, Any]) -> dict[str, Any]:
    """The twin config of a spec: the preset, except on the TS model (which takes none)."""
    return {} if plant == "ts" else twin


def section_sine(ctx: PaperContext) -> dict[str, Any]:
    """§4.3: the sinusoid on the TS model and the bench twin, every registered controller."""

    twin = ctx.twin_dict()
    names = _controllers(("ts", "bench"))
    specs = {
        (c, p): RunSpec(
            plant=p,
            twin=_twin_of(p, twin),
            reference={"kind": "sine"},
            controller=c,
            Ts=ctx.Ts,
            duration=ctx.budget.sine_duration_s,
            score_start=0.0,
            joint="q1",
            seed=ctx.seed,
        )
        for c in names
        for p in ("ts", "bench")
    }
    rows = dict(zip(specs, _run_specs(ctx, list(specs.values()), "sine"), strict=True))
    header = [
        "controller",
        "RMSE on the TS model (deg)",
        "RMSE on the bench twin (deg)",
        "article (deg)",
        "bench run (safety flags)",
    ]
    table, data, figs = [], {}, []
    for c in names:
        rt, rb = rows[(c, "ts")], rows[(c, "bench")]
        art = (
            f"{ARTICLE_SINE_RMSE_DEG} (TS model) / {ARTICLE_HARDWARE_RMSE_DEG} (hardware)"
            if c == ARTICLE_CONTROLLER
            else "—"
        )
        table.append(
            [
                f"`{c}`",
                _f(_rmse(rt)),
                _f(_rmse(rb)),
                art,
                _status(rb) if rt["status"] == "ok" else "TS: " + _status(rt),
            ]
        )
        data[c] = {
            "ts": _rmse(rt),
            "bench": _rmse(rb),
            "ts_status": rt["status"],
            "bench_status": rb["status"],
        }
        recs = {p: _record(ctx, rows[(c, p)]) for p in ("ts", "bench")}
        recs = {p: r for p, r in recs.items() if r is not None}
        if recs:
            path = ctx.out / "figures" / f"sine_{c}.png"
            plot_levels(recs, path, title=f"§4.3 sinusoid, {c}", joint_names=("q1",))
            figs.append(path)
    md = [
        f"Reference θ_r(t) = {C.SINE_AMPLITUDE_DEG:g}° sin(2π · {C.SINE_FREQUENCY_HZ} Hz · t) "
        "on one actuator (joint q1; horizon and scoring as stated in the assumptions). The "
        "article's 0.7578° is its simulation on "
        "the TS model, 0.3979° its hardware run; the bench twin stands in for the hardware. "
        "(0.7578° is, to rounding, Table 5's test-4 RMS1_SIMU, 0.7579°, the complete-system "
        "simulation with Table 6's poles: the article's 'simulation' may be that one.)",
        "",
        markdown_table(header, table).rstrip("\n"),
        "",
        *[f"![{p.stem}]({_rel(ctx, p)})" for p in figs],
    ]
    return {"markdown": "\n".join(md), "data": data}


def _ellipse_specs(ctx: PaperContext, plants: tuple[str, ...]) -> dict[tuple, Any]:

    twin = ctx.twin_dict()
    out = {}
    for c in _controllers(plants):
        for p in plants:
            for j in (None,) if p == "coupled" else ("q1", "q12"):
                out[(c, p, j)] = RunSpec(
                    plant=p,
                    twin=_twin_of(p, twin),
                    reference={"kind": "ellipse"},
                    controller=c,
                    Ts=ctx.Ts,
                    duration=ctx.budget.ellipse_duration_s,
                    score_start=0.0,
                    joint=j,
                    seed=ctx.seed,
                )
    return out


def _ellipse_rows(ctx: PaperContext, plants: tuple[str, ...], tag: str) -> dict[tuple, dict]:
    specs = _ellipse_specs(ctx, plants)
    return dict(zip(specs, _run_specs(ctx, list(specs.values()), tag), strict=True))


def _lap_text(ctx: PaperContext) -> str:
    lap = 2 * math.pi
    if ctx.budget.ellipse_duration_s >= 1.5 * lap:
        return f"; the second lap alone ({lap:.2f} s on) in brackets"
    return ""


def section_ellipse(ctx: PaperContext) -> dict[str, Any]:
    """§4.5: the ellipse, each joint on its own actuator (TS model; bench twin)."""

    rows = _ellipse_rows(ctx, ("ts", "bench"), "ellipse")
    names = sorted({k[0] for k in rows}, key=_controllers(("ts", "bench")).index)
    lap = 2 * math.pi
    header = [
        "controller",
        "plant",
        "RMSE q1 (deg)",
        "RMSE q12 (deg)",
        "article q1 / q12",
        "run (safety flags)",
    ]
    table: list[Any] = []
    data: dict[str, Any] = {}
    figs: list[Any] = []
    for c in names:
        recs = {}
        for p in ("ts", "bench"):
            r1, r2 = rows[(c, p, "q1")], rows[(c, p, "q12")]
            l1 = _second_lap_rmse(ctx, r1, lap).get("q1")
            l2 = _second_lap_rmse(ctx, r2, lap).get("q12")
            cell = [
                f"{_f(_rmse(r1))}" + (f" ({_f(l1)})" if l1 is not None else ""),
                f"{_f(_rmse(r2))}" + (f" ({_f(l2)})" if l2 is not None else ""),
            ]
            art = (
                f"{ARTICLE_ELLIPSE_RMSE_DEG['q1']} / {ARTICLE_ELLIPSE_RMSE_DEG['q12']}"
                if c == ARTICLE_CONTROLLER
                else "—"
            )
            st = "; ".join(f"{j}: {_status(r)}" for j, r in (("q1", r1), ("q12", r2)))
            if _status(r1) == _status(r2):
                st = _status(r1)
            label = {"ts": "TS model (per joint)", "bench": "bench twin (per joint)"}[p]
            table.append([f"`{c}`", label, *cell, art, st])
            data.setdefault(c, {})[p] = {
                "q1": _rmse(r1),
                "q12": _rmse(r2),
                "q1_second_lap": l1,
                "q12_second_lap": l2,
            }
            parts = {j: _record(ctx, r) for j, r in (("q1", r1), ("q12", r2))}
            if all(v is not None for v in parts.values()):
                recs[p] = parts
        if recs:
            path = ctx.out / "figures" / f"ellipse_{c}.png"
            plot_levels(recs, path, title=f"§4.5 ellipse, {c}")
            figs.append(path)
    md = [
        f"Eq. 40: x = {C.ELLIPSE_XC} + {C.ELLIPSE_A} cos t, y = {C.ELLIPSE_YC} + {C.ELLIPSE_B} "
        "sin t (m, origin at the motor axes), through inverse kinematics to q1 and q12; each "
        "joint's controller drives its own actuator, unified only in the trajectory (as in the "
        f"article). Horizon and scoring as stated in the assumptions{_lap_text(ctx)}.",
        "",
        markdown_table(header, table).rstrip("\n"),
        "",
        *[f"![{p.stem}]({_rel(ctx, p)})" for p in figs],
    ]
    return {"markdown": "\n".join(md), "data": data}


def section_coupled(ctx: PaperContext) -> dict[str, Any]:
    """The same controllers on the coupled closed-chain twin (the article deferred this)."""

    rows = _ellipse_rows(ctx, ("coupled",), "coupled")
    decoupled = (
        _ellipse_rows(ctx, ("ts", "bench"), "decoupled")
        if ctx.results.get("ellipse", {}).get("status") == "ok"
        else {}
    )
    lap = 2 * math.pi
    header = [
        "controller",
        "RMSE q1 (deg)",
        "RMSE q12 (deg)",
        "handle RMSE (mm)",
        "bench twin q1 / q12 (deg)",
        "run (safety flags)",
    ]
    table, data, figs = [], {}, []
    for (c, _, _), r in rows.items():
        lap_r = _second_lap_rmse(ctx, r, lap)
        hm = (r.get("metrics") or {}).get("handle_error_mm", {}).get("rms_mm")
        b = [
            _rmse(decoupled[(c, "bench", j)], j) if (c, "bench", j) in decoupled else None
            for j in ("q1", "q12")
        ]
        cells = [
            _f(_rmse(r, j)) + (f" ({_f(lap_r[j])})" if j in lap_r else "") for j in ("q1", "q12")
        ]
        table.append([f"`{c}`", *cells, _f(hm, 2), f"{_f(b[0])} / {_f(b[1])}", _status(r)])
        data[c] = {
            "q1": _rmse(r, "q1"),
            "q12": _rmse(r, "q12"),
            "handle_rms_mm": hm,
            "status": r["status"],
            "run": _status(r),
            "second_lap": lap_r,
        }
        rec = _record(ctx, r)
        if rec is not None:
            levels: dict[str, Any] = {"coupled": rec}
            for p in ("ts", "bench"):
                parts = {
                    j: _record(ctx, decoupled[(c, p, j)])
                    for j in ("q1", "q12")
                    if (c, p, j) in decoupled
                }
                if len(parts) == 2 and all(v is not None for v in parts.values()):
                    levels[p] = parts
            path = ctx.out / "figures" / f"coupled_{c}.png"
            plot_coupled_vs_decoupled(levels, path, title=f"coupled vs decoupled, {c}")
            figs.append(path)
    md = [
        "The article ran §4.5 with each joint on its own actuator model and left the coupled "
        "robot for later; here the same controllers and the same ellipse run on the coupled "
        "closed-chain twin (both motors driving the parallelogram linkage, the twin preset "
        f"above). Same horizon and window as §4.5{_lap_text(ctx)}. The article "
        "printed no value for this case.",
        "",
        markdown_table(header, table).rstrip("\n"),
        "",
        *[f"![{p.stem}]({_rel(ctx, p)})" for p in figs],
    ]
    return {"markdown": "\n".join(md), "data": data}


def section_readings(ctx: PaperContext) -> dict[str, Any]:
    """The readings of the article's PDC law ranked against its printed numbers."""

    folder = ctx.out / "readings"

    top = TWIN_TOP if ctx.budget.name == "full" else 2
    res = run_readings(
        folder,
        Ts=ctx.Ts,
        bench_duration=ctx.budget.sine_duration_s,
        twin_top=top,
        workers=ctx.workers,
        sine_s=ctx.budget.sine_duration_s,
        ellipse_s=ctx.budget.ellipse_duration_s,
        log=ctx.log if ctx.progress else _quiet,
    )
    md = report_markdown(res, figures=False).split("\n", 2)[2]  # without its title
    md += "\n" + "\n".join(
        f"![{n}]({_rel(ctx, folder / n)})" for n in ("readings.png", "readings_ts.png")
    )
    keep = {k: res[k] for k in ("best", "former", "shipped_name", "closest", "Ts")}
    return {"markdown": md, "data": keep}


#: The sections in report order: name -> (title, function).
SECTIONS: dict[str, tuple[str, Callable[[PaperContext], dict[str, Any]]]] = {
    "table3": ("Table 3: ANFIS configurations (§4.1)", section_table3),
    "tables5_7": ("Tables 5 and 7: GWO pole tuning (§4.2)", section_tables5_7),
    "gains6_8": (
        "Tables 6 and 8: the article's poles and the printed gains (§4.2)",
        section_gains6_8,
    ),
    "sine": ("§4.3: actuator along the sinusoid (45°, 0.005 Hz)", section_sine),
    "ellipse": ("§4.5: the ellipse of Eq. 40, joints decoupled", section_ellipse),
    "coupled": ("Coupled validation (deferred by the article)", section_coupled),
    "readings": (
        "Readings of the article's PDC law, ranked against the printed numbers",
        section_readings,
    ),
}
#: Sections whose figures use another section's runs (re-run when that one is re-run).
DEPENDS: dict[str, tuple[str, ...]] = {"coupled": ("ellipse",)}


# ------------------------------------------------------------------------------ summary
def _summary_rows(res: Mapping[str, dict[str, Any]]) -> list[list[str]]:
    """The main table: each printed number beside ours (sections that did not run: a dash)."""

    def data(name: str) -> dict[str, Any] | None:
        r = res.get(name)
        return r["data"] if r and r.get("status") == "ok" else None

    return [
        *_summary_table3(data("table3")),
        *_summary_tables5_7(data("tables5_7")),
        *_summary_gains(data("gains6_8")),
        *_summary_sine(data("sine")),
        *_summary_ellipse(data("ellipse")),
        *_summary_readings(data("readings")),
        *_summary_coupled(data("coupled")),
    ]


def _summary_table3(t3: dict[str, Any] | None) -> list[list[str]]:
    """Table 3's best two- and three-input models: training RMSE, deg."""
    from experiments.identification_runs import TABLE3

    rows: list[list[str]] = []
    labels = (
        (0, "Table 3 best, θ(k), u(k), 3,3 MFs"),
        (4, "Table 3 best, θ(k), θ(k−1), u(k), 3,3,3 MFs"),
    )
    for k, label in labels:
        ours = t3["rows"][k]["rmse_train_deg"] if t3 else None
        rows.append(
            [
                label,
                "training RMSE (deg)",
                f"{TABLE3[k].article_rmse}",
                _f(ours),
                "bench twin, not the real actuator",
            ]
        )
    return rows


def _summary_tables5_7(t57: dict[str, Any] | None) -> list[list[str]]:
    """Tables 5 and 7, the largest GWO setting run: RMS of the tuned poles, deg."""
    from experiments.tuning import ARTICLE_TABLE5, ARTICLE_TABLE7

    if not t57:
        return [["Table 5", "RMS1_GWO / RMS1_SIMU (deg)", "see section", "—", "not run"]]
    r5, r7 = t57["table5"]["rows"][-1], t57["table7"]["rows"][-1]
    i5, i7 = r5["test"] - 1, r7["test"] - 1
    n5 = f"test {r5['test']} ({r5['iterations']}×{r5['agents']})"
    n7 = f"test {r7['test']} ({r7['iterations']}×{r7['agents']})"
    a7 = ARTICLE_TABLE7[i7]
    return [
        [
            f"Table 5, {n5}",
            "RMS1_GWO / RMS1_SIMU (deg)",
            f"{ARTICLE_TABLE5[i5][0]} / {ARTICLE_TABLE5[i5][1]}",
            f"{_f(r5['rms_gwo'])} / {_f(r5['rms_simu'])}",
            "SIMU: bench twin",
        ],
        [
            f"Table 7, {n7}",
            "RMS1 / RMS2, GWO (deg)",
            f"{a7[0]} / {a7[2]}",
            f"{_f(r7['rms1_gwo'])} / {_f(r7['rms2_gwo'])}",
            "TS model",
        ],
        [
            f"Table 7, {n7}",
            "RMS1 / RMS2, SIMU (deg)",
            f"{a7[1]} / {a7[3]}",
            f"{_f(r7['rms1_simu'])} / {_f(r7['rms2_simu'])}",
            "coupled twin",
        ],
    ]


def _summary_gains(g: dict[str, Any] | None) -> list[list[str]]:
    """Tables 6 and 8: the gains the printed poles give against the printed gain blocks."""
    rows: list[list[str]] = []
    labels = (
        ("table6", "Table 6 poles → q1 gain block"),
        ("table8_q2", "Table 8 q2 poles → q2 gain block"),
        ("table8_q1", "Table 8 q1 poles → a gain block"),
    )
    for name, label in labels:
        s = g["summary"][name] if g else None
        ours = (
            "—"
            if s is None
            else (
                f"match, max abs Δ {s['max_abs_diff']:.4f}"
                if s["matched"]
                else f"no match (closest: max abs Δ {s['max_abs_diff']:.2f})"
            )
        )
        note = "magnitudes" + (
            "; expected, docs/ts_reconstruction.md" if name == "table8_q1" else ""
        )
        rows.append([label, "Ackermann gains", "printed (3 decimals)", ours, note])
    return rows


def _summary_sine(sd: dict[str, Any] | None) -> list[list[str]]:
    """The section 4.3 sinusoid on the TS model and the section 4.4 one on the bench: RMSE,
    deg."""
    s = (sd or {}).get(ARTICLE_CONTROLLER, {})
    return [
        [
            "§4.3 sinusoid, TS model",
            "RMSE (deg)",
            f"{ARTICLE_SINE_RMSE_DEG}",
            _f(s.get("ts")),
            f"`{ARTICLE_CONTROLLER}`",
        ],
        [
            "§4.4 hardware / bench twin",
            "RMSE (deg)",
            f"{ARTICLE_HARDWARE_RMSE_DEG}",
            _f(s.get("bench")),
            f"`{ARTICLE_CONTROLLER}` on the bench twin",
        ],
    ]


def _summary_ellipse(ed: dict[str, Any] | None) -> list[list[str]]:
    """The section 4.5 ellipse, joints decoupled, on the TS model and the bench: RMSE, deg."""
    rows: list[list[str]] = []
    for p, label in (("ts", "TS model"), ("bench", "bench twin")):
        e = (ed or {}).get(ARTICLE_CONTROLLER, {}).get(p, {})
        rows.append(
            [
                f"§4.5 ellipse, {label}",
                "RMSE q1 / q12 (deg)",
                f"{ARTICLE_ELLIPSE_RMSE_DEG['q1']} / {ARTICLE_ELLIPSE_RMSE_DEG['q12']}",
                f"{_f(e.get('q1'))} / {_f(e.get('q12'))}",
                f"`{ARTICLE_CONTROLLER}`, joints decoupled",
            ]
        )
    return rows


def _summary_readings(rd: dict[str, Any] | None) -> list[list[str]]:
    """The best reading of the article's PDC law against each printed number, deg."""
    if not rd:
        return []
    b = rd["best"]
    v = b["values"]
    shipped = rd.get("shipped_name")
    which = (
        "`pdc-article`'s default"
        if b["name"] == shipped
        else f"the best under the TS-model hypothesis at this budget; `pdc-article`'s "
        f"default is `{shipped}`, kept (docs/readings.md says why)"
    )
    name = f"best reading `{b['name']}`"
    return [
        [
            name,
            "§4.3 / Table 5 RMS1_GWO (deg)",
            "0.7578 / 0.7546–0.8117",
            f"{_f(v.get('s43'))} / {_f(v.get('t5'))}",
            f"TS model; {which}",
        ],
        [
            name,
            "§4.5 q1 / q12 (deg)",
            "2.7817 / 5.1978",
            f"{_f(v.get('e45q1'))} / {_f(v.get('e45q12'))}",
            "TS model",
        ],
        [
            name,
            "Table 7 RMS1 / RMS2_GWO (deg)",
            "2.51–2.78 / 2.53–2.62",
            f"{_f(v.get('t7q1'))} / {_f(v.get('t7q2'))}",
            "TS model, Table 8 poles",
        ],
        [name, "§4.4 (deg)", "0.3979 (hardware)", _f(v.get("s44")), "bench twin"],
    ]


def _summary_coupled(cd: dict[str, Any] | None) -> list[list[str]]:
    """The coupled twin along the ellipse (the validation the article deferred): RMSE, deg."""
    return [
        [
            f"coupled twin, ellipse, `{c}`",
            "RMSE q1 / q12 (deg)",
            "not printed",
            f"{_f(v.get('q1'))} / {_f(v.get('q12'))}",
            v.get("run", v.get("status", "")),
        ]
        for c, v in (cd or {}).items()
    ]


def _best_reading() -> str:
    from controllers.article_readings import BEST_READING

    return BEST_READING


def _controller_lines() -> list[str]:

    return [f"  - `{n}`: {e.doc}" for n, e in CONTROLLERS.items()]


def _assumptions(ctx: PaperContext) -> list[str]:

    lo, hi = C.ARTICLE_TS_INTERVAL_S
    outside = "; the assumed value lies OUTSIDE it (`ARTICLE_TS_ASSUMED_OUTSIDE_INTERVAL`)"
    desc = " ".join(str(describe(ctx.preset).get("description", "")).split())
    return [
        f"- **Sampling period** Ts = {ctx.Ts} s (`twin.constants.ARTICLE_TS_ASSUMED_S`; the "
        f"article never states it; the evidence allows {lo}–{hi} s, `ARTICLE_TS_INTERVAL_S`, "
        "the model's full-PWM runs bounding it from below"
        + (outside if C.ARTICLE_TS_ASSUMED_OUTSIDE_INTERVAL else "")
        + "; evidence in "
        "docs/sampling_period.md). Every discrete number of the article (TS model, poles, "
        "gains, GWO costs) is read at this Ts.",
        f"- **Horizons**: sinusoid {ctx.budget.sine_duration_s:g} s (article: one period, "
        f"{FULL.sine_duration_s:g} s, E1 protocol of Tables 5/6 too); ellipse "
        f"{ctx.budget.ellipse_duration_s:.4g} s at ω = 1 rad/s (two laps = 4π s; E2 protocol "
        "of Tables 7/8 too). Every run starts at rest on the reference; RMSE (Eq. 39) over the "
        "whole run unless a column says otherwise.",
        "- **Premise**: the PDC's premise uses u(k−1) (u(k) is what the controller computes; "
        '`controllers.pdc`, premise_u = "previous").',
        f"- **Twin preset** `{ctx.preset}` (`twin.presets`): {desc}",
        "- **Controllers**: every entry of `experiments.registry.CONTROLLERS` that supports the "
        f"plants; `{ARTICLE_CONTROLLER}` is the article's (printed gains: Table 6's poles for "
        "q1, Table 8's q2 poles for q12; the article's law on the tracking error under its best "
        f"reading `{_best_reading()}`, section 'Readings' below) and the one set beside the "
        "article's values:",
        *_controller_lines(),
        f"- **Seed** {ctx.seed} (staircases of Table 3: seed, seed + 1; GWO setting i: 2025 + i).",
    ]


def render_report(ctx: PaperContext) -> str:
    """The whole report (Markdown) from the sections' results."""
    b = ctx.budget
    reduced = b.reduced()
    head = [
        "# The article regenerated on the twin",
        "",
        "Ramirez-Dominguez et al., *Identification and Fuzzy Control of the Trajectory of a "
        "Parallel Robot*, Actuators 2025, 14, 495: every numeric result beside the value "
        "printed in the article.",
        "",
        f"Budget: **{b.name}**"
        + (
            " — REDUCED, the numbers below are not the article's budget: "
            + "; ".join(reduced)
            + ". `rehabtwin paper --full` runs the article's budgets."
            if reduced
            else " (the article's budgets)."
        ),
        "",
        "## Assumptions (stated once)",
        "",
        *_assumptions(ctx),
        "",
        "## Summary: article vs regenerated",
        "",
        "RMSE in degrees (Eq. 39). Where ours and the article's differ by much, the section "
        "below has the run's figure and its safety flags.",
        "",
        markdown_table(
            ["result", "quantity", "article", "ours", "note"], _summary_rows(ctx.results)
        ).rstrip("\n"),
        "",
    ]
    failed = [n for n, r in ctx.results.items() if r.get("status") != "ok"]
    if failed:
        head += [f"**Failed sections**: {', '.join(failed)} (see below).", ""]
    body = []
    for name, (title, _) in SECTIONS.items():
        r = ctx.results.get(name)
        if r is None:
            continue
        body += [f"## {title}", ""]
        if r.get("status") == "ok":
            body += [r["markdown"].rstrip("\n"), ""]
            body += [
                f"*{r['wall_s']:.1f} s{' (stored, not re-run)' if r.get('reused') else ''}*",
                "",
            ]
        else:
            body += [f"**FAILED**: {r.get('error')}", ""]
    return "\n".join(head + body) + "\n"


# ------------------------------------------------------------------------------ run
def run_paper(
    out: str | Path,
    *,
    budget: Budget = QUICK,
    preset: str | None = None,
    seed: int = 0,
    workers: int = 1,
    force: bool = False,
    only: tuple[str, ...] | None = None,
    progress: bool = True,
    log: Callable[[str], None] = print,
) -> dict[str, dict[str, Any]]:
    """Run the sections into ``out`` and write ``out/report.md``.

    A section whose ``sections/<name>.json`` says ``ok`` for the same inputs (budget, preset,
    seed, Ts) is reused unless ``force``.  A section that raises is recorded as failed (its
    error in the report and its JSON); the others still run.

    Returns
    -------
    dict
        ``{section: {"status": "ok" | "failed", "error", "wall_s", "markdown", "data"}}``.
    """

    preset = presets.DEFAULT if preset is None else preset
    presets.describe(preset)  # unknown names refused here, before any work
    names = tuple(SECTIONS) if only is None else tuple(only)
    unknown = [n for n in names if n not in SECTIONS]
    if unknown:
        raise ConfigError(f"unknown section(s) {unknown}; valid sections: {list(SECTIONS)}")
    out = Path(out)
    (out / "sections").mkdir(parents=True, exist_ok=True)
    ctx = PaperContext(
        out=out,
        budget=budget,
        preset=preset,
        seed=seed,
        workers=workers,
        progress=progress,
        log=log,
    )
    inputs = ctx.inputs()
    rerun: set[str] = set()
    for name in SECTIONS:
        path = out / "sections" / f"{name}.json"
        stored = _load(path)
        if name not in names:
            if stored is not None and stored.get("inputs") == inputs:
                ctx.results[name] = stored | {"reused": True}
            continue
        if (
            not force
            and stored is not None
            and stored.get("status") == "ok"
            and stored.get("inputs") == inputs
            and not rerun.intersection(DEPENDS.get(name, ()))
        ):
            if progress:
                log(f"[paper] {name}: stored ({path}), not re-run (--force re-runs)")
            ctx.results[name] = stored | {"reused": True}
            continue
        if progress:
            log(f"[paper] {name}: {SECTIONS[name][0]} ...")
        rerun.add(name)
        t0 = time.perf_counter()
        try:
            got = SECTIONS[name][1](ctx)
            res = {"status": "ok", "error": None, **got}
        except Exception as exc:  # reported; others go on
            res = {
                "status": "failed",
                "error": f"{type(exc).__name__}: " + " ".join(str(exc).split())[:300],
                "traceback": traceback.format_exc(),
                "markdown": "",
                "data": None,
            }
        res |= {"section": name, "inputs": inputs, "wall_s": time.perf_counter() - t0}
        atomic_write_text(path, json.dumps(res, indent=1, default=jsonable, allow_nan=True))
        ctx.results[name] = res
        if progress:
            log(
                f"[paper] {name}: {res['status']} in {res['wall_s']:.1f} s"
                + (f" ({res['error']})" if res["error"] else "")
            )
    atomic_write_text(out / "report.md", render_report(ctx))
    return ctx.results


def _load(path: Path) -> dict[str, Any] | None:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None
