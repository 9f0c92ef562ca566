"""Forward and inverse kinematics of the parallelogram robot (article §3.1), vectorised, SI units.

Joint angles follow the article's D-H table (Table 2): crank ``l1`` points along ``pi/2 + q1``
from the x axis, the coupler ``l3 + l5`` (parallel to crank ``l2``) along ``q12``.  The handle is

    x = (l3 + l5) cos(q12) - l1 sin(q1)
    y = (l3 + l5) sin(q12) + l1 cos(q1)

(the article's Eq. for x and y with the minus sign the text extraction lost restored).  The
relative angle ``q2 = q12 - q1`` measures how far the parallelogram is from its singular,
flattened configurations ``q2 = +-pi/2``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from twin import constants as C
from twin.errors import RehabTwinError


class UnreachableError(RehabTwinError, ValueError):
    """A Cartesian point lies outside the robot's reachable region."""


@dataclass(frozen=True, kw_only=True)
class Geometry:
    """Link lengths of the parallelogram (m).

    Parameters
    ----------
    l1 : float
        Crank on joint q1 (equal to the closing link l4 in the ideal parallelogram).
    l2 : float
        Crank on joint q12 (equal to the coupler l3).
    l5 : float
        Extension of the coupler l3 to the handle.
    margin : float
        Smallest allowed ``cos(q2)`` for IK; points closer to the singular boundary are refused.
    """

    l1: float = C.L1
    l2: float = C.L2
    l5: float = C.L5
    margin: float = 0.05

    def __post_init__(self) -> None:
        for name in ("l1", "l2", "l5"):
            value = getattr(self, name)
            if not np.isfinite(value) or value <= 0.0:
                raise ValueError(
                    f"link length {name} must be a positive finite number, got {value}"
                )
        if not 0.0 <= self.margin < 1.0:
            raise ValueError(f"margin must lie in [0, 1), got {self.margin}")

    @property
    def l3(self) -> float:
        """Coupler length (m), equal to l2 in the ideal parallelogram."""
        return self.l2

    @property
    def l4(self) -> float:
        """Closing-link length (m), equal to l1 in the ideal parallelogram."""
        return self.l1

    @property
    def reach(self) -> float:
        """Handle distance from the coupler pin, ``l3 + l5`` (m)."""
        return self.l3 + self.l5

    def reachable_radii(self) -> tuple[float, float]:
        """Return the radii (m) of the annulus that IK accepts, margin included."""
        a, b = self.l1, self.reach
        # |p|^2 = a^2 + b^2 + 2ab sin(q2) with |sin(q2)| <= sqrt(1 - margin^2)
        s = np.sqrt(1.0 - self.margin**2)
        return float(np.sqrt(a * a + b * b - 2 * a * b * s)), float(
            np.sqrt(a * a + b * b + 2 * a * b * s)
        )


DEFAULT_GEOMETRY = Geometry()


def forward(
    q1: ArrayLike, q12: ArrayLike, geometry: Geometry = DEFAULT_GEOMETRY
) -> NDArray[np.float64]:
    """Handle position for joint angles (article §3.1).

    Parameters
    ----------
    q1, q12 : array_like
        Joint angles in rad (broadcast together).
    geometry : Geometry
        Link lengths.

    Returns
    -------
    ndarray, shape (..., 2)
        Handle position ``(x, y)`` in m, in the base frame at the motor axes.
    """
    q1 = np.asarray(q1, dtype=float)
    q12 = np.asarray(q12, dtype=float)
    L = geometry.reach
    x = L * np.cos(q12) - geometry.l1 * np.sin(q1)
    y = L * np.sin(q12) + geometry.l1 * np.cos(q1)
    return np.stack(np.broadcast_arrays(x, y), axis=-1)


def inverse(
    x: ArrayLike, y: ArrayLike, geometry: Geometry = DEFAULT_GEOMETRY
) -> NDArray[np.float64]:
    """Joint angles for a handle position, by the article's triangle relations (§3.1).

    With ``P = |p|``, the law of cosines in triangle (base, coupler pin, handle) gives
    ``sin(q2) = (P^2 - (l2 + l5)^2 - l4^2) / (2 (l2 + l5) l4)`` and the angle
    ``gamma`` between ``p`` and the coupler,
    ``cos(gamma) = ((l2 + l5)^2 + P^2 - l4^2) / (2 (l2 + l5) P)``;
    then ``q12 = atan2(y, x) - gamma`` and ``q1 = q12 - q2`` (the branch with ``cos(q2) > 0``, the
    article's; ``atan2`` replaces its ``tan^-1`` so that every quadrant is handled).

    Parameters
    ----------
    x, y : array_like
        Handle position in m (broadcast together).
    geometry : Geometry
        Link lengths and singularity margin.

    Returns
    -------
    ndarray, shape (..., 2)
        ``(q1, q12)`` in rad.

    Raises
    ------
    UnreachableError
        If any point lies outside the annulus ``r_min <= |p| <= r_max`` returned by
        :meth:`Geometry.reachable_radii`; the message names the first such point.
    """
    x, y = np.broadcast_arrays(np.asarray(x, dtype=float), np.asarray(y, dtype=float))
    P2 = x * x + y * y
    P = np.sqrt(P2)
    a, b = geometry.l4, geometry.reach
    r_min, r_max = geometry.reachable_radii()
    bad = ~np.isfinite(P) | (r_min - 1e-12 > P) | (r_max + 1e-12 < P)
    if np.any(bad):
        i = np.flatnonzero(bad.ravel())[0]
        px, py = float(x.ravel()[i]), float(y.ravel()[i])
        raise UnreachableError(
            f"point ({px:.6g}, {py:.6g}) m at distance {float(P.ravel()[i]):.6g} m from the motor "
            f"axes is not reachable: IK accepts {r_min:.6g} m <= |p| <= {r_max:.6g} m "
            f"(links l1={geometry.l1} m, l3+l5={geometry.reach} m, singularity margin "
            f"cos(q2) >= {geometry.margin})"
        )
    s2 = np.clip((P2 - a * a - b * b) / (2.0 * a * b), -1.0, 1.0)
    q2 = np.arctan2(s2, np.sqrt(1.0 - s2 * s2))
    cg = np.clip((b * b + P2 - a * a) / (2.0 * b * P), -1.0, 1.0)
    gamma = np.arctan2(np.sqrt(1.0 - cg * cg), cg)
    q12 = np.arctan2(y, x) - gamma
    q1 = q12 - q2
    return np.stack([q1, q12], axis=-1)


def jacobian(
    q1: ArrayLike, q12: ArrayLike, geometry: Geometry = DEFAULT_GEOMETRY
) -> NDArray[np.float64]:
    """Analytic Jacobian ``d(x, y) / d(q1, q12)`` of :func:`forward`.

    Returns
    -------
    ndarray, shape (..., 2, 2)
        In m/rad; its determinant is ``-l1 (l3 + l5) cos(q12 - q1)``.
    """
    q1, q12 = np.broadcast_arrays(np.asarray(q1, dtype=float), np.asarray(q12, dtype=float))
    L, l1 = geometry.reach, geometry.l1
    J = np.empty((*q1.shape, 2, 2))
    J[..., 0, 0] = -l1 * np.cos(q1)
    J[..., 0, 1] = -L * np.sin(q12)
    J[..., 1, 0] = -l1 * np.sin(q1)
    J[..., 1, 1] = L * np.cos(q12)
    return J


def passive_angles(q1: ArrayLike, q12: ArrayLike) -> NDArray[np.float64]:
    """Angles of the two passive pins that close the loop for given actuated angles.

    Returns
    -------
    ndarray, shape (..., 2)
        ``(coupler, closing)`` pin angles in rad: the coupler turns by ``q12 - q1`` relative to
        crank l1 and the closing link by ``q1 - q12`` relative to crank l2.
    """
    q1 = np.asarray(q1, dtype=float)
    q12 = np.asarray(q12, dtype=float)
    return np.stack(np.broadcast_arrays(q12 - q1, q1 - q12), axis=-1)
