"""The odometer interface: one calling shape for the closed form, the analog computer
and the fixed-point twin, so a bench is a loop over implementations.

    odo.run(u, dt, *, pose0=(0, 0, 0), key=None) -> OdometryResult

``u`` (K, 2) duty cycles, each held ``dt`` world seconds; ``key`` turns on a variant's
transient noise (``None``: noiseless; deterministic variants ignore it).
"""

import abc
from typing import Any, NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp

from robot._kinematics import THESIS_MOTOR_MAP, odometry_closed_form
from robot._validate import check_motor_map


class OdometryResult(NamedTuple):
    """A run of K commands: the pose at every command boundary and the flags every
    variant reports (a variant that cannot raise a flag reports 0).

    ``pose`` (K+1, 3): x m, y m, theta rad (unwrapped). The flags are counts over the run:
    ``saturated`` substeps with a multiplier input beyond its range, ``railed`` substeps
    with a node at a supply rail, ``overrun`` commands that needed a second reset of the
    theta node, ``overflowed`` fixed-point words that overflowed. ``diagnostics`` holds
    what a variant adds (node voltages, per-step overflows), or ``None``.
    """

    pose: jax.Array
    saturated: jax.Array
    railed: jax.Array
    overrun: jax.Array
    overflowed: jax.Array
    diagnostics: Any = None

    @property
    def flagged(self):
        """Whether anything left its valid range during the run (bool)."""
        return (self.saturated + self.railed + self.overrun + self.overflowed) > 0


def no_flags():
    """The four flag counts of a variant that raises none."""
    zero = jnp.zeros((), dtype=jnp.int64)
    return {"saturated": zero, "railed": zero, "overrun": zero, "overflowed": zero}


class AbstractOdometer(eqx.Module):
    """Dead reckoning from duty cycles: every odometer implements :meth:`run`."""

    @abc.abstractmethod
    def run(self, u, dt, *, pose0=(0.0, 0.0, 0.0), key=None) -> OdometryResult:
        """The pose after each of the commands ``u`` (K, 2), each held ``dt`` world s."""


class ClosedFormOdometer(AbstractOdometer):
    """The exact arc (4.2) in float64: the reference every other odometer is scored
    against.

    Attributes:
        motor_map: C (2x2), (m/s, rad/s) per unit duty.

    >>> odo = ClosedFormOdometer()
    >>> [round(float(p), 12) for p in odo.run([[1.0, 1.0]], 2.0).pose[-1]]
    [0.2, 0.0, 0.0]
    """

    motor_map: jax.Array = eqx.field(
        converter=lambda c: jnp.asarray(c, dtype=jnp.float64), default=THESIS_MOTOR_MAP
    )

    def __check_init__(self):
        check_motor_map(self.motor_map)

    def run(self, u, dt, *, pose0=(0.0, 0.0, 0.0), key=None):
        del key  # deterministic
        pose = odometry_closed_form(u, self.motor_map, dt, pose0)
        return OdometryResult(pose=pose, **no_flags())
