"""The one reader of shipped gains: format tag, tuning period, joints."""

from __future__ import annotations

import json

import pytest

from controllers.shipped import check_period, joint_columns, load_shipped
from twin.constants import ARTICLE_TS_ASSUMED_S as TS


def test_wrong_format_is_refused(tmp_path):
    path = tmp_path / "g.json"
    path.write_text(json.dumps({"format": "something/1"}))
    with pytest.raises(ValueError, match="not a tuned-PID file"):
        load_shipped(path, default_file="x", fmt="rehabtwin.tuned_pid/1", what="tuned-PID")


def test_shipped_files_load_with_their_tags():
    for name, fmt in (
        ("pid", "rehabtwin.tuned_pid/1"),
        ("pdc", "rehabtwin.tuned_pdc/1"),
        ("pdc_rules", "rehabtwin.tuned_pdc/1"),
    ):
        data = load_shipped(None, default_file=f"data/tuned_{name}.json", fmt=fmt, what=name)
        assert data["Ts"] == TS and data["joint_names"] == ["q1", "q12"]


def test_another_period_names_the_regenerating_command():
    data = {"Ts": TS, "command": "rehabtwin tune coupled --Ts 0.02 --ship"}
    check_period(data, TS, what="PID")  # the tuning's own period passes
    with pytest.raises(ValueError) as info:
        check_period(data, 0.05, what="PID")
    text = str(info.value)
    assert f"tuned at Ts = {TS:g} s" in text and "`rehabtwin tune coupled --Ts 0.05 --ship`" in text


def test_joint_columns_by_name():
    data = {"joint_names": ["q1", "q12"]}
    assert joint_columns(data, ("q12",), what="x") == [1]
    assert joint_columns(data, ("q1", "q12"), what="x") == [0, 1]
    with pytest.raises(ValueError, match=r"covers joints \['q1', 'q12'\], asked for \['q3'\]"):
        joint_columns(data, ("q3",), what="x")
