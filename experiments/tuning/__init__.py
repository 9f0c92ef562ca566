"""Tuning of the fuzzy PDC and its baselines, one module per concern.

* :mod:`~experiments.tuning.protocol` — the fixed protocol of the article's campaigns (Ts,
  horizons in seconds, references, bounds, settings) and the printed Tables 5 and 7;
* :mod:`~experiments.tuning.costs` — the internal-model costs ``RMS_GWO`` (compiled kernel);
* :mod:`~experiments.tuning.pool` — twin runs of a gain set and the process pool;
* :mod:`~experiments.tuning.report` — tables, convergence plots, protocol text;
* :mod:`~experiments.tuning.campaigns` — Tables 5 and 7;
* :mod:`~experiments.tuning.article_poles` — Tables 6 and 8;
* :mod:`~experiments.tuning.baselines` — PID / PDC / coupling feed-forward on the protocols;
* :mod:`~experiments.tuning.coupled` — GWO of the tracking PDC (poles per joint and per rule)
  and the strong PID on batched coupled twins over a scenario set (worst case), the same budget
  for each, validated on held-out twins;
* :mod:`~experiments.tuning.region` — the region-restricted Lyapunov check of the shipped gains.
"""

from __future__ import annotations

from experiments.plots import plot_convergence
from experiments.tuning.article_poles import BLOCK_MATCH_TOL, POLE_SETS, run_article_poles
from experiments.tuning.baselines import BASELINES, baseline_controller, run_baselines
from experiments.tuning.campaigns import run_campaign, run_table5, run_table7
from experiments.tuning.costs import e1_cost, e2_cost
from experiments.tuning.pool import simulate_on_twin
from experiments.tuning.protocol import (
    ARTICLE_TABLE5,
    ARTICLE_TABLE7,
    BOUNDS,
    SETTINGS,
    TuningProtocol,
)

__all__ = [
    "ARTICLE_TABLE5",
    "ARTICLE_TABLE7",
    "BASELINES",
    "BLOCK_MATCH_TOL",
    "BOUNDS",
    "POLE_SETS",
    "SETTINGS",
    "TuningProtocol",
    "baseline_controller",
    "e1_cost",
    "e2_cost",
    "plot_convergence",
    "run_article_poles",
    "run_baselines",
    "run_campaign",
    "run_table5",
    "run_table7",
    "simulate_on_twin",
]
