"""The robot's kinematics (thesis 4.1-4.4): what every odometer computes.

For piecewise-constant body velocities (v, omega), held dt seconds each, the unicycle
equations (4.1) integrate exactly to (4.2):

    x_{k+1} = x_k + v/omega (sin th_{k+1} - sin th_k)
    y_{k+1} = y_k + v/omega (cos th_k - cos th_{k+1})                            (4.2)
    th_{k+1} = th_k + omega dt

written here without the division by omega (:func:`arc_increment`). The velocities come
from duty cycles u = (u_L, u_R) in [-1, 1] through the motor map [v, omega]' = C u (4.4).
``THESIS_MOTOR_MAP`` is illustrative (up to 0.1 m/s and 2 rad/s at full duty), not a
calibration from the thesis.
"""

import jax
import jax.numpy as jnp

from robot._validate import check_commands, check_dt, check_motor_map, check_pose

THESIS_MOTOR_MAP = ((0.05, 0.05), (-1.0, 1.0))  # illustrative C: m/s and rad/s per duty
THESIS_DT = 0.5  # s a command is held (illustrative)


def body_velocities(u, motor_map=THESIS_MOTOR_MAP):
    """[v (m/s), omega (rad/s)] from duty cycles, (4.4): ``u @ C'``.

    >>> body_velocities([[1.0, 1.0], [-1.0, 1.0]]).tolist()
    [[0.1, 0.0], [0.0, 2.0]]
    """
    return jnp.asarray(u, dtype=jnp.float64) @ jnp.asarray(motor_map, dtype=jnp.float64).T


def arc_increment(theta, v, omega, dt):
    """(dx, dy, dtheta) of the exact arc (4.2) from heading ``theta`` (rad), in the
    division-free form sin th1 - sin th0 = 2 cos(m) sin(D/2), m = th0 + D/2, D = omega dt:

        dx = v dt sinc(D/2) cos(m),   dy = v dt sinc(D/2) sin(m),   dtheta = D,

    the same function as (4.2), smooth through omega = 0 (the straight line) and so
    differentiable there. Broadcasts over arrays.
    """
    delta = omega * dt
    mid = theta + delta / 2
    chord = v * dt * jnp.sinc(delta / (2 * jnp.pi))  # jnp.sinc(x) = sin(pi x) / (pi x)
    return chord * jnp.cos(mid), chord * jnp.sin(mid), delta


def arc_step(pose, v, omega, dt):
    """The pose (3,) after holding (v m/s, omega rad/s) for ``dt`` s, exactly (4.2)."""
    dx, dy, dtheta = arc_increment(pose[2], v, omega, dt)
    return jnp.stack([pose[0] + dx, pose[1] + dy, pose[2] + dtheta])


def odometry_closed_form(u, motor_map=THESIS_MOTOR_MAP, dt=THESIS_DT, pose0=(0.0, 0.0, 0.0)):
    """The exact pose after each command, (K+1, 3) of (x m, y m, theta rad), float64.

    (4.2) through :func:`arc_increment`; theta is not wrapped. Pure jnp: jit, vmap and
    grad apply.

    >>> import math
    >>> pose = odometry_closed_form([[1.0, 1.0]], dt=2.0)  # straight ahead, 0.1 m/s
    >>> [round(float(p), 12) for p in pose[-1]]
    [0.2, 0.0, 0.0]
    >>> c = [[0, 0.5], [-1, 1]]
    >>> pose = odometry_closed_form([[-1.0, 1.0]] * 2, motor_map=c, dt=math.pi / 4)
    >>> [round(float(p), 6) for p in pose[-1]]  # half a circle of radius 0.25 m
    [0.0, 0.5, 3.141593]
    """
    check_commands(u)
    check_motor_map(motor_map)
    check_dt(dt)
    check_pose(pose0)
    return _closed_form(*(jnp.asarray(a, dtype=jnp.float64) for a in (u, motor_map, dt, pose0)))


@jax.jit  # one program, not a dozen eagerly dispatched (each compiled) operations
def _closed_form(u, motor_map, dt, pose0):
    vw = body_velocities(u, motor_map)
    zero = jnp.zeros(1)
    theta = pose0[2] + jnp.concatenate([zero, jnp.cumsum(vw[:, 1] * dt)])
    dx, dy, _ = arc_increment(theta[:-1], vw[:, 0], vw[:, 1], dt)
    x = pose0[0] + jnp.concatenate([zero, jnp.cumsum(dx)])
    y = pose0[1] + jnp.concatenate([zero, jnp.cumsum(dy)])
    return jnp.stack([x, y, theta], axis=-1)


def unicycle_rhs(pose, v, omega):
    """d(x, y, theta)/dt = (v cos theta, v sin theta, omega) (4.1), world units.

    >>> [float(a) for a in unicycle_rhs(jnp.array([0.0, 0.0, 0.0]), 0.1, 2.0)]
    [0.1, 0.0, 2.0]
    """
    theta = pose[..., 2]
    return jnp.stack([v * jnp.cos(theta), v * jnp.sin(theta), omega * jnp.ones_like(theta)], -1)


def travelled_distance(trajectory):
    """s_k = ||(x_k, y_k) - (x_{k-1}, y_{k-1})|| (4.3), shape (K,) for a (K+1, 3) path.

    >>> path = jnp.array([[0.0, 0.0, 0.0], [3.0, 4.0, 0.0]])
    >>> [float(s) for s in travelled_distance(path)]
    [5.0]
    """
    step = jnp.diff(trajectory[..., :2], axis=-2)
    return jnp.sqrt(jnp.sum(step**2, axis=-1))


@jax.jit
def position_snr(trajectory, reference):
    """SNR of a computed trajectory against a reference, full scale over RMS error.

    Full scale is the reference's range of position, the larger of its x and y spans
    (max - min, m): the span a position register has to cover. The error is the RMS over
    steps and both coordinates of the position difference. Heading is left out.

    >>> import numpy as np
    >>> ref = np.array([[0.0, 0.0, 0.0], [1.0, 0.5, 0.0]])
    >>> float(position_snr(ref + 0.01, ref))
    100.0
    """
    t, r = jnp.asarray(trajectory), jnp.asarray(reference)
    full_scale = jnp.maximum(jnp.ptp(r[..., 0], axis=-1), jnp.ptp(r[..., 1], axis=-1))
    rms = jnp.sqrt(jnp.mean((t[..., :2] - r[..., :2]) ** 2, axis=(-2, -1)))
    return full_scale / rms
