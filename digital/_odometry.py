"""Closed-form odometry (4.2): the float64 reference and its fixed-point twin.

For piecewise-constant body velocities (v, omega), held dt seconds each, the equations of
motion (4.1) integrate exactly to (4.2):

    x_{k+1} = x_k + v/omega (sin th_{k+1} - sin th_k)
    y_{k+1} = y_k + v/omega (cos th_k - cos th_{k+1})                            (4.2)
    th_{k+1} = th_k + omega dt

The velocities come from duty cycles u = (u_L, u_R) in [-1, 1] through the calibrated motor
map [v, omega]' = C [u_L, u_R]' (4.4). ``THESIS_MOTOR_MAP`` is illustrative (up to 0.1 m/s
and 2 rad/s at full duty), not a calibration from the thesis.
"""

import math
from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from digital import _ledger
from digital._fixed import (
    Fixed,
    abs_,
    add,
    branch,
    cast,
    constant,
    div,
    less,
    mul,
    quantize,
    sub,
)
from digital._functions import METHODS, sin_cos, wrap_angle
from digital._qformat import QFormat
from digital._rounding import as_overflow, as_rounding

THESIS_MOTOR_MAP = ((0.05, 0.05), (-1.0, 1.0))  # illustrative C: m/s and rad/s per duty
THESIS_DT = 0.5  # s a command is held (illustrative)


def _is_traced(x):
    return isinstance(x, jax.core.Tracer)


def _check_commands(u, name="u"):
    if _is_traced(u):
        return
    arr = np.asarray(u, dtype=float)
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(f"{name} must have shape (K, 2) (duty cycles u_L, u_R); got {arr.shape}")
    if not np.all(np.isfinite(arr)) or np.any(np.abs(arr) > 1.0):
        raise ValueError(f"{name} must be finite duty cycles in [-1, 1]; got values out of range")


def _check_map(c, dt):
    if not _is_traced(c):
        arr = np.asarray(c, dtype=float)
        if arr.shape != (2, 2) or not np.all(np.isfinite(arr)):
            raise ValueError(f"c must be a finite 2x2 motor map (m/s, rad/s per duty); got {arr}")
    if not _is_traced(dt):
        v = np.asarray(dt, dtype=float)
        if v.shape != () or not (np.isfinite(v) and v > 0):
            raise ValueError(f"dt must be a finite scalar > 0 (s); got {v}")


def motor_map(u, c=THESIS_MOTOR_MAP):
    """Body velocities [v (m/s), omega (rad/s)] from duty cycles, (4.4): ``u @ C'``.

    >>> from digital import motor_map
    >>> motor_map([[1.0, 1.0], [-1.0, 1.0]]).tolist()
    [[0.1, 0.0], [0.0, 2.0]]
    """
    return jnp.asarray(u, dtype=jnp.float64) @ jnp.asarray(c, dtype=jnp.float64).T


def odometry_closed_form(u, c=THESIS_MOTOR_MAP, dt=THESIS_DT, pose0=(0.0, 0.0, 0.0)):
    """The exact pose after each command, (K+1, 3) of (x m, y m, theta rad), float64.

    (4.2) rewritten without the division by omega: sin th1 - sin th0 = 2 cos(m) sin(D/2)
    with m = th0 + D/2, D = omega dt, so

        x_{k+1} = x_k + v dt sinc(D/2) cos(m),   y_{k+1} = y_k + v dt sinc(D/2) sin(m),

    which is the same function, smooth through omega = 0 (the straight line) and so
    differentiable there; theta is not wrapped. Pure jnp: jit, vmap and grad apply.

    >>> import math
    >>> from digital import odometry_closed_form
    >>> pose = odometry_closed_form([[1.0, 1.0]], dt=2.0)  # straight ahead, 0.1 m/s
    >>> [round(float(p), 12) for p in pose[-1]]
    [0.2, 0.0, 0.0]
    >>> pose = odometry_closed_form([[-1.0, 1.0]] * 2, c=[[0, 0.5], [-1, 1]], dt=math.pi / 4)
    >>> [round(float(p), 6) for p in pose[-1]]  # half a circle of radius 0.25 m
    [0.0, 0.5, 3.141593]
    """
    _check_commands(u)
    _check_map(c, dt)
    return _closed_form(*(jnp.asarray(a, dtype=jnp.float64) for a in (u, c, dt, pose0)))


@jax.jit  # one program, not a dozen eagerly dispatched (each compiled) operations
def _closed_form(u, c, dt, pose0):
    vw = motor_map(u, c)
    v, w = vw[:, 0], vw[:, 1]
    delta = w * dt
    zero = jnp.zeros(1)
    theta = pose0[2] + jnp.concatenate([zero, jnp.cumsum(delta)])
    mid = theta[:-1] + delta / 2
    chord = v * dt * jnp.sinc(delta / (2 * jnp.pi))  # jnp.sinc(x) = sin(pi x) / (pi x)
    x = pose0[0] + jnp.concatenate([zero, jnp.cumsum(chord * jnp.cos(mid))])
    y = pose0[1] + jnp.concatenate([zero, jnp.cumsum(chord * jnp.sin(mid))])
    return jnp.stack([x, y, theta], axis=-1)


@jax.jit
def position_snr(trajectory, reference):
    """SNR of a computed trajectory against a reference, full scale over RMS error.

    Full scale is the reference's range of position, the larger of its x and y spans
    (max - min, m): the span a position register has to cover. The error is the RMS over
    steps and both coordinates of the position difference. Heading is left out.

    >>> import numpy as np
    >>> from digital import position_snr
    >>> ref = np.array([[0.0, 0.0, 0.0], [1.0, 0.5, 0.0]])
    >>> float(position_snr(ref + 0.01, ref))
    100.0
    """
    t, r = jnp.asarray(trajectory), jnp.asarray(reference)
    full_scale = jnp.maximum(jnp.ptp(r[..., 0], axis=-1), jnp.ptp(r[..., 1], axis=-1))
    rms = jnp.sqrt(jnp.mean((t[..., :2] - r[..., :2]) ** 2, axis=(-2, -1)))
    return full_scale / rms


def thesis_snr(bits):
    """*(thesis 5.4.2)* the best SNR of M-bit arithmetic, SNR = 2**M (256:1 at 8 bits)."""
    return 2.0**bits


class OdometerFormats(eqx.Module):
    """The Q format of every quantity the twin stores (static: they shape the code).

    ``u`` duty cycles; ``c_v``, ``c_w`` the two rows of C; ``v`` m/s; ``omega`` rad/s;
    ``dt`` s; ``delta`` = omega dt and ``theta`` rad; ``trig`` sines and cosines; ``radius``
    v/omega (m); ``step`` v dt (m); ``pos`` x, y (m); ``d2`` delta**2 (straight branch).
    """

    u: QFormat = eqx.field(static=True)
    c_v: QFormat = eqx.field(static=True)
    c_w: QFormat = eqx.field(static=True)
    v: QFormat = eqx.field(static=True)
    omega: QFormat = eqx.field(static=True)
    dt: QFormat = eqx.field(static=True)
    delta: QFormat = eqx.field(static=True)
    theta: QFormat = eqx.field(static=True)
    trig: QFormat = eqx.field(static=True)
    radius: QFormat = eqx.field(static=True)
    step: QFormat = eqx.field(static=True)
    pos: QFormat = eqx.field(static=True)
    d2: QFormat = eqx.field(static=True)

    def describe(self):
        """``{name: 'sQi.f'}`` for reports."""
        return {name: str(getattr(self, name)) for name in self.__dataclass_fields__}


class OdometerState(NamedTuple):
    """Pose as the MCU holds it: x, y (m), theta in [-pi, pi) (rad), its sine and cosine
    (kept from the last step), and the whole turns taken (int)."""

    x: Fixed
    y: Fixed
    theta: Fixed
    sin: Fixed
    cos: Fixed
    turns: jax.Array


class OdometryRun(NamedTuple):
    """What :meth:`FixedPointOdometer.run` returns.

    ``trajectory`` (K+1, 3) float64 (x m, y m, unwrapped theta rad); ``overflows`` (K,)
    element overflows in each step (int; the first also counts those of quantising u and
    the start pose); ``overflowed`` (K+1,) whether a pose holds a flagged value; ``final``
    the last :class:`OdometerState`.
    """

    trajectory: jax.Array
    overflows: jax.Array
    overflowed: jax.Array
    final: OdometerState


def _balance_threshold(word):
    """|omega dt| below which the series branch is taken: where its truncation error,
    v dt D**4 / 120 (relative), meets the arc branch's rounding error |v/omega| LSB_trig
    = v dt LSB_trig / D: D**5 = 120 LSB_trig."""
    return (120.0 * QFormat(word, word - 2).lsb) ** 0.2


class FixedPointOdometer(eqx.Module):
    """Closed-form odometry (4.2) as a microcontroller computes it, in fixed point.

    One step, on the MCU's words: the motor map (4.4), D = omega dt, theta + D wrapped to
    [-pi, pi) with a turn counter, one ``sin_cos`` call (the previous step's values are
    kept), then one of two branches:

    - ``"arc"`` (|omega| >= ``omega_min``): r = v / omega (software division), then
      x += r (sin th1 - sin th0), y += r (cos th0 - cos th1), literally (4.2);
    - ``"straight"`` (|omega| < ``omega_min``, where v / omega is ill-conditioned): the
      same step written as x += v dt g (cos th0 + cos th1) / 2, y likewise with sines,
      g = tan(D/2)/(D/2) ~ 1 + D**2/12 (exact identities; the series leaves out D**4/120).

    Args:
        formats: the :class:`OdometerFormats` of every stored quantity.
        c: motor map C (2x2; m/s and rad/s per unit duty), ``THESIS_MOTOR_MAP`` by default.
        dt: how long each command is held, s.
        omega_min: rad/s; below it the straight branch runs. :meth:`thesis` puts it where
            the branches' errors meet: the series leaves out v dt D**4/120, the arc's
            r (sin - sin) carries |v/omega| LSB_trig = v dt LSB_trig / D, so
            D_min**5 = 120 LSB_trig.
        rounding, overflow: the modes of every operation of the step (the functions'
            internal sums wrap, their formats leave no room to overflow).
        trig: ``"taylor"`` or ``"cordic"`` for ``sin_cos``.

    :meth:`thesis` sizes the formats for a word length from C, dt and the position range.
    Outputs are float64 poses. The
    odometer is a pytree: compile with ``jax.jit(lambda odo, u: odo(u))`` (or
    ``eqx.filter_jit``), batch command sequences with ``jax.vmap``.

    >>> from digital import FixedPointOdometer, odometry_closed_form
    >>> odo = FixedPointOdometer.thesis(16)
    >>> u = [[1.0, 0.5], [0.2, 0.9], [-0.3, 0.3]]
    >>> err = odo(u) - odometry_closed_form(u)
    >>> bool(abs(err[:, :2]).max() < 1e-3)
    True
    """

    c: jax.Array
    dt: jax.Array
    formats: OdometerFormats
    c_v: Fixed
    c_w: Fixed
    dt_fx: Fixed
    omega_min: Fixed
    rounding: object = eqx.field(static=True)
    overflow: object = eqx.field(static=True)
    trig: str = eqx.field(static=True)

    def __init__(
        self,
        formats,
        c=THESIS_MOTOR_MAP,
        dt=THESIS_DT,
        *,
        omega_min,
        rounding="half_up",
        overflow="saturate",
        trig="taylor",
    ):
        if not isinstance(formats, OdometerFormats):
            raise ValueError("formats must be a digital.OdometerFormats")
        _check_map(c, dt)
        if trig not in METHODS:
            raise ValueError(f"trig must be one of {', '.join(METHODS)}; got {trig!r}")
        if not (math.isfinite(omega_min) and omega_min >= 0):
            raise ValueError(f"omega_min must be finite and >= 0 (rad/s); got {omega_min!r}")
        f = formats
        if f.theta.max_value < math.pi:
            raise ValueError(f"formats.theta ({f.theta}) must hold +-pi (rad)")
        self.c = jnp.asarray(c, dtype=jnp.float64)
        self.dt = jnp.asarray(dt, dtype=jnp.float64)
        self.formats = f
        self.c_v = constant(np.asarray(c, dtype=float)[0], f.c_v)
        self.c_w = constant(np.asarray(c, dtype=float)[1], f.c_w)
        self.dt_fx = constant(float(dt), f.dt)
        self.omega_min = constant(omega_min, f.omega)
        self.rounding = as_rounding(rounding)
        self.overflow = as_overflow(overflow)
        self.trig = trig

    @classmethod
    def thesis(
        cls,
        word=16,
        *,
        c=THESIS_MOTOR_MAP,
        dt=THESIS_DT,
        position_range=4.0,
        rounding="half_up",
        overflow="saturate",
        trig="taylor",
    ):
        """Every quantity in ``word`` bits, each format with as many fraction bits as its
        largest value allows (``QFormat.fit``): |v|, |omega| from C at full duty, |theta|
        <= pi + |omega| dt before the wrap, |x|, |y| <= ``position_range`` (m). The branch
        threshold balances the two branches' errors (``omega_min`` in the class
        docstring), and the sines use a Taylor series (the thesis counts (4.2) "using
        Taylor series expansion").

        >>> from digital import FixedPointOdometer
        >>> f = FixedPointOdometer.thesis(16).formats
        >>> str(f.theta), str(f.pos), str(f.trig)
        ('sQ4.12', 'sQ4.12', 'sQ2.14')
        """
        _check_map(c, dt)
        if not (isinstance(word, int) and 8 <= word <= 32):
            raise ValueError(f"word must be an int in [8, 32] bits; got {word!r}")
        if not (math.isfinite(position_range) and position_range > 0):
            raise ValueError(f"position_range must be finite and > 0 (m); got {position_range!r}")
        cm = np.abs(np.asarray(c, dtype=float))
        v_max, w_max = float(cm[0].sum()), float(cm[1].sum())
        dt = float(dt)
        d_thr = _balance_threshold(word)
        omega_min = d_thr / dt
        tiny = 2.0**-word  # keeps fit() away from 0 for an all-zero row

        def q(max_abs):
            return QFormat.fit(max_abs, word)

        formats = OdometerFormats(
            u=q(1.0),
            c_v=q(max(float(cm[0].max()), tiny)),
            c_w=q(max(float(cm[1].max()), tiny)),
            v=q(max(v_max, tiny)),
            omega=q(max(w_max, omega_min)),
            dt=q(dt),
            delta=q(max(w_max * dt, tiny)),
            theta=q(math.pi + w_max * dt),
            trig=QFormat(word, word - 2),
            radius=q(max(v_max / omega_min, tiny)),
            step=q(max(v_max * dt, tiny)),
            pos=q(position_range),
            d2=q(min(w_max * dt, d_thr) ** 2 + tiny),
        )
        return cls(
            formats,
            c,
            dt,
            omega_min=omega_min,
            rounding=rounding,
            overflow=overflow,
            trig=trig,
        )

    # -- the MCU's code -------------------------------------------------------------

    def _ops(self):
        r, o = self.rounding, self.overflow
        return (
            lambda a, b, out: mul(a, b, out, rounding=r, overflow=o),
            lambda a, b: add(a, b, overflow=o),
            lambda a, b: sub(a, b, overflow=o),
            lambda a, out: cast(a, out, rounding=r, overflow=o),
        )

    def initial_state(self, pose0=(0.0, 0.0, 0.0)):
        """The state for a start pose (x m, y m, theta rad), theta reduced to [-pi, pi)."""
        f = self.formats
        pose0 = jnp.asarray(pose0, dtype=jnp.float64)
        if not _is_traced(pose0):
            if pose0.shape != (3,) or not bool(jnp.all(jnp.isfinite(pose0))):
                raise ValueError(f"pose0 must be a finite (x, y, theta); got {pose0}")
        turns0 = jnp.round(pose0[2] / (2 * jnp.pi))
        theta0 = pose0[2] - 2 * jnp.pi * turns0
        q = {"rounding": self.rounding, "overflow": self.overflow}
        theta = quantize(theta0, f.theta, **q)
        s, c = sin_cos(theta, f.trig, method=self.trig, rounding=self.rounding)
        return OdometerState(
            quantize(pose0[0], f.pos, **q),
            quantize(pose0[1], f.pos, **q),
            theta,
            s,
            c,
            turns0.astype(jnp.int64),
        )

    def step(self, state, u):
        """One command: ``state`` -> next state, ``u`` a (2,) Fixed in ``formats.u``."""
        f = self.formats
        mul_, add_, sub_, cast_ = self._ops()
        if u.fmt != f.u:
            raise ValueError(f"u must be in formats.u ({f.u}); got {u.fmt}")
        # motor map (4.4)
        v = add_(mul_(self.c_v[0], u[0], f.v), mul_(self.c_v[1], u[1], f.v))
        w = add_(mul_(self.c_w[0], u[0], f.omega), mul_(self.c_w[1], u[1], f.omega))
        # heading
        delta = mul_(w, self.dt_fx, f.delta)
        theta, turns = wrap_angle(add_(state.theta, cast_(delta, f.theta)))
        s1, c1 = sin_cos(theta, f.trig, method=self.trig, rounding=self.rounding)
        s0, c0 = state.sin, state.cos

        def arc(v, w):
            r = div(v, w, f.radius, rounding=self.rounding, overflow=self.overflow)
            dx = mul_(r, sub_(s1, s0), f.pos)
            dy = mul_(r, sub_(c0, c1), f.pos)
            return add_(state.x, dx), add_(state.y, dy)

        def straight(v, w):
            wide = QFormat(f.trig.word, f.trig.frac - 1)  # sums of two sines reach +-2
            d2 = mul_(delta, delta, f.d2)
            coef = constant(1 / 24, QFormat(f.trig.word, f.trig.word))
            half_g = add_(constant(0.5, f.trig), mul_(d2, coef, f.trig))
            k = mul_(mul_(v, self.dt_fx, f.step), half_g, f.step)  # v dt g / 2
            dx = mul_(k, add_(cast_(c0, wide), cast_(c1, wide)), f.pos)
            dy = mul_(k, add_(cast_(s0, wide), cast_(s1, wide)), f.pos)
            return add_(state.x, dx), add_(state.y, dy)

        small = less(abs_(w, overflow=self.overflow), self.omega_min)
        x, y = branch(small, straight, arc, v, w, names=("straight", "arc"))
        _ledger.record_op("add", n=1, word=16)  # the turn counter (charged always)
        return OdometerState(x, y, theta, s1, c1, state.turns + turns)

    # -- running it -----------------------------------------------------------------

    def pose(self, state):
        """(x, y, theta) float64 of a state, theta unwrapped with the MCU's 2 pi."""
        two_pi = constant(2 * math.pi, self.formats.theta).value
        theta = state.theta.value + state.turns.astype(jnp.float64) * two_pi
        return jnp.stack([state.x.value, state.y.value, theta], axis=-1)

    def run(self, u, pose0=(0.0, 0.0, 0.0)):
        """Run the twin on duty cycles ``u`` (K, 2) in [-1, 1]: an :class:`OdometryRun`."""
        _check_commands(u)
        q = {"rounding": self.rounding, "overflow": self.overflow}
        with _ledger.overflow_tally() as start:
            u_fx = quantize(jnp.asarray(u, dtype=jnp.float64), self.formats.u, **q)
            state0 = self.initial_state(pose0)

        def body(state, u_k):
            with _ledger.overflow_tally() as tally:
                new = self.step(state, u_k)
            flagged = new.x.overflowed | new.y.overflowed | new.theta.overflowed
            return new, (self.pose(new), tally.total(), flagged)

        final, (poses, events, flagged) = jax.lax.scan(body, state0, u_fx)
        first = state0.x.overflowed | state0.y.overflowed | state0.theta.overflowed
        events = events.at[0].add(start.total())
        return OdometryRun(
            jnp.concatenate([self.pose(state0)[None], poses]),
            events,
            jnp.concatenate([first[None], flagged]),
            final,
        )

    def __call__(self, u, pose0=(0.0, 0.0, 0.0)):
        """The (K+1, 3) trajectory (x m, y m, theta rad) for duty cycles ``u`` (K, 2)."""
        return self.run(u, pose0).trajectory

    def step_ops(self):
        """The :class:`~digital.OpCount` of one step, both branches labelled ("arc",
        "straight"); ``.path("arc")`` is the case (4.2) describes."""
        from digital._cost import count_ops

        state = self.initial_state()
        u = quantize(jnp.zeros(2), self.formats.u)
        return count_ops(self.step, state, u)
