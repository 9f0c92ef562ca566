"""``rehabtwin tune``: GWO pole tuning (Tables 5 and 7) and the article's poles (Tables 6 and 8).

::

    rehabtwin tune table5 --out reports/tune        # E1: 16 shared poles, bench twin
    rehabtwin tune table7 --out reports/tune        # E2: 32 per-actuator poles, coupled twin
    rehabtwin tune campaign --out reports/tune      # both tables, twin runs overlapped
    rehabtwin tune article-poles --out reports/tune # gains of Tables 6/8 vs the printed blocks
    rehabtwin tune baselines --out reports/tune     # PID / PDC / PDC + coupling feed-forward
    rehabtwin tune coupled --out reports/coupled    # pdc, pdc-rules, pid on batched coupled twins
    rehabtwin tune validate --out reports/validate  # the shipped controllers on held-out twins
    rehabtwin tune stability --out reports/stab     # region-restricted Lyapunov check (cvxpy)
    rehabtwin tune verdict --runs reports/fair5 --out reports/verdict  # seeds, MC, bootstrap

The protocol (Ts, horizons, initial state, law) is :class:`experiments.tuning.TuningProtocol`.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from experiments.outputs import declare

# The campaign code (numba, MuJoCo) is imported when a tune command runs, so that the CLI's
# discovery of subcommands stays light.


def _period(Ts: float | None) -> float:
    """``--Ts`` (s), default the article's assumed period; refused unless finite and > 0."""
    import math

    from twin.constants import ARTICLE_TS_ASSUMED_S
    from twin.errors import ConfigError

    if Ts is None:
        return ARTICLE_TS_ASSUMED_S
    if not (math.isfinite(Ts) and Ts > 0):
        raise ConfigError(f"--Ts must be a control period > 0 in s, got {Ts!r}")
    return Ts


def _protocol(args: argparse.Namespace):  # -> experiments.tuning.TuningProtocol
    from experiments.tuning import TuningProtocol
    from twin.presets import describe

    describe(args.twin)  # an unknown preset: a ConfigError naming the valid ones, exit 2
    kw: dict[str, Any] = {}
    if args.Ts is not None:
        kw["Ts"] = _period(args.Ts)
    if args.settings is not None:
        kw["settings"] = _settings(args.settings)
    return TuningProtocol(
        law=args.law, premise_u=args.premise, seed=args.seed, twin_preset=args.twin, **kw
    )


def _settings(text: str) -> tuple[tuple[int, int], ...]:
    """``"5x10,15x15"`` -> ((5, 10), (15, 15)) (iterations x agents)."""
    from twin.errors import ConfigError

    out = []
    for part in text.split(","):
        try:
            it, ag = (int(v) for v in part.lower().split("x"))
        except ValueError:
            raise ConfigError(
                f"--settings: {part!r} is not ITERATIONSxAGENTS (e.g. 5x10,15x15)"
            ) from None
        if it < 1 or ag < 3:
            raise ConfigError(f"--settings: {part!r} needs iterations >= 1 and agents >= 3")
        out.append((it, ag))
    return tuple(out)


def _table5(args: argparse.Namespace) -> int:
    from experiments.tuning import run_table5

    return _table(run_table5, args)


def _table7(args: argparse.Namespace) -> int:
    from experiments.tuning import run_table7

    return _table(run_table7, args)


def _checked(args: argparse.Namespace) -> Any:
    """The protocol of a table / campaign sub-command, every flag checked before any work."""
    from twin.errors import ConfigError

    if args.workers is not None and args.workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {args.workers}")
    if args.seed < 0:
        raise ConfigError(f"--seed must be >= 0, got {args.seed}")
    return _protocol(args)


def _table(run, args: argparse.Namespace) -> int:
    from experiments.store import writing

    protocol = _checked(args)
    with writing(args.outputs(args)):
        data = run(Path(args.out), protocol, progress=args.progress, workers=args.workers)
    print(data["markdown"])
    print(f"GWO {data['gwo_wall_s']:.1f} s, total {data['total_wall_s']:.1f} s -> {args.out}")
    return 0


def _campaign(args: argparse.Namespace) -> int:
    from experiments.store import writing
    from experiments.tuning import run_campaign

    protocol = _checked(args)
    with writing(args.outputs(args)):
        data = run_campaign(Path(args.out), protocol, progress=args.progress, workers=args.workers)
    print(data["table5"]["markdown"])
    print(data["table7"]["markdown"])
    print(f"Table 5 + Table 7 campaign: {data['wall_s']:.1f} s -> {args.out}")
    return 0


def _article_poles(args: argparse.Namespace) -> int:
    from experiments.store import writing
    from experiments.tuning import run_article_poles

    protocol = _checked(args)
    with writing(args.outputs(args)):
        data = run_article_poles(Path(args.out), protocol, workers=args.workers)
    print(data["markdown"])
    return 0


def _baselines(args: argparse.Namespace) -> int:
    from experiments.store import writing
    from experiments.tuning import run_baselines

    protocol = _checked(args)
    with writing(args.outputs(args)):
        data = run_baselines(Path(args.out), protocol, workers=args.workers)
    print(data["markdown"])
    return 0


def _check_warm_source(args: argparse.Namespace, budget: Any, Ts: float) -> None:
    """Refuse, before anything is written, a warm-started design (``pdc-rules-warm``) whose
    source runs are neither tuned in this call nor found in ``--warm-from`` (same budget, Ts
    and belief): the check :func:`~experiments.tuning.coupled.tune_coupled` makes itself."""
    from experiments.tuning.coupled import warm_sources
    from twin.errors import ConfigError

    warm_from = None if args.warm_from is None else Path(args.warm_from)
    try:
        warm_sources(tuple(args.designs), warm_from, budget, Ts, args.belief)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None


def _coupled(args: argparse.Namespace) -> int:
    from experiments.tuning.coupled import CoupledBudget, tune_coupled
    from twin.errors import ConfigError

    if args.iterations < 1 or args.agents < 3:
        raise ConfigError("--iterations must be >= 1 and --agents >= 3")
    if args.workers < 1:
        raise ConfigError("--workers must be >= 1")
    seeds = tuple(args.seeds) if args.seeds else (args.seed,)
    if len(set(seeds)) != len(seeds):
        raise ConfigError(f"--seeds must be distinct, got {list(seeds)}")
    Ts = _period(args.Ts)
    budget = CoupledBudget(
        iterations=args.iterations,
        agents=args.agents,
        seed=seeds[0],
        leaders=args.leaders,
        scenarios=args.scenarios,
    )
    command = (
        f"rehabtwin tune coupled --Ts {Ts} --iterations {args.iterations} "
        f"--agents {args.agents} --seeds {' '.join(str(s) for s in seeds)} "
        f"--leaders {args.leaders} --designs {' '.join(args.designs)} "
        f"--out {args.out} --ship"
    )
    if any(s < 0 for s in seeds):
        raise ConfigError(f"--seeds must be >= 0, got {list(seeds)}")
    if args.ship and args.belief != "truth":
        raise ConfigError(
            f"--ship with --belief {args.belief}: a tuning not told is compared, not shipped "
            "(the shipped gains are tuned told)"
        )
    if args.belief != "truth":
        command = command.replace(" --ship", f" --belief {args.belief}")
    if args.scenarios != "default":
        if args.ship:
            raise ConfigError(
                f"--ship with --scenarios {args.scenarios}: a tuning on another set is "
                "compared, not shipped (the shipped gains are tuned on the default set)"
            )
        command = command.replace(" --ship", "") + f" --scenarios {args.scenarios}"
    if args.warm_from is not None:
        if "pdc-rules-warm" not in args.designs:
            raise ConfigError("--warm-from is read by pdc-rules-warm only: add it to --designs")
        if "pdc" in args.designs:
            raise ConfigError(
                "--warm-from with pdc in --designs: the warm start is this call's pdc runs or "
                "the folder's, not both"
            )
        command += f" --warm-from {args.warm_from}"
    _check_warm_source(args, budget, Ts)
    from experiments.store import writing

    with writing(args.outputs(args)):
        data = tune_coupled(
            Path(args.out),
            Ts=Ts,
            budget=budget,
            seeds=seeds,
            designs=tuple(args.designs),
            ship=args.ship,
            progress=not args.quiet,
            nthread=args.threads,
            command=command,
            workers=args.workers,
            resume=not args.fresh,
            belief=args.belief,
            warm_from=None if args.warm_from is None else Path(args.warm_from),
        )
    print(data["markdown"])
    print(f"-> {args.out}" + (" (shipped into controllers/data/)" if args.ship else ""))
    return 0


def _stability(args: argparse.Namespace) -> int:
    import math

    from experiments.store import writing
    from experiments.tuning.region import region_check
    from twin.errors import ConfigError

    if not (math.isfinite(args.payload) and args.payload >= 0):
        raise ConfigError(f"--payload must be a mass >= 0 kg, got {args.payload}")
    with writing(args.outputs(args)):
        data = region_check(
            Path(args.out), controllers=tuple(args.controllers), payload=args.payload
        )
    print(data["markdown"])
    return 0


def _validate(args: argparse.Namespace) -> int:
    from experiments.registry import make_controller
    from experiments.tuning.coupled import validate_shipped

    Ts = _period(args.Ts)
    for name in ("pdc", "pdc-article", "pid"):  # refused up front (one line, the command to
        make_controller(name, Ts=Ts, joint_names=("q1", "q12"), plant="coupled")  # regenerate)
    beliefs = {"both": ("truth", "nominal"), "all": ("truth", "nominal", "calibrated")}.get(
        args.belief, (args.belief,)
    )
    from experiments.store import writing

    with writing(args.outputs(args)):
        data = validate_shipped(Path(args.out), Ts=Ts, beliefs=beliefs)
    print(data["markdown"])
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``tune`` and its sub-commands."""
    p = subparsers.add_parser("tune", help="GWO pole tuning of the fuzzy PDC (Tables 5-8)")
    sub = p.add_subparsers(dest="tune_command", metavar="WHAT")
    sub.required = True
    _add_article_campaigns(sub)
    _add_coupled(sub)
    _add_validate(sub)
    _add_lmi_and_stability(sub)


def _add_article_campaigns(sub: argparse._SubParsersAction) -> None:
    """``tune table5 / table7 / campaign / article-poles / baselines``: the article's GWO
    campaigns and their runs, one set of options."""
    for name, func, help_ in (
        ("table5", _table5, "E1: 16 shared poles, RMS_SIMU on the bench twin (Table 5)"),
        ("table7", _table7, "E2: 32 per-actuator poles, RMS_SIMU on the coupled twin (Table 7)"),
        ("campaign", _campaign, "Tables 5 and 7 together (one process pool, overlapped)"),
        ("article-poles", _article_poles, "gains, stability and runs of Tables 6 and 8"),
        ("baselines", _baselines, "PID, PDC and PDC + coupling feed-forward on the twin"),
    ):
        q = sub.add_parser(name, help=help_)
        q.add_argument("--out", required=True, help="output folder (created)")
        q.add_argument(
            "--law",
            choices=("article", "feedforward"),
            default="article",
            help="PDC tracking law (default: the article's law on the tracking error)",
        )
        q.add_argument(
            "--premise",
            choices=("previous", "fixed_point"),
            default="previous",
            help="how u(k) in the premise is resolved (default u(k-1))",
        )
        q.add_argument("--seed", type=int, default=2025, help="base seed (setting i: seed + i)")
        q.add_argument("--workers", type=int, default=None, help="processes for twin runs")
        q.add_argument("--progress", action="store_true", help="show GWO progress bars")
        q.add_argument(
            "--Ts",
            type=float,
            default=None,
            help="control period in s (default twin.constants.ARTICLE_TS_ASSUMED_S)",
        )
        q.add_argument(
            "--twin-preset",
            "--twin",
            dest="twin",
            default="article",
            metavar="NAME",
            help="twin preset of the RMS_SIMU runs (twin/presets/NAME.json; default 'article': "
            "calibrated to the article's TS model; 'nominal': the rated motor)",
        )
        q.add_argument(
            "--settings",
            default=None,
            metavar="ITxAG,...",
            help="GWO budgets instead of the article's five, e.g. 5x10,15x15",
        )
        q.set_defaults(func=func, outputs=_tune_outputs(name))


def _add_coupled_search(q: argparse.ArgumentParser) -> None:
    """``tune coupled``'s designs, tuning set and warm start."""
    q.add_argument(
        "--designs",
        nargs="+",
        choices=("pdc", "pdc-rules", "pid", "pdc-lmi", "pdc-rules-warm"),
        default=["pdc", "pdc-rules", "pid"],
        help="designs to tune: pdc (poles per joint), pdc-rules (poles per rule), pid (gains per "
        "joint), pdc-lmi (LMI knobs on the robot's TS models), pdc-rules-warm (poles per rule, "
        "the search started from the best pdc run: tune pdc in the same call or --warm-from)",
    )
    q.add_argument(
        "--scenarios",
        choices=("default", "corners", "box"),
        default="default",
        help="the tuning twins: default (11, one factor at a time), corners (the same and four "
        "vertices of the robustness box: a half factorial of payload, friction, dead zone) or "
        "box (the same and all eight vertices)",
    )
    q.add_argument(
        "--warm-from",
        default=None,
        metavar="DIR",
        help="a tune coupled folder whose runs/ hold the pdc runs (same budget, Ts and --belief) "
        "pdc-rules-warm starts from (default: the pdc runs of this call)",
    )


def _add_coupled(sub: argparse._SubParsersAction) -> None:
    """``tune coupled``: one GWO budget for every design on batched coupled twins."""
    q = sub.add_parser(
        "coupled",
        help="GWO of pdc, pdc-rules and pid on batched coupled twins, the same runs, agents and "
        "iterations for each (worst case over payload 0/1.5/3 kg, friction +-30 %%, dead zone "
        "0-10, the calibrated twin), held-out validation",
    )
    q.add_argument("--out", required=True, help="output folder (created)")
    q.add_argument(
        "--Ts",
        type=float,
        default=None,
        help="control period in s (default twin.constants.ARTICLE_TS_ASSUMED_S)",
    )
    q.add_argument("--iterations", type=int, default=8, help="GWO iterations (default 8)")
    q.add_argument("--agents", type=int, default=8, help="GWO pack size (default 8)")
    q.add_argument("--seed", type=int, default=2025, help="GWO seed when --seeds is not given")
    q.add_argument(
        "--seeds",
        type=int,
        nargs="+",
        default=None,
        help="one GWO run per seed and design (every design the same runs); the run with the "
        "lowest tuning cost is shipped",
    )
    _add_coupled_search(q)
    q.add_argument(
        "--leaders",
        choices=("elitist", "reference"),
        default="elitist",
        help="GWO leader rule (default elitist; 'reference' = the authors' code)",
    )
    q.add_argument("--threads", type=int, default=2, help="threads of each batch (default 2)")
    q.add_argument("--workers", type=int, default=1, help="GWO runs at a time (processes)")
    q.add_argument(
        "--fresh",
        action="store_true",
        help="rerun every GWO run (default: reuse OUT/runs/ files of the same budget)",
    )
    q.add_argument(
        "--ship",
        action="store_true",
        help="write the tuned parameters into controllers/data/ (shipped defaults)",
    )
    q.add_argument(
        "--belief",
        choices=("truth", "nominal"),
        default="truth",
        help="what the candidates are told while tuned: each scenario twin's truth (default; "
        "how the shipped gains are tuned) or the nominal twin (tuned the way an uncalibrated "
        "robot runs; not shipped)",
    )
    q.add_argument("--quiet", action="store_true", help="no progress bars")
    q.set_defaults(
        func=_coupled,
        outputs=declare(
            "coupled.md",
            "coupled.json",
            "runs/*",
            "tuned_*.json",
            command="tune coupled",
            clean=False,
        ),
    )


def _add_validate(sub: argparse._SubParsersAction) -> None:
    """``tune validate``: the shipped controllers on the nominal and held-out twins."""
    q = sub.add_parser(
        "validate",
        help="the shipped pdc, pdc-article and pid on the nominal and held-out coupled twins",
    )
    q.add_argument("--out", required=True, help="output folder (created)")
    q.add_argument(
        "--Ts",
        type=float,
        default=None,
        help="control period in s (default twin.constants.ARTICLE_TS_ASSUMED_S)",
    )
    q.add_argument(
        "--belief",
        choices=("truth", "nominal", "calibrated", "both", "all"),
        default="truth",
        help="what the controllers are told: each twin's truth, the nominal twin (their "
        "compensations stay at the nominal dead zone and friction), the start-up calibration's "
        "estimate of each twin (calibrated), both = truth + nominal (the truth/belief table), "
        "all = the three (default: truth)",
    )
    q.set_defaults(
        func=_validate, outputs=declare("validation.md", "validation.json", command="tune validate")
    )


def _add_lmi_and_stability(sub: argparse._SubParsersAction) -> None:
    """``tune lmi`` (:mod:`experiments.lmi_runs`) and ``tune stability`` (the region-restricted
    Lyapunov check of the shipped gains)."""
    from experiments.lmi_runs import register_cli as _lmi  # rehabtwin tune lmi (i26)

    _lmi(sub)
    from experiments.cli_verdict import register_cli as _verdict  # rehabtwin tune verdict (i26)

    _verdict(sub)
    q = sub.add_parser(
        "stability",
        help="region-restricted Lyapunov check: a common P over the frozen TS loops of each "
        "shipped gain set's operating region (cvxpy), with its margin",
    )
    q.add_argument("--out", required=True, help="output folder (created)")
    q.add_argument(
        "--controllers",
        nargs="+",
        choices=("pdc", "pdc-rules", "pdc-article", "pid"),
        default=["pdc", "pdc-rules", "pdc-article", "pid"],
        help="shipped gain sets to check",
    )
    q.add_argument(
        "--payload", type=float, default=1.5, help="payload (kg) of the run that gives the region"
    )
    q.set_defaults(
        func=_stability, outputs=declare("stability.md", "stability.json", command="tune stability")
    )


def _tune_outputs(name: str) -> Any:
    """The ``outputs`` of a table / campaign sub-command (experiments.store.writing)."""
    stems = {
        "table5": ("table5",),
        "table7": ("table7",),
        "campaign": ("table5", "table7"),
        "article-poles": ("article_poles",),
        "baselines": ("baselines",),
    }[name]
    names = [
        f"{stem}{tail}"
        for stem in stems
        for tail in (".md", ".csv", ".json", "_convergence.png", "_protocol.txt", "_*.csv")
    ]
    return declare(*names, command=f"tune {name}")
