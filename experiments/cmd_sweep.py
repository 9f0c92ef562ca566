"""``rehabtwin sweep``: the ellipse task over a grid of any twin parameters, Monte-Carlo draws and
controllers, into a results store that resumes.

See DESCRIPTION below (printed by ``rehabtwin sweep --help``).
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from experiments.cli import (
    CONTROLLER_TABLE,
    DEFAULT_DURATION_S,
    DEFAULT_TS_S,
    PLANT_NAMES,
    HelpFormatter,
    add_reference_args,
    add_twin_args,
)
from experiments.outputs import declare
from twin import constants as C

BACKEND_NAMES = ("inline", "processes", "batch", "dask")
#: Shipped sweep definitions (experiments/sweeps/<name>.toml).
PRESETS = ("robustness",)
#: The draw example of the help: the motor constant's default (twin.constants.K_MOTOR, N m/A)
#: with a 5 % standard deviation.
_KT = C.K_MOTOR
DRAW_EXAMPLE = f"motor.motor_constant=normal:{_KT:.4f},{0.05 * _KT:.4f}"
#: Seconds a Dask sweep waits for a worker (at the start, and after the last one left);
#: experiments.execute.DASK_WORKER_TIMEOUT_S (a test checks they agree).
DEFAULT_WORKER_TIMEOUT_S = 60.0
#: The files a sweep writes besides records/ and figures/.
SWEEP_FILES: tuple[str, ...] = (
    "sweep.json",
    "status.json",
    "summary.md",
    "summary.csv",
    "results.jsonl",
)
#: What a sweep folder written before manifests existed holds as its own.
SWEEP_LEGACY: tuple[str, ...] = (*SWEEP_FILES, "figures/*.png")

DESCRIPTION = f"""\
Runs every case of a sweep and stores one row per case in OUT/results.jsonl, keyed by the
case's run-spec hash.  Re-running the same command resumes: cases already stored are not
computed again (--fresh discards them).  Ctrl-C keeps every finished row and writes
OUT/status.json with status "interrupted" (a killed sweep's "running" status reads as
interrupted: it names the writer's pid).  OUT belongs to one definition: another one is refused
unless --new (which keeps the stored rows of the cases both share and removes the others).  One
sweep writes OUT at a time (a second fails at once, naming the first's pid).  A file in OUT that
rehabtwin did not write is never overwritten or removed.

Cases = grid x Monte-Carlo draws x plants x joints (single-joint plants) x controllers.
Dimensions (for --grid and --draw):
  section.key        any twin parameter in SI units: payload.mass (kg), friction.coulomb (N m),
                     friction.enabled (true/false), driver.deadzone (counts),
                     motor.motor_constant (N m/A), encoder.counts_per_rev, ...
  Ts                 control period, s (pdc, pid and pdc-article run only at the period they
                     were tuned / identified at, 0.025 s: another one is refused up front with
                     the command that regenerates them)
  omega              ellipse rate, rad/s (trajectory speed); also reference.a|b|xc|yc, m
Distributions for --draw KEY=DIST:P1,P2, drawn with numpy.random.default_rng(SEED):
  uniform:LOW,HIGH   normal:MEAN,SD   lognormal:MU,SIGMA (of the underlying normal)

Truth and belief: the plant is the swept twin; the controller is told the base twin with the
KNOWN swept values (its calibration).  Grid values are known unless --unknown KEY; drawn values
are unknown unless --known KEY.  Column "unknown" of every row and summary names the values the
controller was not told ("none": told the truth).

Outputs: OUT/sweep.json (the definition), OUT/results.jsonl, OUT/records/HASH.npz (--records),
OUT/summary.md and OUT/summary.csv (case parameters, metrics over the scoring window (the second
lap), safety flags), OUT/figures/*.png (handle RMSE vs the first parameter per controller; a heat
map for two parameters), OUT/status.json.  Exit status: 0 all cases ok, 1 some failed or are
invalid, 2 bad input, 130 interrupted.

Sweep file (--file sweep.toml); flags given on the command line win over the file:
  controllers = ["pid", "pdc"]
  plants = ["coupled"]
  duration = 6.283
  Ts = 0.025
  config = "twin.json"              # base twin config
  unknown = ["payload.mass"]        # grid values the controller is not told (--unknown)
  known = []                        # drawn values the controller is told (--known)
  [grid]
  "payload.mass" = [0, 1.5, 3]
  [mc]
  n = 16
  seed = 1
  draw = {{"motor.motor_constant" = "normal:{_KT:.4f},{0.05 * _KT:.4f}"}}
  [set]
  "friction.coulomb" = 0.5
  [reference]
  omega = 1.0

Valid controllers:
{CONTROLLER_TABLE}
Plants: {", ".join(PLANT_NAMES)}; backends: {", ".join(BACKEND_NAMES)}.
"""


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``sweep`` subcommand."""
    p = sub.add_parser(
        "sweep",
        help="grid / Monte-Carlo sweep over any twin parameter x controllers (resumes)",
        description=DESCRIPTION,
        formatter_class=HelpFormatter,
    )
    _add_case_arguments(p)
    _add_run_arguments(p)
    _add_execution_arguments(p)
    _add_store_arguments(p)
    add_twin_args(p)
    add_reference_args(p)
    p.set_defaults(func=_main, outputs=declare(*SWEEP_FILES, command="sweep", legacy=SWEEP_LEGACY))


def _add_case_arguments(p: argparse.ArgumentParser) -> None:
    """The sweep's cases: its folder, definition file or preset, grid and Monte-Carlo draws."""
    p.add_argument("--out", type=Path, default=Path("reports/sweep"), help="results folder")
    p.add_argument(
        "--file",
        type=Path,
        default=None,
        metavar="TOML",
        help="sweep definition file (format above)",
    )
    p.add_argument(
        "--preset",
        default=None,
        choices=PRESETS,
        help="a shipped sweep definition (experiments/sweeps/NAME.toml; robustness: Monte-Carlo "
        "over the twin's uncertainty, pid and pdc); flags win over it",
    )
    p.add_argument(
        "--grid",
        action="append",
        default=[],
        metavar="KEY=V1,V2,...",
        help="grid dimension, repeatable (default: payload.mass=0,0.5,1,2,3,5 when "
        "neither --grid, --payload, --mc nor --file gives one)",
    )
    p.add_argument(
        "--payload",
        type=float,
        nargs="+",
        default=None,
        metavar="KG",
        help="shorthand for --grid payload.mass=...",
    )
    p.add_argument(
        "--mc",
        type=int,
        default=None,
        metavar="N",
        help="number of Monte-Carlo draws (default: none)",
    )
    p.add_argument("--seed", type=int, default=None, help="seed of the draws (default: 0)")
    p.add_argument(
        "--draw",
        action="append",
        default=[],
        metavar="KEY=DIST:P1,P2",
        help=f"drawn dimension, repeatable (distributions above), e.g. {DRAW_EXAMPLE} "
        "(the default motor constant, 5 %% standard deviation)",
    )
    p.add_argument(
        "--unknown",
        action="append",
        default=None,
        metavar="KEY",
        help="grid dimension the controller is NOT told (its compensation keeps the base "
        "twin's value), repeatable (default: grid values are known)",
    )
    p.add_argument(
        "--known",
        action="append",
        default=None,
        metavar="KEY",
        help="drawn dimension the controller IS told, repeatable (default: draws are unknown)",
    )


def _add_run_arguments(p: argparse.ArgumentParser) -> None:
    """What each case runs: controllers, plants, joints, run length and control period."""
    p.add_argument(
        "--controller", action="append", default=None, help="controller, repeatable (default: pid)"
    )
    p.add_argument(
        "--plant", action="append", default=None, help="plant, repeatable (default: coupled)"
    )
    p.add_argument(
        "--calibrate",
        action="store_true",
        help="every case's controller is told its start-up calibration's estimate (a short "
        "identification motion on its twin, experiments/self_calibration.py)",
    )
    p.add_argument(
        "--joint",
        action="append",
        default=None,
        choices=("q1", "q12"),
        help="joint a single-joint plant tracks, repeatable (default: both)",
    )
    p.add_argument(
        "--duration",
        type=float,
        default=None,
        metavar="S",
        help=f"run length, s (default: two laps, {DEFAULT_DURATION_S:.3f} s)",
    )
    p.add_argument(
        "--Ts",
        type=float,
        default=None,
        metavar="S",
        help=f"control period, s (default: {DEFAULT_TS_S})",
    )


def _add_execution_arguments(p: argparse.ArgumentParser) -> None:
    """Where and how the cases execute: backend, workers, chunks, records, SIL / PIL."""
    p.add_argument(
        "--backend",
        default=None,
        choices=BACKEND_NAMES,
        help="where cases run (default: batch; dask when --scheduler is given)",
    )
    p.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="Dask scheduler address, e.g. tcp://10.0.0.5:8786 (dask backend)",
    )
    p.add_argument(
        "--workers",
        type=int,
        default=None,
        help="processes of the processes backend (default: one per CPU)",
    )
    p.add_argument(
        "--nthread", type=int, default=0, help="C threads of a batched plant (0: one per CPU)"
    )
    p.add_argument(
        "--chunk",
        type=int,
        default=None,
        metavar="N",
        help="most twins per batched plant; rows are stored as each chunk finishes (default: 256)",
    )
    p.add_argument(
        "--records",
        action="store_true",
        default=None,
        help="store each case's record in OUT/records/HASH.npz",
    )
    p.add_argument(
        "--sil",
        type=Path,
        default=None,
        metavar="DIR",
        help="software in the loop: every case runs the compiled C export in DIR (rehabtwin "
        "export) of its controller (default: the Python controllers)",
    )
    p.add_argument(
        "--pil",
        type=Path,
        default=None,
        metavar="DIR",
        help="processor in the loop: every case runs on the emulated target of the export in "
        "DIR (rehabtwin export --target ...); one emulator per case, backend inline or "
        "processes",
    )


def _add_store_arguments(p: argparse.ArgumentParser) -> None:
    """The results store and the terminal: resume or start afresh, timeouts, progress."""
    p.add_argument("--fresh", action="store_true", help="discard stored rows instead of resuming")
    p.add_argument(
        "--new",
        action="store_true",
        help="OUT holds another sweep definition: replace it with this one (rows of the cases "
        "both share are kept, the others removed); without it another definition is refused",
    )
    p.add_argument(
        "--worker-timeout",
        type=float,
        default=DEFAULT_WORKER_TIMEOUT_S,
        metavar="S",
        help="dask backend: fail when no worker is connected for this long, s",
    )
    p.add_argument(
        "--no-progress",
        dest="progress",
        action="store_false",
        help="no progress bar (cases done / total, ETA) on stderr",
    )


def definition_from_args(args: argparse.Namespace) -> tuple[Any, dict[str, Any]]:
    """``(SweepDefinition, options)`` from a sweep file and the flags (flags win)."""
    from experiments.cli import reference_from_args
    from experiments.sweep_def import SweepDefinition

    data, base = _sweep_file(args)
    twin = _base_twin(args, data, base)
    grid = _grid(args, data)
    mc = dict(data.get("mc", {}))
    draws = _draws(args, mc)
    n_mc = _n_draws(args, mc)
    seed = args.seed if args.seed is not None else mc.get("seed", 0)
    if not grid and not n_mc:
        grid = {"payload.mass": [0.0, 0.5, 1.0, 2.0, 3.0, 5.0]}
    ref = {"kind": "ellipse"} | dict(data.get("reference", {}))
    ref |= reference_from_args(args)
    definition = SweepDefinition(
        grid=grid,
        controllers=args.controller or data.get("controllers", ["pid"]),
        plants=args.plant or data.get("plants", ["coupled"]),
        joints=args.joint or data.get("joints", ["q1", "q12"]),
        mc=n_mc,
        seed=seed,
        draws=draws,
        twin=twin,
        reference=ref,
        Ts=args.Ts if args.Ts is not None else data.get("Ts", DEFAULT_TS_S),
        duration=args.duration
        if args.duration is not None
        else data.get("duration", DEFAULT_DURATION_S),
        unknown=_names(args.unknown, data, "unknown"),
        known=_names(args.known, data, "known"),
        calibrate=getattr(args, "calibrate", False),
        sil=_sil(args, data, base),
        pil=_sil(args, data, base, key="pil"),
    )
    return definition, _options(args, data, definition)


def _sweep_file(args: argparse.Namespace) -> tuple[dict[str, Any], Path]:
    """The sweep file's contents (``--file`` or ``--preset``; empty without) and its folder."""
    from experiments.spec import SpecError
    from experiments.sweep_def import load_sweep_file

    file = args.file
    if getattr(args, "preset", None) is not None:
        if file is not None:
            raise SpecError("give --file or --preset, not both")
        file = Path(__file__).with_name("sweeps") / f"{args.preset}.toml"
    data = load_sweep_file(file) if file is not None else {}
    base = file.parent if file is not None else Path(".")
    return data, base


def _base_twin(args: argparse.Namespace, data: dict[str, Any], base: Path) -> Any:
    """The base twin: the config (flag, else the file's, relative to it), then --patient, the
    file's ``[set]`` and ``--set`` in that order."""
    from experiments.cli import apply_overrides, base_twin, parse_assignment

    config = args.config if args.config is not None else data.get("config")
    if config is not None:
        config = Path(config) if args.config is not None else base / config
    twin = base_twin(args, config)
    overrides: dict[str, Any] = {}
    if getattr(args, "patient", None) is not None:  # --patient NAME: before the file's [set]
        from twin.patient import profile_overrides

        overrides |= profile_overrides(args.patient)
    overrides |= dict(data.get("set", {}))
    overrides |= dict(parse_assignment(s) for s in args.overrides)
    return apply_overrides(twin, overrides)


def _grid(args: argparse.Namespace, data: dict[str, Any]) -> dict[str, list[Any]]:
    """The grid: the file's ``[grid]``, then each ``--grid`` (once per key) and ``--payload``."""
    from experiments.spec import SpecError
    from experiments.sweep_def import parse_grid

    grid = {k: list(v) if isinstance(v, list) else [v] for k, v in data.get("grid", {}).items()}
    given: dict[str, str] = {}  # a command-line dimension given twice is refused, not dropped
    for text in args.grid:
        key, values = parse_grid(text)
        if key in given:
            raise SpecError(
                f"--grid {key} is given twice ({given[key]!r} and {text!r}); give its values "
                f"once, e.g. --grid {key}=V1,V2,V3"
            )
        given[key] = text
        grid[key] = values
    if args.payload is not None:
        if "payload.mass" in given:
            raise SpecError("--payload is --grid payload.mass=...: give one of them, not both")
        grid["payload.mass"] = list(args.payload)
    return grid


def _draws(args: argparse.Namespace, mc: dict[str, Any]) -> dict[str, str]:
    """The drawn dimensions: the file's ``[mc] draw``, then each ``--draw`` (once per key)."""
    from experiments.spec import SpecError

    draws = dict(mc.get("draw", {}))
    drawn: set[str] = set()
    for text in args.draw:
        key, _, dist = text.partition("=")
        if key.strip() in drawn:
            raise SpecError(f"--draw {key.strip()} is given twice; give one distribution")
        drawn.add(key.strip())
        draws[key.strip()] = dist
    return draws


def _n_draws(args: argparse.Namespace, mc: dict[str, Any]) -> int:
    """The number of Monte-Carlo draws: ``--mc`` (at least 1), else the file's, else 0."""
    from experiments.spec import SpecError

    if args.mc is not None and args.mc < 1:
        raise SpecError(
            f"--mc must be >= 1 Monte-Carlo draws, got {args.mc} (leave it out for none)"
        )
    return args.mc if args.mc is not None else mc.get("n", 0)


def _options(args: argparse.Namespace, data: dict[str, Any], definition: Any) -> dict[str, Any]:
    """How the sweep executes: backend (a PIL sweep only inline or processes), scheduler,
    records."""
    scheduler = args.scheduler or data.get("scheduler")
    backend = args.backend or data.get("backend") or ("dask" if scheduler else "batch")
    if definition.pil is not None:  # one emulator per case: no batched plant
        if args.backend is None and data.get("backend") is None and not scheduler:
            backend = "inline"
        elif backend not in ("inline", "processes"):
            from experiments.sweep_def import SpecError

            raise SpecError(
                f"--pil runs one emulator per case: backend {backend!r} cannot; use inline or "
                "processes"
            )
    records = args.records if args.records is not None else bool(data.get("records", False))
    return {"backend": backend, "scheduler": scheduler, "records": records}


def _names(flags: list[str] | None, data: dict[str, Any], key: str) -> list[str]:
    """A list of dimension names from the flags, else the sweep file's ``key`` (a list)."""
    from experiments.sweep_def import SpecError

    if flags is not None:
        return list(flags)
    value = data.get(key, [])
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise SpecError(f"sweep file: {key} must be a list of dimension names, got {value!r}")
    return value


def _sil(
    args: argparse.Namespace, data: dict[str, Any], base: Path, key: str = "sil"
) -> str | None:
    """The ``--sil DIR`` (``--pil DIR``) flag, else the sweep file's ``sil`` (``pil``),
    relative to the file."""
    flag = getattr(args, key, None)
    if flag is not None:
        return str(flag)
    if data.get(key) is not None:
        return str(base / str(data[key]))
    return None


@dataclass
class SummaryWritten:
    """What :func:`write_summary` wrote: the figure paths, the number of rows and of them not
    ``ok`` (failed or invalid)."""

    figures: list[Path]
    n_rows: int
    bad: int


#: The parts of a row the sweep figures read (not the spec: a few hundred bytes per row).
_FIGURE_KEYS = ("hash", "status", "case", "metrics", "error")


@dataclass
class _Scan:
    """The first read of a sweep's rows: counts, the tables' optional columns, what the figures
    read (the Monte-Carlo summary, or the slim rows of a grid's figures)."""

    n_rows: int = 0
    bad: int = 0
    draw: bool = False
    unknown: bool = False
    monte_carlo: Any = None
    slim: list[dict[str, Any]] = field(default_factory=list)


def write_summary(
    out: Path,
    rows: Iterable[dict[str, Any]] | Callable[[], Iterable[dict[str, Any]]],
    parameters: list[str],
    *,
    mc: bool = False,
    files: Any = None,
) -> SummaryWritten:
    """``summary.md``, ``summary.csv`` and the summary figures.

    ``rows``: the rows, or a function that reads them again (a sweep's store, read from its
    file a row at a time: the rows are read twice, once for what the tables' columns and the
    figures need, once to write the tables line by line, so no table or row list is held).

    Figures (``figures/``), one set per plant (and joint of a single-joint plant): with one swept
    parameter, the handle RMS error (coupled) or the joint RMSE (single joint) against it, one
    line per controller (``sweep_<plant>.png``); with two, a heat map per controller
    (``heatmap_<plant>_<controller>.png``).  Monte-Carlo sweeps get the robustness report
    (:mod:`experiments.robustness`: ``robustness.md``, ``robustness.json``, ``mc_<plant>.png``,
    gathered a row at a time); more than two grid parameters get the table only.  ``files`` (the
    folder's :class:`experiments.store.OwnedFiles`) claims each file before it is written; a
    figure name held by a file rehabtwin did not write is skipped, with a note on stderr.
    """
    from experiments.reports import summary_ids

    def read() -> Iterable[dict[str, Any]]:
        return rows() if callable(rows) else rows

    plotted = not mc and bool(parameters) and len(parameters) <= 2
    scan = _scan_rows(read(), parameters, mc=mc, plotted=plotted)
    _write_tables(out, read, summary_ids(parameters, draw=scan.draw, unknown=scan.unknown))

    def written(paths: list[Path]) -> SummaryWritten:
        return SummaryWritten(paths, scan.n_rows, scan.bad)

    if scan.monte_carlo is not None and scan.n_rows:
        return written(_write_robustness(out, scan.monte_carlo, parameters, files))
    if not scan.slim or not plotted:
        return written([])
    return written(_write_grid_figures(out, scan.slim, parameters, files))


def _scan_rows(
    rows: Iterable[dict[str, Any]], parameters: list[str], *, mc: bool, plotted: bool
) -> _Scan:
    """The first read of the rows: columns, counts, what the figures need."""
    from experiments.robustness import MonteCarloSummary

    scan = _Scan(monte_carlo=MonteCarloSummary(parameters) if mc else None)
    for row in rows:
        scan.n_rows += 1
        scan.bad += row["status"] != "ok"
        case = row.get("case") or {}
        scan.draw = scan.draw or "draw" in case
        scan.unknown = scan.unknown or "unknown" in case
        if scan.monte_carlo is not None:
            scan.monte_carlo.add(row)
        elif plotted:
            violations = (row.get("safety") or {}).get("violations") or []
            scan.slim.append(
                {k: row.get(k) for k in _FIGURE_KEYS} | {"safety": {"violations": violations}}
            )
    return scan


def _write_tables(out: Path, read: Callable[[], Iterable[dict[str, Any]]], ids: Any) -> None:
    """``summary.md`` and ``summary.csv``: the second read of the rows, a line at a time."""
    from experiments.reports import csv_line, markdown_line, summary_header, summary_line
    from twin.record import atomic_writer

    header = summary_header(ids)
    with atomic_writer(out / "summary.md") as md, atomic_writer(out / "summary.csv") as sheet:
        md.write((markdown_line(header) + "|" + "|".join("---" for _ in header) + "|\n").encode())
        sheet.write(csv_line(header).encode())
        for row in read():
            cells, raw = summary_line(row, ids)
            md.write(markdown_line(cells).encode())
            sheet.write(csv_line(raw).encode())


def _write_robustness(out: Path, monte_carlo: Any, parameters: list[str], files: Any) -> list[Path]:
    """The Monte-Carlo report (percentiles, the distribution figure, failing draws); nothing
    when a file of it in ``out`` is not rehabtwin's.  Returns the figures written."""
    from experiments.robustness import REPORT_FILES, write_report

    if files is not None:
        foreign = files.foreign(list(REPORT_FILES))
        if foreign:
            print(
                f"rehabtwin: {', '.join(foreign)} in {out} not rehabtwin's; no robustness "
                "report written",
                file=sys.stderr,
            )
            return []
        plants = {g[1].replace("/", "_") for g in monte_carlo.groups}
        files.claim(*REPORT_FILES, *(f"figures/mc_{p}.png" for p in sorted(plants)))
    return write_report(out, monte_carlo, parameters)


def _claim_figure(out: Path, path: Path, files: Any) -> bool:
    """Claim a figure's name in ``out`` (False, with a note on stderr, when a file rehabtwin
    did not write holds it)."""
    name = path.relative_to(out).as_posix()
    if files is None:
        return True
    if files.foreign([name]):
        print(f"rehabtwin: {path} is not rehabtwin's; not overwritten", file=sys.stderr)
        return False
    files.claim(name)
    return True


def _write_grid_figures(
    out: Path, rows: list[dict[str, Any]], parameters: list[str], files: Any
) -> list[Path]:
    """A grid's figures: per plant (and joint), the error against one numeric parameter, or a
    heat map per controller over two.  Returns the figures written."""
    import matplotlib.pyplot as plt

    from experiments import plots

    def numeric(key: str) -> bool:
        return all(
            isinstance(r["case"].get(key), int | float) and not isinstance(r["case"].get(key), bool)
            for r in rows
        )

    figures: list[Path] = []
    if not all(numeric(p) for p in parameters):  # a named dimension (patient.profile): tables only
        return figures
    series: dict[tuple[str, str | None], list[dict[str, Any]]] = {}
    for r in rows:
        series.setdefault((r["case"]["plant"], r["case"]["joint"]), []).append(r)
    fig_dir = out / "figures"
    for (plant, joint), sel in series.items():
        if not any(r["status"] == "ok" for r in sel):
            continue
        tag = plant if joint is None else f"{plant}_{joint}"
        y = "metrics.handle_error_mm.rms_mm" if joint is None else f"metrics.joint_rmse_deg.{joint}"
        if plant != "coupled" and joint is None:
            continue
        if len(parameters) == 1:
            path = fig_dir / f"sweep_{tag}.png"
            if not _claim_figure(out, path, files):
                continue
            plt.close(plots.plot_sweep(sel, x=parameters[0], y=y, group="controller", path=path))
            figures.append(path)
            continue
        for ctrl in sorted({r["case"]["controller"] for r in sel}):
            rows_c = [r for r in sel if r["case"]["controller"] == ctrl]
            path = fig_dir / f"heatmap_{tag}_{ctrl}.png"
            if not _claim_figure(out, path, files):
                continue
            fig = plots.plot_heatmap(rows_c, x=parameters[0], y=parameters[1], z=y, path=path)
            plt.close(fig)
            figures.append(path)
    return figures


def stored_definition(out: Path) -> dict[str, Any] | None:
    """The definition ``out/sweep.json`` holds (without the run's bookkeeping), or None."""
    import json

    path = out / "sweep.json"
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {"unreadable": str(path)}
    if not isinstance(data, dict):
        return {"unreadable": str(path)}
    return {
        k: v for k, v in data.items() if k not in ("backend", "n_cases", "hashes", "produced_by")
    }


def _producer_change(out: Path, order: list[str]) -> str | None:
    """What changed since ``out``'s rows were computed, in words (None: nothing, or no earlier
    sweep): the model files or the code (:mod:`experiments.provenance`), read from ``sweep.json``
    and from the rows the new keys no longer find."""
    import json

    from experiments.provenance import produced_by

    try:
        data = json.loads((out / "sweep.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(data, dict) or not isinstance(data.get("hashes"), list):
        return None
    if set(data["hashes"]) == set(order):
        return None
    got = data.get("produced_by")
    before: dict[str, Any] = got if isinstance(got, dict) else {}
    now = produced_by()
    what = [
        f"{k} {before.get(k, '?')} -> {now[k]}"
        for k in ("model", "code")
        if before.get(k) != now[k]
    ]
    return ", ".join(what) or "the shipped gains"


def _definition_change(out: Path, definition: Any) -> list[str] | None:
    """The keys in which ``out``'s stored definition differs from ``definition`` (None: no
    stored definition, [] the same)."""
    import json

    from experiments.reports import jsonable

    stored = stored_definition(out)
    if stored is None:
        return None
    mine = json.loads(json.dumps(definition.to_dict(), default=jsonable))
    keys = sorted(set(stored) | set(mine))
    return [k for k in keys if stored.get(k, None) != mine.get(k, None)]


def run_sweep(
    out: Path,
    definition: Any,
    *,
    backend: str = "batch",
    scheduler: Any = None,
    records: bool = False,
    fresh: bool = False,
    new: bool = False,
    progress: bool = True,
    workers: int | None = None,
    nthread: int = 0,
    chunk: int | None = None,
    worker_timeout: float | None = DEFAULT_WORKER_TIMEOUT_S,
) -> dict[str, Any]:
    """Run (or resume) a sweep into ``out``; returns ``{"store", "hashes", "n_rows", "bad",
    "computed", "skipped"}``: the :class:`experiments.store.ResultStore`, the cases' hashes in
    definition order (``store.iter_rows(hashes)`` reads their rows), the number of rows, of
    them not ``ok``, computed now and found in the store.

    Rows reach the store as each chunk finishes (``chunk``: most twins per batched plant,
    default :data:`experiments.execute.BATCH_CHUNK`; a group's first plants are smaller,
    :data:`experiments.execute.FIRST_CHUNK`, so the first rows come in seconds), with
    ``status.json`` updated then; the progress bar moves within a chunk too (ticks done, on
    every backend); records are kept only with ``records``.  What the sweep
    holds is bounded whatever the number of cases: the cases are built one at a time (twice:
    once to check and hash them all before ``out`` changes, then as the executor takes them),
    the executor holds a few chunks (:func:`experiments.execute.execute_chunks`), the store
    holds each row's place in its file, not the row, and the summary is written from the file
    a row at a time.

    Everything is checked before ``out`` changes: the cases (each spec, each controller at its
    case's period), the files (nothing in ``out`` that rehabtwin did not write is overwritten)
    and the definition (``out`` holds one; another is refused unless ``new``, which keeps the
    rows of shared cases, or ``fresh``, which discards every row).  Then ``out`` is locked for
    the whole sweep.

    Raises
    ------
    SpecError
        A case that cannot run.
    FolderError
        A foreign file, or another definition without ``new`` / ``fresh``.
    FolderBusyError
        Another process is writing ``out``.
    KeyboardInterrupt
        After writing ``status.json`` = interrupted (finished rows are kept).
    """
    from experiments.store import FolderLock, OwnedFiles

    order = _case_hashes(definition)
    _check_folder(out, definition, order, records=records, new=new, fresh=fresh)  # OUT unchanged
    lock = FolderLock(out, command="sweep").acquire()
    files: OwnedFiles | None = None
    try:
        files, change = _check_folder(  # again, under the lock
            out, definition, order, records=records, new=new, fresh=fresh
        )
        store = _open_store(out, order, records=records, fresh=fresh, change=change)
        files.remove_previous(keep=("results.jsonl",))
        files.claim(*SWEEP_FILES)
        _write_definition(out, definition, backend, order)
        skipped = sum(h in store for h in order)
        computed, t0, started = _execute(
            store,
            definition,
            order,
            skipped,
            backend=backend,
            scheduler=scheduler,
            records=records,
            progress=progress,
            workers=workers,
            nthread=nthread,
            chunk=chunk,
            worker_timeout=worker_timeout,
        )
        summary = write_summary(
            out,
            lambda: store.iter_rows(order),
            definition.summary_parameters,
            mc=bool(definition.mc),
            files=files,
        )
        bad, n_rows = summary.bad, summary.n_rows
        store.write_status(
            "ok" if not bad else "failed",
            reason=f"{bad} of {n_rows} cases failed or are invalid" if bad else None,
            total=len(order),
            done=n_rows,
            computed=computed,
            skipped=skipped,
            started=started,
            wall_s=time.perf_counter() - t0,
            figures=[str(p.relative_to(out)) for p in summary.figures],
        )
        return {
            "store": store,
            "hashes": order,
            "n_rows": n_rows,
            "bad": bad,
            "computed": computed,
            "skipped": skipped,
        }
    finally:
        try:
            if files is not None:
                files.seal()
        finally:
            lock.release()


def _case_hashes(definition: Any) -> list[str]:
    """Every case built and validated once, one at a time (a sweep holds its cases' hashes,
    not their specs: they are built again as the run takes them), each controller checked at
    its case's period; returns the distinct hashes in definition order."""
    first_of: dict[tuple[Any, ...], tuple[dict[str, Any], Any]] = {}  # per controller check

    def hashes() -> Iterator[str]:
        for case, spec in definition.iter_cases():
            first_of.setdefault((spec.controller, spec.plant, spec.joint, spec.Ts), (case, spec))
            yield spec.hash

    order = list(dict.fromkeys(hashes()))
    definition.check_controllers(first_of.values())
    return order


def _check_folder(
    out: Path, definition: Any, order: list[str], *, records: bool, new: bool, fresh: bool
) -> tuple[Any, list[str] | None]:
    """Check ``out`` before it changes: not a run's folder, no foreign file at a sweep's names
    (or a record's), a readable rows file, the same definition (unless ``new`` / ``fresh``).

    Returns
    -------
    files : experiments.store.OwnedFiles
        The folder's owned files.
    change : list of str or None
        The keys in which the stored definition differs (None: none stored).
    """
    from experiments.store import FolderError, OwnedFiles, ResultStore, check_records

    if (out / "record.npz").exists() and (out / "config.json").exists():
        raise FolderError(
            f"{out} holds a run's folder (config.json, record.npz), which a sweep would "
            "replace; choose another --out"
        )
    files = OwnedFiles(out, legacy=SWEEP_LEGACY)
    files.check(SWEEP_FILES, what="this sweep")
    if records:  # a user's file at a case's record name survives: refused here
        check_records(out, order)
    ResultStore.check(out)  # a damaged rows file is refused before OUT changes
    change = _definition_change(out, definition)
    if change and not (new or fresh):
        raise FolderError(
            f"{out} holds another sweep definition (it differs in {', '.join(change)}); "
            "add --new to replace it there (the rows of the cases both share are kept, the "
            "others removed), or choose another --out"
        )
    return files, change


def _open_store(
    out: Path, order: list[str], *, records: bool, fresh: bool, change: list[str] | None
) -> Any:
    """The results store of ``out``: resumed, cleared (``fresh``), or kept to the rows this
    definition and this model and code still compute."""
    from experiments.store import ResultStore, read_status

    before = read_status(out)
    if before is not None and before.get("status") == "interrupted" and before.get("pid"):
        why = before.get("reason") or "interrupted"
        print(f"sweep: resuming {out} ({why})", file=sys.stderr)
    store = ResultStore(out, records=records)
    producer = None if (fresh or change) else _producer_change(out, order)
    if fresh:
        store.clear()
    elif change or producer:
        stale = store.keep_only(order)
        if producer:
            print(
                f"sweep: {out}'s stored rows were computed by another model or code "
                f"({producer}); {stale} stored row(s) removed, their cases computed "
                "again",
                file=sys.stderr,
            )
    return store


def _write_definition(out: Path, definition: Any, backend: str, order: list[str]) -> None:
    """``out/sweep.json``: the definition, the backend, the cases' hashes, their producer."""
    from experiments.provenance import produced_by
    from experiments.reports import write_json

    write_json(
        out / "sweep.json",
        definition.to_dict()
        | {
            "backend": backend,
            "n_cases": len(order),
            "hashes": order,
            "produced_by": produced_by(),
        },
    )


def _execute(
    store: Any,
    definition: Any,
    order: list[str],
    skipped: int,
    *,
    backend: str,
    scheduler: Any,
    records: bool,
    progress: bool,
    workers: int | None,
    nthread: int,
    chunk: int | None,
    worker_timeout: float | None,
) -> tuple[int, float, str]:
    """Run the cases the store lacks, a chunk at a time, each chunk's rows stored as it
    finishes, with the progress bar and ``status.json``; an interrupt or a failure writes
    ``status.json`` (interrupted / failed, the rows the file holds) and raises on.

    Returns
    -------
    computed : int
        Cases computed now.
    t0 : float
        ``time.perf_counter()`` when the first chunk was handed on, s.
    started : str
        When the run started (ISO time), for ``status.json``.
    """
    from tqdm import tqdm

    from experiments.execute import BATCH_CHUNK, execute_chunks
    from experiments.store import now_iso

    n_todo = len(order) - skipped
    pending: dict[str, dict[str, Any]] = {}  # the case of each spec handed to the executor
    given: set[str] = set()  # the hashes handed to it (a repeated case runs once)

    def todo() -> Iterator[Any]:
        """The specs still to run, built as the executor takes them (first of a hash)."""
        for case, spec in definition.iter_cases():
            h = spec.hash
            if h in store or h in given:
                continue
            given.add(h)
            pending[h] = case
            yield spec

    started = now_iso()
    store.write_status("running", total=len(order), done=skipped, started=started)
    bar = tqdm(
        total=len(order),
        initial=skipped,
        unit="case",
        disable=not progress,
        desc="sweep",
        file=sys.stderr,
        dynamic_ncols=True,
    )
    computed = 0
    partial = [0.0]  # cases' worth done in the tasks not finished yet (the executor's report)

    def show() -> None:  # the bar moves forward only, a whole case at a time, never past done
        at = skipped + computed + int(partial[0])
        if at > bar.n:
            bar.update(at - bar.n)

    def within(cases: float) -> None:  # the bar moves within a chunk
        partial[0] = cases
        show()

    extra: dict[str, Any] = {"worker_timeout": worker_timeout} if backend == "dask" else {}
    results = execute_chunks(
        todo(),
        backend=backend,
        scheduler=scheduler,
        workers=workers,
        nthread=nthread,
        records=records,
        total=n_todo,
        chunk=BATCH_CHUNK if chunk is None else chunk,
        progress=within if progress else None,
        **extra,
    )
    t0 = time.perf_counter()
    try:
        for chunk_results in results:  # each finished chunk: one write, then progress
            cases = [pending.pop(r.spec.hash) for r in chunk_results]
            store.add_many(chunk_results, cases)
            computed += len(chunk_results)
            partial[0] = 0.0  # until the executor reports the tasks still running
            show()
            store.write_status(
                "running", total=len(order), done=skipped + computed, started=started
            )
    except BaseException as exc:
        interrupted = isinstance(exc, KeyboardInterrupt)
        # done = the rows the rows FILE holds: an interrupt can land after a row was written
        # and before it was counted (here or in the store's memory), and the file is what a
        # re-run resumes from
        store.reload()
        store.write_status(
            "interrupted" if interrupted else "failed",
            reason=None if interrupted else f"{type(exc).__name__}: {exc}",
            total=len(order),
            done=sum(h in store for h in order),
            started=started,
        )
        raise
    finally:
        close = getattr(results, "close", None)
        if close is not None:
            close()
        bar.close()
    return computed, t0, started


def _main(args: argparse.Namespace) -> int:
    definition, options = definition_from_args(args)
    result = run_sweep(
        args.out,
        definition,
        backend=options["backend"],
        scheduler=options["scheduler"],
        records=options["records"],
        fresh=args.fresh,
        new=args.new,
        progress=args.progress,
        worker_timeout=args.worker_timeout,
        workers=args.workers,
        nthread=args.nthread,
        chunk=args.chunk,
    )
    with open(args.out / "summary.md", encoding="utf-8") as fh:  # a line at a time
        for line in fh:
            sys.stdout.write(line)
    print(
        f"sweep: {result['n_rows']} cases ({result['computed']} computed, {result['skipped']} "
        f"from the store), {result['bad']} failed or invalid; results in {args.out}/"
    )
    return 1 if result["bad"] else 0
