"""``rehabtwin tune verdict``: issue 26's fair verdict (:mod:`experiments.verdict_runs`), its
command line only (the run code is imported when the command runs: the CLI's discovery of
subcommands stays light)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from experiments.outputs import declare


def register_cli(sub: Any) -> None:
    """Add ``rehabtwin tune verdict``."""
    q = sub.add_parser(
        "verdict",
        help="issue 26's fair verdict: every GWO run per seed held out, each design's selected "
        "seed (by tuning cost) over Monte-Carlo draws told / not told / self-calibrated, "
        "bootstrap interval on the p99 difference to pid",
    )
    q.add_argument("--out", required=True, help="output folder (created; reused: resumes)")
    q.add_argument(
        "--runs",
        nargs="+",
        required=True,
        type=Path,
        metavar="DIR",
        help="tune coupled output folders (their runs/ files; one budget)",
    )
    q.add_argument("--mc", type=int, default=1000, help="draws, told and not told (default 1000)")
    q.add_argument(
        "--mc-calibrated",
        type=int,
        default=None,
        metavar="N",
        help="of them, draws self-calibrated (default all; 0: none)",
    )
    q.add_argument(
        "--reuse",
        nargs="+",
        type=Path,
        default=[],
        metavar="DIR",
        help="other tune verdict folders whose Monte-Carlo results of the same gains, belief and "
        "draws are taken instead of running them again (default: none)",
    )
    q.add_argument(
        "--beliefs",
        nargs="+",
        default=None,
        metavar="BELIEF",
        help="beliefs run: told, 'not told', self-calibrated (default all three)",
    )
    q.add_argument("--workers", type=int, default=1, help="processes (default 1)")
    q.add_argument("--resamples", type=int, default=2000, help="bootstrap resamples (>= 100)")
    q.add_argument("--boot-seed", type=int, default=2026, help="seed of the bootstrap")
    q.set_defaults(
        func=_cli,
        outputs=declare(
            "seeds.md",
            "seeds.json",
            "calibration.json",
            "mc/*",
            "verdict.md",
            "verdict.json",
            command="tune verdict",
            clean=False,
        ),
    )


def _cli(args: Any) -> int:
    from experiments.store import preflight, writing
    from twin.errors import ConfigError

    preflight(args.outputs(args))  # a user's file or another writer: refused before the rest
    if args.workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {args.workers}")
    if args.resamples < 100:
        raise ConfigError(f"--resamples must be >= 100, got {args.resamples}")
    if args.mc < 2:
        raise ConfigError(f"--mc must be >= 2 draws (a bootstrap needs two), got {args.mc}")
    if args.mc_calibrated is not None and not 0 <= args.mc_calibrated <= args.mc:
        raise ConfigError(
            f"--mc-calibrated must be in [0, --mc = {args.mc}] draws, got {args.mc_calibrated}"
        )
    for f in args.runs:
        if not (Path(f) / "runs").is_dir():
            raise ConfigError(f"--runs {f}: no runs/ folder (a tune coupled --out folder)")
    from experiments.verdict_runs import BELIEFS, run_verdict

    beliefs = BELIEFS if args.beliefs is None else tuple(dict.fromkeys(args.beliefs))
    bad = [b for b in beliefs if b not in BELIEFS]
    if bad:
        raise ConfigError(f"--beliefs: unknown {bad}; valid: {list(BELIEFS)}")

    with writing(args.outputs(args)):
        doc = run_verdict(
            Path(args.out),
            folders=args.runs,
            n_mc=args.mc,
            n_calibrated=args.mc_calibrated,
            workers=args.workers,
            resamples=args.resamples,
            boot_seed=args.boot_seed,
            reuse=args.reuse,
            beliefs=beliefs,
        )
    print(doc["markdown"])
    return 0
