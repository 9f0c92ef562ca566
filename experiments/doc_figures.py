"""Example figures (``reports/figures/``: shown nowhere in the docs), from real runs of the three
plant levels.

``python -m experiments.doc_figures [--out reports/figures] [--controller pid]`` runs the article's
ellipse (Eq. 40, two laps at the assumed Ts, scored over the second lap) with one controller on

* the TS model of each joint (:class:`identification.ts_plant.TSPlant`), one joint at a time,
* the bench twin of each joint (``BatchedPlant.from_scene("bench")``), one joint at a time,
* the coupled twin (both joints, the parallelogram),

and the coupled twin over handle payloads of 0 / 0.5 / 1 / 2 / 3 / 5 kg
(``rehabtwin sweep``'s definition, batch backend), then writes, per controller ``C`` (default the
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
from experiments.execute import execute
from experiments.registry import CONTROLLERS
from experiments.running import run_spec
from experiments.spec import RunSpec
from experiments.sweep_def import SweepDefinition
from identification.excitation import staircase
from identification.ts_model import TSModel
from twin.constants import ARTICLE_TS_ASSUMED_S

PAYLOADS: tuple[float, ...] = (0.0, 0.5, 1.0, 2.0, 3.0, 5.0)


def level_records(
    controller: str = "pid", *, duration: float = 4 * np.pi, Ts: float = ARTICLE_TS_ASSUMED_S
) -> dict[str, Any]:
    """Run ``controller`` along the ellipse on the three plant levels (run specs, one loop).

    Returns
    -------
    dict
        ``{"ts": {"q1": rec, "q12": rec}, "bench": {...}, "coupled": rec}``; every record's meta
        carries its spec (controller, plant, joint, scoring window: the second lap).
    """
    out: dict[str, Any] = {}
    for level in ("ts", "bench"):
        out[level] = {}
        for joint in ("q1", "q12"):
            spec = RunSpec(
                plant=level, joint=joint, controller=controller, Ts=Ts, duration=duration
            )
            out[level][joint] = _record(spec)
    out["coupled"] = _record(RunSpec(controller=controller, Ts=Ts, duration=duration))
    return out


def _record(spec: RunSpec) -> Any:
    result = run_spec(spec)
    if not result.ok:
        raise SystemExit(f"{spec.plant} / {spec.controller}: run {result.status}: {result.reason}")
    return result.record


def payload_rows(
    controllers: tuple[str, ...] = ("pid", "pdc"), *, duration: float = 4 * np.pi
) -> list[dict[str, Any]]:
    """Payload sweep rows, as in ``results.jsonl`` (``experiments.execute``, batch backend)."""

    definition = SweepDefinition(
        grid={"payload.mass": list(PAYLOADS)},
        controllers=list(controllers),
        duration=duration,
        Ts=ARTICLE_TS_ASSUMED_S,
    )
    cases = definition.cases()
    by_hash = {spec.hash: case for case, spec in cases}
    rows = [
        r.row(case=by_hash[r.spec.hash]) for r in execute([s for _, s in cases], backend="batch")
    ]
    return sorted(rows, key=lambda r: (r["case"]["controller"], r["case"]["payload.mass"]))


def article_model_data(n: int = 1275, seed: int = 0):
    """The article's TS model driven by the identification staircase (§4.1): its own data."""
    from experiments.identification_runs import excite

    return TSModel.article(), excite(
        "article",
        staircase(n, ARTICLE_TS_ASSUMED_S, seed=seed),
        ARTICLE_TS_ASSUMED_S,
        f"seed{seed}",
    )


def main(argv: list[str] | None = None) -> int:
    """Write the README's example figures; print what was written."""
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--out", type=Path, default=Path("reports/figures"))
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
