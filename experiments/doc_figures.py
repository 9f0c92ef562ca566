"""Example figures for the README (``docs/img/``), from real runs of the three plant levels.

``python -m experiments.doc_figures [--out docs/img] [--controller NAME ...]`` runs, per
controller (default the main job's ``pdc`` and ``pid``), the article's ellipse as
:class:`experiments.spec.RunSpec` defaults (Eq. 40, two laps, the default Ts, the default
scoring window: the second lap) on

* the TS model of each joint (``plant="ts"``), one joint at a time,
* the bench twin of each joint (``plant="bench"``), one joint at a time,
* the coupled twin (both joints, the parallelogram),

and the coupled twin over handle payloads of 0 / 0.5 / 1 / 2 / 3 / 5 kg
(:func:`experiments.execute.execute`, batched backend), then writes per controller ``C``
``tracking_coupled_C.png``, ``levels_C.png`` and ``coupled_vs_decoupled_C.png``;
``sweep_payload.png`` (one line per controller); and the article TS model's
``memberships.png`` and ``surfaces.png`` (its own staircase response as data).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from experiments import plots
from experiments.registry import CONTROLLERS
from experiments.spec import RunSpec

PAYLOADS: tuple[float, ...] = (0.0, 0.5, 1.0, 2.0, 3.0, 5.0)
JOINTS: tuple[str, ...] = ("q1", "q12")


def _record(spec: RunSpec):
    result = spec.run()
    if result.record is None:
        raise RuntimeError(f"{spec.plant} run of {spec.controller} failed: {result.reason}")
    return result.record


def level_records(controller: str = "pdc") -> dict[str, Any]:
    """Run ``controller`` along the article's ellipse (the spec's defaults) on the three levels.

    Returns
    -------
    dict
        ``{"ts": {"q1": rec, "q12": rec}, "bench": {...}, "coupled": rec}``; every record's meta
        carries its :class:`experiments.spec.RunSpec` and scoring window.
    """
    out: dict[str, Any] = {}
    for level in ("ts", "bench"):
        out[level] = {
            j: _record(RunSpec(plant=level, controller=controller, joint=j)) for j in JOINTS
        }
    out["coupled"] = _record(RunSpec(plant="coupled", controller=controller))
    return out


def payload_rows(controllers: tuple[str, ...] = ("pdc", "pid")) -> list[dict[str, Any]]:
    """Coupled-twin rows over :data:`PAYLOADS` per controller (``results.jsonl`` rows)."""
    from experiments.execute import execute

    specs, cases = [], {}
    for name in controllers:
        for m in PAYLOADS:
            spec = RunSpec(plant="coupled", controller=name, twin={"payload": {"mass": m}})
            specs.append(spec)
            cases[spec.hash] = {"controller": name, "plant": "coupled", "payload.mass": m}
    return [r.row(case=cases[r.spec.hash]) for r in execute(specs, backend="batch")]


def article_model_data(n: int = 1275, seed: int = 0):
    """The article's TS model driven by the identification staircase (§4.1): its own data."""
    from experiments.identification_runs import excite
    from identification.excitation import staircase
    from identification.ts_model import TSModel

    model = TSModel.article()
    Ts = float(model.Ts) if model.Ts else 0.05
    return model, excite("article", staircase(n, Ts, seed=seed), Ts, f"seed{seed}")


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
        paths = [
            out / f"{stem}_{name}.png"
            for stem in ("tracking_coupled", "levels", "coupled_vs_decoupled")
        ]
        plots.plot_tracking(
            levels["coupled"],
            paths[0],
            title="Ellipse (Eq. 40) on the coupled twin (cf. Figs 22-26)",
        )
        plots.plot_levels(
            levels, paths[1], title="The ellipse's joint references on the three plant levels"
        )
        plots.plot_coupled_vs_decoupled(levels, paths[2])
        written += paths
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
