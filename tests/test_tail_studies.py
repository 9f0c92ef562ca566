"""The tail studies of the verdict (``experiments.verdict_oracle``, ``experiments.tail_tuning``).

Expected values are independent of the code under test: the p99 rank from numpy's percentile
itself, the draws' RMSE from the verdict's own Monte-Carlo path (:func:`experiments.verdict_runs.
mc_rmse`, one controller for every draw), the GWO warm start's guarantee (never above its start).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import experiments.tail_tuning as tail_tuning
from experiments.tail_tuning import mine, tail_tune
from experiments.verdict_oracle import DrawScorer, main, oracle_report, p99_rank
from experiments.verdict_runs import mc_rmse, preset_seed, preset_specs

#: A PID gain vector (the parameters of ``experiments.tuning.coupled.PID_SPACE``): an input of
#: these tests, a tuned set rounded
PID_X = [1343.19, 5294.36, 34.68, 50.94, 9.594, 1551.42, 4332.04, 43.34, 55.28, 10.006, 1.2318]


@pytest.mark.parametrize("n", [1, 2, 100, 999, 1000, 1001, 12345])
def test_p99_rank_is_where_numpys_percentile_falls(n: int) -> None:
    """The p99 of n values is at least the m-th largest and (for distinct values) below the
    (m-1)-th: m = p99_rank(n)."""
    x = np.random.default_rng(n).permutation(n).astype(float)
    m = p99_rank(n)
    top = np.sort(x)[::-1]
    p99 = np.percentile(x, 99)
    assert p99 >= top[m - 1]
    if m >= 2:
        assert p99 < top[m - 2]


def _specs(n: int) -> list[Any]:
    return preset_specs(1000)[:n]


def test_draw_scorer_scores_each_candidate_on_each_draw() -> None:
    """A pack of two candidates on two draws: each cell is the verdict path's RMSE of that
    candidate on that draw (the batch's twin order is candidate-major)."""
    specs = _specs(2)
    x_b = np.array(PID_X) * np.r_[0.8 * np.ones(10), 1.0]
    got = DrawScorer("pid", specs).rmse(np.array([PID_X, x_b]))
    for c, x in enumerate((np.array(PID_X), x_b)):
        ref, _ = mc_rmse("pid", x.tolist(), specs)
        np.testing.assert_allclose(got[c], ref, rtol=1e-12)
    assert not np.allclose(got[0], got[1])


def _verdict(tmp_path: Path, n: int = 3, scale: float = 1.0) -> Path:
    """A verdict folder with one Monte-Carlo file of ``pid``: its first ``n`` draws' RMSE as the
    verdict path computes them (times ``scale``: a corrupted file)."""
    r, _ = mc_rmse("pid", PID_X, _specs(n))
    key = {"design": "pid", "seed": 1, "x": PID_X, "belief": "not told", "n": n, "of": 1000}
    (tmp_path / "mc").mkdir(parents=True)
    f = tmp_path / "mc" / "pid_1_tuned-nominal_not-told.json"
    f.write_text(json.dumps({"key": key, "rmse": (scale * r).tolist()}))
    return tmp_path


def test_a_draw_tuned_alone_never_ends_above_the_selected_gains(tmp_path: Path) -> None:
    """The worst draw is the file's; the first wolf re-runs its RMSE; the search ends at or
    below it (the warm start's guarantee)."""
    d = _verdict(tmp_path)
    rep = oracle_report(d, "pid", "not told", top=1, agents=3, iterations=1)
    r = np.max(json.loads(next((d / "mc").iterdir()).read_text())["rmse"], axis=1)
    row = rep["rows"][0]
    assert row["draw"] == int(np.argmax(r))
    assert max(row["selected_rmse"]) == pytest.approx(r.max(), rel=1e-12)
    assert max(row["tuned_rmse"]) <= max(row["selected_rmse"]) + 1e-12
    assert rep["p99_rank"] == p99_rank(3) and rep["p99_ruled_out"] == (
        rep["above_target_tuned_alone"] >= p99_rank(3)
    )


def test_a_file_whose_rmse_the_gains_do_not_give_is_refused(tmp_path: Path) -> None:
    d = _verdict(tmp_path, scale=1.01)
    with pytest.raises(RuntimeError, match="not the Monte-Carlo file's"):
        oracle_report(d, "pid", "not told", top=1, agents=3, iterations=1)


def test_oracle_cli_refuses_bad_input_and_a_foreign_out_file(tmp_path: Path, capsys: Any) -> None:
    d = _verdict(tmp_path / "v", n=1)
    assert main(["--verdict", str(d), "--design", "nope"]) == 2
    assert "valid:" in capsys.readouterr().err
    assert main(["--verdict", str(d), "--design", "pid", "--top", "5"]) == 2
    assert "--top must be 1..1" in capsys.readouterr().err
    foreign = tmp_path / "mine.json"
    foreign.write_text('{"a": 1}')
    args = ["--verdict", str(d), "--design", "pid", "--top", "1", "--agents", "3"]
    assert main([*args, "--iterations", "1", "--out", str(foreign)]) == 2
    assert foreign.read_text() == '{"a": 1}'


def test_mining_takes_the_worst_draws_not_yet_taken(monkeypatch: Any) -> None:
    r = np.array([[0.1, 0.2], [0.5, 0.1], [0.3, 0.4], [0.05, 0.05], [0.45, 0.0]])
    monkeypatch.setattr(tail_tuning, "mc_rmse", lambda d, x, s: (r, []))
    new, worst = mine("pid", np.zeros(3), [None] * 5, {1}, 2)
    assert new == [4, 2]  # 0.5 (draw 1) taken; then 0.45, 0.4
    np.testing.assert_array_equal(worst, [0.2, 0.5, 0.4, 0.05, 0.45])


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"belief": "self-calibrated"}, "not told"),
        ({"mine_n": 0}, "--mine must be an integer >= 1"),
        ({"rounds": 1.5}, "--rounds must be an integer"),
        ({"mine_seed": preset_seed()}, "the preset's own seed"),
    ],
)
def test_tail_tuning_refuses_what_it_cannot_mean(kw: dict[str, Any], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        tail_tune(Path("nowhere"), "pid", **kw)


def test_a_resume_of_another_study_is_refused(tmp_path: Path) -> None:
    d = _verdict(tmp_path, n=1)
    other = {"kind": "tail-tuning", "design": "pdc", "belief": "not told", "rounds": [{}]}
    with pytest.raises(ValueError, match=r"--resume: not a record of this study .*'design'"):
        tail_tune(d, "pid", resume=other, mine_n=5)


def test_the_effort_table_reads_tail_tuning_records(tmp_path: Path, capsys: Any) -> None:
    """A record's gains run on the main job (an ok run, with its effort metrics); a file of
    another kind: one line, exit 2."""
    from experiments.effort_table import effort_rows_tail
    from experiments.effort_table import main as effort_main

    f = tmp_path / "t.json"
    f.write_text(json.dumps({"kind": "tail-tuning", "design": "pid", "x": PID_X}))
    rows = effort_rows_tail([f])
    m = rows["pid (tail-tuned)"]
    assert m["status"] == "ok" and m["effort"]["pwm_tv_counts_per_s"]["q1"] > 0
    (tmp_path / "bad.json").write_text('{"kind": "other"}')
    assert effort_main(["--tail", str(tmp_path / "bad.json")]) == 2
    assert "not a tail-tuning record" in capsys.readouterr().err


def test_tail_tuning_refuses_a_foreign_out_file_before_it_runs(tmp_path: Path, capsys: Any) -> None:
    """A user's file (not JSON) at --out: one line, exit 2, untouched, nothing run (the verdict
    folder does not even exist)."""
    mine_file = tmp_path / "mine.json"
    mine_file.write_text("my notes\n")
    argv = ["--verdict", str(tmp_path / "nowhere"), "--design", "pid", "--out", str(mine_file)]
    assert tail_tuning.main(argv) == 2
    assert "not a file this module wrote" in capsys.readouterr().err
    assert mine_file.read_text() == "my notes\n"
