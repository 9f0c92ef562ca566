"""``rehabtwin readings``: rank the readings of the article's PDC law against its printed numbers.

rehabtwin readings --out DIR [--Ts S] [--twin-top N] [--bench-duration S] [--dz-widths W ...]
                   [--workers N]
"""

from __future__ import annotations

import argparse
from pathlib import Path

from experiments.outputs import declare
from twin import constants as C

DESCRIPTION = """\
Run every reading of the article's PDC law (controllers/article_readings.py: mounting and gain
sign per joint, error sign, premise u(k) or u(k-1), affine terms, drive with a fitted dead-zone
width (0-10 counts), single-actuator gains, initial condition, q12 block, delayed state) on the
article's TS model; the best laws also on the twin (bench sine, coupled ellipse). Each distinct
run counts once; ranked under both hypotheses (section 4.x = TS-model runs / = the complete-
system SIMU runs of Tables 5/7). Writes DIR/readings.{md,csv,json}, readings_ts.csv and
readings.png. About two minutes on 2 cores."""


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``readings`` command."""
    from experiments.cli import HelpFormatter

    p = subparsers.add_parser("readings", help="rank the readings of the article's PDC law",
                              description=DESCRIPTION, formatter_class=HelpFormatter)  # fmt: skip
    p.add_argument("--out", type=Path, required=True, metavar="DIR", help="output folder")
    p.add_argument("--Ts", type=float, default=C.ARTICLE_TS_ASSUMED_S,
                   help="period of the ranking (s; default the assumed Ts)")  # fmt: skip
    p.add_argument("--twin-top", type=int, default=3, metavar="N",
                   help="best laws per hypothesis run on the twin (0: none)")  # fmt: skip
    p.add_argument("--bench-duration", type=float, default=100.0, metavar="S",
                   help="bench-twin horizon (s; the sine's period is 200 s)")  # fmt: skip
    p.add_argument("--dz-widths", type=float, nargs="+", default=None, metavar="W",
                   help="dead-zone widths the fit tries (counts, each in [0, 10]; default "
                   "1, 2, ..., 10, the best families refined by ±0.5)")  # fmt: skip
    p.add_argument("--workers", type=int, default=2, help="processes for the bench runs")
    p.set_defaults(func=run, outputs=declare(*OUTPUTS, command="readings"))


#: The files ``readings`` writes in its ``--out`` (experiments.store.writing).
OUTPUTS: tuple[str, ...] = (
    "readings.md", "readings.csv", "readings.json", "readings_ts.csv", "readings.png",
    "readings_ts.png",
)  # fmt: skip


def run(args: argparse.Namespace) -> int:
    """Run the study."""
    import math

    from controllers.article_readings import DZ_MAX
    from experiments.readings import DZ_GRID, run_readings
    from twin.errors import ConfigError

    if not (math.isfinite(args.Ts) and args.Ts > 0):
        raise ConfigError(f"--Ts must be a positive number of seconds, got {args.Ts}")
    if args.twin_top < 0:
        raise ConfigError(f"--twin-top must be >= 0, got {args.twin_top}")
    if not (math.isfinite(args.bench_duration) and args.bench_duration >= 1.0):
        raise ConfigError(f"--bench-duration must be >= 1 s, got {args.bench_duration}")
    if args.workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {args.workers}")
    grid = DZ_GRID
    if args.dz_widths is not None:
        bad = [w for w in args.dz_widths if not (math.isfinite(w) and 0.0 <= w <= DZ_MAX)]
        if bad:
            raise ConfigError(f"--dz-widths: {bad[0]:g} is outside the fitted range "
                              f"[0, {DZ_MAX:g}] counts")  # fmt: skip
        grid = tuple(sorted(set(args.dz_widths)))
    from experiments.store import writing

    with writing(args.outputs(args)):
        run_readings(args.out, Ts=args.Ts, twin_top=args.twin_top,
                     bench_duration=args.bench_duration, workers=args.workers,
                     dz_grid=grid)  # fmt: skip
    print(f"wrote {args.out}/readings.md")
    return 0
