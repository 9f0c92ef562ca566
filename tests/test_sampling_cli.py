"""``rehabtwin identify ts`` writes the evidence report; calibrate offers --preset-out."""

from __future__ import annotations

import json
from pathlib import Path

from experiments.cli import build_parser
from experiments.sampling_runs import run_ts_report
from twin.constants import ARTICLE_TS_ASSUMED_S
from twin.constants import ARTICLE_TS_ASSUMED_S as TS


def test_identify_ts_report(tmp_path: Path) -> None:
    rep = run_ts_report(tmp_path, tables=False, log=lambda _s: None)
    assert rep["Ts"] == ARTICLE_TS_ASSUMED_S
    saved = json.loads((tmp_path / "sampling_period.json").read_text())
    assert saved["interval"][1] < saved["Ts"]  # above the rated-speed evidence (a lower bound)
    assert "assumed" in (tmp_path / "sampling_period.md").read_text()
    assert saved["interval_evidence"] == [0.021, 0.05] and saved["assumed_inside_interval"] is True


def test_parser_knows_the_stages() -> None:
    p = build_parser()
    args = p.parse_args(["identify", "ts", "--no-tables"])
    assert args.no_tables
    args = p.parse_args(
        ["identify", "calibrate", "--from-article", "--out", "x", "--preset-out", "p.json"]
    )
    assert args.preset_out == Path("p.json") and args.ts is None and args.ts_search is None


def test_identify_ts_default_path_with_tables(tmp_path: Path) -> None:
    """The documented default (printed-table evidence on) runs; short horizons here.

    The E1 cost of the article law at the assumed Ts equals an independent closed loop: the plain
    reading of ``pdc-article`` (TrackingPDC) on the TS plant through ``run_closed_loop``.
    """
    from controllers.tracking_pdc import former_article_pdc
    from identification.ts_plant import TSPlant
    from twin.loop import run_closed_loop
    from twin.metrics import joint_rmse_deg
    from twin.references import SinusoidReference

    rep = run_ts_report(
        tmp_path,
        tables=True,
        log=lambda _s: None,
        grid=(TS, 0.05),
        e1_duration=20.0,
        e2_duration=2.0,
    )
    rows = rep["tables"]
    assert {(r["Ts"], r["law"]) for r in rows} == {
        (T, law) for T in (TS, 0.05) for law in ("article", "feedforward")
    }
    ref = SinusoidReference()
    c = former_article_pdc(Ts=TS, reference=ref, joint_names=("q1",))
    rec = run_closed_loop(TSPlant(Ts=TS), c, ref, duration=20.0, Ts=TS)
    e1 = next(r["e1"] for r in rows if r["Ts"] == TS and r["law"] == "article")
    assert e1 == __import__("pytest").approx(joint_rmse_deg(rec)["q1"], rel=1e-9)
    assert "E1 Table 6" in (tmp_path / "sampling_period.md").read_text()
