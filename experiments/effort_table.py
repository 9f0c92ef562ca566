"""The effort table: what a patient feels of each design on the main job.

``python -m experiments.effort_table [--out FILE.md]``: the main job (coupled twin, 1.5 kg,
the article's ellipse, second lap, sensing defaults, told the truth) for every registry design
that ships (``pdc``, ``pdc-rules``, ``pid``, ``pdc-article``, ``pdc-lmi``), with the effort
metrics of every run (:func:`twin.effort.effort_metrics`: PWM total variation, sign reversals,
the error's dominant ripple) beside the joint RMSE, and each design's total variation over
``pid``'s (the issue's target for the new design: within 1.5×).

``--verdict DIR``: instead, the gain sets a ``tune verdict`` folder selected (per design the
seed of lowest tuning cost, its vector read from the GWO run file the folder names), on the
same main job (the nominal twin: told and not told are the same twin there).

``--tail FILE …``: the gain sets of ``python -m experiments.tail_tuning`` records, at the
robustness preset's period.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from experiments.assemble import assemble
from experiments.reports import markdown_table
from experiments.running import run_spec
from experiments.scoring import drive
from experiments.spec import RunSpec
from experiments.tuning.coupled import DESIGNS as TUNED_DESIGNS
from experiments.verdict_runs import controller_builder, preset_specs
from twin.config import TwinConfig
from twin.constants import ARTICLE_TS_ASSUMED_S
from twin.errors import ConfigError
from twin.record import atomic_write_text

__all__ = ["DESIGNS", "effort_markdown", "effort_rows", "effort_rows_selected", "effort_rows_tail"]

#: The designs of the table, in order.
DESIGNS: tuple[str, ...] = ("pid", "pdc", "pdc-rules", "pdc-article", "pdc-lmi")


def effort_rows(
    designs: tuple[str, ...] = DESIGNS, *, Ts: float = ARTICLE_TS_ASSUMED_S, payload: float = 1.5
) -> dict[str, dict[str, Any]]:
    """``{design: metrics}`` of the main job (second lap) per design; a design whose shipped
    data is missing or refuses the period is left out with its reason."""
    twin = TwinConfig().to_dict()
    twin["payload"]["mass"] = payload
    out: dict[str, dict[str, Any]] = {}
    for d in designs:
        try:
            res = run_spec(RunSpec(plant="coupled", twin=twin, controller=d, Ts=Ts))
        except (ValueError, OSError) as exc:  # not shipped, or shipped at another period
            out[d] = {"skipped": f"{type(exc).__name__}: {exc}"}
            continue
        out[d] = {"status": res.status} | (res.metrics or {"reason": res.reason})
    return out


def effort_rows_selected(verdict: Path, *, payload: float = 1.5) -> dict[str, dict[str, Any]]:
    """``{design (seed): metrics}`` of the main job (second lap) for each gain set the
    ``tune verdict`` folder ``verdict`` selected (its ``seeds.json``), at the runs' period."""
    try:
        seeds = json.loads((Path(verdict) / "seeds.json").read_text(encoding="utf-8"))
        selected = dict(seeds["selected"])
    except (OSError, ValueError, KeyError) as exc:
        raise ConfigError(f"--verdict {verdict}: not a tune verdict folder ({exc})") from None
    twin = TwinConfig().to_dict()
    twin["payload"]["mass"] = payload
    out: dict[str, dict[str, Any]] = {}
    order = [d for d in ("pid", *TUNED_DESIGNS) if d in selected]
    for d in dict.fromkeys(order):
        seed = int(selected[d])
        run = json.loads(Path(seeds["runs"][d][str(seed)]["file"]).read_text(encoding="utf-8"))
        x, Ts = np.asarray(run["result"]["x"], dtype=float), float(run["key"]["Ts"])
        spec = RunSpec(plant="coupled", twin=twin, controller=TUNED_DESIGNS[d].controller, Ts=Ts)
        t0 = time.perf_counter()
        res = drive(spec, assemble(spec, controller=controller_builder(d, x, 1, Ts)), t0)
        out[f"{d} ({seed})"] = {"status": res.status} | (res.metrics or {"reason": res.reason})
    return out


def effort_rows_tail(files: list[Path], *, payload: float = 1.5) -> dict[str, dict[str, Any]]:
    """``{design (tail-tuned): metrics}`` of the main job (second lap) for each
    :mod:`experiments.tail_tuning` record in ``files``, at the robustness preset's period."""
    twin = TwinConfig().to_dict()
    twin["payload"]["mass"] = payload
    Ts = preset_specs(1)[0].Ts
    out: dict[str, dict[str, Any]] = {}
    for f in files:
        try:
            rec = json.loads(Path(f).read_text(encoding="utf-8"))
            d, x = str(rec["design"]), np.asarray(rec["x"], dtype=float)
        except (OSError, ValueError, KeyError) as exc:
            raise ConfigError(f"--tail {f}: not a tail-tuning record ({exc})") from None
        if rec.get("kind") != "tail-tuning" or d not in TUNED_DESIGNS:
            raise ConfigError(f"--tail {f}: not a tail-tuning record of a tuned design")
        spec = RunSpec(plant="coupled", twin=twin, controller=TUNED_DESIGNS[d].controller, Ts=Ts)
        t0 = time.perf_counter()
        res = drive(spec, assemble(spec, controller=controller_builder(d, x, 1, Ts)), t0)
        out[f"{d} (tail-tuned)"] = {"status": res.status} | (res.metrics or {"reason": res.reason})
    return out


def effort_markdown(rows: dict[str, dict[str, Any]]) -> str:
    """The table (joint columns q1 / q12); the total variation over the ``pid`` row's (``pid``
    or ``pid (SEED)``)."""
    ref = next((k for k in rows if k == "pid" or k.startswith("pid (")), None)
    pid = None if ref is None else rows[ref].get("effort")

    def pair(m: dict[str, Any], key: str, fmt: str) -> str:
        v = m["effort"][key]
        return " / ".join("—" if v[j] is None else format(v[j], fmt) for j in ("q1", "q12"))

    table = []
    for d, m in rows.items():
        if "effort" not in m:
            table.append([f"`{d}`", m.get("skipped") or m.get("reason", "failed"), "", "", "", ""])
            continue
        tv = m["effort"]["pwm_tv_counts_per_s"]
        ratio = (
            " / ".join(f"{tv[j] / pid['pwm_tv_counts_per_s'][j]:.2f}" for j in ("q1", "q12"))
            if pid
            else "—"
        )
        rm = m["joint_rmse_deg"]
        table.append(
            [
                f"`{d}`",
                f"{rm['q1']:.3f} / {rm['q12']:.3f}",
                pair(m, "pwm_tv_counts_per_s", ".0f"),
                ratio,
                pair(m, "pwm_reversals_per_s", ".1f"),
                pair(m, "error_ripple_hz", ".1f") + " (" + pair(m, "error_ripple_deg", ".3f") + ")",
            ]
        )
    return markdown_table(
        [
            "design",
            "joint RMSE (deg)",
            "PWM TV (counts/s)",
            "TV / pid's",
            "sign reversals (1/s)",
            "error ripple Hz (amplitude deg)",
        ],
        table,
    )


def main(argv: list[str] | None = None) -> int:
    """Print the table (and write it with ``--out``)."""
    p = argparse.ArgumentParser(prog="python -m experiments.effort_table", description=__doc__)
    p.add_argument("--out", type=Path, default=None, help="write the table here (.md)")
    p.add_argument(
        "--verdict",
        type=Path,
        default=None,
        help="a tune verdict folder: its selected gain sets instead of the shipped designs",
    )
    p.add_argument(
        "--tail",
        type=Path,
        nargs="+",
        default=None,
        help="tail-tuning records (python -m experiments.tail_tuning --out): their gain sets",
    )
    args = p.parse_args(argv)
    try:
        if args.tail is not None:
            rows = effort_rows_tail(list(args.tail))
        elif args.verdict is not None:
            rows = effort_rows_selected(args.verdict)
        else:
            rows = effort_rows()
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    md = effort_markdown(rows)
    if args.out is not None:
        atomic_write_text(args.out, md)
    sys.stdout.write(md)
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
