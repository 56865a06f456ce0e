"""Float64 reference filters for the range-to-one-beacon problem (thesis 7.4, issue #5).

Two extended Kalman filters of the unicycle (4.1), f(x, u) = (v cos th, v sin th, omega) with
[v, omega]' = C u, that share one measurement update and one interface
(``filt.run(run, *, key=None) -> EKFResult``):

- :class:`HybridEKF` (7.4.1): between measurements the estimate follows xdot = f(x, u) and
  the covariance Pdot = A P + P A' + Q (7.1), A = df/dx, B = df/d[v, omega],
  Q = B C Sigma_motor C' B'. Commands are held for ``dt``, so over a command the estimate
  moves on the exact arc (4.2) and theta(t) = theta_0 + omega t is known in closed form; the
  six unique entries of P are integrated by classical RK4 with ``n_substeps`` steps per
  command, using theta(t) at the stage times: fourth order in dt / n_substeps.
- :class:`DiscreteEKF` (the MATLAB prototype of ch. 5 / 7.4): ``n_substeps`` prediction
  steps of T = dt / n_substeps per command, x <- arc_step(x, v, omega, T),
  P <- F P F' + G (Sigma_motor / T) G' with F = d arc_step / dx and G = d arc_step / du
  (closed forms). It tends to the hybrid filter as O(T).

The update is the scalar range update: h(x) = ||p - b||, H = [(x - bx)/r, (y - by)/r, 0],
S = H P H' + R, K = P H' / S, Joseph form P <- (I - K H) P (I - K H)' + K R K', then
P <- (P + P')/2. No matrix is inverted.

When an update happens: at the end of command k iff ``measured[k]``, ``z[k]`` is finite and
the prior estimate is farther than ``min_range`` from the beacon (the range Jacobian is
undefined on the beacon). A measured NaN (or inf) range is skipped and counted in
``EKFResult.skipped``; an on-beacon estimate is counted in ``EKFResult.near_beacon``. Where
no update happens the innovation is 0 and ``innovation_var`` still holds the prior's
predicted S (R on the beacon), so nu^2 / S never divides by zero.

``EKFResult.min_eig`` is the smallest eigenvalue of every prior and posterior P of the run;
``max_asymmetry`` is the largest |P - P'| produced by the arithmetic before each
symmetrisation (0 for the hybrid prediction, which integrates the six unique entries).
"""

import abc
from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from analog._block import field_array
from analog._checks import (
    check_finite,
    check_nonnegative,
    check_positive_finite,
    check_shape,
)
from robot import (
    AbstractRangeFilter,
    EKFResult,
    arc_step,
    check_run,
    pack_covariance,
    unpack_covariance,
)

# Below this |omega T / 2| the slope of sin(a)/a is taken from its Taylor series (the
# direct form loses digits to cancellation; the series' truncation error is < 1e-15 here).
_SERIES_BELOW = 0.1


class RangeUpdate(NamedTuple):
    """One measurement update: the posterior and what happened."""

    x: jax.Array  # (3,) posterior mean
    p: jax.Array  # (3, 3) posterior covariance (symmetrised)
    innovation: jax.Array  # z - h(x_prior), m (0 where no update)
    innovation_var: jax.Array  # S = H P H' + R, m^2 (the predicted S even without update)
    updated: jax.Array  # bool
    near_beacon: jax.Array  # bool: finite z but the estimate within min_range of the beacon
    asymmetry: jax.Array  # max |P - P'| of the Joseph result before symmetrising


def covariance_rate(p6, theta, v, m):
    """Pdot = A P + P A' + Q (7.1) entrywise on the six unique entries, (m, rad)^2/s.

    ``m`` = C Sigma_motor C' (2x2, (m/s, rad/s)^2 s); A has only its third column nonzero
    (A13 = -v sin th, A23 = v cos th), and Q = B m B' with B = df/d[v, omega].
    """
    _, _, pxt, _, pyt, ptt = p6  # the rate needs only the theta column of P
    s, c = jnp.sin(theta), jnp.cos(theta)
    mvv, mvw, mww = m[0, 0], m[0, 1], m[1, 1]
    vs, vc = v * s, v * c
    return jnp.stack(
        [
            -2 * vs * pxt + c * c * mvv,
            vc * pxt - vs * pyt + s * c * mvv,
            -vs * ptt + c * mvw,
            2 * vc * pyt + s * s * mvv,
            vc * ptt + s * mvw,
            mww,
        ]
    )


def _sinc_slope(a):
    """d/da of sin(a)/a, smooth (and differentiable) through a = 0."""
    small = jnp.abs(a) < _SERIES_BELOW
    a_big = jnp.where(small, 1.0, a)  # keeps the unused branch finite for grad
    direct = (jnp.cos(a_big) - jnp.sin(a_big) / a_big) / a_big
    a2 = a * a
    series = a * (-1 / 3 + a2 * (1 / 30 + a2 * (-1 / 840 + a2 / 45360)))
    return jnp.where(small, series, direct)


def arc_jacobians(pose, v, omega, dt):
    """Closed-form Jacobians of :func:`robot.arc_step` over ``dt`` s.

    Returns (F, G): F = d arc / d pose (3x3), G = d arc / d[v, omega] (3x2).
    """
    a = omega * dt / 2
    mid = pose[2] + a
    sinc = jnp.sinc(a / jnp.pi)
    chord = v * dt * sinc
    cm, sm = jnp.cos(mid), jnp.sin(mid)
    zero, one = jnp.zeros_like(chord), jnp.ones_like(chord)
    f = jnp.stack(
        [
            jnp.stack([one, zero, -chord * sm]),
            jnp.stack([zero, one, chord * cm]),
            jnp.stack([zero, zero, one]),
        ]
    )
    dchord = v * dt * dt / 2 * _sinc_slope(a)  # d chord / d omega
    half = dt / 2  # d mid / d omega
    g = jnp.stack(
        [
            jnp.stack([dt * sinc * cm, dchord * cm - chord * sm * half]),
            jnp.stack([dt * sinc * sm, dchord * sm + chord * cm * half]),
            jnp.stack([zero, dt * one]),
        ]
    )
    return f, g


def _symmetrise(p):
    return (p + p.T) / 2, jnp.max(jnp.abs(p - p.T))


class _RangeEKF(AbstractRangeFilter):
    """Shared parameters, update and run of the two float filters (not public)."""

    motor_map: jax.Array = field_array()
    sigma_motor: jax.Array = field_array()
    sigma_range: jax.Array = field_array()
    beacon: jax.Array = field_array()
    dt: float = eqx.field(static=True, default=0.5)
    n_substeps: int = eqx.field(static=True, default=1)
    min_range: float = eqx.field(static=True, default=1e-3)

    def __check_init__(self):
        check_shape("motor_map", self.motor_map, (2, 2))
        check_finite("motor_map", self.motor_map, "(m/s, rad/s) per duty")
        check_shape("sigma_motor", self.sigma_motor, (2,))
        check_nonnegative("sigma_motor", self.sigma_motor, "duty/sqrt(Hz)")
        check_shape("sigma_range", self.sigma_range, ())
        check_positive_finite("sigma_range", self.sigma_range, "m")
        check_shape("beacon", self.beacon, (2,))
        check_finite("beacon", self.beacon, "m")
        if not (np.isfinite(self.dt) and self.dt > 0):
            raise ValueError(f"dt must be a finite number > 0 (s); got {self.dt}")
        if not isinstance(self.n_substeps, int | np.integer) or self.n_substeps < 1:
            raise ValueError(f"n_substeps must be an integer >= 1; got {self.n_substeps}")
        if not (np.isfinite(self.min_range) and self.min_range > 0):
            raise ValueError(f"min_range must be a finite number > 0 (m); got {self.min_range}")

    @classmethod
    def from_scenario(cls, scenario, *, n_substeps=None, min_range=1e-3):
        """The filter matched to ``scenario`` (its C, noises, beacon and dt)."""
        extra = {} if n_substeps is None else {"n_substeps": n_substeps}
        return cls(
            motor_map=scenario.motor_map,
            sigma_motor=scenario.sigma_motor,
            sigma_range=scenario.sigma_range,
            beacon=scenario.beacon,
            dt=float(scenario.dt),
            min_range=min_range,
            **extra,
        )

    def replace(self, **changes):
        """A copy with some parameters replaced (validated like a new filter)."""
        fields = {name: getattr(self, name) for name in self.__dataclass_fields__}
        fields.update(changes)
        return type(self)(**fields)

    @property
    def motor_noise(self):
        """M = C Sigma_motor C', the (v, omega) noise density, (m/s, rad/s)^2 s (2x2)."""
        c = self.motor_map
        return (c * self.sigma_motor**2) @ c.T

    @property
    def range_variance(self):
        """R, m^2."""
        return self.sigma_range**2

    def velocities(self, u):
        """[v m/s, omega rad/s] = C u (4.4)."""
        return self.motor_map @ u

    @abc.abstractmethod
    def _predict(self, x, p, u):
        """(x, P, largest asymmetry met) after one command: each filter's own prediction."""

    def propagate(self, x, p, u):
        """Prior (x, P) at the end of a command ``u`` (duty, (2,)) held for ``dt`` s."""
        x, p, _ = self._predict(x, p, u)
        return x, p

    def update(self, x, p, z):
        """Scalar range update with the Joseph form; a non-finite ``z`` (m) means none.

        Returns a :class:`RangeUpdate`. Gradients stay finite on the skip paths.
        """
        d = x[:2] - self.beacon
        far = jnp.sum(d**2) > self.min_range**2
        d = jnp.where(far, d, jnp.array([1.0, 0.0]))  # any unit vector: H unused there
        r = jnp.sqrt(jnp.sum(d**2))
        h = jnp.concatenate([d / r, jnp.zeros(1)])
        big_r = self.range_variance
        ph = p @ h
        s = jnp.where(far, h @ ph + big_r, big_r)
        finite = jnp.isfinite(z)
        ok = finite & far
        nu = jnp.where(ok, z, r) - r
        k = ph / s
        x_new = x + k * nu
        ikh = jnp.eye(3) - jnp.outer(k, h)
        joseph = ikh @ p @ ikh.T + big_r * jnp.outer(k, k)
        p_sym, asym = _symmetrise(joseph)
        return RangeUpdate(
            x=jnp.where(ok, x_new, x),
            p=jnp.where(ok, p_sym, p),
            innovation=nu,
            innovation_var=s,
            updated=ok,
            near_beacon=finite & ~far,
            asymmetry=jnp.where(ok, asym, 0.0),
        )

    def run(self, run, *, key=None):
        """Filter a :class:`robot.ScenarioRun` -> :class:`robot.EKFResult`.

        A measured range that is NaN (or inf) is skipped and counted in ``skipped``; an
        estimate within ``min_range`` of the beacon is not updated and is counted in
        ``near_beacon``. ``key`` is unused (the float filter is deterministic); it is
        accepted so every filter has one interface. Inputs are validated when concrete;
        under ``jit``/``vmap`` they are not, and the result's counts report what happened.
        """
        del key
        check_run(run)
        return _filter(self, run.x0, run.p0, run.u, run.z, run.measured)


@eqx.filter_jit
def _filter(filt, x0, p0, u, z, measured):
    x0 = jnp.asarray(x0, dtype=float)
    p0 = jnp.asarray(p0, dtype=float)
    u = jnp.asarray(u, dtype=float)
    z = jnp.asarray(z, dtype=float)
    measured = jnp.asarray(measured, dtype=bool)

    def command(carry, inputs):
        x, p = carry
        u_k, z_k, m_k = inputs
        x_prior, p_prior, asym = filt._predict(x, p, u_k)
        upd = filt.update(x_prior, p_prior, jnp.where(m_k, z_k, jnp.nan))
        out = (upd, p_prior, jnp.maximum(asym, upd.asymmetry))
        return (upd.x, upd.p), out

    _, (upd, priors, asym) = jax.lax.scan(command, (x0, p0), (u, z, measured))
    xs = jnp.concatenate([x0[None], upd.x])
    ps = jnp.concatenate([p0[None], upd.p])
    # Diagnostics only: no gradient flows through the eigenvalues.
    eigs = jnp.linalg.eigvalsh(jax.lax.stop_gradient(jnp.concatenate([ps, priors])))
    return EKFResult(
        x=xs,
        p=ps,
        innovation=upd.innovation,
        innovation_var=upd.innovation_var,
        updated=upd.updated,
        skipped=jnp.sum(measured & ~jnp.isfinite(z)),
        near_beacon=jnp.sum(measured & upd.near_beacon),
        min_eig=jnp.min(eigs),
        max_asymmetry=jnp.max(asym),
    )


class HybridEKF(_RangeEKF):
    """Continuous-discrete EKF (7.4.1): exact arc for x, RK4 of (7.1) for P.

    Attributes:
        motor_map: C, 2x2, (m/s, rad/s) per unit duty (4.4).
        sigma_motor: per-wheel duty noise density, duty/sqrt(Hz) (Sigma_motor = diag^2).
        sigma_range: range noise standard deviation, m.
        beacon: (x, y) m.
        dt: static; s each command is held.
        n_substeps: static; RK4 steps of the covariance per command (error ~ n^-4).
        min_range: static; no update closer than this to the beacon, m.

    >>> import robot
    >>> filt = HybridEKF.from_scenario(robot.Scenario())
    >>> x, p = filt.propagate(jnp.zeros(3), jnp.eye(3) * 1e-4, jnp.array([1.0, 1.0]))
    >>> [round(float(v), 6) for v in x]  # straight at 0.1 m/s for 0.5 s
    [0.05, 0.0, 0.0]
    """

    n_substeps: int = eqx.field(static=True, default=8)

    def dynamics(self, x, u):
        """f(x, u) = (v cos th, v sin th, omega) (4.1), (m/s, m/s, rad/s)."""
        v, omega = self.velocities(u)
        return jnp.stack([v * jnp.cos(x[2]), v * jnp.sin(x[2]), omega])

    def jacobians(self, x, u):
        """(A, B): A = df/dx (3x3, 1/s), B = df/d[v, omega] (3x2)."""
        v, _ = self.velocities(u)
        s, c = jnp.sin(x[2]), jnp.cos(x[2])
        z = jnp.zeros_like(s)
        a = jnp.stack([jnp.stack([z, z, -v * s]), jnp.stack([z, z, v * c]), jnp.zeros(3)])
        b = jnp.stack([jnp.stack([c, z]), jnp.stack([s, z]), jnp.stack([z, z + 1])])
        return a, b

    def process_noise(self, x):
        """Q = B C Sigma_motor C' B' (7.4.1), (m, m, rad)^2/s (independent of v)."""
        _, b = self.jacobians(x, jnp.zeros(2))
        return b @ self.motor_noise @ b.T

    def _predict(self, x, p, u):
        v, omega = self.velocities(u)
        m = self.motor_noise
        h = self.dt / self.n_substeps

        def rk4(p6, j):
            th0 = x[2] + omega * h * j
            th_mid, th_end = th0 + omega * h / 2, th0 + omega * h
            k1 = covariance_rate(p6, th0, v, m)
            k2 = covariance_rate(p6 + h / 2 * k1, th_mid, v, m)
            k3 = covariance_rate(p6 + h / 2 * k2, th_mid, v, m)
            k4 = covariance_rate(p6 + h * k3, th_end, v, m)
            return p6 + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4), None

        steps = jnp.arange(self.n_substeps, dtype=float)
        p6, _ = jax.lax.scan(rk4, pack_covariance(p), steps)
        return arc_step(x, v, omega, self.dt), unpack_covariance(p6), jnp.zeros(())


class DiscreteEKF(_RangeEKF):
    """Discrete-time EKF (the ch. 5 MATLAB prototype): ``n_substeps`` arc steps per command.

    Per step of T = dt / n_substeps: x <- arc_step(x, v, omega, T),
    P <- F P F' + G (Sigma_motor / T) G' (F, G closed-form Jacobians of the arc w.r.t. the
    pose and the duty), then P is symmetrised. Attributes as :class:`HybridEKF`.

    >>> import robot
    >>> filt = DiscreteEKF.from_scenario(robot.Scenario())
    >>> x, p = filt.propagate(jnp.zeros(3), jnp.eye(3) * 1e-4, jnp.array([1.0, 1.0]))
    >>> round(float(p[0, 0]) * 1e4, 6)  # 1e-4 m^2 plus T^2 M_vv / T = 0.5 * 1.25e-5 m^2
    1.0625
    """

    @property
    def step(self):
        """T, s: one prediction step."""
        return self.dt / self.n_substeps

    def jacobians(self, x, u):
        """(F, G) of one prediction step: F = d step / dx (3x3), G = d step / du (3x2)."""
        v, omega = self.velocities(u)
        f, g = arc_jacobians(x, v, omega, self.step)
        return f, g @ self.motor_map

    def process_noise(self, x, u):
        """Q_d = G (Sigma_motor / T) G' of one prediction step, (m, m, rad)^2."""
        v, omega = self.velocities(u)
        _, g = arc_jacobians(x, v, omega, self.step)
        return g @ self.motor_noise @ g.T / self.step

    def _predict(self, x, p, u):
        v, omega = self.velocities(u)
        t = self.step
        m = self.motor_noise / t

        def one(carry, _):
            x, p, asym = carry
            f, g = arc_jacobians(x, v, omega, t)
            p, a = _symmetrise(f @ p @ f.T + g @ m @ g.T)
            return (arc_step(x, v, omega, t), p, jnp.maximum(asym, a)), None

        (x, p, asym), _ = jax.lax.scan(one, (x, p, jnp.zeros(())), None, self.n_substeps)
        return x, p, asym
