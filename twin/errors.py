"""The project's error types: one root, :class:`RehabTwinError`, for every expected failure.

A command line or a service catches ``RehabTwinError`` and turns it into a one-line message and a
non-zero exit code; anything else is a bug and keeps its traceback.  Each error also subclasses
the matching built-in (``ValueError`` for bad input, ``RuntimeError`` for a failed simulation), so
``except ValueError`` catches bad input whatever module raised it.

Errors defined in other modules subclass the root where they are defined:
:class:`twin.record.RecordError`, :class:`twin.kinematics.UnreachableError`,
``identification.ts_model.TSModelError``, ``identification.calibration.CalibrationError``,
``identification.data_io.DataError``, ``controllers.ackermann.PolePlacementError``.
"""

from __future__ import annotations


class RehabTwinError(Exception):
    """Root of every expected failure of the project (bad input, invalid or failed run)."""


class ConfigError(RehabTwinError, ValueError):
    """A configuration value or key is invalid (the message names source, section and key)."""


class ModelError(RehabTwinError, ValueError):
    """A model file is missing, malformed or lacks what the twin needs."""


class TimingError(RehabTwinError, ValueError):
    """A control period or duration the loop cannot honour."""


class RenderError(RehabTwinError, RuntimeError):
    """Offscreen rendering is unavailable or a video cannot be written."""


class RenderOptionError(RenderError, ValueError):
    """A video or image cannot be made as asked: an option out of range, an unknown camera or GL
    backend, a record that cannot be drawn (the message names the option and what is valid)."""


class MetricsError(RehabTwinError, ValueError):
    """A metric or safety assessment cannot be computed (empty window, missing channel)."""


class SimulationError(RehabTwinError, RuntimeError):
    """MuJoCo reported a warning, the state became non-finite, or a command was non-finite.

    Attributes
    ----------
    record : twin.record.RunRecord or None
        The run up to the failing tick (set by the loop).
    """

    def __init__(self, message: str, record: object | None = None) -> None:
        super().__init__(message)
        self.record = record


class PhysicsInvalidError(SimulationError):
    """The run left the region where the twin's physics is valid (e.g. the loop-closure gap
    exceeded its bound): its numbers must not be reported.  ``record`` holds the ticks so far.
    """
