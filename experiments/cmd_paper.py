"""``rehabtwin paper``: every numeric result of the article regenerated beside its printed value.

rehabtwin paper --out DIR [--full] [--force] [--only SECTION ...] [--no-progress]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from experiments.outputs import declare

#: Section names (:data:`experiments.paper.SECTIONS`, listed here so ``--help`` imports nothing).
SECTION_NAMES: tuple[str, ...] = (
    "table3",
    "tables5_7",
    "gains6_8",
    "sine",
    "ellipse",
    "coupled",
    "readings",
)

DESCRIPTION = """\
Regenerate the article's numeric results on the twin and write OUT/report.md (Markdown with
figures): Table 3 (ANFIS), Tables 5 and 7 (GWO tuning), the gains of Tables 6/8 against the
printed blocks, the section 4.3 sinusoid (45 deg, 0.005 Hz) on the TS model and the bench twin,
the section 4.5 ellipse (Eq. 40), and the coupled-twin validation the article deferred. Each
value is set beside the article's.

Budgets: the default (quick, about 30 s on 2 cores) runs 500 ANFIS epochs, the article's first
three GWO settings (5x10, 15x15, 30x15) and half a period (100 s) of the sinusoid, and says so in
the report; --full runs the article's budgets (10000 epochs, all five GWO settings up to 100x100,
one period, 200 s: about 2 minutes on 2 cores). Each budget flag below overrides one item of the
chosen budget. The ellipse runs two laps (4 pi s) in both.

Resuming: each section writes OUT/sections/NAME.json; a re-run with the same budget, preset,
seed and Ts reuses finished sections (and finished runs, OUT/runs/results.jsonl) unless --force.
A failed section is reported in the report; the others are still written; exit status 1.

Sections: """ + ", ".join(SECTION_NAMES)


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``paper`` command."""
    from experiments.cli import HelpFormatter

    p = subparsers.add_parser(
        "paper",
        help="the article's numeric results regenerated beside the printed values",
        description=DESCRIPTION,
        formatter_class=HelpFormatter,
    )
    _add_report_arguments(p)
    _add_run_arguments(p)
    _add_budget_arguments(p)
    p.set_defaults(
        func=_main,
        outputs=declare(
            *OUTPUTS, command="paper", clean=False, legacy=LEGACY, legacy_marker="sections/*.json"
        ),
    )


def _add_report_arguments(p: argparse.ArgumentParser) -> None:
    """The report: its folder, the budget, re-runs and the sections to run."""
    p.add_argument(
        "--out",
        type=Path,
        required=True,
        metavar="DIR",
        help="report folder (created): report.md, sections/, figures/, runs/",
    )
    p.add_argument(
        "--full",
        action="store_true",
        help="the article's budgets (about 2 min on 2 cores) instead of the quick default",
    )
    p.add_argument(
        "--force", action="store_true", help="re-run sections (and runs) already stored in DIR"
    )
    p.add_argument(
        "--only",
        nargs="+",
        choices=SECTION_NAMES,
        default=None,
        metavar="SECTION",
        help="run only these sections (the report keeps the others' stored "
        "results); one of: " + ", ".join(SECTION_NAMES),
    )


def _add_run_arguments(p: argparse.ArgumentParser) -> None:
    """How the runs go: the twin preset, the seed, the workers, progress lines."""
    p.add_argument(
        "--twin-preset",
        "--preset",
        dest="preset",
        default=None,
        metavar="NAME",
        help="twin preset of every twin run (default: twin.presets.DEFAULT, "
        "'article', the twin calibrated to the article's TS model)",
    )
    p.add_argument(
        "--seed",
        type=int,
        default=0,
        help="seed of the Table 3 staircases (training: seed, checking: seed + 1)",
    )
    p.add_argument(
        "--workers",
        type=int,
        default=1,
        help="processes for the twin runs (1: all in this process)",
    )
    p.add_argument(
        "--no-progress",
        dest="progress",
        action="store_false",
        help="no progress lines on stderr (default: progress on)",
    )


def _add_budget_arguments(p: argparse.ArgumentParser) -> None:
    """The budget overrides, each replacing one item of the quick / full budget."""
    g = p.add_argument_group("budget overrides (each replaces one item of the quick/full budget)")
    g.add_argument(
        "--epochs",
        type=int,
        default=None,
        metavar="N",
        help="ANFIS epochs of Table 3 (quick 500, full 10000)",
    )
    g.add_argument(
        "--settings",
        default=None,
        metavar="ITxAG,...",
        help="GWO settings of Tables 5/7, iterations x agents (quick 5x10,15x15,30x15; "
        "full adds 50x50,100x100)",
    )
    g.add_argument(
        "--sine-duration",
        type=float,
        default=None,
        metavar="S",
        help="horizon of the sinusoid and of E1, s (quick 100, full 200)",
    )
    g.add_argument(
        "--ellipse-duration",
        type=float,
        default=None,
        metavar="S",
        help="horizon of the ellipse, of the coupled runs and of E2, s (4 pi = 12.57, "
        "two laps, in both budgets)",
    )


#: What ``paper`` writes in its ``--out`` (experiments.store.writing; it resumes from these, so
#: a re-run does not clean them first).
OUTPUTS: tuple[str, ...] = (
    "report.md",
    "sections/*.json",
    "figures/sine_*.png",
    "figures/ellipse_*.png",
    "figures/coupled_*.png",
    "runs/**/*",
    "table3/*",
    "tuning/*",
    "readings/*",
)
#: What a ``paper`` folder written before manifests existed holds as the command's own, by name
#: (adopted when one of its ``sections/<name>.json`` is a section record naming ``<name>``): the
#: report, the sections' records, the section figures, the runs' store and records, and the
#: files of the folders the sections write.
LEGACY: tuple[str, ...] = (
    "report.md",
    *(f"sections/{n}.json" for n in SECTION_NAMES),
    "figures/sine_*.png",
    "figures/ellipse_*.png",
    "figures/coupled_*.png",
    "runs/results.jsonl",
    "runs/status.json",
    "runs/records/*.npz",
    "table3/*",
    "tuning/*",
    "readings/*",
)


def _settings(text: str) -> tuple[tuple[int, int], ...]:
    from twin.errors import ConfigError

    out = []
    for part in text.split(","):
        try:
            it, ag = (int(x) for x in part.lower().split("x"))
        except ValueError:
            raise ConfigError(
                f"--settings: {part!r} is not ITERATIONSxAGENTS (e.g. 5x10)"
            ) from None
        out.append((it, ag))
    return tuple(out)


def _main(args: argparse.Namespace) -> int:
    import dataclasses
    import time

    from experiments.paper import FULL, QUICK, run_paper

    budget = FULL if args.full else QUICK
    changes: dict[str, Any] = {
        k: v
        for k, v in (
            ("anfis_epochs", args.epochs),
            ("gwo_settings", _settings(args.settings) if args.settings else None),
            ("sine_duration_s", args.sine_duration),
            ("ellipse_duration_s", args.ellipse_duration),
        )
        if v is not None
    }
    if changes:
        budget = dataclasses.replace(budget, name="custom", **changes)
    from twin import presets
    from twin.errors import ConfigError

    if args.workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {args.workers}")
    if args.seed < 0:
        raise ConfigError(f"--seed must be >= 0, got {args.seed}")
    presets.describe(presets.DEFAULT if args.preset is None else args.preset)  # before OUT

    def log(msg: str) -> None:
        print(msg, file=sys.stderr, flush=True)

    from experiments.store import writing

    t0 = time.perf_counter()
    with writing(args.outputs(args)):
        results = run_paper(
            args.out,
            budget=budget,
            preset=args.preset,
            seed=args.seed,
            workers=args.workers,
            force=args.force,
            only=tuple(args.only) if args.only else None,
            progress=args.progress,
            log=log,
        )
    report = Path(args.out) / "report.md"
    failed = {n: r for n, r in results.items() if r.get("status") != "ok"}
    print(f"{report} ({budget.name} budget, {time.perf_counter() - t0:.0f} s)")
    if failed:
        first = next(iter(failed.values()))["error"]
        print(
            f"rehabtwin paper: error: {len(failed)} section(s) failed: {', '.join(failed)} "
            f"(first: {first}); the other sections are in {report}",
            file=sys.stderr,
        )
        return 1
    return 0
