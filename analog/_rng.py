"""Thermal-noise random number generator and analog shift register (thesis 5.3.1).

The randomized receding-horizon controller samples random piecewise-constant motor
commands. The thesis builds them from compact Bernoulli true-RNGs (amplified thermal noise
against a comparator), several combined by a DAC into an approximately Gaussian value, and
two parallel-to-serial analog shift registers of length N, one per motor, that play the
values out one per step period T.

:class:`ThermalNoiseRNG` — each of M bit sources amplifies a resistor's thermal noise (one-
sided density 4kTR) by ``gain`` through a first-order low-pass of -3 dB frequency f_c, whose
noise bandwidth is (pi/2) f_c, so the comparator sees a Gaussian of rms

    sigma_v = gain sqrt(4 k T R (pi/2) f_c)

and outputs 1 while it exceeds the comparator's offset: p = P(bit = 1) = Phi(-V_os/sigma_v).
Sampled every T_s, the first-order (Ornstein-Uhlenbeck) noise has correlation
rho = exp(-2 pi f_c T_s) between successive samples. A unary DAC sums unit currents w_i of
the one-bits: each output has mean sum(w_i p_i) and variance sum(w_i^2 p_i (1 - p_i)) (the
sources are independent; successive outputs correlate only through rho). With equal units
the output is w Binomial(M, p), Gaussian as M grows; binary weights 2^i would instead give
a uniform distribution, which is why the DAC is unary.

:class:`AnalogShiftRegister` — N sample-and-hold stages storing currents on the gates of
weak-inversion memory devices (hold capacitors C). Every sampling leaves kT/C noise dV on
the gate, which multiplies the stored current by exp(kappa dV / U_T); a held value droops as
exp(-r t) (a leakage I_leak on C gives r = kappa I_leak / (C U_T)); every shift multiplies it
by the transfer gain g (ideally 1).
"""

import functools
from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.special import ndtr

from analog._block import Block, field_array
from analog._checks import (
    check_finite,
    check_nonnegative,
    check_positive_finite,
    check_range,
)
from analog._constants import BOLTZMANN, ROOM_TEMPERATURE, thermal_voltage
from analog._diffpair import THESIS_DEVICE
from analog._noise import ktc_noise, thermal_noise_psd_voltage
from analog._process import Process


def _check_count(name, n):
    if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 1:
        raise ValueError(f"{name} must be a positive Python int (static under jit); got {n!r}")


def _check_broadcasts(name, value, shape):
    try:
        ok = jnp.broadcast_shapes(jnp.shape(value), shape) == tuple(shape)
    except ValueError:
        ok = False
    if not ok:
        raise ValueError(
            f"{name} must be a scalar or broadcast to shape {tuple(shape)}; "
            f"got shape {jnp.shape(value)}"
        )


@functools.partial(jax.jit, static_argnums=(1, 2))
def _unit_ar1(key, n, m, rho, innovation):
    """(n, m) stationary unit-variance AR(1) sequences; innovation t from fold_in(key, t)."""
    e = jax.vmap(lambda t: jax.random.normal(jax.random.fold_in(key, t), (m,)))(jnp.arange(n))

    def step(z, e_t):
        z = rho * z + innovation * e_t
        return z, z

    _, rest = jax.lax.scan(step, e[0], e[1:])
    return jnp.concatenate([e[:1], rest], axis=0)


class ThermalNoiseRNG(Block):
    """M Bernoulli thermal-noise bit sources summed by a unary current DAC (thesis 5.3.1).

    Bit source i: a resistor's thermal noise, amplified (AC-coupled, so the amplifier's own
    offset is blocked) through a first-order low-pass, compared every ``sample_period_s``
    with the comparator's offset V_os,i; bit = 1 while the amplified noise exceeds V_os,i.
    The amplifier's input noise and the resistor's flicker noise are neglected against the
    resistor's thermal noise; the M sources are independent.

    Attributes:
        dac_unit_a: (M,) DAC unit currents w_i in A (M = ``n_bits``, the shape sets it).
        resistance_ohm: noise resistor R in Ohm.
        gain: amplifier voltage gain in V/V.
        bandwidth_hz: amplifier -3 dB frequency f_c in Hz (first-order roll-off).
        sample_period_s: comparator sampling period T_s in s.
        i_bias_amp: bias current of one bit source's amplifier in A.
        i_bias_comparator: bias current of one comparator in A.
        v_offset: comparator offset(s) V_os in V, scalar or (M,); nonzero makes p != 1/2.
        temperature_k: temperature in K.
        kappa: gate coupling of the DAC's unit devices (sets their current mismatch).
        comparator_w_m, comparator_l_m: comparator input-pair device size in m.
        dac_w_m, dac_l_m: DAC unit device size in m.

    >>> rng = ThermalNoiseRNG.thesis()
    >>> round(float(rng.sigma_v()), 4), float(rng.p_one()[0]), rng.n_bits
    (0.2551, 0.5, 8)
    >>> round(float(rng.mean()) * 1e9, 3), round(float(jnp.sqrt(rng.variance())) * 1e9, 3)
    (40.0, 14.142)
    """

    dac_unit_a: jax.Array = field_array()
    resistance_ohm: jax.Array = field_array()
    gain: jax.Array = field_array()
    bandwidth_hz: jax.Array = field_array()
    sample_period_s: jax.Array = field_array()
    i_bias_amp: jax.Array = field_array()
    i_bias_comparator: jax.Array = field_array()
    v_offset: jax.Array = field_array(default=0.0)
    temperature_k: jax.Array = field_array(default=ROOM_TEMPERATURE)
    kappa: jax.Array = field_array(default=0.7)
    comparator_w_m: jax.Array = field_array(default=THESIS_DEVICE)
    comparator_l_m: jax.Array = field_array(default=THESIS_DEVICE)
    dac_w_m: jax.Array = field_array(default=THESIS_DEVICE)
    dac_l_m: jax.Array = field_array(default=THESIS_DEVICE)

    def __check_init__(self):
        if jnp.ndim(self.dac_unit_a) != 1 or jnp.size(self.dac_unit_a) < 1:
            raise ValueError(
                "dac_unit_a must have shape (M,), one unit current (A) per bit, M >= 1; "
                f"got shape {jnp.shape(self.dac_unit_a)}"
            )
        check_positive_finite("dac_unit_a", self.dac_unit_a, "A")
        check_positive_finite("resistance_ohm", self.resistance_ohm, "Ohm")
        check_positive_finite("gain", self.gain, "V/V")
        check_positive_finite("bandwidth_hz", self.bandwidth_hz, "Hz")
        check_positive_finite("sample_period_s", self.sample_period_s, "s")
        check_positive_finite("i_bias_amp", self.i_bias_amp, "A")
        check_positive_finite("i_bias_comparator", self.i_bias_comparator, "A")
        check_finite("v_offset", self.v_offset, "V")
        _check_broadcasts("v_offset", self.v_offset, (self.n_bits,))
        check_positive_finite("temperature_k", self.temperature_k, "K")
        check_range("kappa", self.kappa, 0.0, 1.0)
        for name in ("comparator_w_m", "comparator_l_m", "dac_w_m", "dac_l_m"):
            check_positive_finite(name, getattr(self, name), "m")

    @classmethod
    def thesis(cls, **overrides):
        """An illustrative design (the thesis gives no circuit values for the RNG).

        R = 1 MOhm (128.7 nV/sqrt(Hz) at 300 K), f_c = 100 kHz, gain 5000 (74 dB, e.g. three
        stages of 25 dB) give sigma_v = 255 mV at the comparator; sampled every 10 us (one
        value per shift-register step) the correlation is exp(-2 pi) = 0.0019. M = 8 unary
        units of 10 nA: mean 40 nA, rms 14.1 nA at p = 1/2. 300 nA per amplifier and 100 nA
        per comparator.
        """
        params = dict(
            dac_unit_a=jnp.full(8, 10e-9),
            resistance_ohm=1e6,
            gain=5000.0,
            bandwidth_hz=100e3,
            sample_period_s=10e-6,
            i_bias_amp=300e-9,
            i_bias_comparator=100e-9,
        )
        params.update(overrides)
        return cls(**params)

    @property
    def n_bits(self):
        """M, the number of bit sources the DAC combines (static: a shape)."""
        return jnp.shape(self.dac_unit_a)[-1]

    def noise_bandwidth_hz(self):
        """(pi/2) f_c: the noise bandwidth of the first-order amplifier, in Hz."""
        return 0.5 * jnp.pi * self.bandwidth_hz

    def sigma_v(self):
        """sigma_v = gain sqrt(4kTR (pi/2) f_c): rms amplified noise at the comparator, V."""
        density = thermal_noise_psd_voltage(self.resistance_ohm, self.temperature_k)
        return self.gain * jnp.sqrt(density * self.noise_bandwidth_hz())

    def _offsets(self):
        return jnp.broadcast_to(self.v_offset, (self.n_bits,))

    def p_one(self):
        """P(bit = 1) = Phi(-V_os / sigma_v) of each source, shape (M,)."""
        return ndtr(-self._offsets() / self.sigma_v())

    def correlation(self):
        """rho = exp(-2 pi f_c T_s): correlation of successive noise samples (first order)."""
        return jnp.exp(-2.0 * jnp.pi * self.bandwidth_hz * self.sample_period_s)

    def voltages(self, n, *, key):
        """n samples of the M amplified noise voltages at the comparators, (n, M) in V.

        Each source is a stationary AR(1) Gaussian sequence: z_0 ~ N(0, 1),
        z_t = rho z_(t-1) + sqrt(1 - rho^2) e_t, scaled by sigma_v — the Ornstein-Uhlenbeck
        process of first-order filtered white noise, sampled exactly. The innovation e_t is
        drawn from ``fold_in(key, t)``, so a longer run extends a shorter one.
        """
        _check_count("n", n)
        x = 2.0 * jnp.pi * self.bandwidth_hz * self.sample_period_s
        innovation = jnp.sqrt(-jnp.expm1(-2.0 * x))  # sqrt(1 - rho^2), accurate as rho -> 1
        return self.sigma_v() * _unit_ar1(key, n, self.n_bits, self.correlation(), innovation)

    def bits(self, n, *, key):
        """n samples of the M comparator outputs, (n, M) int32 0/1 (1: noise above V_os)."""
        return (self.voltages(n, key=key) > self._offsets()).astype(jnp.int32)

    def sample(self, n, *, key):
        """n DAC outputs, (n,) in A: the sum of the unit currents of the one-bits.

        Differentiable in ``dac_unit_a``; the bits themselves are discrete (zero gradient in
        the noise parameters: use :meth:`mean` and :meth:`variance` for those).
        """
        return jnp.asarray(self.bits(n, key=key), dtype=float) @ self.dac_unit_a

    def mean(self):
        """Closed-form mean of the DAC output, sum(w_i p_i), in A."""
        return jnp.sum(self.dac_unit_a * self.p_one())

    def variance(self):
        """Closed-form variance of one DAC output, sum(w_i^2 p_i (1 - p_i)), in A^2."""
        p = self.p_one()
        return jnp.sum(self.dac_unit_a**2 * p * (1.0 - p))

    def standardize(self, values):
        """(values - mean) / sqrt(variance): DAC outputs (A) to zero mean, unit variance."""
        return (values - self.mean()) / jnp.sqrt(self.variance())

    def bias_currents(self):
        """One amplifier and one comparator per bit source, then the M DAC unit currents.

        The DAC is current-steering: each unit flows all the time, to the output or to a
        dump node, so the units are drawn from the supply whatever the bits.
        """
        m = self.n_bits
        return jnp.concatenate(
            [
                jnp.broadcast_to(self.i_bias_amp, (m,)),
                jnp.broadcast_to(self.i_bias_comparator, (m,)),
                self.dac_unit_a,
            ]
        )

    def mismatch_from(self, normals, process):
        """Comparator offsets from the input pairs' dV_T; DAC units from their current factor.

        The offset of a pair is the difference of two thresholds, sqrt(2) sigma_VT
        = A_VT / sqrt(W L). The resistor's and amplifier's spread (a few % on sigma_v) are
        not modelled: p depends on them only through V_os / sigma_v.
        """
        shape = (self.n_bits,)
        area = self.comparator_w_m * self.comparator_l_m
        d_offset = jnp.sqrt(2.0) * process.threshold_shift(normals, shape, area)
        factor = process.current_factor(
            normals, shape, self.dac_w_m * self.dac_l_m, self.kappa, self.temperature_k
        )
        return self.replace(
            v_offset=self._offsets() + d_offset, dac_unit_a=self.dac_unit_a * factor
        )


def droop_rate_from_leakage(i_leak_a, c_hold_farad, kappa, temperature_k):
    """Relative droop rate kappa I_leak / (C U_T) in 1/s of a weak-inversion current memory.

    A leakage I_leak moves the hold capacitor's voltage at I_leak / C; the stored current
    I_s exp(kappa V / U_T) then decays as exp(-r t) with this r.

    >>> round(float(droop_rate_from_leakage(10e-15, 0.5e-12, 0.7, 300.0)), 4)
    0.5416
    """
    check_nonnegative("i_leak_a", i_leak_a, "A")
    check_positive_finite("c_hold_farad", c_hold_farad, "F")
    check_range("kappa", kappa, 0.0, 1.0)
    check_positive_finite("temperature_k", temperature_k, "K")
    return kappa * i_leak_a / (c_hold_farad * thermal_voltage(temperature_k))


class RegisterState(NamedTuple):
    """Shift-register state: the N stored currents (A; stage 0 drives the output) and the
    number of shifts done since the load."""

    values: jax.Array
    step: jax.Array


class AnalogShiftRegister(Block):
    """A parallel-to-serial analog shift register of N current sample-and-hold stages.

    Stage s (s = 0 is the output stage) stores a current on the gate of a weak-inversion
    memory device (hold capacitor C_s); a second device on that gate copies the current into
    stage s - 1 when the register shifts, with gain g_s (the mirror ratio, ideally 1); a
    buffer biased at ``i_bias_buffer`` keeps the memory device's drain fixed.

    Timing model. At t = 0 the N stages sample their inputs in parallel (:meth:`load`). The
    output stage is read at t = k T, k = 0..N-1, and its value is the command held over
    [k T, (k + 1) T) (the motor controller latches it at the start of the step). Right
    after each read every stage moves one place towards the output (:meth:`shift`), so the
    value loaded into stage k is read at t = k T, after k transfers (into stages
    k-1, ..., 0) and k T of holding (T in each of stages k, ..., 1):

        out_k = v_k  prod_(s<k) g_s  prod_(1<=s<=k) exp(-r_s T)  exp((kappa/U_T) sum dV)

    with one kT/C draw dV ~ N(0, kT/C_s) for each of the k + 1 samplings (onto stages
    k, k-1, ..., 0). So ln(out_k / v_k) has mean ln(:meth:`gain_profile`) and standard
    deviation :meth:`log_noise_std` = (kappa/U_T) sqrt(kT sum_(s<=k) 1/C_s). The lognormal
    factor's mean exp(var/2) exceeds 1 by a few ppm and is not corrected.

    Attributes:
        n_stages: static; N, the number of stages (steps per sequence).
        step_period_s: step period T in s.
        c_hold_farad: hold capacitance C in F, scalar or (N,).
        i_bias_buffer: bias of one stage's buffer in A.
        droop_rate_per_s: relative decay rate r of a held value in 1/s, scalar or (N,).
        transfer_gain: current gain g of one shift into a stage, scalar or (N,).
        kappa: gate coupling of the memory devices.
        temperature_k: temperature in K.
        w_m, l_m: memory/copy device size in m (sets transfer-gain mismatch).

    >>> reg = AnalogShiftRegister.thesis()
    >>> reg.n_stages, round(float(reg.log_noise_std()[0]) * 1e3, 3)  # per mille
    (8, 2.464)
    """

    n_stages: int = eqx.field(static=True)
    step_period_s: jax.Array = field_array()
    c_hold_farad: jax.Array = field_array()
    i_bias_buffer: jax.Array = field_array()
    droop_rate_per_s: jax.Array = field_array(default=0.0)
    transfer_gain: jax.Array = field_array(default=1.0)
    kappa: jax.Array = field_array(default=0.7)
    temperature_k: jax.Array = field_array(default=ROOM_TEMPERATURE)
    w_m: jax.Array = field_array(default=THESIS_DEVICE)
    l_m: jax.Array = field_array(default=THESIS_DEVICE)

    def __check_init__(self):
        _check_count("n_stages", self.n_stages)
        shape = (self.n_stages,)
        check_positive_finite("step_period_s", self.step_period_s, "s")
        check_positive_finite("c_hold_farad", self.c_hold_farad, "F")
        _check_broadcasts("c_hold_farad", self.c_hold_farad, shape)
        check_positive_finite("i_bias_buffer", self.i_bias_buffer, "A")
        check_nonnegative("droop_rate_per_s", self.droop_rate_per_s, "1/s")
        _check_broadcasts("droop_rate_per_s", self.droop_rate_per_s, shape)
        check_positive_finite("transfer_gain", self.transfer_gain, "A/A")
        _check_broadcasts("transfer_gain", self.transfer_gain, shape)
        check_range("kappa", self.kappa, 0.0, 1.0)
        check_positive_finite("temperature_k", self.temperature_k, "K")
        check_positive_finite("w_m", self.w_m, "m")
        check_positive_finite("l_m", self.l_m, "m")

    @classmethod
    def thesis(cls, **overrides):
        """An illustrative register: N = 8 steps of T = 10 us, 500 fF holds, 10 fA leakage.

        T = 10 us of circuit time is 1 s of world time at the odometry computer's
        tau_scale ~ 1e5 (SPEC 1), so a sequence is an 8 s horizon of 1 s commands. The hold
        capacitor is the memory device's own gate, 500 fF (a 14.4 um square at the
        process's 2400 aF/um^2): 91 uV of kT/C, 0.25 % of the stored current per sampling,
        and about 3 % transfer-gain mismatch per shift. 10 fA of leakage droops 0.54 /s,
        4e-5 over a whole sequence. 100 nA per stage buffer. The thesis gives no values
        for the register.
        """
        c_hold = 0.5e-12
        side = float(jnp.sqrt(c_hold / Process.thesis().c_density))
        params = dict(
            n_stages=8,
            step_period_s=10e-6,
            c_hold_farad=c_hold,
            i_bias_buffer=100e-9,
            droop_rate_per_s=droop_rate_from_leakage(10e-15, c_hold, 0.7, ROOM_TEMPERATURE),
            w_m=side,
            l_m=side,
        )
        params.update(overrides)
        return cls(**params)

    def _per_stage(self, value):
        return jnp.broadcast_to(value, (self.n_stages,))

    def _kt_over_c_factor(self, c_farad, *, key):
        """exp(kappa dV / U_T) for fresh kT/C draws dV on capacitors ``c_farad``."""
        dv = ktc_noise(key, c_farad, self.temperature_k)
        return jnp.exp(self.kappa * dv / thermal_voltage(self.temperature_k))

    def gain_profile(self):
        """Deterministic factor out_k / v_k of each output (droop and transfer gain), (N,)."""
        g = self._per_stage(self.transfer_gain)
        r = self._per_stage(self.droop_rate_per_s)
        log_g = jnp.concatenate([jnp.zeros(1), jnp.cumsum(jnp.log(g[:-1]))])
        held = jnp.concatenate([jnp.zeros(1), jnp.cumsum(r[1:])]) * self.step_period_s
        return jnp.exp(log_g - held)

    def log_noise_std(self):
        """Standard deviation of ln(out_k / v_k) from the k + 1 kT/C samplings, (N,)."""
        inv_c = jnp.cumsum(1.0 / self._per_stage(self.c_hold_farad))
        return (
            self.kappa
            / thermal_voltage(self.temperature_k)
            * jnp.sqrt(BOLTZMANN * self.temperature_k * inv_c)
        )

    def load(self, values, *, key):
        """Sample N currents (A, >= 0) into the stages in parallel, with kT/C noise.

        ``values[k]`` goes into stage k, read out k steps later.
        """
        if jnp.shape(values) != (self.n_stages,):
            raise ValueError(
                f"values must have shape ({self.n_stages},), one current (A) per stage; "
                f"got shape {jnp.shape(values)}"
            )
        check_nonnegative("values", values, "A (a weak-inversion memory stores I >= 0)")
        c = self._per_stage(self.c_hold_farad)
        stored = jnp.asarray(values, dtype=float) * self._kt_over_c_factor(c, key=key)
        return RegisterState(values=stored, step=jnp.asarray(0))

    def shift(self, state, *, key):
        """Read the output stage, then advance one step T: returns (output A, next state).

        Every value droops over the step it was held, exp(-r_s T), and moves from stage s to
        s - 1 with gain g_(s-1) and a fresh kT/C draw; the input-side stage is left empty.
        """
        g = self._per_stage(self.transfer_gain)
        r = self._per_stage(self.droop_rate_per_s)
        c = self._per_stage(self.c_hold_farad)
        held = state.values[1:] * jnp.exp(-r[1:] * self.step_period_s)
        moved = g[:-1] * held * self._kt_over_c_factor(c[:-1], key=key)
        values = jnp.concatenate([moved, jnp.zeros(1)])
        return state.values[0], RegisterState(values=values, step=state.step + 1)

    @eqx.filter_jit
    def shift_out(self, values, *, key):
        """Load ``values`` (N,) and shift them all out: the N outputs (A), read at k T."""
        k_load, k_shift = jax.random.split(key)

        def step(state, k):
            out, state = self.shift(state, key=jax.random.fold_in(k_shift, k))
            return state, out

        _, outputs = jax.lax.scan(step, self.load(values, key=k_load), jnp.arange(self.n_stages))
        return outputs

    def sequence(self, rng, *, key, n_sequences=None):
        """Random piecewise-constant command levels (A): N successive ``rng`` samples shifted
        out, shape (N,), or (n_sequences, N) for that many independent sequences.

        ``rng`` is a :class:`ThermalNoiseRNG`; how its samples reach the stages' inputs is
        outside the model (the load is the first sampling, see the timing model).
        """

        def one(k):
            k_rng, k_reg = jax.random.split(k)
            return self.shift_out(rng.sample(self.n_stages, key=k_rng), key=k_reg)

        if n_sequences is None:
            return one(key)
        _check_count("n_sequences", n_sequences)
        return jax.vmap(one)(jax.random.split(key, n_sequences))

    def waveform(self, outputs, t):
        """The piecewise-constant signal at times t (s): ``outputs[..., k]`` on [kT, (k+1)T).

        Zero outside [0, N T) (no command). The result has shape
        ``outputs.shape[:-1] + t.shape``.
        """
        outputs = jnp.asarray(outputs, dtype=float)
        if jnp.shape(outputs)[-1:] != (self.n_stages,):
            raise ValueError(
                f"outputs must end in the {self.n_stages} stages; got shape {outputs.shape}"
            )
        check_finite("t", t, "s")
        index = jnp.floor(jnp.asarray(t, dtype=float) / self.step_period_s).astype(jnp.int32)
        inside = (index >= 0) & (index < self.n_stages)
        level = jnp.take(outputs, jnp.clip(index, 0, self.n_stages - 1), axis=-1)
        return jnp.where(inside, level, 0.0)

    def duty_cycles(self, rng_left, rng_right, full_scale_a, center_a=None, *, key):
        """Random motor duty cycles from two registers of this design, one per motor.

        u = (out - center) / full_scale, clipped to [-1, 1]; ``center_a`` is a fixed sink
        current (A, scalar or (2,)), by default each RNG's closed-form mean. Returns
        ``(duty, n_saturated)``: duty of shape (N, 2), columns (u_L, u_R), and the number of
        entries that were clipped.

        >>> import jax
        >>> reg, rng = AnalogShiftRegister.thesis(), ThermalNoiseRNG.thesis()
        >>> duty, n_sat = reg.duty_cycles(rng, rng, 40e-9, key=jax.random.key(0))
        >>> duty.shape, int(n_sat)
        ((8, 2), 0)
        """
        check_positive_finite("full_scale_a", full_scale_a, "A")
        if center_a is None:
            center_a = jnp.stack([rng_left.mean(), rng_right.mean()])
        check_finite("center_a", center_a, "A")
        k_left, k_right = jax.random.split(key)
        out = jnp.stack(
            [self.sequence(rng_left, key=k_left), self.sequence(rng_right, key=k_right)], axis=-1
        )
        duty = (out - center_a) / full_scale_a
        n_saturated = jnp.sum(jnp.abs(duty) > 1.0)
        return jnp.clip(duty, -1.0, 1.0), n_saturated

    def bias_currents(self):
        """One buffer bias per stage, (N,) in A."""
        return self._per_stage(self.i_bias_buffer).ravel()

    def mismatch_from(self, normals, process):
        """Per-stage transfer gains from the copy pair's current factors; hold capacitors.

        A transfer's gain is the ratio of the memory and copy devices' weak-inversion
        currents at the same gate voltage (two independent current factors). Hold
        capacitors spread as a MOSCAP of area C / c_density. Leakage is not a matching
        quantity and is left as it is. (A current-copier transfer, where one device both
        samples and replays, would have no such gain term; this model is the mirror.)
        """
        shape = (self.n_stages,)
        area = self.w_m * self.l_m
        copy = process.current_factor(normals, shape, area, self.kappa, self.temperature_k)
        memory = process.current_factor(normals, shape, area, self.kappa, self.temperature_k)
        ratio = copy / memory
        c = self._per_stage(self.c_hold_farad)
        c = c * process.capacitor_factor(normals, shape, c / process.c_density)
        return self.replace(transfer_gain=self.transfer_gain * ratio, c_hold_farad=c)
