"""Command decomposition: how much of a controller's command is compensation, feed-forward and
feedback, per joint, over a run's scoring window.

Every tick ``k`` of a run is replayed on a fresh controller of the run's spec, fed the record's
own inputs ``(t[k], q_meas[k], q_ref[k])``; the replay must reproduce the recorded ``u_ctrl``
(else :class:`CommandPartsError`: the record is not this spec's).  Before each tick two
counterfactual copies of the controller, in the same internal state, compute the same tick

* ``u_nc``: with the compensations off (dead-zone inverse and Coulomb term);
* ``u_ff``: with the compensations and the feedback off (no gains, no integrator, no derivative
  state): the command that depends on the reference (and, for ``pdc``'s TS inverse, the measured
  state it inverts from) alone;

and the command ``u`` (in PWM counts) is split exactly, ``u = c + f + b``, into

* compensation ``c = u − u_nc``;
* feed-forward ``f = u_ff``;
* feedback ``b = u_nc − u_ff``.

Per controller: ``pid`` (:class:`controllers.pid.PID`): ``f = kv ṙ``, ``b = kp e + I + D``,
``c`` = the Coulomb term ``kc tanh(ṙ / v_c)`` and the dead-zone inverse.  ``pdc`` / ``pdc-rules``
(:class:`controllers.tracking_pdc.TrackingPDC`, ``ff_state="inverse"``): ``f`` = the TS map's
inverse that puts the model on ``r(k+1)`` from the measured state (the designed error term
``Σ h g x_a`` zeroed), ``b`` = what that error term adds to the inverse, ``c`` = dead-zone
inverse + Coulomb term.  ``pdc-article`` (:class:`controllers.article_readings.ReadingPDC`):
``f`` = the reading's affine terms (none for ``A0``), ``b`` = its gain blocks on the error,
``c`` = its drive stage's dead-zone inverse (``dz6``).  Saturation is inside each counterfactual
(each is clipped like the command), so the split stays exact.

Shares over the window (:func:`shares`), per joint and part ``X``:

* ``rms_ratio`` = RMS(X) / RMS(u): the part's size relative to the command (the three need not
  sum to 1: parts can oppose each other);
* ``projection`` = mean(X u) / mean(u²): the part's signed share of the command's power; the
  three sum to exactly 1 (negative: the part works against the command).
"""

from __future__ import annotations

import argparse
import copy
import math
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from controllers.pid import PID
from experiments.assemble import parts as assembly_parts
from experiments.reports import markdown_table
from experiments.running import run_spec
from experiments.spec import RunSpec
from twin.errors import RehabTwinError
from twin.record import atomic_write_text

__all__ = ["PARTS", "CommandPartsError", "command_parts", "decompose", "shares"]

#: The parts, in table order.
PARTS: tuple[str, ...] = ("compensation", "feedforward", "feedback")
#: Largest |replayed − recorded| command (counts) accepted as the same run.
REPLAY_TOL: float = 1e-6


class CommandPartsError(RehabTwinError):
    """A command cannot be decomposed (unknown controller class, a record that is not the
    spec's)."""


def _counterfactual(ctrl: Any, *, compensation: bool, feedback: bool) -> Any:
    """A shallow copy of ``ctrl`` in the same state with the compensations and / or the feedback
    switched off (its state arrays copied, so computing a tick on it leaves ``ctrl`` as is)."""
    from controllers.article_readings import ReadingPDC
    from controllers.tracking_pdc import TrackingPDC

    if isinstance(ctrl, TrackingPDC):
        if ctrl.ff_state not in ("inverse", "reference", "measured"):
            raise CommandPartsError(f"TrackingPDC ff_state {ctrl.ff_state!r}: no feed-forward")
        return ctrl.counterfactual(compensation=compensation, feedback=feedback)
    if isinstance(ctrl, PID):
        return ctrl.counterfactual(compensation=compensation, feedback=feedback)
    cp = copy.copy(ctrl)
    if isinstance(ctrl, ReadingPDC):
        if not compensation:
            limit, free = ctrl.pwm_limit, ctrl.reading.drive == "free"
            cp.drive = lambda u: u if free else np.clip(u, -limit, limit)
        if not feedback:
            cp.K = np.zeros_like(ctrl.K)
        return cp
    raise CommandPartsError(
        f"cannot decompose the command of a {type(ctrl).__name__}; valid: PID (pid), TrackingPDC "
        "(pdc, pdc-rules), ReadingPDC (pdc-article)"
    )


def command_parts(spec: RunSpec, record: Any) -> dict[str, NDArray[np.float64]]:
    """The command of every tick of ``record`` (a run of ``spec``) split into its parts.

    Returns
    -------
    dict
        ``"command"`` (the replayed ``u_ctrl``) and each of :data:`PARTS`, arrays (n, n_joints)
        in PWM counts, ``command = compensation + feedforward + feedback``.

    Raises
    ------
    CommandPartsError
        Unknown controller class; a record without ``u_ctrl`` / ``q_meas``; a replay that does
        not reproduce the recorded command within :data:`REPLAY_TOL` counts.
    """

    for name in ("u_ctrl", "q_meas", "q_ref"):
        if name not in record:
            raise CommandPartsError(f"the record has no channel {name!r}; it cannot be replayed")
    ctrl = assembly_parts(spec).controller
    ctrl.reset()
    t = np.asarray(record.t, dtype=float)
    y, r = np.asarray(record["q_meas"], dtype=float), np.asarray(record["q_ref"], dtype=float)
    u_rec = np.asarray(record["u_ctrl"], dtype=float)
    n = len(t)
    out = {k: np.empty_like(u_rec) for k in ("command", "u_nc", "u_ff")}
    for k in range(n):
        nc = _counterfactual(ctrl, compensation=False, feedback=True)
        ff = _counterfactual(ctrl, compensation=False, feedback=False)
        out["u_nc"][k] = nc.compute(float(t[k]), y[k], r[k])
        out["u_ff"][k] = ff.compute(float(t[k]), y[k], r[k])
        out["command"][k] = ctrl.compute(float(t[k]), y[k], r[k])
    worst = float(np.max(np.abs(out["command"] - u_rec))) if n else 0.0
    if not worst <= REPLAY_TOL:
        raise CommandPartsError(
            f"the replayed command differs from the record's u_ctrl by {worst:.3g} counts "
            f"(> {REPLAY_TOL}): the record is not a run of this spec"
        )
    return {
        "command": out["command"],
        "compensation": out["command"] - out["u_nc"],
        "feedforward": out["u_ff"],
        "feedback": out["u_nc"] - out["u_ff"],
    }


def shares(
    parts: dict[str, NDArray[np.float64]],
    t: NDArray[np.float64],
    joint_names: tuple[str, ...],
    *,
    start: float = 0.0,
    stop: float | None = None,
) -> dict[str, dict[str, dict[str, float]]]:
    """``rms_ratio`` and ``projection`` (module docstring) of each part per joint over the ticks
    ``start <= t < stop`` (s).

    Returns
    -------
    dict
        ``{"rms_ratio": {part: {joint: value}}, "projection": {...}, "rms_counts": {"command" and
        each part: {joint: RMS in counts}}}``.
    """
    t = np.asarray(t, dtype=float)
    sel = (t >= start) & (t < (math.inf if stop is None else stop))
    if not np.any(sel):
        raise CommandPartsError(f"no tick in the window [{start}, {stop}) s")
    u = parts["command"][sel]
    rms_u = np.sqrt(np.mean(u**2, axis=0))
    power = np.mean(u**2, axis=0)
    out: dict[str, dict[str, dict[str, float]]] = {
        "rms_ratio": {},
        "projection": {},
        "rms_counts": {},
    }

    def per_joint(a: NDArray[np.float64]) -> dict[str, float]:
        return {j: float(v) for j, v in zip(joint_names, a, strict=True)}

    out["rms_counts"]["command"] = per_joint(rms_u)
    with np.errstate(divide="ignore", invalid="ignore"):
        for name in PARTS:
            x = parts[name][sel]
            rms_x = np.sqrt(np.mean(x**2, axis=0))
            out["rms_counts"][name] = per_joint(rms_x)
            out["rms_ratio"][name] = per_joint(np.where(rms_u > 0, rms_x / rms_u, np.nan))
            out["projection"][name] = per_joint(
                np.where(power > 0, np.mean(x * u, axis=0) / power, np.nan)
            )
    return out


def decompose(spec: RunSpec, result: Any = None) -> dict[str, Any]:
    """Run ``spec`` (or take its :class:`~experiments.scoring.RunResult` ``result``) and return the
    shares of its command over the run's scoring window (:func:`shares`), with ``window_s``.

    Raises
    ------
    CommandPartsError
        A failed run, or as :func:`command_parts`.
    """
    res = run_spec(spec) if result is None else result
    if res.status != "ok" or res.record is None:
        raise CommandPartsError(f"the run did not finish ok ({res.status}): nothing to decompose")
    lo, hi = res.window
    p = command_parts(spec, res.record)
    out = shares(p, res.record.t, tuple(res.record.joint_names), start=lo, stop=hi)
    return out | {"window_s": [lo, hi]}


#: The twins of the told / not-told study (``python -m experiments.command_parts``): the nominal
#: scenario (the main job's twin) and the held-out twins where ``pid`` and ``pdc`` lose most when
#: not told (``rehabtwin tune validate --belief both``).
TOLD_TWINS: tuple[tuple[str, str], ...] = (
    ("SCENARIOS", "nominal (1.5 kg)"),
    ("HELD_OUT", "calibrated twin, 1.5 kg, counterweight balanced"),
    ("HELD_OUT", "1.5 kg, friction +45 %, dead zone 12 (beyond)"),
)


def told_study(controllers: tuple[str, ...] = ("pid", "pdc")) -> list[dict[str, Any]]:
    """The decomposition of each controller on :data:`TOLD_TWINS`, told the truth and not told
    (compensations held at the nominal twin's), on the coupled twin along two laps of the
    ellipse: one row per (twin, controller, belief) with ``rmse_deg`` and the shares."""
    from experiments.tuning import coupled as sc

    nominal = sc.scenario_config(*sc.SCENARIOS["nominal (1.5 kg)"]).to_dict()
    rows = []
    for table, name in TOLD_TWINS:
        cfg = sc.scenario_config(*getattr(sc, table)[name]).to_dict()
        for ctrl in controllers:
            for told in (True, False):
                spec = RunSpec(
                    plant="coupled",
                    controller=ctrl,
                    twin=cfg,
                    controller_twin=None if told else nominal,
                )
                res = run_spec(spec)
                d = decompose(spec, res)
                rows.append(
                    {
                        "twin": name,
                        "controller": ctrl,
                        "told": told,
                        "rmse_deg": (res.metrics or {})["joint_rmse_deg"],
                        **d,
                    }
                )
    return rows


def told_markdown(rows: list[dict[str, Any]]) -> str:
    """:func:`told_study` as a Markdown table (q1 / q12 in every cell)."""

    def pair(x: dict[str, float], fmt: str) -> str:
        return f"{x['q1']:{fmt}} / {x['q12']:{fmt}}"

    head = [
        "twin",
        "controller",
        "told",
        "RMSE (deg)",
        "command RMS (counts)",
        *(f"{p} RMS ratio (power share)" for p in PARTS),
    ]
    body = []
    for r in rows:
        cells = [
            f"{pair(r['rms_ratio'][p], '.2f')} ({pair(r['projection'][p], '+.2f')})" for p in PARTS
        ]
        body.append(
            [
                r["twin"],
                r["controller"],
                "yes" if r["told"] else "no",
                pair(r["rmse_deg"], ".3f"),
                pair(r["rms_counts"]["command"], ".1f"),
                *cells,
            ]
        )
    return markdown_table(head, body)


def main(argv: list[str] | None = None) -> int:
    """``python -m experiments.command_parts [--out FILE]``: the told / not-told decomposition
    (:func:`told_study`), printed as Markdown and, with ``--out``, written there (atomically)."""

    p = argparse.ArgumentParser(
        prog="python -m experiments.command_parts", description=told_study.__doc__
    )
    p.add_argument("--out", type=Path, default=None, metavar="FILE", help="Markdown file")
    args = p.parse_args(argv)
    if args.out is not None and args.out.exists() and args.out.is_dir():
        p.exit(2, f"--out {args.out} is a folder; give a file path\n")
    text = told_markdown(told_study())
    if args.out is not None:
        atomic_write_text(args.out, text)
    print(text, end="")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
