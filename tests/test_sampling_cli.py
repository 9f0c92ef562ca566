"""``rehabtwin identify ts`` writes the evidence report; calibrate offers --preset-out."""

from __future__ import annotations

import json
from pathlib import Path

from experiments.cli import build_parser
from experiments.sampling_runs import run_ts_report
from twin.constants import ARTICLE_TS_ASSUMED_S


def test_identify_ts_report(tmp_path: Path) -> None:
    rep = run_ts_report(tmp_path, tables=False, log=lambda _s: None)
    assert rep["Ts"] == ARTICLE_TS_ASSUMED_S
    saved = json.loads((tmp_path / "sampling_period.json").read_text())
    assert saved["interval"][0] < saved["Ts"] < saved["interval"][1]
    assert "settled" in (tmp_path / "sampling_period.md").read_text()


def test_parser_knows_the_stages() -> None:
    p = build_parser()
    args = p.parse_args(["identify", "ts", "--no-tables"])
    assert args.no_tables
    args = p.parse_args(
        ["identify", "calibrate", "--from-article", "--out", "x", "--preset-out", "p.json"]
    )
    assert args.preset_out == Path("p.json") and args.ts is None and args.ts_search is None
