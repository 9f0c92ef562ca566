"""Tune a design on the tail of the robustness preset: mine its worst draws, tune on them, repeat.

::

    python -m experiments.tail_tuning --verdict reports/verdict_nt5 --design pdc-rules \\
        --belief "not told" --mine 300 --rounds 2 --add 12 --out reports/tail_pdc_rules.json

The tuning set of ``rehabtwin tune coupled`` varies one factor at a time and holds none of the
draws that make a design's p99; tuned alone, each of those draws reaches 2-3× lower
(:mod:`experiments.verdict_oracle`).  This asks whether one gain set serves the tail and the
bulk: starting from the gains a ``rehabtwin tune verdict`` folder selected for ``--design``,

1. **mine**: run the current gains on ``--mine`` draws of the preset's distribution drawn with
   another seed (``--mine-seed``: never the verdict's own draws) and add the ``--add`` worst
   draws not yet in the tuning set;
2. **tune**: a Grey Wolf search of the design's whole box on the tuning set (cost: the worst
   over its draws and joints of the second-lap RMSE, deg; :class:`experiments.verdict_oracle.
   DrawScorer`), warm-started from the current gains (:func:`experiments.tuning.coupled.
   warm_pack`: never above them on the set);

``--rounds`` times, under the verdict file's belief (``not told``: every draw's controller told
the nominal twin); then
3. **judge on held-out draws**: the final gains over the verdict folder's own 1 000 draws (none
   of them mined), p50 / p95 / p99 and the paired bootstrap interval of the p99 difference to
   the selected gains and to ``pid``'s file in the same folder (:func:`experiments.verdict.
   paired_bootstrap`).

Run it for ``pid`` too, the same way (the baseline tuned as the design is).  Prints Markdown;
``--out`` writes the whole (rounds, gains, per-draw RMSE) as JSON, atomically (an existing file
of another kind is refused).  Exit 0; 1 when a held-out draw failed (its RMSE +inf, the p99 not
finite); 2 on bad input.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from controllers.gwo import grey_wolf
from experiments.tuning.coupled import DESIGNS, warm_pack
from experiments.verdict import paired_bootstrap
from experiments.verdict_oracle import DrawScorer, check_record_out, write_record
from experiments.verdict_runs import believing, mc_rmse, preset_seed, preset_specs
from experiments.verdict_tail import mc_file

__all__ = ["KIND", "mine", "tail_tune"]

#: The ``kind`` of the JSON this module writes.
KIND = "tail-tuning"


def _worst(r: NDArray[np.float64]) -> NDArray[np.float64]:
    """Per draw, the worse joint's RMSE (deg)."""
    return np.max(np.asarray(r, dtype=float), axis=1)


def mine(
    design: str, x: NDArray[np.float64], specs: list[Any], taken: set[int], add: int
) -> tuple[list[int], NDArray[np.float64]]:
    """The ``add`` worst of ``specs`` under gains ``x`` not in ``taken`` (indices, worst first)
    and every draw's worse-joint RMSE (deg)."""
    r, _ = mc_rmse(design, x.tolist(), specs)
    worst = _worst(r)
    order = [int(i) for i in np.argsort(-worst, kind="stable") if int(i) not in taken]
    return order[:add], worst


def _percentiles(r: NDArray[np.float64]) -> dict[str, float]:
    return {f"p{q}": float(np.percentile(r, q)) for q in (50, 95, 99)}


def _interval(a: NDArray[np.float64], b: NDArray[np.float64]) -> dict[str, float]:
    d = paired_bootstrap(a, b)
    return {"estimate": d.estimate, "low": d.low, "high": d.high}


def _round(
    design: str,
    x: NDArray[np.float64],
    mining: list[Any],
    train: list[int],
    budget: dict[str, int],
    r: int,
) -> tuple[NDArray[np.float64], dict[str, Any]]:
    """One round: mine, tune; the new gains and the round's record."""
    c0 = time.process_time()
    new, worst = mine(design, x, mining, set(train), budget["add"])
    train.extend(new)
    scorer = DrawScorer(design, [mining[i] for i in train])
    space = DESIGNS[design].space
    seed = budget["seed"] + r
    res = grey_wolf(
        scorer,
        dim=space.dim,
        lower=space.lower,
        upper=space.upper,
        n_agents=budget["agents"],
        n_iter=budget["iterations"],
        seed=seed,
        init=warm_pack(x, space, budget["agents"], seed),
    )
    x_new = np.asarray(res.x, dtype=float)
    return x_new, {
        "round": r,
        "mined": new,
        "mining_p99_before": float(np.percentile(worst, 99)),
        "train": list(train),
        "train_cost_before": float(worst[train].max()),  # x on the set: mined just now
        "train_cost": float(res.cost),
        "x": x_new.tolist(),
        "n_evals": int(res.n_evals),
        "cpu_s": time.process_time() - c0,
    }


def tail_tune(
    folder: Path,
    design: str,
    belief: str = "not told",
    *,
    mine_n: int = 300,
    mine_seed: int = 7,
    rounds: int = 2,
    add: int = 12,
    agents: int = 10,
    iterations: int = 14,
    seed: int = 2026,
    resume: dict[str, Any] | None = None,
    against: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """The study of the module docstring; its record as a dict.  ``resume``: an earlier record
    of the same study (design, belief, mining, budget) whose rounds this one continues with
    ``rounds`` more; ``against``: another design's record on the same held-out draws (its p99
    compared, paired by draw)."""
    if belief == "self-calibrated":
        raise ValueError("tail tuning runs 'not told' or 'told' (no calibrations of mined draws)")
    for name, v, lo in (("--mine", mine_n, 1), ("--rounds", rounds, 1), ("--add", add, 1)):
        if int(v) != v or v < lo:
            raise ValueError(f"{name} must be an integer >= {lo}, got {v}")
    if int(mine_seed) == preset_seed():
        raise ValueError(
            f"--mine-seed {mine_seed} is the preset's own seed: the mined draws would be the "
            "held-out ones"
        )
    doc = json.loads(mc_file(folder, design, belief).read_text(encoding="utf-8"))
    key = doc["key"]
    x = np.asarray(key["x"], dtype=float)
    budget = {"agents": agents, "iterations": iterations, "seed": seed, "add": add}
    mining = believing(preset_specs(int(mine_n), seed=int(mine_seed)), belief)
    t0 = time.perf_counter()
    train: list[int] = []
    log: list[dict[str, Any]] = []
    if resume is not None:
        _check_resume(resume, design, belief, int(mine_n), int(mine_seed), budget)
        log = list(resume["rounds"])
        x, train = np.asarray(resume["x"], dtype=float), list(log[-1]["train"])
    for r in range(len(log), len(log) + int(rounds)):
        x, rec = _round(design, x, mining, train, budget, r)
        log.append(rec)
    held = believing(preset_specs(int(key["of"]))[: int(key["n"])], belief)
    r_new, failed = mc_rmse(design, x.tolist(), held)
    new, old = _worst(r_new), _worst(np.asarray(doc["rmse"]))
    out: dict[str, Any] = {
        "kind": KIND,
        "verdict": str(folder),
        "design": design,
        "seed": key["seed"],
        "belief": belief,
        "mining": {"n": int(mine_n), "seed": int(mine_seed)},
        "budget": budget,
        "rounds": log,
        "x": x.tolist(),
        "held_out": {"n": len(new), "failed": failed, "selected": _percentiles(old)}
        | {"tail_tuned": _percentiles(new), "vs_selected": _interval(new, old)},
        "rmse": r_new.tolist(),
    }
    pid_file = _pid_file(folder, belief)
    if pid_file is not None:
        pid = _worst(np.asarray(json.loads(pid_file.read_text(encoding="utf-8"))["rmse"]))
        out["held_out"]["vs_pid_file"] = _interval(new, pid)
        out["held_out"]["pid_file"] = pid_file.name
    if against is not None:
        other = _worst(np.asarray(against["rmse"], dtype=float))
        if len(other) != len(new) or against.get("verdict") != str(folder):
            raise ValueError("--against: a record on another verdict folder's draws")
        out["held_out"]["vs_against"] = _interval(new, other) | {"design": against["design"]}
    out["wall_s"] = time.perf_counter() - t0
    out["cpu_s"] = sum(rec["cpu_s"] for rec in log)
    return out


def _check_resume(
    rec: dict[str, Any], design: str, belief: str, n: int, seed: int, budget: dict[str, int]
) -> None:
    """Refuse to continue a record of another study (naming what differs)."""
    mine = {"design": design, "belief": belief, "mining": {"n": n, "seed": seed}, "budget": budget}
    bad = [k for k, v in mine.items() if rec.get(k) != v]
    if rec.get("kind") != KIND or bad or not rec.get("rounds"):
        raise ValueError(
            f"--resume: not a record of this study (differs in {bad or ['kind / rounds']}); "
            "resume with the same design, belief, --mine, --mine-seed, --add and budget"
        )


def _pid_file(folder: Path, belief: str) -> Path | None:
    try:
        return mc_file(folder, "pid", belief)
    except ValueError:
        return None


def markdown(rep: dict[str, Any]) -> str:
    """The record as Markdown."""
    b, h = rep["budget"], rep["held_out"]
    lines = [
        f"`{rep['design']}` from seed {rep['seed']}'s gains, {rep['belief']}: {len(rep['rounds'])} "
        f"rounds of mining {rep['mining']['n']} draws (seed {rep['mining']['seed']}), +{b['add']} "
        f"worst each, GWO {b['agents']} × {b['iterations']} on the set",
        "",
        "| round | mining p99 before (deg) | tuning set | its worst before (deg) | after (deg) |",
        "|---|---|---|---|---|",
    ]
    for r in rep["rounds"]:
        lines.append(
            f"| {r['round'] + 1} | {r['mining_p99_before']:.3f} | {len(r['train'])} draws | "
            f"{r['train_cost_before']:.3f} | {r['train_cost']:.3f} |"
        )
    s, t = h["selected"], h["tail_tuned"]
    vs_other = ""
    if "vs_against" in h:
        vs_other = f"; to `{h['vs_against']['design']}` tail-tuned {_fmt(h['vs_against'])}"
    vs_pid = (
        f"; to `pid`'s file ({h['pid_file']}) {_fmt(h['vs_pid_file'])}" if "pid_file" in h else ""
    )
    lines += [
        "",
        f"Held out, the verdict's {h['n']} draws ({len(h['failed'])} failed): selected gains "
        f"p50 / p95 / p99 {s['p50']:.3f} / {s['p95']:.3f} / {s['p99']:.3f} deg; tail-tuned "
        f"{t['p50']:.3f} / {t['p95']:.3f} / {t['p99']:.3f} deg; p99 difference "
        f"{_fmt(h['vs_selected'])}"
        + vs_pid
        + vs_other
        + f". {rep['cpu_s']:.0f} CPU-s of rounds, {rep['wall_s']:.0f} s wall.",
    ]
    return "\n".join(lines) + "\n"


def _fmt(d: dict[str, float]) -> str:
    return f"{d['estimate']:+.3f} [{d['low']:+.3f}, {d['high']:+.3f}] deg"


def main(argv: list[str] | None = None) -> int:
    """Run the study (module docstring)."""
    ap = argparse.ArgumentParser(prog="python -m experiments.tail_tuning", description=__doc__)
    ap.add_argument("--verdict", required=True, help="a rehabtwin tune verdict --out folder")
    ap.add_argument("--design", required=True, help="a design of that folder")
    ap.add_argument("--belief", default="not told", help='"not told" or told')
    ap.add_argument("--mine", type=int, default=300, help="mining draws per round")
    ap.add_argument("--mine-seed", type=int, default=7, help="the mining draws' seed")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--add", type=int, default=12, help="worst draws added per round")
    ap.add_argument("--agents", type=int, default=10)
    ap.add_argument("--iterations", type=int, default=14)
    ap.add_argument("--seed", type=int, default=2026, help="the searches' seed (+ round)")
    ap.add_argument("--resume", type=Path, default=None, help="a record to continue")
    ap.add_argument("--against", type=Path, default=None, help="another design's record")
    ap.add_argument("--out", type=Path, default=None, help="also write the record as JSON")
    a = ap.parse_args(argv)
    if a.design not in DESIGNS:
        print(f"unknown design {a.design!r}; valid: {sorted(DESIGNS)}", file=sys.stderr)
        return 2
    try:
        check_record_out(a.out, KIND)
        records = [
            None if f is None else json.loads(f.read_text(encoding="utf-8"))
            for f in (a.resume, a.against)
        ]
        rep = tail_tune(
            Path(a.verdict),
            a.design,
            a.belief,
            mine_n=a.mine,
            mine_seed=a.mine_seed,
            rounds=a.rounds,
            add=a.add,
            agents=a.agents,
            iterations=a.iterations,
            seed=a.seed,
            resume=records[0],
            against=records[1],
        )
        if a.out is not None:
            write_record(a.out, rep)
    except (ValueError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(markdown(rep), end="")
    return 0 if math.isfinite(rep["held_out"]["tail_tuned"]["p99"]) else 1


if __name__ == "__main__":
    sys.exit(main())
