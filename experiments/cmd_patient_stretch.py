"""``rehabtwin patient-stretch``: the passive-stretch bench, the patient's elbow extended at set
speeds, torque vs angle and velocity against the published data of a Modified Ashworth grade.

See DESCRIPTION below (printed by ``rehabtwin patient-stretch --help``).
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

from experiments.outputs import declare

DESCRIPTION = """\
The patient arm's elbow (models/arm, the twin's patient section for a Modified Ashworth grade:
twin.patient.ashworth_fields) held at the shoulder and extended from 137.5 to 11.5 deg of flexion
at each --speed (default 0.5, 1, 2, 3 rad/s), its stretch reflex and non-neural stiffness on
(twin.stretch).  The torque resisting the stretch is fitted as McCrea, Eng & Hodgson (2003) fitted
their patients', T = K (-theta) + B w + c, and compared with the published regressions on the
grade (twin.patient.ashworth_data: K, B, the reflex threshold angle and mu), as increments over
grade 0 (the relaxed arm).

Writes OUT/stretch.md (the fit vs the data, the reflex onset angle per speed vs Feldman's
lambda - mu w), OUT/stretch.json, OUT/stretch.csv (every sample of every ramp), OUT/stretch.png
(torque vs angle per speed, the data's onset angles marked; K and B vs grade, model vs data) and
OUT/status.json; only these files (listed in OUT's manifest), atomically.  Bad input (an unknown
grade, a speed outside (0, 10] rad/s, a patient parameter out of its range in --set) changes
nothing and exits 2.
"""

STRETCH_FILES: tuple[str, ...] = (
    "stretch.md",
    "stretch.json",
    "stretch.csv",
    "stretch.png",
    "status.json",
)


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``patient-stretch`` subcommand."""
    from experiments.cli import HelpFormatter

    p = sub.add_parser(
        "patient-stretch",
        help="passive-stretch bench of the patient's elbow vs published data per Ashworth grade",
        description=DESCRIPTION,
        formatter_class=HelpFormatter,
    )
    p.add_argument(
        "--grade", required=True, help="Modified Ashworth grade: 0, 1, 1+, 2, 3, 4 or all"
    )
    p.add_argument(
        "--speed",
        action="append",
        type=float,
        default=None,
        metavar="RAD_S",
        help="stretch speed, rad/s, repeatable (default: 0.5, 1, 2, 3)",
    )
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="patient.KEY=VALUE",
        help="a patient field over the grade's (e.g. patient.strength=0.5), repeatable",
    )
    p.add_argument("--out", type=Path, default=Path("reports/stretch"), help="report folder")
    p.set_defaults(func=_main, outputs=declare(*STRETCH_FILES, command="patient-stretch"))


def _config(grade: float, items: list[str]) -> Any:
    """The grade's patient section with ``--set`` items applied (validated: bad input raises)."""
    import dataclasses

    from twin.config import ConfigError, TwinConfig, parse_override
    from twin.stretch import grade_config

    cfg = grade_config(grade)
    if items:
        over: dict[str, Any] = {}
        for item in items:
            key, value = parse_override(item)
            if not key.startswith("patient.") or key == "patient.profile":
                raise ConfigError(f"--set {item!r}: expected patient.KEY=VALUE (not the profile)")
            over[key] = value
        twin = TwinConfig().with_overrides({"patient.profile": "relaxed"})
        twin = dataclasses.replace(twin, patient=cfg).with_overrides(over)
        cfg = twin.patient
        cfg.validate()
    return cfg


def _grade_report(grade: float, cfg: Any, speeds: tuple[float, ...], relaxed: dict) -> tuple:
    """The ramps of one grade and their report (fit vs data, onsets vs lambda + mu w)."""
    from twin import stretch as S
    from twin.patient import ashworth_data

    model = S.arm_model(cfg)
    trials = [S.stretch_trial(cfg, s, model=model) for s in speeds]
    fit = S.spring_damper_fit(trials)
    data, zero = ashworth_data(grade), ashworth_data(0.0)
    target = {
        "stiffness": relaxed["stiffness"] + data["stiffness"] - zero["stiffness"],
        "damping": relaxed["damping"] + data["damping"] - zero["damping"],
    }
    onsets = []
    for tr in trials:
        on = (tr.velocity > 0) & (tr.excitation.max(axis=1) > 0)
        got = float(tr.angle[on][0]) if on.any() else None
        # Feldman: the dynamic threshold lambda - mu w (capped at the ramp's start)
        want = data["threshold_angle"] + cfg.reflex_mu * tr.speed
        onsets.append(
            {
                "speed_rad_s": tr.speed,
                "onset_angle_rad": got,
                "threshold_angle_rad": min(want, S.START),
                "delay_shift_rad": cfg.reflex_delay * tr.speed,
            }
        )
    keys = (
        "reflex_gain",
        "reflex_threshold_angle",
        "reflex_mu",
        "reflex_delay",
        "nonneural_stiffness",
        "stiffness_elbow",
        "damping_elbow",
        "strength",
    )
    report = {
        "grade": grade,
        "patient": {k: getattr(cfg, k) for k in keys},
        "fit": fit,
        "relaxed_fit": relaxed,
        "data": data,
        "target": target,
        "onsets": onsets,
    }
    return trials, report


def _main(args: argparse.Namespace) -> int:
    from experiments.reports import csv_table, write_json
    from experiments.store import now_iso, writing
    from twin import stretch as S
    from twin.errors import ConfigError
    from twin.patient import ASHWORTH_GRADES, ashworth_grade
    from twin.record import atomic_write_text

    # bad input refused before OUT changes
    grades = ASHWORTH_GRADES if args.grade == "all" else (ashworth_grade(args.grade),)
    speeds = tuple(args.speed) if args.speed else S.SPEEDS
    for s in speeds:
        if not (math.isfinite(s) and 0 < s <= 10):
            raise ConfigError(f"--speed {s!r}: must lie in (0, 10] rad/s")
    cfgs = [_config(g, args.set) for g in grades]
    out: Path = args.out
    with writing(args.outputs(args)):
        started = now_iso()
        write_json(out / "status.json", {"status": "running", "started": started})
        try:
            relaxed = S.spring_damper_fit([S.stretch_trial(S.grade_config(0.0), s) for s in speeds])
            pairs = zip(grades, cfgs, strict=True)
            results = [_grade_report(g, c, speeds, relaxed) for g, c in pairs]
        except BaseException as exc:
            write_json(
                out / "status.json",
                {"status": "failed", "started": started, "reason": f"{type(exc).__name__}: {exc}"},
            )
            raise
        reports = [r for _, r in results]
        write_json(out / "stretch.json", reports if len(reports) > 1 else reports[0])
        rows = [
            [
                f"{rep['grade']:g}",
                f"{tr.speed:g}",
                f"{t:.4f}",
                f"{a:.5f}",
                f"{v:.3f}",
                f"{T:.5f}",
                f"{e:.5f}",
            ]
            for trials, rep in results
            for tr in trials
            for t, a, v, T, e in zip(
                tr.t, tr.angle, tr.velocity, tr.torque, tr.excitation.max(axis=1), strict=True
            )
        ]
        atomic_write_text(
            out / "stretch.csv",
            csv_table(
                [
                    "grade",
                    "speed_rad_s",
                    "t_s",
                    "elbow_angle_rad",
                    "extension_speed_rad_s",
                    "torque_nm",
                    "reflex_excitation",
                ],
                rows,
            ),
        )
        md = "\n".join(_markdown(r) for r in reports)
        atomic_write_text(out / "stretch.md", md)
        _figure(results, out / "stretch.png")
        write_json(out / "status.json", {"status": "ok", "started": started, "finished": now_iso()})
    print(md)
    return 0


def _markdown(r: dict[str, Any]) -> str:
    g = r["grade"]
    name = "1+" if g == 1.5 else f"{g:g}"
    f, t, d, z = r["fit"], r["target"], r["data"], r["relaxed_fit"]
    lines = [
        f"# Passive stretch of the elbow, Modified Ashworth grade {name}",
        "",
        "Spring-damper fit T = K (-theta) + B w + c over the ramps (McCrea et al. 2003), model vs",
        "the published regressions as increments over grade 0 (the relaxed arm's own fit:"
        f" K {z['stiffness']:.3f} N m/rad, B {z['damping']:.3f} N m s/rad).",
        "",
        "| quantity | model | data | model / data |",
        "|---|---|---|---|",
        f"| K (N m/rad) | {f['stiffness']:.3f} | {t['stiffness']:.3f} | "
        f"{f['stiffness'] / t['stiffness']:.3f} |",
        f"| B (N m s/rad) | {f['damping']:.3f} | {t['damping']:.3f} | "
        f"{f['damping'] / t['damping']:.3f} |",
        f"| fit residual (N m, RMS) | {f['rms']:.3f} | | |",
        "",
        f"Reflex threshold: static {math.degrees(d['threshold_angle']):.1f} deg of elbow flexion "
        f"(180 - gamma, gamma = 73.37 - 5.70 G deg), mu {d['mu']} s.",
        "",
        "| speed (rad/s) | reflex onset (deg) | lambda + mu w (deg) | + delay x w (deg) |",
        "|---|---|---|---|",
    ]
    for o in r["onsets"]:
        got = (
            "none" if o["onset_angle_rad"] is None else f"{math.degrees(o['onset_angle_rad']):.1f}"
        )
        lines.append(
            f"| {o['speed_rad_s']:g} | {got} | "
            f"{math.degrees(o['threshold_angle_rad']):.1f} | "
            f"{math.degrees(o['delay_shift_rad']):.1f} |"
        )
    return "\n".join(lines) + "\n"


def _figure(results: list[tuple], path: Path) -> None:
    """Left: torque vs angle, per speed (one grade) or at 2 rad/s (or the fastest, all grades),
    with the data's dynamic threshold lambda + mu w dotted; right: K and B vs grade, the model's
    (markers) vs the published regressions as increments over grade 0 (lines)."""
    import matplotlib
    import numpy as np

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from experiments.reports import save_png
    from twin.patient import ASHWORTH_GRADES, ashworth_data

    fig, (ax, bx) = plt.subplots(1, 2, figsize=(11, 4.2))
    one = len(results) == 1
    for trials, rep in results:
        name = "1+" if rep["grade"] == 1.5 else f"{rep['grade']:g}"
        pick = trials if one else [min(trials, key=lambda tr: abs(tr.speed - 2.0))]
        for tr in pick:
            o = next(o for o in rep["onsets"] if o["speed_rad_s"] == tr.speed)
            label = f"{tr.speed:g} rad/s" if one else f"grade {name} ({tr.speed:g} rad/s)"
            (ln,) = ax.plot(np.degrees(tr.angle[tr.ramp]), tr.torque[tr.ramp], label=label)
            ax.axvline(math.degrees(o["threshold_angle_rad"]), color=ln.get_color(), ls=":", lw=1)
    ax.invert_xaxis()
    ax.set_xlabel("elbow flexion (deg), extended ->")
    ax.set_ylabel("torque resisting the stretch (N m)")
    ax.set_title("model (lines); data's threshold lambda + mu w (dotted)", fontsize=10)
    ax.legend(fontsize=8)
    rel = results[0][1]["relaxed_fit"]
    z0 = ashworth_data(0.0)
    gs = list(ASHWORTH_GRADES)
    bx.plot(
        gs,
        [rel["stiffness"] + ashworth_data(x)["stiffness"] - z0["stiffness"] for x in gs],
        "k-",
        label="K data (McCrea et al. 2003 regression)",
    )
    bx.plot(
        gs,
        [rel["damping"] + ashworth_data(x)["damping"] - z0["damping"] for x in gs],
        "k--",
        label="B data",
    )
    mg = [rep["grade"] for _, rep in results]
    bx.plot(mg, [rep["fit"]["stiffness"] for _, rep in results], "o", color="C0", label="K model")
    bx.plot(mg, [rep["fit"]["damping"] for _, rep in results], "s", color="C1", label="B model")
    bx.set_xlabel("Modified Ashworth grade (1+ = 1.5)")
    bx.set_ylabel("K (N m/rad), B (N m s/rad)")
    bx.set_title("spring-damper fit of the ramps, model vs data", fontsize=10)
    bx.legend(fontsize=8)
    fig.tight_layout()
    save_png(fig, path, dpi=110)
    plt.close(fig)
