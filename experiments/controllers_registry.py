"""Named controller factories shared by the experiments (``--controller NAME``).

A factory is called as ``f(*, Ts, joint_names, reference)`` and returns a fresh controller for the
given joints (``("q1", "q12")`` on the coupled twin, one of them on a single-joint plant).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from controllers.ackermann import rule_gains
from controllers.pdc import PDCController, ts_arrays
from controllers.pid import JointPID
from identification.reconstruction import load_printed
from identification.ts_model import TSModel
from twin.protocols import Controller

#: Pole set behind the article's printed per-joint gain blocks of §4.2 ("the per-joint gains above
#: were used in the two-actuator experiments"): the q1 block is reproduced by Table 6's poles and
#: the q2 block by Table 8's q2 column; Table 8's q1 column reproduces no printed block
#: (docs/ts_reconstruction.md).
ARTICLE_POLES: dict[str, str] = {"q1": "table6", "q12": "table8_q2"}


def article_gains(joint_names: tuple[str, ...]) -> np.ndarray:
    """Ackermann gains of the article's per-joint gain blocks, shape (n_joints, 8, 2)."""
    model = TSModel.article()
    ts = ts_arrays(model)
    poles = load_printed()["poles"]
    try:
        sets = [ARTICLE_POLES[name] for name in joint_names]
    except KeyError as exc:
        raise KeyError(
            f"no article poles for joint {exc}; valid joints: {sorted(ARTICLE_POLES)}"
        ) from None
    return np.stack([rule_gains(ts.A, ts.B, np.asarray(poles[s], dtype=float)) for s in sets])


def _pid(*, Ts: float, joint_names: tuple[str, ...], **_: Any) -> Controller:
    return JointPID(Ts=Ts, n_joints=len(joint_names))


def _pdc(law: str) -> Callable[..., Controller]:
    def factory(*, Ts: float, joint_names: tuple[str, ...], reference: Any, **_: Any) -> Controller:
        return PDCController(
            TSModel.article(),
            article_gains(joint_names),
            law=law,  # type: ignore[arg-type]
            Ts=Ts,
            preview=reference,
        )

    return factory


#: Controllers by name: the twin's joint PID; the article's PDC (TS model of §4.1, printed gains)
#: with the article's law on the tracking error or with the model-inverse feed-forward.
CONTROLLERS: dict[str, Callable[..., Controller]] = {
    "pid": _pid,
    "pdc": _pdc("feedforward"),
    "pdc-article": _pdc("article"),
}


def make_controller(name: str, **kwargs: Any) -> Controller:
    """Build a named controller; unknown names list the valid ones."""
    try:
        factory = CONTROLLERS[name]
    except KeyError:
        raise KeyError(
            f"unknown controller {name!r}; valid controllers: {sorted(CONTROLLERS)}"
        ) from None
    return factory(**kwargs)
