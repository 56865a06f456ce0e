"""The EKF scenario (thesis 7.4): a robot, its motor noise, one beacon, range measurements.

A :class:`Scenario` is data, so users write their own. :func:`simulate_scenario` draws a ground
truth from a key: piecewise-constant duty cycles (each held ``dt`` s) pass through the
motor map with white motor noise on the duty cycles, the pose is integrated exactly on a
fine grid, and the TDOA sensor measures the range to the beacon with Gaussian noise of its
resolution (thesis Table 2.1) every ``measure_every`` commands.

Motor noise model: w(t) white with power spectral density ``Sigma_motor`` =
diag(``sigma_motor``^2) (duty^2 s), added to the commanded duty cycles. This is the
process-noise model the hybrid EKF assumes, Q = B C Sigma_motor C' B' (thesis 7.1), so a
consistent filter is a testable claim. On the truth grid of step h the noise is held
constant over each step with variance Sigma_motor / h.
"""

from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from robot._kinematics import THESIS_DT, THESIS_MOTOR_MAP, arc_step

# TDOA range resolution (thesis Table 2.1 and ch. 2), m: the new sensor with the best
# interpolation method, and the old sensor.
SENSOR_RESOLUTION_M = {"new": 0.0027, "old": 0.011}


@dataclass(frozen=True)
class Scenario:
    """A robot with one beacon.

    Attributes:
        motor_map: C, 2x2, (m/s, rad/s) per unit duty (4.4).
        sigma_motor: per-wheel duty noise density, duty/sqrt(Hz); Sigma_motor = diag(sigma^2).
        sigma_range: range measurement standard deviation, m.
        beacon: beacon position (x, y), m.
        dt: world seconds each command is held; measurements come at command ends.
        n_commands: commands per run.
        measure_every: a range measurement after every ``measure_every``-th command.
        pose0: the true initial pose (x m, y m, theta rad).
        p0_std: initial estimate standard deviations (m, m, rad); the filter's initial
            estimate is drawn from N(pose0, diag(p0_std^2)), so P0 is honest.
        truth_substeps: steps per command of the ground-truth integration.
    """

    motor_map: tuple = THESIS_MOTOR_MAP
    sigma_motor: tuple = (0.05, 0.05)
    sigma_range: float = SENSOR_RESOLUTION_M["new"]
    beacon: tuple = (0.5, 0.25)
    dt: float = THESIS_DT
    n_commands: int = 200
    measure_every: int = 1
    pose0: tuple = (0.0, 0.0, 0.0)
    p0_std: tuple = (0.02, 0.02, 0.1)
    truth_substeps: int = 32

    def __post_init__(self):
        c = np.asarray(self.motor_map, dtype=float)
        if c.shape != (2, 2) or not np.all(np.isfinite(c)):
            raise ValueError(f"motor_map must be a finite 2x2 matrix; got {self.motor_map}")
        _check_vector("sigma_motor", self.sigma_motor, 2, "duty/sqrt(Hz)", allow_zero=True)
        _check_vector("p0_std", self.p0_std, 3, "(m, m, rad)", allow_zero=False)
        _check_vector("sigma_range", (self.sigma_range,), 1, "m", allow_zero=False)
        if not np.all(np.isfinite(np.asarray(self.pose0, dtype=float))) or len(self.pose0) != 3:
            raise ValueError(f"pose0 must be a finite (x, y, theta); got {self.pose0}")
        b = np.asarray(self.beacon, dtype=float)
        if b.shape != (2,) or not np.all(np.isfinite(b)):
            raise ValueError(f"beacon must be a finite (x, y) in m; got {self.beacon}")
        if np.hypot(*(b - np.asarray(self.pose0[:2], dtype=float))) < 1e-6:
            raise ValueError(
                "beacon must not sit at the robot's start position: the range Jacobian "
                "is undefined at zero range"
            )
        if not (np.isfinite(self.dt) and self.dt > 0):
            raise ValueError(f"dt must be a finite number > 0 (s); got {self.dt}")
        for name in ("n_commands", "measure_every", "truth_substeps"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name} must be an integer >= 1; got {getattr(self, name)}")

    @property
    def sigma_motor_matrix(self):
        """Sigma_motor, the duty-noise spectral density, duty^2 s (2x2 diagonal)."""
        return jnp.diag(jnp.asarray(self.sigma_motor, dtype=float) ** 2)

    @property
    def range_variance(self):
        """R, m^2 (scalar: one beacon)."""
        return jnp.asarray(self.sigma_range, dtype=float) ** 2

    @property
    def p0(self):
        """Initial covariance, diag(p0_std^2)."""
        return jnp.diag(jnp.asarray(self.p0_std, dtype=float) ** 2)

    @property
    def measured(self):
        """(K,) bool: whether a range arrives at the end of each command."""
        k = np.arange(1, self.n_commands + 1)
        return jnp.asarray(k % self.measure_every == 0)


class ScenarioRun(NamedTuple):
    """One drawn run: what the filters see (u, z, measured, x0, p0) and the truth."""

    u: jax.Array  # (K, 2) commanded duty cycles
    z: jax.Array  # (K,) range at the end of each command, m (0 where not measured)
    measured: jax.Array  # (K,) bool
    x0: jax.Array  # (3,) the filter's initial estimate
    p0: jax.Array  # (3, 3)
    truth: jax.Array  # (K+1, 3) true pose at the command boundaries


def beacon_range(pose, beacon):
    """Distance from the pose's (x, y) to the beacon, m (works on batches of poses)."""
    d = pose[..., :2] - jnp.asarray(beacon, dtype=float)
    return jnp.sqrt(jnp.sum(d**2, axis=-1))


def random_commands(key, n_commands):
    """Duty cycles uniform in [-1, 1], (n_commands, 2)."""
    return jax.random.uniform(key, (n_commands, 2), minval=-1.0, maxval=1.0)


def circling_commands(key, n_commands):
    """Duty cycles (0.2, 0.6) +- 0.2 uniform, (n_commands, 2): the robot circles near its
    start (radius ~0.1 m), so that a long run stays inside every filter's position range
    and the beacon's neighbourhood; random commands would random-walk metres away."""
    return jnp.asarray([0.2, 0.6]) + jax.random.uniform(
        key, (n_commands, 2), minval=-0.2, maxval=0.2
    )


def simulate_scenario(key, scenario, u=None):
    """Draw a ground-truth run of ``scenario`` from ``key`` (jit/vmap over keys work; the
    key comes first, as in every drawing function).

    ``u`` (K, 2) overrides the random commands (K must equal ``n_commands``).
    """
    k_u, k_w, k_z, k_x0 = jax.random.split(key, 4)
    n, m = scenario.n_commands, scenario.truth_substeps
    if u is None:
        u = random_commands(k_u, n)
    u = jnp.asarray(u, dtype=float)
    if u.shape != (n, 2):
        raise ValueError(f"u must have shape ({n}, 2) for this scenario; got {u.shape}")
    c = jnp.asarray(scenario.motor_map, dtype=float)
    h = scenario.dt / m
    w = jax.random.normal(k_w, (n, m, 2)) * jnp.asarray(scenario.sigma_motor) / jnp.sqrt(h)

    def command(pose, inputs):
        u_k, w_k = inputs

        def sub(p, w_j):
            v, omega = c @ (u_k + w_j)
            return arc_step(p, v, omega, h), None

        pose, _ = jax.lax.scan(sub, pose, w_k)
        return pose, pose

    pose0 = jnp.asarray(scenario.pose0, dtype=float)
    _, poses = jax.lax.scan(command, pose0, (u, w))
    truth = jnp.concatenate([pose0[None], poses])
    measured = scenario.measured
    noise = scenario.sigma_range * jax.random.normal(k_z, (n,))
    z = jnp.where(measured, beacon_range(poses, scenario.beacon) + noise, 0.0)
    x0 = pose0 + jnp.asarray(scenario.p0_std) * jax.random.normal(k_x0, (3,))
    return ScenarioRun(u=u, z=z, measured=measured, x0=x0, p0=scenario.p0, truth=truth)


def _check_vector(name, value, size, unit, *, allow_zero):
    arr = np.asarray(value, dtype=float)
    bad = arr.shape != (size,) or not np.all(np.isfinite(arr))
    bad = bad or np.any(arr < 0) or (not allow_zero and np.any(arr == 0))
    if bad:
        bound = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"{name} must be {size} finite values {bound} ({unit}); got {value}")
