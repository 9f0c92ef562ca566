"""The two small protocols every plant and every controller implements.

One simulation loop (:func:`twin.loop.run_closed_loop`) drives any :class:`Plant` with any
:class:`Controller`.  Three plants exist: the article's TS fuzzy model of one joint
(``identification.ts_plant``), the single-actuator bench twin and the coupled closed-chain twin
(both :class:`twin.batch.BatchedPlant`; a single run is a batch of one).

Units: measurements and references are joint angles in rad; the control signal is PWM counts
in [-255, 255] (the driver converts counts to volts inside the plant).
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from twin.errors import ConfigError


@runtime_checkable
class Plant(Protocol):
    """A plant that the simulation loop can drive.

    Attributes
    ----------
    joint_names : tuple of str
        Names of the actuated joints, in the order of every per-joint array.
    timestep : float
        The plant's internal integration step in s.  The loop's control period must be a whole
        multiple of it.
    """

    @property
    def joint_names(self) -> tuple[str, ...]:
        """Names of the actuated joints (read only)."""
        ...

    @property
    def timestep(self) -> float:
        """The internal integration step (s; read only)."""
        ...

    def reset(self, q0: NDArray[np.float64] | None = None) -> None:
        """Reset to the home configuration, or to joint angles ``q0`` (rad)."""
        ...

    def measure(self) -> NDArray[np.float64]:
        """Return the measured joint angles (rad), as the encoder reports them."""
        ...

    def apply(self, pwm: NDArray[np.float64]) -> None:
        """Latch one PWM command per joint (counts); held until the next call (zero-order hold)."""
        ...

    def advance(self, nstep: int) -> None:
        """Advance the physics by ``nstep`` internal steps with the latched command held."""
        ...

    def readouts(self) -> dict[str, NDArray[np.float64]]:
        """Return the current values of the plant's recorded channels (SI units).

        Keys are channel names of :data:`twin.record.CHANNELS`; a plant returns the subset it has.
        """
        ...


@runtime_checkable
class TwinPlant(Plant, Protocol):
    """A MuJoCo twin (:class:`twin.batch.BatchedPlant`, or the former single plant): a
    :class:`Plant` with the drive, payload and patient channels the tick stages use (the TS
    model has none of them; :func:`twin_plant` refuses it)."""

    #: Where the compiled model keeps the patient's arm (:class:`twin.patient.PatientIndex`, a
    #: record of MuJoCo ids), None without the arm.
    patient_index: Any

    @property
    def is_coupled(self) -> bool:
        """True for the closed chain (both joints, the loop-closure pin)."""
        ...

    def set_drive(
        self,
        *,
        stuck: ArrayLike | None = None,
        supply: ArrayLike | None = None,
        mode: ArrayLike | None = None,
    ) -> None:
        """Change the drive's state now (a stuck command, the supply fraction, the bridge mode)."""
        ...

    def set_payload(self, mass: float) -> None:
        """Set the payload mass (kg) now."""
        ...

    def motor_state(self) -> dict[str, NDArray[np.float64]]:
        """Voltage (V), current (A), winding temperature (°C), output torque (N m) per motor."""
        ...

    def patient_state(self) -> dict[str, NDArray[np.float64]]:
        """The arm's joint angles (rad), velocities and stretch velocities."""
        ...

    def interaction_force_sensor(self) -> NDArray[np.float64]:
        """The handle's force sensor (N, base frame xy)."""
        ...

    def apply_muscles(self, excitation: ArrayLike) -> None:
        """Set the six muscles' excitations (0..1)."""
        ...

    def muscle_peak_force(self) -> NDArray[np.float64]:
        """Peak isometric force of the six muscles (N), strength applied."""
        ...


def twin_plant(plant: Plant, who: str) -> TwinPlant:
    """``plant`` as a :class:`TwinPlant`, for a stage that needs the twin's channels.

    Raises
    ------
    ConfigError
        Naming ``who`` (the stage), for a plant that is no MuJoCo twin (the TS model).
    """
    if not isinstance(plant, TwinPlant):
        raise ConfigError(
            f"{who} needs a MuJoCo twin plant (bench or coupled), got {type(plant).__name__}"
        )
    return plant


@runtime_checkable
class Controller(Protocol):
    """A discrete-time controller called once per control period by the loop."""

    def reset(self) -> None:
        """Clear all internal state (integrators, past samples)."""
        ...

    def compute(
        self, t: float, measurement: NDArray[np.float64], reference: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """Return the PWM command per joint (counts) for time ``t`` (s).

        Parameters
        ----------
        t : float
            Time of the control tick in s.
        measurement : ndarray, shape (n_joints,)
            Measured joint angles in rad.
        reference : ndarray, shape (n_joints,)
            Reference joint angles in rad.
        """
        ...
