"""One reader of results.jsonl (twin.record.read_rows): the store and the viewer read the same rows
with the same tolerance (a last line cut by a kill), and refuse the same damage."""

from __future__ import annotations

import json

import pytest

from experiments.store import ResultStore
from twin.record import RecordError, read_rows
from twin.visual.results import open_results


def _row(h: str, status: str = "ok") -> dict:
    return {"hash": h, "status": status, "case": {"controller": "pid"}, "metrics": None}


def _write(folder, text: str) -> None:
    folder.mkdir(exist_ok=True)
    (folder / "results.jsonl").write_text(text, encoding="utf-8")


def test_a_last_line_cut_by_a_kill_is_skipped_by_both(tmp_path):
    good = json.dumps(_row("a")) + "\n" + json.dumps(_row("b")) + "\n"
    _write(tmp_path / "s", good + '{"hash": "c", "sta')
    found = read_rows(tmp_path / "s" / "results.jsonl")
    assert [r["hash"] for r in found.rows] == ["a", "b"] and found.tail == "truncated"
    assert [c.key for c in open_results(tmp_path / "s").cases] == ["a", "b"]
    store = ResultStore(tmp_path / "s")
    assert store.hashes() == {"a", "b"}
    assert (tmp_path / "s" / "results.jsonl").read_text() == good  # cut before the next append


def test_an_unterminated_complete_row_counts(tmp_path):
    _write(tmp_path / "s", json.dumps(_row("a")) + "\n" + json.dumps(_row("b")))
    assert read_rows(tmp_path / "s" / "results.jsonl").tail == "unterminated"
    assert ResultStore(tmp_path / "s").hashes() == {"a", "b"}
    assert (tmp_path / "s" / "results.jsonl").read_text().endswith("}\n")


@pytest.mark.parametrize(
    "text,match",
    [
        ("not json\n" + json.dumps(_row("b")) + "\n", "line 1 is not a JSON row"),
        (json.dumps({"hash": "a"}) + "\n", "line 1 is not a results row \\(no status\\)"),
        ("[1, 2]\n", "line 1 is not a results row \\(a JSON object\\)"),
    ],
)
def test_damage_before_the_last_line_is_refused_alike(tmp_path, text, match):
    _write(tmp_path / "s", text)
    with pytest.raises(RecordError, match=match):
        ResultStore(tmp_path / "s")
    with pytest.raises(RecordError, match=match):
        open_results(tmp_path / "s")
