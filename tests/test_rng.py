"""Thermal-noise RNG and analog shift register: statistics against closed forms and scipy."""

import itertools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.stats
from conftest import assert_close

import analog  # noqa: F401  (x64 on)
from analog import (
    BOLTZMANN,
    UM,
    AnalogShiftRegister,
    Process,
    RegisterState,
    ThermalNoiseRNG,
    droop_rate_from_leakage,
    thermal_voltage,
)

PROCESS = Process.thesis()


def rng_with_correlation(rho, **overrides):
    """The thesis RNG sampled so that successive noise samples correlate by ``rho``."""
    base = ThermalNoiseRNG.thesis()
    period = -math.log(rho) / (2 * math.pi * float(base.bandwidth_hz))
    return base.replace(sample_period_s=period, **overrides)


def pooled_autocorrelation(x, lag):
    """Correlation coefficient of x[t] and x[t + lag], pooled over the columns of x (n, M)."""
    x = np.asarray(x, dtype=float)
    x = x - x.mean(axis=0)
    return float(np.sum(x[:-lag] * x[lag:]) / np.sum(x * x) * len(x) / (len(x) - lag))


# -- ThermalNoiseRNG: closed forms ---------------------------------------------------------


def test_thesis_rng_closed_forms():
    rng = ThermalNoiseRNG.thesis(v_offset=jnp.linspace(-0.3, 0.3, 8))
    sigma = 5000.0 * math.sqrt(4 * BOLTZMANN * 300.0 * 1e6 * (math.pi / 2) * 100e3)
    assert_close(rng.sigma_v(), sigma)
    assert 0.1 < sigma < 0.5  # "a few hundred mV" at the comparator
    assert_close(rng.p_one(), scipy.stats.norm.sf(np.linspace(-0.3, 0.3, 8) / sigma))
    assert_close(rng.correlation(), math.exp(-2 * math.pi))
    assert rng.n_bits == 8


def test_mean_and_variance_match_enumeration_of_all_bit_patterns():
    # Brute force over the 2^M patterns with their probabilities (independent bits).
    units = jnp.array([3e-9, 5e-9, 7e-9, 11e-9, 13e-9, 17e-9])
    rng = ThermalNoiseRNG.thesis(dac_unit_a=units, v_offset=jnp.linspace(-0.2, 0.25, 6))
    p = np.asarray(rng.p_one())
    patterns = np.array(list(itertools.product([0, 1], repeat=6)), dtype=float)
    prob = np.prod(np.where(patterns == 1, p, 1 - p), axis=1)
    values = patterns @ np.asarray(units)
    mean = np.sum(prob * values)
    assert_close(rng.mean(), mean)
    assert_close(rng.variance(), np.sum(prob * (values - mean) ** 2))


# -- ThermalNoiseRNG: Monte Carlo statistics -----------------------------------------------


def test_empirical_p_matches_phi(key):
    n = 20000
    rng = ThermalNoiseRNG.thesis(v_offset=jnp.linspace(-0.3, 0.3, 8))
    bits = np.asarray(rng.bits(n, key=key))
    assert bits.shape == (n, 8) and set(np.unique(bits)) <= {0, 1}
    p = np.asarray(rng.p_one())
    # Binomial standard error; rho = 0.0019 inflates it by a negligible 1 + O(rho).
    assert np.all(np.abs(bits.mean(axis=0) - p) < 5 * np.sqrt(p * (1 - p) / n))


def test_voltages_are_stationary_ar1(key):
    rng = rng_with_correlation(0.7)
    v = np.asarray(rng.voltages(20000, key=key))
    sd = math.sqrt(2 / v.size)  # relative sd of a variance estimate, about 0.3 %
    assert_close(v.var(axis=0).mean(), rng.sigma_v() ** 2, rtol=5 * sd * 3)
    for lag in (1, 2, 3):
        # sd of a pooled lag correlation ~ sqrt((1 + rho^2) / (1 - rho^2) / (n M)) ~ 0.004
        assert abs(pooled_autocorrelation(v, lag) - 0.7**lag) < 0.02


def test_bit_autocorrelation_is_arcsine_law(key):
    # For p = 1/2, sign(z_t) and sign(z_(t+k)) of a Gaussian pair with correlation r have
    # correlation (2/pi) arcsin(r) (Van Vleck); here r = rho^k.
    rng = rng_with_correlation(0.8)
    bits = rng.bits(20000, key=key)
    for lag in (1, 2, 4):
        expected = 2 / math.pi * math.asin(0.8**lag)
        # pooled over 8 sources x 20000 samples: sd ~ 0.006
        assert abs(pooled_autocorrelation(bits, lag) - expected) < 0.03


def test_longer_run_extends_a_shorter_one(key):
    rng = rng_with_correlation(0.5)
    assert_close(rng.bits(20000, key=key)[:50], rng.bits(50, key=key), rtol=0)
    assert_close(rng.voltages(20000, key=key)[:50], rng.voltages(50, key=key))


def test_dac_output_mean_and_variance(key):
    n = 20000
    units = 1e-9 * jnp.array([8.0, 9.0, 10.0, 10.0, 11.0, 12.0, 9.5, 10.5])
    rng = ThermalNoiseRNG.thesis(dac_unit_a=units, v_offset=jnp.linspace(-0.2, 0.2, 8))
    s = np.asarray(rng.sample(n, key=key))
    mean, var = float(rng.mean()), float(rng.variance())
    assert abs(s.mean() - mean) < 5 * math.sqrt(var / n)
    # Relative sd of a variance estimate is sqrt((2 + excess kurtosis) / n) <= sqrt(2 / n).
    assert_close(s.var(), var, rtol=5 * math.sqrt(2 / n))
    z = np.asarray(rng.standardize(jnp.asarray(s)))
    assert abs(z.mean()) < 5 / math.sqrt(n) and abs(z.var() - 1) < 5 * math.sqrt(2 / n)
    assert_close(rng.standardize(rng.mean()), 0.0, atol=1e-12)


def test_equal_units_give_the_exact_binomial_pmf(key):
    # With equal units the output is w Binomial(M, p): a chi-square goodness-of-fit test
    # against the exact pmf (the right reference for a discrete sum, unlike a normal test).
    n, m, unit = 20000, 8, 10e-9
    rng = ThermalNoiseRNG.thesis(v_offset=0.1)
    p = float(rng.p_one()[0])
    counts = np.rint(np.asarray(rng.sample(n, key=key)) / unit).astype(int)
    observed = np.bincount(counts, minlength=m + 1)
    expected = n * scipy.stats.binom.pmf(np.arange(m + 1), m, p)
    # Pool the sparse tail cells so that every expected count is >= 5.
    keep = expected >= 5
    obs = np.append(observed[keep], observed[~keep].sum())
    exp = np.append(expected[keep], expected[~keep].sum())
    if exp[-1] == 0:
        obs, exp = obs[:-1], exp[:-1]
    assert scipy.stats.chisquare(obs, exp).pvalue > 1e-3


@pytest.mark.parametrize("m", [4, 16, 64])
def test_skew_and_kurtosis_approach_normal(key, m):
    # Reference: scipy's binomial moments; skew (1-2p)/sqrt(Mp(1-p)) and excess kurtosis
    # (1-6p(1-p))/(Mp(1-p)) fall as 1/sqrt(M) and 1/M towards the normal's 0, 0.
    n = 20000
    rng = ThermalNoiseRNG.thesis(dac_unit_a=jnp.full(m, 10e-9), v_offset=0.15)
    p = float(rng.p_one()[0])
    s = np.asarray(rng.sample(n, key=key))
    _, _, skew, kurt = scipy.stats.binom.stats(m, p, moments="mvsk")
    # Standard errors of sample skew and excess kurtosis: sqrt(6/n), sqrt(24/n); 5 sd.
    assert abs(scipy.stats.skew(s) - skew) < 5 * math.sqrt(6 / n)
    assert abs(scipy.stats.kurtosis(s) - kurt) < 5 * math.sqrt(24 / n)
    if m == 64:
        assert abs(scipy.stats.skew(s)) < 0.15 and abs(scipy.stats.kurtosis(s)) < 0.15


# -- ThermalNoiseRNG: transformations ------------------------------------------------------


def test_rng_jit_and_vmap(key):
    rng = ThermalNoiseRNG.thesis()
    eager = rng.sample(500, key=key)
    assert_close(jax.jit(lambda r, k: r.sample(500, key=k))(rng, key), eager)
    keys = jax.random.split(key, 3)
    # A Monte Carlo batch of mismatched instances under vmap equals instance by instance.
    batch = jax.vmap(lambda k: rng.mismatch(PROCESS, key=k))(keys)
    batched = jax.vmap(lambda r, k: r.sample(500, key=k))(batch, keys)
    for i, k in enumerate(keys):
        one = jax.tree.map(lambda x, i=i: x[i], batch)
        assert_close(batched[i], one.sample(500, key=k), rtol=1e-12)


def test_rng_grad(key):
    rng = ThermalNoiseRNG.thesis(v_offset=jnp.linspace(-0.1, 0.1, 8))

    def mean_sample(units):
        return jnp.mean(rng.replace(dac_unit_a=units).sample(500, key=key))

    g = jax.grad(mean_sample)(rng.dac_unit_a)
    # The output is linear in the units: the gradient is each bit's empirical frequency.
    assert_close(g, jnp.mean(jnp.asarray(rng.bits(500, key=key), dtype=float), axis=0))
    h = 1e-11
    e0 = jnp.zeros(8).at[0].set(h)
    fd = (mean_sample(rng.dac_unit_a + e0) - mean_sample(rng.dac_unit_a - e0)) / (2 * h)
    assert_close(g[0], fd, rtol=1e-6)
    # The closed-form mean is smooth in the offsets and the noise parameters.
    mean_of = lambda v: rng.replace(v_offset=v).mean()  # noqa: E731
    gv = jax.grad(mean_of)(rng.v_offset)
    d = jnp.zeros(8).at[3].set(1e-6)
    assert_close(gv[3], (mean_of(rng.v_offset + d) - mean_of(rng.v_offset - d)) / 2e-6, rtol=1e-6)


# -- ThermalNoiseRNG: mismatch and bias ----------------------------------------------------


def test_comparator_offset_sigma_scales_as_inverse_sqrt_area(key):
    rng = ThermalNoiseRNG.thesis()
    areas_um2 = np.array([1.0, 4.0, 16.0, 64.0])
    sigmas = []
    for i, area in enumerate(areas_um2):
        side = math.sqrt(area) * UM
        r = rng.replace(comparator_w_m=side, comparator_l_m=side)
        keys = jax.random.split(jax.random.fold_in(key, i), 2000)
        offsets = jax.vmap(lambda k, r=r: r.mismatch(PROCESS, key=k).v_offset)(keys)
        sigmas.append(float(jnp.std(offsets)))
    sigmas = np.array(sigmas)
    slope, _ = np.polyfit(np.log(areas_um2), np.log(sigmas), 1)
    # 16000 draws per area: sigma to 0.6 %, the slope to ~0.005.
    assert abs(slope + 0.5) < 0.02
    # A pair's offset is the difference of two thresholds: A_VT / sqrt(W L).
    assert_close(sigmas, float(PROCESS.a_vt) / (np.sqrt(areas_um2) * UM), rtol=0.03)


def test_dac_unit_mismatch_matches_the_weak_inversion_factor(key):
    rng = ThermalNoiseRNG.thesis()
    keys = jax.random.split(key, 2000)
    units = jax.vmap(lambda k: rng.mismatch(PROCESS, key=k).dac_unit_a)(keys) / 10e-9
    area = float(rng.dac_w_m * rng.dac_l_m)
    s = 0.7 * float(PROCESS.a_vt) / math.sqrt(2 * area) / float(thermal_voltage(300.0))
    sb = float(PROCESS.a_beta) / math.sqrt(2 * area)
    # exp(s Z) (1 + sb Z'): mean e^(s^2/2), variance e^(2 s^2)(1 + sb^2) - e^(s^2).
    sd = math.sqrt(math.exp(2 * s * s) * (1 + sb * sb) - math.exp(s * s))
    assert_close(jnp.std(units), sd, rtol=0.03)  # 16000 draws: 0.6 % sd
    assert_close(jnp.mean(units), math.exp(s * s / 2), rtol=5 * sd / math.sqrt(16000))


def test_rng_bias_currents():
    rng = ThermalNoiseRNG.thesis()
    bias = rng.bias_currents()
    assert bias.shape == (24,)
    assert_close(jnp.sum(bias), 8 * (300e-9 + 100e-9) + 80e-9)


@pytest.mark.parametrize(
    ("change", "name"),
    [
        (dict(dac_unit_a=jnp.array(1e-8)), "dac_unit_a"),
        (dict(dac_unit_a=jnp.zeros(0)), "dac_unit_a"),
        (dict(dac_unit_a=jnp.array([1e-8, -1e-8])), "dac_unit_a"),
        (dict(resistance_ohm=0.0), "resistance_ohm"),
        (dict(resistance_ohm=jnp.inf), "resistance_ohm"),
        (dict(gain=-5.0), "gain"),
        (dict(bandwidth_hz=jnp.nan), "bandwidth_hz"),
        (dict(sample_period_s=0.0), "sample_period_s"),
        (dict(i_bias_amp=-1e-9), "i_bias_amp"),
        (dict(i_bias_comparator=0.0), "i_bias_comparator"),
        (dict(v_offset=jnp.nan), "v_offset"),
        (dict(v_offset=jnp.zeros(3)), "v_offset"),
        (dict(temperature_k=0.0), "temperature_k"),
        (dict(kappa=1.2), "kappa"),
        (dict(comparator_w_m=0.0), "comparator_w_m"),
        (dict(dac_l_m=-1e-6), "dac_l_m"),
    ],
)
def test_rng_bad_parameters_raise(change, name):
    with pytest.raises(ValueError, match=name):
        ThermalNoiseRNG.thesis(**change)


@pytest.mark.parametrize("n", [0, -3, 2.0, True])
def test_rng_bad_count_raises(key, n):
    with pytest.raises(ValueError, match="n must be"):
        ThermalNoiseRNG.thesis().bits(n, key=key)


# -- AnalogShiftRegister -------------------------------------------------------------------

QUIET = 1.0  # F: kT/C noise of 64 pV, 2e-9 of the stored current, for deterministic checks


def test_droop_and_transfer_gain_follow_the_timing_model(key):
    reg = AnalogShiftRegister.thesis(
        n_stages=6, c_hold_farad=QUIET, droop_rate_per_s=1e4, transfer_gain=0.97
    )
    values = 1e-9 * jnp.arange(1.0, 7.0)
    k = np.arange(6)
    # Stage k is read at k T after k transfers: v_k g^k exp(-r k T).
    expected = np.asarray(values) * 0.97**k * np.exp(-1e4 * k * 10e-6)
    assert_close(reg.shift_out(values, key=key), expected, rtol=1e-7)
    assert_close(reg.gain_profile(), 0.97**k * np.exp(-1e4 * k * 10e-6))


def test_per_stage_parameters(key):
    g = jnp.array([0.9, 1.1, 0.95, 1.05])
    r = jnp.array([1e3, 2e3, 3e3, 4e3])
    reg = AnalogShiftRegister.thesis(
        n_stages=4, c_hold_farad=QUIET, droop_rate_per_s=r, transfer_gain=g
    )
    # Reference by hand: value k is held T in stages k..1 and copied into stages k-1..0.
    t = 10e-6
    expected = [
        math.prod(float(g[s]) for s in range(k))
        * math.exp(-sum(float(r[s]) for s in range(1, k + 1)) * t)
        for k in range(4)
    ]
    assert_close(reg.gain_profile(), expected)
    assert_close(reg.shift_out(jnp.ones(4), key=key), expected, rtol=1e-7)


def test_state_in_state_out(key):
    reg = AnalogShiftRegister.thesis(n_stages=3)
    k_load, k_shift = jax.random.split(key)
    state = reg.load(jnp.array([1e-9, 2e-9, 3e-9]), key=k_load)
    assert isinstance(state, RegisterState) and int(state.step) == 0
    outs = []
    for i in range(3):
        out, state = reg.shift(state, key=jax.random.fold_in(k_shift, i))
        outs.append(out)
    assert int(state.step) == 3
    assert_close(state.values, jnp.zeros(3), rtol=0)  # emptied
    assert_close(jnp.stack(outs), reg.shift_out(jnp.array([1e-9, 2e-9, 3e-9]), key=key))


def test_ktc_noise_of_each_output(key):
    c = 5e-15  # small, so the effect is large: 0.91 mV, 2.5 % of the current per sampling
    reg = AnalogShiftRegister.thesis(c_hold_farad=c, droop_rate_per_s=0.0)
    n = 10000
    logs = np.log(
        np.asarray(jax.vmap(lambda k: reg.shift_out(jnp.ones(8), key=k))(jax.random.split(key, n)))
    )
    # Reference: k + 1 independent samplings, each exp(kappa dV / U_T), dV ~ N(0, kT/C).
    per_sampling = 0.7 / float(thermal_voltage(300.0)) * math.sqrt(BOLTZMANN * 300.0 / c)
    expected = per_sampling * np.sqrt(np.arange(1, 9))
    assert_close(reg.log_noise_std(), expected)
    assert_close(logs.std(axis=0), expected, rtol=5 / math.sqrt(2 * n))  # 3.5 %
    assert np.all(np.abs(logs.mean(axis=0)) < 5 * expected / math.sqrt(n))


def test_sequence_is_rng_samples_shifted_out(key):
    reg, rng = AnalogShiftRegister.thesis(), ThermalNoiseRNG.thesis()
    k_rng, k_reg = jax.random.split(key)
    assert_close(reg.sequence(rng, key=key), reg.shift_out(rng.sample(8, key=k_rng), key=k_reg))
    many = reg.sequence(rng, key=key, n_sequences=4000)
    assert many.shape == (4000, 8)
    # The level statistics are the RNG's (droop and kT/C change them by < 1 %).
    assert_close(
        jnp.mean(many), rng.mean(), rtol=5 * float(jnp.sqrt(rng.variance() / 32000)) / 40e-9
    )
    assert_close(jnp.var(many), rng.variance(), rtol=0.05)


def test_waveform_is_piecewise_constant():
    reg = AnalogShiftRegister.thesis(n_stages=4)
    outputs = jnp.array([1.0, 2.0, 3.0, 4.0])
    t = (jnp.arange(4.0) + 0.5) * 10e-6
    assert_close(reg.waveform(outputs, t), outputs, rtol=0)
    assert_close(
        reg.waveform(outputs, jnp.array([0.0, 9.99e-6, 10.01e-6])), jnp.array([1.0, 1.0, 2.0])
    )
    assert_close(reg.waveform(outputs, jnp.array([-1e-9, 40.01e-6, 1.0])), jnp.zeros(3), rtol=0)
    batch = jnp.stack([outputs, 2 * outputs])
    assert reg.waveform(batch, t).shape == (2, 4)
    assert_close(reg.waveform(batch, t)[1], 2 * outputs)


def test_duty_cycles(key):
    reg, rng = AnalogShiftRegister.thesis(), ThermalNoiseRNG.thesis()
    full_scale = 15e-9  # about 1 sd of the RNG: many commands saturate
    duty, n_sat = reg.duty_cycles(rng, rng, full_scale, key=key)
    assert duty.shape == (8, 2)
    assert bool(jnp.all(jnp.abs(duty) <= 1.0))
    k_left, k_right = jax.random.split(key)
    raw = jnp.stack([reg.sequence(rng, key=k_left), reg.sequence(rng, key=k_right)], axis=-1)
    raw = (raw - rng.mean()) / full_scale
    assert int(n_sat) == int(jnp.sum(jnp.abs(raw) > 1))
    assert_close(duty, jnp.clip(raw, -1, 1))
    # Over many draws P(|k - 4| 10 nA > 15 nA) = P(k <= 2 or k >= 6) of the commands
    # saturate (about 29 %, the binomial's lattice version of P(|Z| > 1) = 32 %).
    many = reg.sequence(rng, key=key, n_sequences=4000)
    frac = float(jnp.mean(jnp.abs(many - rng.mean()) > full_scale))
    expected = 2 * scipy.stats.binom.cdf(2, 8, 0.5)
    assert abs(frac - expected) < 5 * math.sqrt(expected * (1 - expected) / 32000)
    # The two motors draw independent commands.
    assert not np.allclose(duty[:, 0], duty[:, 1])


def test_register_jit_vmap_and_grad(key):
    reg, rng = AnalogShiftRegister.thesis(droop_rate_per_s=2e3), ThermalNoiseRNG.thesis()
    eager = reg.sequence(rng, key=key)
    assert_close(jax.jit(lambda g, k, r: g.sequence(r, key=k))(reg, key, rng), eager)
    keys = jax.random.split(key, 3)
    assert_close(
        jax.vmap(lambda k: reg.sequence(rng, key=k))(keys),
        jnp.stack([reg.sequence(rng, key=k) for k in keys]),
    )

    def mean_out(rate, gain):
        held = reg.replace(droop_rate_per_s=rate, transfer_gain=gain)
        return jnp.mean(held.sequence(rng, key=key))

    g_rate, g_gain = jax.grad(mean_out, argnums=(0, 1))(2e3, 1.0)
    h_r, h_g = 1e-2, 1e-7
    assert_close(
        g_rate, (mean_out(2e3 + h_r, 1.0) - mean_out(2e3 - h_r, 1.0)) / (2 * h_r), rtol=1e-6
    )
    assert_close(
        g_gain, (mean_out(2e3, 1.0 + h_g) - mean_out(2e3, 1.0 - h_g)) / (2 * h_g), rtol=1e-6
    )


def test_register_mismatch(key):
    reg = AnalogShiftRegister.thesis()
    batch = jax.vmap(lambda k: reg.mismatch(PROCESS, key=k))(jax.random.split(key, 2000))
    assert batch.transfer_gain.shape == (2000, 8)
    area = float(reg.w_m * reg.l_m)
    s = 0.7 * float(PROCESS.a_vt) / math.sqrt(2 * area) / float(thermal_voltage(300.0))
    # Ratio of two independent weak-inversion factors: ln-sd ~ sqrt(2) s (current-factor
    # term 0.1 % here is negligible against 2 %).
    assert_close(jnp.std(jnp.log(batch.transfer_gain)), math.sqrt(2) * s, rtol=0.05)
    c_area = 0.5e-12 / float(PROCESS.c_density)
    assert_close(jnp.std(batch.c_hold_farad / 0.5e-12), float(PROCESS.sigma_cap(c_area)), rtol=0.03)


def test_register_bias_and_leakage_droop():
    reg = AnalogShiftRegister.thesis()
    assert_close(reg.bias_currents(), jnp.full(8, 100e-9))
    # Leakage I on C moves the gate at I/C; I = I_s exp(kappa V / U_T) then decays at
    # kappa I / (C U_T). Checked on the numerical slope of ln I(t).
    u_t = float(thermal_voltage(300.0))
    ln_i = lambda t: 0.7 * (1.0 - 10e-15 * t / 0.5e-12) / u_t  # noqa: E731
    slope = (ln_i(1e-3) - ln_i(0.0)) / 1e-3
    assert_close(droop_rate_from_leakage(10e-15, 0.5e-12, 0.7, 300.0), -slope, rtol=1e-9)


@pytest.mark.parametrize(
    ("change", "name"),
    [
        (dict(n_stages=0), "n_stages"),
        (dict(step_period_s=0.0), "step_period_s"),
        (dict(c_hold_farad=-1e-12), "c_hold_farad"),
        (dict(c_hold_farad=jnp.ones(3) * 1e-12), "c_hold_farad"),
        (dict(i_bias_buffer=jnp.nan), "i_bias_buffer"),
        (dict(droop_rate_per_s=-1.0), "droop_rate_per_s"),
        (dict(transfer_gain=0.0), "transfer_gain"),
        (dict(transfer_gain=jnp.ones(9)), "transfer_gain"),
        (dict(kappa=0.0), "kappa"),
        (dict(temperature_k=-300.0), "temperature_k"),
        (dict(w_m=0.0), "w_m"),
    ],
)
def test_register_bad_parameters_raise(change, name):
    with pytest.raises(ValueError, match=name):
        AnalogShiftRegister.thesis(**change)


def test_register_bad_calls_raise(key):
    reg, rng = AnalogShiftRegister.thesis(), ThermalNoiseRNG.thesis()
    with pytest.raises(ValueError, match="values"):
        reg.load(jnp.ones(7), key=key)
    with pytest.raises(ValueError, match="values"):
        reg.load(-jnp.ones(8), key=key)
    with pytest.raises(ValueError, match="n_sequences"):
        reg.sequence(rng, key=key, n_sequences=0)
    with pytest.raises(ValueError, match="outputs"):
        reg.waveform(jnp.ones(3), 0.0)
    with pytest.raises(ValueError, match="full_scale_a"):
        reg.duty_cycles(rng, rng, 0.0, key=key)
    with pytest.raises(ValueError, match="i_leak_a"):
        droop_rate_from_leakage(-1e-15, 1e-12, 0.7, 300.0)
