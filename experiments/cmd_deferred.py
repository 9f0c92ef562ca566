"""``rehabtwin deferred``: the article's controller, pdc and pid, decoupled vs coupled.

rehabtwin deferred --out DIR [--full] [--no-figures]
"""

from __future__ import annotations

import argparse
from pathlib import Path

from experiments.outputs import declare

DESCRIPTION = """\
The validation the article deferred (section 3.9): pdc-article (the article's PDC under its
best reading), pdc and pid along the ellipse on the TS model and the bench twin (each joint on
its own actuator) and on the coupled twin (nominal and the article-matched preset, or the
preset --twin-preset NAME names), with
payload 0 / 1.5 / 3 kg, trajectory speed x0.5 / x1 / x2 and the counterweight off / on. The
default varies one factor at a time around 1.5 kg, x1, off (about 2 min on 2 cores); --full
runs the factorial (18 conditions). Writes DIR/deferred.{md,csv,json} and figures: joint RMSE
(deg), handle RMSE (mm) and coupling-torque RMS (N m) per run."""


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``deferred`` command."""
    from experiments.cli import HelpFormatter

    p = subparsers.add_parser(
        "deferred",
        help="the article's controller decoupled vs coupled",
        description=DESCRIPTION,
        formatter_class=HelpFormatter,
    )
    p.add_argument("--out", type=Path, required=True, metavar="DIR", help="output folder")
    p.add_argument("--full", action="store_true", help="the factorial of every condition")
    p.add_argument("--no-figures", action="store_true", help="tables only")
    p.add_argument(
        "--twin-preset",
        default="article",
        metavar="NAME",
        help="twin preset of the second bench / coupled pair (twin/presets/NAME.json; default "
        "'article', the twin calibrated to the article's TS model; the first pair is 'nominal')",
    )
    p.set_defaults(func=run, outputs=declare(*OUTPUTS, command="deferred"))


#: The files ``deferred`` writes in its ``--out`` (experiments.store.writing).
OUTPUTS: tuple[str, ...] = ("deferred.md", "deferred.csv", "deferred.json", "deferred_*.png")


def run(args: argparse.Namespace) -> int:
    """Run the study."""
    from experiments.deferred import run_deferred
    from experiments.store import writing
    from twin.presets import describe

    describe(args.twin_preset)  # an unknown preset: one line naming the valid ones, exit 2
    with writing(args.outputs(args)):
        run_deferred(
            args.out, full=args.full, figures=not args.no_figures, matched=args.twin_preset
        )
    print(f"wrote {args.out}/deferred.md")
    return 0
