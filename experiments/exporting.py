"""Export a registered controller as C: the registry builds it, controllers.export writes it."""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from controllers.export import (
    DEFAULT_JOINTS,
    ExportError,
    ExportResult,
    controller_kind,
    export_object,
)
from controllers.export.provenance import data_files, file_provenance
from controllers.export.targets import TARGET_NAMES, require
from experiments.registry import RegistryError, controller_entry, make_controller
from twin.config import TwinConfig
from twin.constants import ARTICLE_TS_ASSUMED_S

__all__ = ["export_controller"]


def export_controller(
    name: str,
    out: str | Path,
    *,
    Ts: float = ARTICLE_TS_ASSUMED_S,
    twin_config: Any = None,
    params: Mapping[str, Any] | None = None,
    data_file: str | Path | None = None,
    joint_names: Sequence[str] = DEFAULT_JOINTS,
    command: str = "",
    measure: bool = True,
    fixed_point: bool = False,
    target: str = "host",
    inverse: Mapping[str, int] | None = None,
    expf: str = "libm",
) -> ExportResult:
    """Export registered controller ``name`` as C (module docstring).

    Parameters
    ----------
    name : str
        Controller registry name (``pdc``, ``pid``, ``pdc-article``, or a registered variant of
        a supported structure).
    out : path
        Export directory.
    Ts : float
        Control period (s); the shipped tunings run only at their own.
    twin_config : TwinConfig, optional
        The calibration twin the controller is told (its dead zone and Coulomb friction fix the
        compensations; its encoder resolution is what the step function reads); default the
        nominal twin ``TwinConfig()``.
    params : mapping, optional
        Controller parameters (the registry entry's names) replacing the shipped ones.
    data_file : path, optional
        Another tuning file (``pid`` / ``pdc`` and their variants: the factory's ``path``).
    joint_names : sequence of str
    command : str
        The command line that regenerates this export (written into the files).
    measure : bool
        Compile on the host and record the object's sizes and stack in the README.
    fixed_point : bool
        The integer-only variant (``pid`` only).
    target : str
        ``host``, ``atmega2560`` or ``cortex-m4f`` (:mod:`controllers.export.targets`).
    inverse, expf
        A reduced TS inverse, a table-driven ``expf``
        (:func:`controllers.export.export_object`).

    Raises
    ------
    ExportError
        An unsupported controller, a data file for a controller that reads none, a twin without
        an encoder.
    RegistryError
        Unknown controller or parameter, a Ts the tuning refuses.
    """

    if target not in TARGET_NAMES:
        raise ExportError(f"unknown target {target!r}; valid: {', '.join(TARGET_NAMES)}")
    if target != "host":
        require(target)  # before any work
    cfg = TwinConfig() if twin_config is None else twin_config
    params = dict(params or {})
    entry = controller_entry(name)
    if data_file is not None:
        data_file = Path(data_file)
        if not data_file.is_file():
            raise ExportError(f"--data: no file {str(data_file)!r}")
        if name == "pdc-article":
            raise ExportError(
                "--data: pdc-article reads the article's printed poles, not a tuning file; "
                "valid with a tuned controller (pdc, pid)"
            )
        unknown = sorted(set(params) - set(entry.params))
        if unknown:
            raise RegistryError(f"controller {name!r} takes no parameter(s) {unknown}")
        try:
            ctrl = entry.factory(
                Ts=Ts,
                joint_names=tuple(joint_names),
                reference=None,
                twin_config=cfg,
                path=data_file,
                **params,
            )
        except (ValueError, TypeError, KeyError) as exc:
            raise ExportError(f"--data {data_file}: {exc}") from exc
    else:
        ctrl = make_controller(
            name, Ts=Ts, joint_names=tuple(joint_names), reference=None, twin_config=cfg, **params
        )
    kind = controller_kind(ctrl)
    files = data_files(name, kind, data_file)
    calibration = {
        "driver.deadzone_counts": float(cfg.driver.deadzone),
        "friction.coulomb_Nm": float(cfg.friction.coulomb) if cfg.friction.enabled else 0.0,
        "encoder.counts_per_rev": int(cfg.encoder.counts_per_rev),
        "driver.pwm_resolution": float(cfg.driver.pwm_resolution),
        "payload.mass_kg": float(cfg.payload.mass),
        "twin_sha256": hashlib.sha256(
            json.dumps(cfg.to_dict(), sort_keys=True).encode()
        ).hexdigest(),
    }
    if params:
        calibration["controller_params"] = {k: _jsonable(v) for k, v in params.items()}
    return export_object(
        ctrl,
        out,
        name=name,
        counts_per_rev=int(cfg.encoder.counts_per_rev),
        joint_names=joint_names,
        provenance=file_provenance(files),
        calibration=calibration,
        command=command,
        measure=measure,
        duty_step=_duty_step(cfg),
        fixed_point=fixed_point,
        target=target,
        inverse=inverse,
        expf=expf,
    )


def _duty_step(cfg: Any) -> int:
    """The calibration twin's duty step (counts); an ideal continuous duty (0) exports as 1."""
    step = float(cfg.driver.pwm_resolution)
    return 1 if step == 0 else int(step) if step == int(step) else -1


def _jsonable(v: Any) -> Any:
    a = np.asarray(v)
    return a.tolist() if a.dtype.kind in "fiub" else v
