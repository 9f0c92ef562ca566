"""Building and running one :class:`~experiments.spec.RunSpec`: the spec is a value, this module
turns it into parts, a loop and a result through the one assembly (:mod:`experiments.assemble`).

* :func:`run_spec`: build, run the one loop, score (a :class:`~experiments.scoring.RunResult`;
  failures while running keep their record);
* :func:`build_parts`: ``(plant, controller, reference)`` of the spec;
* :func:`build_stages`: its tick stages (faults and supervisor, sensing, the command path);
* the loop itself is :func:`experiments.assemble.assemble` (``assemble(spec)``), a built loop
  is scored by :func:`experiments.scoring.drive`.

A ``calibrate`` spec is told its start-up calibration first
(:func:`experiments.self_calibration.calibrate_specs`, which runs a closed loop of its own).

The layering (``tests/test_layers.py``): ``running`` -> ``self_calibration`` / ``scoring`` ->
``assemble`` -> ``spec``; the spec imports none of them.
"""

from __future__ import annotations

import time
from typing import Any

from experiments.assemble import assemble, parts, tick_stages
from experiments.scoring import RunResult, drive
from experiments.self_calibration import calibrate_specs
from experiments.spec import RunSpec
from twin.stages import TickStage

__all__ = ["build_parts", "build_stages", "run_spec"]


def build_parts(spec: RunSpec) -> tuple[Any, Any, Any]:
    """``(plant, controller, reference)`` of ``spec``, built by :func:`experiments.assemble.parts`.

    Raises
    ------
    RehabTwinError
        A config, model or timing error (Ts not a whole multiple of the plant's step).
    """
    calibrate_specs(spec)
    a = parts(spec)
    return a.plant, a.controller, a.reference


def build_stages(spec: RunSpec) -> list[TickStage]:
    """The tick stages of ``spec`` (:func:`experiments.assemble.tick_stages`: faults and
    supervisor, sensing and the command path of its twin); none for the TS model."""
    calibrate_specs(spec)
    return tick_stages((spec,))


def run_spec(spec: RunSpec) -> RunResult:
    """Build, run the one loop, score: a :class:`~experiments.scoring.RunResult`.

    Raises
    ------
    RehabTwinError
        When the spec cannot be built (bad config, timing); a run that fails while running is a
        ``failed`` result instead.
    """
    t0 = time.perf_counter()
    calibrate_specs(spec)  # a calibrate spec: its start-up calibration first, told to it
    return drive(spec, assemble(spec), t0)
