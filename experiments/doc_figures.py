"""Example figures for the README (``docs/img/``), from real runs of the three plant levels.

``python -m experiments.doc_figures [--out docs/img] [--controller pid]`` runs the article's
ellipse (Eq. 40, two laps at Ts = 0.05 s, scored over the second lap) with one controller on

* the TS model of each joint (:class:`identification.ts_plant.TSPlant`), one joint at a time,
* the bench twin of each joint (``MujocoPlant.from_scene("bench")``), one joint at a time,
* the coupled twin (both joints, the parallelogram),

and the coupled twin over handle payloads of 0 / 0.5 / 1 / 2 / 3 / 5 kg
(:func:`experiments.cmd_sweep.sweep_payload`), then writes, per controller ``C`` (default the
main job's ``pdc`` and ``pid``), ``tracking_coupled_C.png``, ``levels_C.png`` and
``coupled_vs_decoupled_C.png``; ``sweep_payload.png`` (one line per controller); and the article
TS model's ``memberships.png`` and ``surfaces.png`` (its own staircase response as data).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

from experiments import plots
from experiments.controllers_registry import CONTROLLERS, make_controller
from experiments.reports import metric_start
from identification.ts_plant import TSPlant
from twin.constants import ARTICLE_TS_ASSUMED_S
from twin.loop import run_closed_loop
from twin.plant import MujocoPlant
from twin.references import ArrayReference, EllipseReference

PAYLOADS: tuple[float, ...] = (0.0, 0.5, 1.0, 2.0, 3.0, 5.0)


def _single_joint_reference(ref: EllipseReference, j: int, duration: float, Ts: float):
    t = np.arange(0.0, duration + 3 * Ts, Ts / 10)
    return ArrayReference(t=t, q=ref.joint(t)[:, j], joint_names=("q1",))


def level_records(
    controller: str = "pid", *, duration: float = 4 * np.pi, Ts: float = ARTICLE_TS_ASSUMED_S
) -> dict[str, Any]:
    """Run ``controller`` along the ellipse on the three plant levels.

    Returns
    -------
    dict
        ``{"ts": {"q1": rec, "q12": rec}, "bench": {...}, "coupled": rec}``; every record's meta
        names the controller, the level, the joint and the scoring window (second lap).
    """
    ref = EllipseReference()
    start = metric_start(duration)
    out: dict[str, Any] = {}
    for level in ("ts", "bench"):
        out[level] = {}
        for j, joint in enumerate(ref.joint_names):
            single = _single_joint_reference(ref, j, duration, Ts)
            plant = TSPlant() if level == "ts" else MujocoPlant.from_scene("bench")
            ctrl = make_controller(controller, Ts=Ts, joint_names=(joint,), reference=single)
            meta = {
                "controller": controller,
                "plant": level,
                "joint": joint,
                "score_start": start,
                "score_stop": None,
            }
            out[level][joint] = run_closed_loop(
                plant, ctrl, single, duration=duration, Ts=Ts, meta=meta
            )
    plant = MujocoPlant.from_scene("coupled")
    ctrl = make_controller(controller, Ts=Ts, joint_names=plant.joint_names, reference=ref)
    meta = {"controller": controller, "plant": "coupled", "score_start": start, "score_stop": None}
    out["coupled"] = run_closed_loop(plant, ctrl, ref, duration=duration, Ts=Ts, meta=meta)
    return out


def payload_rows(
    controllers: tuple[str, ...] = ("pid", "pdc"), *, duration: float = 4 * np.pi
) -> list[dict[str, Any]]:
    """Payload sweep rows (``case`` / ``metrics`` / ``status``, as in ``results.jsonl``)."""
    from experiments.cmd_sweep import sweep_payload

    rows = []
    for name in controllers:
        for r in sweep_payload(list(PAYLOADS), controller=name, duration=duration):
            rows.append(
                {
                    "status": "ok",
                    "case": {
                        "controller": name,
                        "plant": "coupled",
                        "payload.mass": r["payload_kg"],
                    },
                    "spec": {
                        "plant": "coupled",
                        "Ts": ARTICLE_TS_ASSUMED_S,
                        "duration": duration,
                        "score_start": r["start_s"],
                        "score_stop": None,
                    },
                    "metrics": {
                        k: v for k, v in r.items() if k not in ("payload_kg", "controller")
                    },
                }
            )
    return rows


def article_model_data(n: int = 1275, seed: int = 0):
    """The article's TS model driven by the identification staircase (§4.1): its own data."""
    from experiments.identification_runs import excite
    from identification.excitation import staircase
    from identification.ts_model import TSModel

    return TSModel.article(), excite(
        "article",
        staircase(n, ARTICLE_TS_ASSUMED_S, seed=seed),
        ARTICLE_TS_ASSUMED_S,
        f"seed{seed}",
    )


def main(argv: list[str] | None = None) -> int:
    """Write the README's example figures; print what was written."""
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--out", type=Path, default=Path("docs/img"))
    p.add_argument(
        "--controller",
        action="append",
        choices=sorted(CONTROLLERS),
        help="repeatable; default pdc (the main job) and pid",
    )
    p.add_argument("--skip-sweep", action="store_true")
    args = p.parse_args(argv)
    out: Path = args.out
    controllers = tuple(args.controller or ("pdc", "pid"))
    written: list[Path] = []
    for name in controllers:
        levels = level_records(name)
        figs = {
            f"tracking_coupled_{name}.png": lambda f, lv=levels: plots.plot_tracking(
                lv["coupled"], f, title="Ellipse (Eq. 40) on the coupled twin (cf. Figs 22-26)"
            ),
            f"levels_{name}.png": lambda f, lv=levels: plots.plot_levels(
                lv, f, title="The ellipse's joint references on the three plant levels"
            ),
            f"coupled_vs_decoupled_{name}.png": lambda f, lv=levels: (
                plots.plot_coupled_vs_decoupled(lv, f)
            ),
        }
        for fname, make in figs.items():
            make(out / fname)
            written.append(out / fname)
    model, data = article_model_data()
    plots.plot_memberships(
        model, out / "memberships.png", data=data, title="Article TS model (Table 4): memberships"
    )
    plots.plot_surfaces(
        model, data, out / "surfaces.png", title="Article TS model (Table 4): surfaces"
    )
    written += [out / "memberships.png", out / "surfaces.png"]
    if not args.skip_sweep:
        rows = payload_rows(controllers)
        plots.plot_sweep(
            rows,
            x="payload.mass",
            y="metrics.handle_error_mm.rms_mm",
            group="controller",
            path=out / "sweep_payload.png",
            title="Handle error vs payload on the coupled twin",
        )
        written.append(out / "sweep_payload.png")
    for f in written:
        print(f)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
