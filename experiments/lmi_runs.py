"""``rehabtwin tune lmi``: one LMI design of one joint on its robot TS model, or its refusal.

    rehabtwin tune lmi --joint q1 --decay 0.3 [--z-ratio 10] [--region rules|box]
                       [--e-max 1] [--u-max COUNTS] --out DIR

Writes ``lmi_design.json`` (gains, P, certified rate, input bound, the largest decay rate the
LMIs reach on the region) and ``lmi_design.md``.  A decay rate no gain reaches (or one the input
bound forbids) is refused with the largest feasible decay rate (the margin): exit 2, nothing
written.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from controllers.lmi_pdc import design_lmi, max_decay, robot_ts_model
from experiments.outputs import declare
from experiments.store import writing
from twin.errors import ConfigError
from twin.record import atomic_write_text

__all__ = ["register_cli"]


def register_cli(sub: Any) -> None:
    """Add ``tune lmi`` to the ``tune`` subparsers."""
    q = sub.add_parser("lmi", help="one LMI design (common P, decay rate, input bound) of a joint")
    q.add_argument("--joint", required=True, choices=("q1", "q12"), help="joint")
    q.add_argument("--decay", type=float, required=True, help="decay rate α in (0, 1)")
    q.add_argument("--z-ratio", type=float, default=10.0, help="integral box, ticks (10)")
    q.add_argument(
        "--region",
        choices=("rules", "box"),
        default="rules",
        help="rule loops (whole premise space) or the premise box's firing vectors",
    )
    q.add_argument("--e-max", type=float, default=1.0, help="error box half-width, deg (1)")
    q.add_argument(
        "--u-max",
        type=float,
        default=None,
        help="input bound on the feedback in the box, counts (default: none)",
    )
    q.add_argument(
        "--model",
        type=Path,
        default=None,
        help="a TS model JSON (default: the shipped robot model of --joint)",
    )
    q.add_argument("--out", type=Path, required=True, help="output folder")
    q.set_defaults(
        func=_cli, outputs=declare("lmi_design.json", "lmi_design.md", command="tune lmi")
    )


def _cli(args: Any) -> int:
    if not (0.0 < args.decay < 1.0):
        raise ConfigError(f"--decay must be in (0, 1), got {args.decay}")
    for flag, v in (("--z-ratio", args.z_ratio), ("--e-max", args.e_max)):
        if not (math.isfinite(v) and v > 0):
            raise ConfigError(f"{flag} must be positive, got {v}")
    if args.u_max is not None and not (math.isfinite(args.u_max) and args.u_max > 0):
        raise ConfigError(f"--u-max must be positive counts, got {args.u_max}")
    model = robot_ts_model(args.joint, args.model)
    # solved before anything is written: an infeasible design (LMIInfeasible) exits 2
    d = design_lmi(
        model,
        decay=args.decay,
        z_ratio=args.z_ratio,
        region=args.region,
        e_max=args.e_max,
        u_max=args.u_max,
    )
    best = max_decay(
        model, region=args.region, z_ratio=args.z_ratio, e_max=args.e_max, u_max=args.u_max
    )
    doc = d.to_dict() | {
        "joint": args.joint,
        "model": model.name,
        "Ts": model.Ts,
        "max_decay": best,
        "margin": best - args.decay,
    }
    md = (
        f"LMI design of {args.joint} on {model.name} ({args.region} region, {d.n_points} loops): "
        f"decay {args.decay:g} (certified rate {d.rho_certified:.4f} <= {1 - args.decay:.4f}), "
        f"feedback bound {d.input_bound:.1f} counts for errors within {args.e_max:g} deg; "
        f"largest feasible decay {best:.3f} (margin {best - args.decay:+.3f}).\n"
    )
    with writing(args.outputs(args)):
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        atomic_write_text(out / "lmi_design.json", json.dumps(doc, indent=2) + "\n")
        atomic_write_text(out / "lmi_design.md", md)
    print(md, end="")
    return 0
