"""Current-mode capacitor integrator (thesis 6.1, 6.1.1).

The positive branch of a differential current sources charge onto a node of capacitance C,
the negative branch sinks it, so the node voltage integrates the difference:

    V(t) = V_0 + (1/C) integral dI dt,     dI = I+ - I-                               (6.1)

in circuit time t. The circuit runs ``tau_scale`` times faster than the world it simulates:
t_world = tau_scale * t. Full scale follows (6.1): a full-scale current dI_max that stands
for a world rate r_max, with V_unit volts per world unit (1 V per 2 pi rad in the thesis),
must slew at SR = V_unit r_max tau_scale volts per circuit second, so C = dI_max / SR
(100 nA <-> 2 pi rad/s, 1 V per 2 pi rad, tau_scale = 1e5: C = 1 pF, a 20 um MOSCAP).

Beyond the ideal integrator the node carries what the thesis leaves as parameters:

- Leak: a conductance ``g_leak_s`` to ``v_leak_ref`` and a constant current ``i_leak_a``
  into the node (junction leakage; negative sinks charge), so for constant dI

      dV/dt = (dI + i_leak - g_leak (V - v_leak_ref)) / C = s - a (V - V_start),

  a = g_leak/C, s = dV/dt at V_start. Over a step of length t the exact solution is
  V = V_start + s t phi(a t), phi(x) = (1 - e^-x)/x = -expm1(-x)/x, evaluated by its
  series near x = 0 so that g_leak -> 0 gives the ideal ramp exactly.
- Rails: the node saturates at ``v_rail_low``/``v_rail_high`` (0 and 5 V). The free
  response is monotone in t, so clipping its end point is the exact saturated trajectory;
  ``railed`` reports each step that hit a rail. With ``smooth_rails`` the clip is the
  softplus surrogate v_lo + w softplus((V - v_lo)/w) - w softplus((V - v_hi)/w),
  w = ``rail_width_v``: its slope is in (0, 1) everywhere, so gradients flow through a
  saturated node; it reads w ln 2 inside a rail it sits on.
- Noise (with an explicit key): the shot noise of the input currents, charge variance
  q I_shot per second (I_shot = |I+| + |I-|, plus |i_leak|), and the thermal noise of the
  leak conductance, 2 k T g_leak per second. Integrated over t through the leak
  (an Ornstein-Uhlenbeck process):

      var V = (q I_shot + 2 k T g_leak) / C^2 * t phi(2 a t),

  which is q I_shot t / C^2 without leak and tends to kT/C for the leak's own noise.
- kT/C: a reset leaves sqrt(kT/C) of sampled noise on the node (64.4 uV at 1 pF, 300 K).
"""

from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp

from analog._block import Block, field_array
from analog._checks import (
    check_finite,
    check_nonnegative,
    check_positive,
    check_positive_finite,
    concrete,
)
from analog._constants import BOLTZMANN, ELECTRON_CHARGE, ROOM_TEMPERATURE
from analog._normals import step_normals

_SERIES_BELOW = 1e-3  # |x| under which phi and psi use their series (truncation < 1e-16)


def _phi(x):
    """(1 - e^-x)/x, with phi(0) = 1, finite value and gradient for every x >= 0."""
    small = jnp.abs(x) < _SERIES_BELOW
    x_safe = jnp.where(small, 1.0, x)
    series = 1.0 - x / 2.0 + x**2 / 6.0 - x**3 / 24.0 + x**4 / 120.0
    return jnp.where(small, series, -jnp.expm1(-x_safe) / x_safe)


def _psi(u):
    """-log(1 - u)/u, with psi(0) = 1, for u < 1 (the inverse of phi in time to reach)."""
    small = jnp.abs(u) < _SERIES_BELOW
    u_safe = jnp.where(small, 0.5, u)
    series = 1.0 + u / 2.0 + u**2 / 3.0 + u**3 / 4.0 + u**4 / 5.0
    return jnp.where(small, series, -jnp.log1p(-u_safe) / u_safe)


@jax.custom_jvp
def _clamped_affine_path(decay, drive, v0, lo, hi):
    """v_k = clip(decay v_(k-1) + drive_k, lo, hi) for every k (V): the hard-rail node.

    Its derivative is the same recurrence linearised, a loop over precomputed gains and
    forcings (``decay`` between the rails, 0 on one), so reverse mode runs one lean loop
    backwards instead of storing each step's intermediates from inside the forward loop.
    """

    def one(v, b):
        v = jnp.clip(decay * v + b, lo, hi)
        return v, v

    return jax.lax.scan(one, v0, drive)[1]


@_clamped_affine_path.defjvp
def _clamped_affine_path_jvp(primals, tangents):
    decay, drive, v0, lo, hi = primals
    d_decay, d_drive, d_v0, d_lo, d_hi = tangents
    v = _clamped_affine_path(decay, drive, v0, lo, hi)
    v_prev = jnp.concatenate([v0[None], v[:-1]])
    v_free = decay * v_prev + drive
    high, low = v_free > hi, v_free < lo
    free = ~(high | low)
    # Between the rails the step's own linearisation; on a rail the node follows the rail.
    gain = jnp.where(free, decay, 0.0)
    forcing = jnp.where(free, d_decay * v_prev + d_drive, jnp.where(high, d_hi, d_lo))

    def one(dv, inputs):
        g, f = inputs
        dv = g * dv + f
        return dv, dv

    return v, jax.lax.scan(one, d_v0, (gain, forcing))[1]


def _safe_sqrt(x):
    """sqrt(x) for x >= 0 with a zero (not NaN) gradient at x = 0."""
    positive = x > 0
    return jnp.where(positive, jnp.sqrt(jnp.where(positive, x, 1.0)), 0.0)


def size_capacitance(i_full_scale_a, v_per_unit, rate_full_scale, tau_scale):
    """Integration capacitance C = dI_max / SR in F, SR = v_per_unit rate tau_scale (6.1).

    Args:
        i_full_scale_a: the differential current dI_max that stands for full scale, A.
        v_per_unit: node volts per world unit (e.g. 1/(2 pi) V per rad).
        rate_full_scale: the world rate that dI_max stands for (e.g. 2 pi rad/s).
        tau_scale: world seconds simulated per circuit second.

    The thesis's numbers, 100 nA <-> 2 pi rad/s at 1 V per 2 pi rad and tau_scale = 1e5:

    >>> import math
    >>> round(float(size_capacitance(100e-9, 1 / (2 * math.pi), 2 * math.pi, 1e5)) * 1e12, 9)
    1.0
    """
    check_positive("i_full_scale_a", i_full_scale_a, "A")
    check_positive("v_per_unit", v_per_unit, "V per world unit")
    check_positive("rate_full_scale", rate_full_scale, "world units per s")
    check_positive("tau_scale", tau_scale, "world s per circuit s")
    slew_rate = jnp.asarray(v_per_unit) * rate_full_scale * tau_scale  # V per circuit s
    return jnp.asarray(i_full_scale_a) / slew_rate


def moscap_side_m(c_farad, c_density):
    """Side W = L in m of a square MOS capacitor of ``c_farad`` at ``c_density`` F/m^2.

    >>> round(float(moscap_side_m(1e-12, 2400e-18 / 1e-12)) * 1e6, 2)  # um, 2400 aF/um^2
    20.41
    """
    check_positive("c_farad", c_farad, "F")
    check_positive("c_density", c_density, "F/m^2")
    return jnp.sqrt(jnp.asarray(c_farad) / c_density)


class IntegratorStep(NamedTuple):
    """One integrator step: the node voltage ``v`` (V) and ``railed``, True where it hit a rail."""

    v: jax.Array
    railed: jax.Array


class CapacitorIntegrator(Block):
    """A differential-current integrator on a capacitor (6.1), in circuit time.

    Every array field broadcasts, so (N,)-shaped fields are N integrators in parallel (the
    odometer has three: theta, x, y).

    Attributes:
        c_farad: integration capacitance C in F.
        tau_scale: world seconds simulated per circuit second (~1e5).
        g_leak_s: leak conductance to ``v_leak_ref`` in S (0: ideal).
        i_leak_a: constant leakage current into the node in A (negative: out of it).
        v_leak_ref: voltage the leak conductance pulls towards, V.
        v_rail_low, v_rail_high: rails where the node saturates, V.
        temperature_k: temperature in K (kT/C and the leak's thermal noise).
        i_bias_amp: bias current of the integrator's amplifier in A (one bias per
            integrator, thesis Table 5.1).
        rail_width_v: softness w of the smooth rails in V (used only with ``smooth_rails``).
        smooth_rails: static; softplus rails instead of a hard clip (for gradients).

    >>> integ = CapacitorIntegrator.thesis()
    >>> round(float(integ.step(2.0, 100e-9, 1e-6).v), 9)  # 100 nA for 1 us on 1 pF
    2.1
    >>> round(float(integ.ktc_noise_rms()) * 1e6, 1)  # uV
    64.4
    """

    c_farad: jax.Array = field_array()
    tau_scale: jax.Array = field_array()
    g_leak_s: jax.Array = field_array(default=0.0)
    i_leak_a: jax.Array = field_array(default=0.0)
    v_leak_ref: jax.Array = field_array(default=0.0)
    v_rail_low: jax.Array = field_array(default=0.0)
    v_rail_high: jax.Array = field_array(default=5.0)
    temperature_k: jax.Array = field_array(default=ROOM_TEMPERATURE)
    i_bias_amp: jax.Array = field_array(default=100e-9)
    rail_width_v: jax.Array = field_array(default=0.01)
    smooth_rails: bool = eqx.field(static=True, default=False)

    def __check_init__(self):
        check_positive_finite("c_farad", self.c_farad, "F")
        check_positive_finite("tau_scale", self.tau_scale, "world s per circuit s")
        check_nonnegative("g_leak_s", self.g_leak_s, "S")
        check_finite("i_leak_a", self.i_leak_a, "A")
        check_finite("v_leak_ref", self.v_leak_ref, "V")
        check_finite("v_rail_low", self.v_rail_low, "V")
        check_finite("v_rail_high", self.v_rail_high, "V")
        lo, hi = concrete(self.v_rail_low), concrete(self.v_rail_high)
        if lo is not None and hi is not None and not (lo < hi).all():
            raise ValueError(
                f"v_rail_low must be < v_rail_high (V); got {self.v_rail_low} >= {self.v_rail_high}"
            )
        check_positive_finite("temperature_k", self.temperature_k, "K")
        check_positive_finite("i_bias_amp", self.i_bias_amp, "A")
        check_positive_finite("rail_width_v", self.rail_width_v, "V")

    @classmethod
    def thesis(cls, **overrides):
        """The theta integrator of 6.1.1: C from (6.1) = 1 pF, tau_scale = 1e5, rails 0-5 V.

        No leak (the thesis does not give one; ``g_leak_s``/``i_leak_a`` are there to study
        it), 300 K, a 100 nA amplifier bias.
        """
        params = dict(
            c_farad=size_capacitance(100e-9, 1.0 / (2.0 * jnp.pi), 2.0 * jnp.pi, 1e5),
            tau_scale=1e5,
        )
        params.update(overrides)
        return cls(**params)

    # -- time scaling -------------------------------------------------------------------

    def world_time(self, t_circuit_s):
        """World seconds simulated in ``t_circuit_s`` circuit seconds."""
        return self.tau_scale * t_circuit_s

    def circuit_time(self, t_world_s):
        """Circuit seconds that simulate ``t_world_s`` world seconds."""
        return t_world_s / self.tau_scale

    def volts_per_world_unit(self, i_full_scale_a, rate_full_scale):
        """Node volts per world unit when ``i_full_scale_a`` stands for ``rate_full_scale``.

        The inverse of :func:`size_capacitance`: dI_max / (rate_max C tau_scale).

        >>> import math
        >>> integ = CapacitorIntegrator.thesis()
        >>> round(float(integ.volts_per_world_unit(100e-9, 2 * math.pi)) * 2 * math.pi, 9)
        1.0
        """
        return i_full_scale_a / (rate_full_scale * self.c_farad * self.tau_scale)

    # -- dynamics -------------------------------------------------------------------------

    def derivative(self, v, di):
        """dV/dt in V per circuit second at node voltage ``v`` (V) for input ``di`` (A).

        The interior vector field (rails are applied by :meth:`step`).
        """
        return (di + self.i_leak_a - self.g_leak_s * (v - self.v_leak_ref)) / self.c_farad

    def free_response(self, v, di, t_s):
        """The node after ``t_s`` circuit seconds of constant ``di`` from ``v``, without rails.

        V + s t phi(a t): exact, including the leak, and the ideal ramp V + dI t / C at
        g_leak = 0.
        """
        a = self.g_leak_s / self.c_farad
        return v + self.derivative(v, di) * t_s * _phi(a * t_s)

    def time_to_reach(self, v, di, v_target):
        """Circuit seconds for the free response from ``v`` to reach ``v_target``; inf if never.

        Inverts the free response: t = (V_target - V)/s psi(u), u = a (V_target - V)/s,
        psi(u) = -log(1 - u)/u; the target is reached where it lies on the side the node is
        moving to and short of the leak's asymptote (u < 1). Value and gradient are finite
        (or inf, with zero gradient) for every input, including s = 0.
        """
        a = self.g_leak_s / self.c_farad
        slope = self.derivative(v, di)
        dv = v_target - v
        moving = slope != 0
        slope_safe = jnp.where(moving, slope, 1.0)
        u = a * dv / slope_safe
        reach = moving & (dv * slope > 0) & (u < 1.0)
        u_safe = jnp.where(reach, u, 0.0)
        t = dv / slope_safe * _psi(u_safe)
        return jnp.where(dv == 0, 0.0, jnp.where(reach, t, jnp.inf))

    def clip(self, v):
        """The node voltage limited by the rails (hard, or the softplus surrogate)."""
        lo, hi = self.v_rail_low, self.v_rail_high
        if self.smooth_rails:
            w = self.rail_width_v
            return lo + w * jax.nn.softplus((v - lo) / w) - w * jax.nn.softplus((v - hi) / w)
        return jnp.clip(v, lo, hi)

    def noise_rms(self, t_s, i_shot_a):
        """RMS in V of the current noise integrated over ``t_s`` circuit seconds.

        var = (q i_shot_a + 2 k T g_leak) / C^2 * t phi(2 a t); ``i_shot_a`` (A) is the sum
        of the magnitudes of every current whose shot noise reaches the node.
        """
        a = self.g_leak_s / self.c_farad
        thermal = 2.0 * BOLTZMANN * self.temperature_k * self.g_leak_s
        diffusion = ELECTRON_CHARGE * i_shot_a + thermal
        return _safe_sqrt(diffusion / self.c_farad**2 * t_s * _phi(2.0 * a * t_s))

    def default_shot_current(self, di):
        """|dI| + |i_leak|: the least shot current a differential input ``di`` can carry."""
        return jnp.abs(di) + jnp.abs(self.i_leak_a)

    def step(self, v, di, dt, *, key=None, normal=None, i_shot_a=None):
        """Advance the node by ``dt`` circuit seconds of constant input ``di`` (A).

        Exact for constant ``di`` (leak included), then clipped at the rails. With ``key``
        the integrated noise is added before the clip (or with ``normal``, standard normals
        shaped like the node, drawn by the caller). ``i_shot_a`` is the current whose
        shot noise is integrated, |I+| + |I-| (+ |i_leak|) in A: pass it where the branch
        currents are known (a differential pair's branches sum to its tail current); it
        defaults to |di| + |i_leak|, the least it can be (one branch idle).

        Returns:
            :class:`IntegratorStep` (v in V, railed: True where the node hit a rail).
        """
        check_positive("dt", dt, "circuit s")
        check_finite("dt", dt, "circuit s")
        v_next = self.free_response(v, di, dt)
        if key is not None or normal is not None:
            if i_shot_a is None:
                i_shot_a = self.default_shot_current(di)
            rms = self.noise_rms(dt, i_shot_a)
            v_next = v_next + rms * step_normals(key, normal, jnp.shape(v_next * rms))
        railed = (v_next < self.v_rail_low) | (v_next > self.v_rail_high)
        return IntegratorStep(v=self.clip(v_next), railed=railed)

    def steps(self, v0, di, dt, *, keys=None, normals=None, i_shot_a=None):
        """:meth:`step` repeated along the leading axis of ``di`` (A), from ``v0`` (V), each
        step ``dt`` circuit seconds.

        ``keys`` (one per step) or ``normals`` (each step's standard normals), or neither
        for no noise, and ``i_shot_a`` follow ``di``'s leading axis.

        Between clips a step is affine in the node, v' = A v + b_k: A = 1 - a t phi(a t) is
        the leak's decay over the step and b_k carries its input, the leak and its noise.
        A and every b_k are computed for all steps at once, outside the loop, so the loop
        carries only the node (and its reverse-mode derivative is as lean a loop): on CPU
        each operation inside a loop costs a dispatch per step.

        Returns:
            :class:`IntegratorStep` with the node after each step and each step's ``railed``.
        """
        check_positive("dt", dt, "circuit s")
        check_finite("dt", dt, "circuit s")
        if keys is not None and normals is not None:
            raise ValueError("give noise keys or standard normals, not both")
        v0, di = jnp.asarray(v0, dtype=float), jnp.asarray(di, dtype=float)
        a = self.g_leak_s / self.c_farad
        t_phi = dt * _phi(a * dt)
        decay = 1.0 - a * t_phi
        drive = (di + self.i_leak_a + self.g_leak_s * self.v_leak_ref) / self.c_farad * t_phi
        per_step = jnp.broadcast_shapes(v0.shape, drive.shape[1:])  # the node's shape
        if keys is not None or normals is not None:
            i_shot = self.default_shot_current(di) if i_shot_a is None else i_shot_a
            rms = self.noise_rms(dt, i_shot)
            per_step = jnp.broadcast_shapes(per_step, jnp.shape(rms)[1:])
            if keys is not None:
                z = jax.vmap(lambda k: jax.random.normal(k, per_step))(keys)
            else:
                z = step_normals(None, normals, (di.shape[0], *per_step))
            drive = drive + rms * z
        lo, hi = self.v_rail_low, self.v_rail_high
        drive = jnp.broadcast_to(drive, (di.shape[0], *per_step))
        v0 = jnp.broadcast_to(v0, per_step)
        if self.smooth_rails:

            def one(v, b):
                v = self.clip(decay * v + b)
                return v, v

            v = jax.lax.scan(one, v0, drive)[1]
        else:
            v = _clamped_affine_path(decay, drive, v0, lo, hi)
        v_free = decay * jnp.concatenate([v0[None], v[:-1]]) + drive
        return IntegratorStep(v=v, railed=(v_free < lo) | (v_free > hi))

    # -- reset noise ----------------------------------------------------------------------

    def ktc_noise_rms(self):
        """sqrt(kT/C) in V: the sampled noise a reset leaves on the node."""
        return jnp.sqrt(BOLTZMANN * self.temperature_k / self.c_farad)

    def reset_noise(self, *, key):
        """One draw of the kT/C noise in V (shape of the block's fields)."""
        rms = self.ktc_noise_rms()
        return rms * jax.random.normal(key, jnp.shape(rms))

    # -- Block interface ------------------------------------------------------------------

    def bias_currents(self):
        return jnp.ravel(self.i_bias_amp)

    def mismatch_from(self, normals, process):
        """A relative error of C (every integrator's gain), area C / process.c_density.

        The amplifier's offset is not modelled: with current inputs it only shifts the
        node's level, which the angle map absorbs into V_0.
        """
        area = self.c_farad / process.c_density
        factor = process.capacitor_factor(normals, jnp.shape(self.c_farad), area)
        return self.replace(c_farad=self.c_farad * factor)
