"""``rehabtwin identify``: Table 3 on the twin, calibration of the twin, the article's Ts.

rehabtwin identify table3 --out DIR [--plant bench|article] [--epochs 10000] [--seed 0]
rehabtwin identify calibrate (--csv LOG.csv | --from-article) --out DIR [--ts S | --ts-search LO HI]
                             [--preset-out FILE.json]
rehabtwin identify ts [--out DIR] [--no-tables]
rehabtwin identify ts-model --joint q1|q12 --out DIR [--epochs N] [--ship]
rehabtwin identify startup --out DIR [--mc 50] [--seed 2026]
"""

from __future__ import annotations

import argparse
import contextlib
import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from experiments.outputs import Outputs, declare
from identification.calibration import DEFAULT_FIT, FITTABLE
from twin.constants import ARTICLE_TS_ASSUMED_S
from twin.errors import ConfigError


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``identify`` command and its two stages."""
    p = subparsers.add_parser("identify", help="ANFIS identification (Table 3) and calibration")
    sub = p.add_subparsers(dest="stage", metavar="STAGE")
    sub.required = True
    _add_table3(sub)
    _add_calibrate(sub)

    from experiments.robot_ts_runs import register_cli as _ts_model  # rehabtwin identify ts-model
    from experiments.self_calibration import register_cli as _startup  # identify startup

    _ts_model(sub)
    _startup(sub)
    _add_ts(sub)


def _add_table3(sub: argparse._SubParsersAction) -> None:
    """``identify table3``: the article's Table 3 re-run on a plant."""
    t3 = sub.add_parser("table3", help="re-run the article's Table 3 on a plant")
    t3.add_argument("--out", type=Path, required=True, help="output folder")
    t3.add_argument(
        "--plant",
        choices=("bench", "article"),
        default="bench",
        help="bench twin (default) or the article's TS model",
    )
    t3.add_argument("--epochs", type=int, default=10_000, help="ANFIS epochs (article: 10000)")
    t3.add_argument("--samples", type=int, default=1275, help="staircase length (article: 1275)")
    t3.add_argument(
        "--ts",
        type=float,
        default=None,
        help=f"sampling period in s (default {ARTICLE_TS_ASSUMED_S}, the article's estimated Ts)",
    )
    t3.add_argument("--seed", type=int, default=0, help="staircase seed (checking data: seed+1)")
    t3.add_argument("--no-plots", action="store_true", help="skip the figures")
    t3.set_defaults(
        func=_table3,
        outputs=declare(
            "table3.md",
            "table3.csv",
            "table3.json",
            "model_*.json",
            "excitation_*.csv",
            "fig12_learning_data.png",
            "membership_functions.png",
            "fig14_surfaces.png",
            command="identify table3",
        ),
    )


def _add_calibrate(sub: argparse._SubParsersAction) -> None:
    """``identify calibrate``: the bench twin fitted to a record (a CSV log, or the article's
    TS model: the article twin)."""
    cal = sub.add_parser("calibrate", help="fit the bench twin to a recorded response")
    src = cal.add_mutually_exclusive_group(required=True)
    src.add_argument("--csv", type=Path, help="log with columns t, pwm, angle_deg|angle_rad")
    src.add_argument(
        "--from-article",
        action="store_true",
        help="use the article's TS model driven by the staircase as the record",
    )
    cal.add_argument("--out", type=Path, required=True, help="output folder")
    ts = cal.add_mutually_exclusive_group()
    ts.add_argument("--ts", type=float, default=None, help="sampling period in s")
    ts.add_argument(
        "--ts-search",
        type=float,
        nargs=2,
        metavar=("LO", "HI"),
        help="search Ts in [LO, HI] s instead (--from-article default: the settled "
        f"{ARTICLE_TS_ASSUMED_S} s)",
    )
    cal.add_argument(
        "--fit",
        nargs="+",
        default=None,
        choices=sorted(FITTABLE),
        help=f"parameters to fit (--csv and --ts-search; default {' '.join(DEFAULT_FIT)}); "
        "--from-article alone calibrates the article twin: Coulomb friction and dead zone on a "
        "physical grid, the rest fitted (experiments/article_twin.py)",
    )
    cal.add_argument(
        "--samples",
        type=int,
        default=None,
        help="staircase length (--from-article; default 1275 with --ts-search, 640 for the "
        "article twin's grid fits)",
    )
    _add_calibration_fit_arguments(cal)
    cal.set_defaults(func=_calibrate, outputs=_calibrate_outputs)


def _add_calibration_fit_arguments(cal: argparse.ArgumentParser) -> None:
    """The fit's options of ``identify calibrate``: the article twin's grids, the staircase's
    seed, the least-squares budget, the shooting window, the preset file."""
    cal.add_argument(
        "--coulomb-grid",
        type=float,
        nargs="+",
        default=None,
        metavar="NM",
        help="the article twin's Coulomb friction grid (N·m, output; default 0.1 0.5 2; each in "
        "the physical bounds)",
    )
    cal.add_argument(
        "--deadzone-grid",
        type=float,
        nargs="+",
        default=None,
        metavar="COUNTS",
        help="the article twin's dead-zone grid (PWM counts; default 1 5 10; each in the "
        "physical bounds)",
    )
    cal.add_argument("--seed", type=int, default=0, help="staircase seed (--from-article)")
    cal.add_argument(
        "--max-iters",
        type=int,
        default=None,
        help="least-squares evaluations per fit (default 30; article twin 15)",
    )
    cal.add_argument(
        "--chunk",
        type=int,
        default=20,
        help="multiple-shooting window in ticks (0: one free run over the record)",
    )
    cal.add_argument(
        "--preset-out",
        type=Path,
        default=None,
        help="also write the result as a twin preset file (twin/presets/<name>.json layout)",
    )


def _add_ts(sub: argparse._SubParsersAction) -> None:
    """``identify ts``: the evidence for the article's sampling period."""
    tsp = sub.add_parser("ts", help="the evidence for the article's sampling period")
    tsp.add_argument("--out", type=Path, default=None, help="write sampling_period.{md,json} here")
    tsp.add_argument(
        "--no-tables", action="store_true", help="skip the printed-table evidence (needs no GWO)"
    )
    tsp.set_defaults(
        func=_ts,
        outputs=declare("sampling_period.md", "sampling_period.json", command="identify ts"),
    )


def _calibrate_outputs(args: argparse.Namespace) -> Outputs:
    """What ``identify calibrate`` writes: its report folder and the ``--preset-out`` file."""
    names: tuple[str, ...] = (
        "calibration.md",
        "calibration.json",
        "calibrated_config.json",
        "calibration_record.csv",
        "calibration_fit.png",
    )
    if args.from_article and args.ts_search is None:  # the article twin
        names = ("article_twin.md", "article_twin.json", "front.csv")
    extra = (
        ()
        if args.preset_out is None
        else (Outputs.file(args.preset_out, command="identify calibrate", flag="--preset-out"),)
    )
    return Outputs(args.out, names, command="identify calibrate", also=extra)


def _table3(args: argparse.Namespace) -> int:
    from experiments.identification_runs import run_table3, table3_markdown
    from experiments.store import writing

    if args.epochs < 1 or args.samples < 50:
        raise ConfigError("--epochs must be >= 1 and --samples >= 50")
    if args.ts is not None and not (math.isfinite(args.ts) and args.ts > 0):
        raise ConfigError(f"--ts must be a positive sampling period in s, got {args.ts}")
    if args.seed < 0:
        raise ConfigError(f"--seed must be >= 0, got {args.seed}")
    print(f"identify table3: plant={args.plant}, {args.samples} samples, {args.epochs} epochs")
    with writing(args.outputs(args)):
        summary = run_table3(
            args.out,
            plant=args.plant,
            epochs=args.epochs,
            n=args.samples,
            Ts=ARTICLE_TS_ASSUMED_S if args.ts is None else args.ts,
            seed=args.seed,
            plots=not args.no_plots,
        )
    print(table3_markdown(summary))
    print(f"written to {args.out}/ (table3.md, table3.csv, table3.json, model_*.json, *.png)")
    return 0


def _ts(args: argparse.Namespace) -> int:
    from experiments.sampling_runs import run_ts_report
    from experiments.store import writing

    if args.out is None:
        run_ts_report(None, tables=not args.no_tables)
        return 0
    with writing(args.outputs(args)):
        run_ts_report(args.out, tables=not args.no_tables)
    return 0


def _calibrate(args: argparse.Namespace) -> int:
    from experiments.store import writing

    _check_calibrate(args)  # bad input refused before anything is written
    with writing(args.outputs(args)), _expected_sensor_mismatch():
        _calibrate_run(args)
    return 0


class _SensorMismatch:
    """absl logging filter: drops mujoco.sysid's "Sensor data dimension 1 does not match model
    sensor dimension 2", expected here (a log measures the angle only; the bench model has more
    sensors; the calibration's residual compares the angle alone,
    ``identification.calibration``), so no user could act on it."""

    def filter(self, record: object) -> bool:
        return "does not match model sensor dimension" not in str(getattr(record, "msg", ""))


@contextlib.contextmanager
def _expected_sensor_mismatch() -> Iterator[None]:
    """:class:`_SensorMismatch` on the absl logger while the calibration runs."""
    import logging

    logger = logging.getLogger("absl")
    f = _SensorMismatch()
    logger.addFilter(f)
    try:
        yield
    finally:
        logger.removeFilter(f)


def _check_calibrate(args: argparse.Namespace) -> None:
    """The ``identify calibrate`` flags that can be checked before any work."""
    if args.csv is not None and not args.csv.is_file():
        raise ConfigError(f"--csv {args.csv}: no such file (a log with columns t, pwm, angle_deg)")
    if args.ts is not None and not (math.isfinite(args.ts) and args.ts > 0):
        raise ConfigError(f"--ts must be a positive sampling period in s, got {args.ts}")
    if args.ts_search is not None:
        lo, hi = args.ts_search
        if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo < hi):
            raise ConfigError(f"--ts-search needs 0 < LO < HI s, got {lo} {hi}")
    samples = 1275 if args.samples is None else args.samples
    iters = 30 if args.max_iters is None else args.max_iters
    if samples < 50 or iters < 1 or args.chunk < 0 or args.seed < 0:
        raise ConfigError("--samples must be >= 50, --max-iters >= 1, --chunk >= 0, --seed >= 0")
    article_twin = args.from_article and args.ts_search is None
    if article_twin:
        _check_article_twin(args)
    elif args.coulomb_grid is not None or args.deadzone_grid is not None:
        raise ConfigError(
            "--coulomb-grid / --deadzone-grid apply to --from-article without "
            "--ts-search (the article twin) only"
        )


def _check_article_twin(args: argparse.Namespace) -> None:
    """The article twin's flags (before anything is written)."""
    from identification.calibration import PHYSICAL_BOUNDS

    if args.fit is not None:
        raise ConfigError(
            "--fit does not apply to --from-article: the article twin fits the motor constant, "
            "viscous friction and rotor inertia with the Coulomb friction and dead zone on a "
            "physical grid; use --csv (or --ts-search) to fit a chosen set"
        )
    if args.chunk < 3:
        raise ConfigError(f"--chunk must be >= 3 for the article twin, got {args.chunk}")
    for key, name in (("coulomb_grid", "friction.coulomb"), ("deadzone_grid", "driver.deadzone")):
        lo, hi = PHYSICAL_BOUNDS[name]
        for g in getattr(args, key) or ():
            if not (math.isfinite(g) and lo <= g <= hi):
                flag = "--" + key.replace("_", "-")
                raise ConfigError(
                    f"{flag}: {g:g} is outside the physical bounds of {name}, [{lo:g}, {hi:g}]"
                )


def _calibrate_run(args: argparse.Namespace) -> None:
    import json
    import shlex
    import sys

    from experiments.identification_runs import run_calibration
    from twin.presets import FORMAT
    from twin.record import atomic_write_text

    if args.from_article and args.ts_search is None:
        _article_twin(args)
        return
    report = run_calibration(
        args.out,
        csv=args.csv,
        from_article=args.from_article,
        n=1275 if args.samples is None else args.samples,
        Ts=args.ts,
        ts_bounds=tuple(args.ts_search) if args.ts_search else None,
        fit=tuple(args.fit or DEFAULT_FIT),
        seed=args.seed,
        max_iters=args.max_iters or 30,
        chunk=args.chunk,
    )
    print(f"written to {args.out}/ (calibration.md, calibration.json, calibrated_config.json)")
    if args.preset_out is not None:
        preset = {
            "format": FORMAT,
            "name": args.preset_out.stem,
            "description": f"Bench twin calibrated to: {report['source']} at Ts = "
            f"{report['Ts']:g} s; fitted {', '.join(report['values'])} with mujoco.sysid over "
            f"{report['chunk']}-tick windows. Fitted values below 1e-9 are written as 0.",
            "command": "rehabtwin " + " ".join(shlex.quote(a) for a in sys.argv[1:]),
            "fit": {
                k: report[k]
                for k in (
                    "Ts",
                    "chunk",
                    "values",
                    "ci95",
                    "fit_percent_windows",
                    "rmse_deg_windows",
                    "fit_percent",
                    "rmse_deg",
                    "fit_percent_nominal",
                )
            },
            "config": _changed_sections(report["config"]),
        }
        atomic_write_text(args.preset_out, json.dumps(preset, indent=2) + "\n")
        print(f"preset written to {args.preset_out}")


def _article_twin(args: argparse.Namespace) -> None:
    """``--from-article`` without a Ts search: the article twin (experiments/article_twin.py)."""
    import json
    import shlex
    import sys

    from experiments.article_twin import calibrate_article_twin, preset_dict
    from twin.record import atomic_write_text

    n = 640 if args.samples is None else args.samples
    grids: dict[str, Any] = {}
    for key in ("coulomb_grid", "deadzone_grid"):
        if getattr(args, key) is not None:
            grids[key] = tuple(getattr(args, key))
    res = calibrate_article_twin(
        args.out,
        n=n,
        seed=args.seed,
        Ts=ARTICLE_TS_ASSUMED_S if args.ts is None else args.ts,
        chunk=args.chunk,
        max_iters=args.max_iters or 10,
        **grids,
    )
    print(f"written to {args.out}/ (article_twin.md, article_twin.json, front.csv)")
    if args.preset_out is not None:
        cmd = "rehabtwin " + " ".join(shlex.quote(a) for a in sys.argv[1:])
        atomic_write_text(args.preset_out, json.dumps(preset_dict(res, cmd), indent=2) + "\n")
        print(f"preset written to {args.preset_out}")


def _changed_sections(config: dict) -> dict:
    """The keys of a TwinConfig dict that differ from the defaults (tiny values written as 0)."""
    from twin.config import TwinConfig

    default = TwinConfig().to_dict()
    out: dict = {}
    for sec, values in config.items():
        for key, v in values.items():
            if v != default[sec][key]:
                if isinstance(v, float) and abs(v) < 1e-9:
                    v = 0.0
                out.setdefault(sec, {})[key] = v
    return out
