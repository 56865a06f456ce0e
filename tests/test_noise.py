"""Noise functions against closed forms, scipy references and Monte Carlo statistics."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.integrate
import scipy.signal
import scipy.stats
from conftest import assert_close

import analog  # noqa: F401  (x64 on)
from analog import (
    BOLTZMANN,
    ELECTRON_CHARGE,
    fit_flicker,
    flicker_noise,
    flicker_psd,
    flicker_rms,
    ktc_noise,
    ktc_noise_rms,
    shot_noise,
    shot_noise_psd,
    thermal_noise_psd_current,
    thermal_noise_psd_voltage,
    white_noise,
)

# -- closed forms --------------------------------------------------------------------------


def test_densities_match_textbook_values():
    assert_close(shot_noise_psd(1e-9), 2 * ELECTRON_CHARGE * 1e-9)
    assert_close(shot_noise_psd(-1e-9), shot_noise_psd(1e-9))
    assert_close(thermal_noise_psd_current(1e-3, 300.0), 4 * BOLTZMANN * 300.0 * 1e-3)
    # 1 kOhm at 300 K: 4.07 nV/sqrt(Hz) (4 sig. figures).
    assert_close(jnp.sqrt(thermal_noise_psd_voltage(1e3, 300.0)), 4.07e-9, rtol=5e-4)
    # G = 1/R gives the Norton equivalent: S_i = S_v / R^2.
    assert_close(
        thermal_noise_psd_current(1e-4, 350.0), thermal_noise_psd_voltage(1e4, 350.0) / 1e8
    )


def test_ktc_value_and_scaling():
    # 1 pF at 300 K is 64.36 uV rms.
    assert_close(ktc_noise_rms(1e-12, 300.0), 64.36e-6, rtol=1e-4)
    c = jnp.array([1e-15, 1e-13, 1e-11])
    assert_close(ktc_noise_rms(c, 300.0), np.sqrt(BOLTZMANN * 300.0 / np.asarray(c)))


def test_ktc_noise_draws_have_the_ktc_variance(key):
    n = 20000
    v = ktc_noise(key, jnp.full(n, 1e-12), 300.0)
    # Sample variance of n normals: relative sd sqrt(2/n) = 1 %; 5 sd.
    assert_close(jnp.var(v), ktc_noise_rms(1e-12, 300.0) ** 2, rtol=5 * math.sqrt(2 / n))


@pytest.mark.parametrize("current_a", [1e-9, 1e-8, 1e-7])
@pytest.mark.parametrize("dt", [1e-6, 1e-4])
def test_shot_noise_variance_is_the_poisson_count(key, current_a, dt):
    n = 20000
    d = shot_noise(key, jnp.full(n, current_a), dt)
    # Reference: the count N ~ Poisson(I dt / q) of carriers, current q N / dt.
    poisson_var = scipy.stats.poisson(current_a * dt / ELECTRON_CHARGE).var()
    expected = poisson_var * ELECTRON_CHARGE**2 / dt**2
    # The same number is the 2qI density through the 1/(2 dt) noise bandwidth.
    assert_close(expected, shot_noise_psd(current_a) / (2 * dt), rtol=1e-9)
    assert abs(float(jnp.mean(d))) < 5 * math.sqrt(expected / n)
    assert_close(jnp.var(d), expected, rtol=5 * math.sqrt(2 / n))


def test_shot_noise_scales_as_current_over_dt(key):
    currents = jnp.array([1e-10, 1e-9, 1e-8, 1e-7])
    dts = jnp.array([1e-6, 1e-5, 1e-4])
    n = 8000
    draws = shot_noise(key, currents[:, None, None], dts[None, :, None] * jnp.ones(n))
    var = np.asarray(jnp.var(draws, axis=-1))
    # log var = log q + log I - log dt: regress both slopes (sd of log var ~ 1.6 %).
    grid_i, grid_dt = np.meshgrid(np.log(currents), np.log(dts), indexing="ij")
    design = np.column_stack([np.ones(var.size), grid_i.ravel(), grid_dt.ravel()])
    (icpt, slope_i, slope_dt), *_ = np.linalg.lstsq(design, np.log(var.ravel()), rcond=None)
    assert abs(slope_i - 1.0) < 0.02 and abs(slope_dt + 1.0) < 0.02
    assert_close(np.exp(icpt), ELECTRON_CHARGE, rtol=0.05)


def test_white_noise_broadcasts_and_is_keyed(key):
    a = white_noise(key, jnp.ones((3, 1)), jnp.array([1.0, 2.0]))
    assert a.shape == (3, 2)
    assert_close(a, white_noise(key, jnp.ones((3, 1)), jnp.array([1.0, 2.0])))
    other = white_noise(jax.random.fold_in(key, 1), jnp.ones((3, 1)), jnp.array([1.0, 2.0]))
    assert not np.allclose(a, other)


# -- flicker noise -------------------------------------------------------------------------

K1, CURRENT, A_EXP = 1e-6, 1e-7, 2.0  # S = 1e-20 / f^b A^2/Hz at b = 1


def test_flicker_psd_closed_form():
    f = jnp.array([1.0, 10.0, 1e3])
    assert_close(flicker_psd(f, K1, CURRENT, A_EXP, 1.0), K1 * CURRENT**2 / f)
    assert_close(flicker_psd(f, K1, -CURRENT, 1.5, 0.8), K1 * CURRENT**1.5 / f**0.8)


@pytest.mark.parametrize("b", [0.5, 1.0, 1.0 + 1e-10, 1.7])
def test_flicker_rms_matches_numerical_integral(b):
    expected, _ = scipy.integrate.quad(
        lambda f: K1 * CURRENT**A_EXP / f**b, 0.1, 1e3, limit=200, epsabs=0.0, epsrel=1e-12
    )
    assert_close(flicker_rms(K1, CURRENT, A_EXP, b, 0.1, 1e3) ** 2, expected, rtol=1e-8)


def test_flicker_rms_is_smooth_through_b_equals_one():
    grad = jax.grad(lambda b: flicker_rms(K1, CURRENT, A_EXP, b, 0.1, 1e3))
    h = 1e-5
    fd = (
        flicker_rms(K1, CURRENT, A_EXP, 1 + h, 0.1, 1e3)
        - flicker_rms(K1, CURRENT, A_EXP, 1 - h, 0.1, 1e3)
    ) / (2 * h)
    assert np.isfinite(float(grad(1.0)))
    assert_close(grad(1.0), fd, rtol=1e-6)


@pytest.mark.parametrize("b", [1.0, 1.5])
def test_flicker_series_welch_level_and_slope(key, b):
    n, dt, nperseg = 2**18, 1e-3, 2048
    x = flicker_noise(key, n, dt, K1, CURRENT, A_EXP, b)
    f, psd = scipy.signal.welch(np.asarray(x), fs=1 / dt, nperseg=nperseg)
    # Skip the lowest 8 bins (Hann-window leakage of the steep low end biases them up) and
    # the Nyquist bin (scipy does not double it). About 255 half-overlapping segments give
    # each bin ~7 % scatter; the median over 1000 bins is good to ~0.3 %, so 10 % bounds
    # the remaining window bias with room.
    band = slice(8, -1)
    ratio = psd[band] / np.asarray(flicker_psd(f[band], K1, CURRENT, A_EXP, b))
    assert 0.9 < np.median(ratio) < 1.1
    assert np.all((ratio > 0.6) & (ratio < 1.5))  # ~6 sd of one bin either way
    b_fit, c_fit = fit_flicker(f[band], psd[band])
    assert abs(b_fit - b) < 0.05
    # ln of a Welch estimate is biased low by ~ var/2 ~ 0.3 %; 20 % on the level.
    assert_close(np.exp(c_fit), K1 * CURRENT**A_EXP, rtol=0.2)


def test_flicker_series_variance_is_the_discrete_band_integral(key):
    n, dt, b, trials = 1024, 1e-3, 1.0, 800
    x = flicker_noise(key, n, dt, K1 * jnp.ones(trials), CURRENT, A_EXP, b)
    assert x.shape == (trials, n)
    df = 1 / (n * dt)
    f = np.arange(1, n // 2 + 1) * df
    s = np.asarray(flicker_psd(f, K1, CURRENT, A_EXP, b))
    expected = df * (s[:-1].sum() + s[-1] / 2)
    # One realisation's mean square has relative sd sqrt(sum S^2)/sum S ~ 17 % (a few low
    # bins dominate); the mean over 800 is good to 0.6 %; 5 sd.
    assert_close(jnp.mean(x**2), expected, rtol=0.03)
    # ... and close to the continuous integral from df to Nyquist.
    assert_close(expected, flicker_rms(K1, CURRENT, A_EXP, b, df, 0.5 / dt) ** 2, rtol=0.1)


def test_flicker_white_limit_is_scaled_white_noise(key):
    # b = 0, a = 0: density K1 flat; the recipe returns the white draw times sqrt(K1/(2 dt))
    # with its mean removed.
    n, dt = 512, 1e-4
    x = flicker_noise(key, n, dt, 3.0, 1.0, 0.0, 0.0)
    w = jax.random.normal(key, (n,))
    assert_close(x, (w - w.mean()) * math.sqrt(3.0 / (2 * dt)), rtol=1e-9, atol=1e-9)


def test_fit_flicker_exact_recovery_and_dc_bin():
    f = np.linspace(0.0, 500.0, 257)
    psd = np.empty_like(f)
    psd[0] = 123.0  # the DC bin holds anything; it is ignored
    psd[1:] = 2.5e-19 / f[1:] ** 1.3
    b, c = fit_flicker(f, psd)
    assert_close(b, 1.3, rtol=1e-12)
    assert_close(c, math.log(2.5e-19), rtol=1e-12)
    b_band, _ = fit_flicker(f, psd, band=(10.0, 100.0))
    assert_close(b_band, 1.3, rtol=1e-12)


# -- jit / vmap ----------------------------------------------------------------------------


def test_jit_and_vmap_agree_with_eager(key):
    keys = jax.random.split(key, 4)
    eager = jnp.stack([flicker_noise(k, 256, 1e-3, K1, CURRENT, A_EXP, 1.0) for k in keys])
    jitted = jax.jit(flicker_noise, static_argnums=1)
    batched = jax.vmap(lambda k: jitted(k, 256, 1e-3, K1, CURRENT, A_EXP, 1.0))(keys)
    assert_close(batched, eager, rtol=1e-12, atol=1e-30)
    shot = jax.vmap(lambda k: jax.jit(shot_noise)(k, 1e-9, 1e-5))(keys)
    assert_close(shot, jnp.stack([shot_noise(k, 1e-9, 1e-5) for k in keys]))


def test_grad_of_ktc_and_shot_rms():
    # d sqrt(kT/C)/dC = -sqrt(kT/C) / (2C); d/dI of the shot rms vs finite differences.
    g = jax.grad(lambda c: ktc_noise_rms(c, 300.0))(1e-12)
    assert_close(g, -ktc_noise_rms(1e-12, 300.0) / 2e-12)
    rms = lambda i: jnp.sqrt(shot_noise_psd(i) / 2e-5)  # noqa: E731
    h = 1e-12
    assert_close(jax.grad(rms)(1e-9), (rms(1e-9 + h) - rms(1e-9 - h)) / (2 * h), rtol=1e-6)


def test_flicker_noise_grad(key):
    def power(k1, b):
        return jnp.mean(flicker_noise(key, 256, 1e-3, k1, CURRENT, A_EXP, b) ** 2)

    # x scales as sqrt(K1) for a fixed key, so d power / d K1 = power / K1 exactly.
    assert_close(jax.grad(power, 0)(K1, 1.2), power(K1, 1.2) / K1, rtol=1e-9)
    h = 1e-6
    fd = (power(K1, 1.2 + h) - power(K1, 1.2 - h)) / (2 * h)
    assert_close(jax.grad(power, 1)(K1, 1.2), fd, rtol=1e-6)


# -- bad inputs ----------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("call", "name"),
    [
        (lambda: ktc_noise_rms(-1e-12, 300.0), "c_farad"),
        (lambda: ktc_noise_rms(0.0, 300.0), "c_farad"),
        (lambda: ktc_noise_rms(1e-12, -1.0), "temperature_k"),
        (lambda: ktc_noise_rms(jnp.nan, 300.0), "c_farad"),
        (lambda: shot_noise_psd(jnp.nan), "current_a"),
        (lambda: thermal_noise_psd_current(-1.0, 300.0), "conductance_s"),
        (lambda: thermal_noise_psd_voltage(1e3, 0.0), "temperature_k"),
        (lambda: thermal_noise_psd_voltage(jnp.inf, 300.0), "resistance_ohm"),
        (lambda: shot_noise(jax.random.key(0), 1e-9, 0.0), "dt"),
        (lambda: shot_noise(jax.random.key(0), 1e-9, -1e-6), "dt"),
        (lambda: white_noise(jax.random.key(0), -1.0, 1e-6), "psd"),
        (lambda: flicker_psd(0.0, K1, CURRENT, A_EXP, 1.0), "f_hz"),
        (lambda: flicker_psd(1.0, -K1, CURRENT, A_EXP, 1.0), "k1"),
        (lambda: flicker_psd(1.0, K1, CURRENT, jnp.nan, 1.0), "a"),
        (lambda: flicker_rms(K1, CURRENT, A_EXP, 1.0, 10.0, 1.0), "f_hi_hz"),
        (lambda: flicker_noise(jax.random.key(0), 0, 1e-3, K1, CURRENT, A_EXP, 1.0), "n"),
        (lambda: flicker_noise(jax.random.key(0), 8.0, 1e-3, K1, CURRENT, A_EXP, 1.0), "n"),
        (lambda: flicker_noise(jax.random.key(0), 8, 0.0, K1, CURRENT, A_EXP, 1.0), "dt"),
        (lambda: flicker_noise(jax.random.key(0), 8, 1e-3, K1, CURRENT, A_EXP, jnp.inf), "b"),
        (lambda: fit_flicker([1.0, 2.0], [1.0]), "f_hz and psd"),
        (lambda: fit_flicker([1.0, 2.0, 3.0], [1.0, 0.0, 1.0]), "psd"),
        (lambda: fit_flicker([-1.0, 2.0, 3.0], [1.0, 1.0, 1.0]), "f_hz"),
        (lambda: fit_flicker([0.0, 2.0], [1.0, 1.0]), "at least 2"),
        (lambda: fit_flicker([1.0, 2.0, 3.0], [1.0, 2.0, 3.0], band=(3.0, 1.0)), "band"),
    ],
)
def test_bad_inputs_raise(call, name):
    with pytest.raises(ValueError, match=name):
        call()
