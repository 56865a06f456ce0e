"""Sine and cosine shapers against the tanh-sum formula (6.4), symmetry and tuning."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import assert_close
from scipy.optimize import minimize_scalar

import analog
from analog import CosineShaper, SineShaper, fitting_error, tune_shaper

U_T = 1.380649e-23 * 300.0 / 1.602176634e-19
LAMBDA = 0.7**2 / (2 * U_T * 1.7)  # (6.4): kappa^2 / (2 U_T (kappa + 1))


def sine_formula(v):
    """Eq. (6.4) written out with NumPy: sum_i (-1)^i I_B tanh(lambda (V - Vref_i))."""
    refs = np.array([1.0, 1.5, 2.0, 2.5, 3.0])
    signs = np.array([(-1.0) ** i for i in range(-2, 3)])
    return np.sum(signs * 100e-9 * np.tanh(LAMBDA * (np.asarray(v)[..., None] - refs)), axis=-1)


def test_sine_shaper_is_equation_6_4():
    v = np.linspace(0.5, 3.5, 301)
    assert_close(SineShaper.thesis()(v), sine_formula(v), rtol=1e-12, atol=1e-22)


def test_angle_map():
    shaper = SineShaper.thesis()
    assert_close(shaper.angle_map.voltage(jnp.array([-2 * np.pi, 0.0, 2 * np.pi])), [1, 2, 3])
    assert_close(shaper.of_angle(0.3), sine_formula(2.0 + 0.3 / (2 * np.pi)), rtol=1e-12)


def test_sine_is_odd_and_cosine_is_even_about_theta_zero():
    u = np.linspace(0.0, 1.0, 101)
    sine, cosine = SineShaper.thesis(), CosineShaper.thesis()
    assert_close(sine(2.0 + u), -sine(2.0 - u), rtol=1e-12, atol=1e-21)
    assert_close(cosine(2.0 + u), cosine(2.0 - u), rtol=1e-12, atol=1e-21)


def test_fitting_error_uses_the_least_squares_amplitude():
    shaper = SineShaper.thesis()
    theta = np.linspace(-2 * np.pi, 2 * np.pi, 801)
    out = np.asarray(shaper.of_angle(theta))

    def rms(a):
        return np.sqrt(np.mean((out / a - np.sin(theta)) ** 2))

    # The least-squares amplitude of out ~ A sin minimises ||out - A sin||, so its
    # relative RMS error is the scalar minimum over A of ||out/A - sin|| weighted by A.
    best = minimize_scalar(
        lambda a: np.sum((out - a * np.sin(theta)) ** 2),
        bounds=(1e-9, 2e-7),
        method="bounded",
        options={"xatol": 1e-20},
    )
    err = fitting_error(shaper)
    assert_close(err.amplitude_a, best.x, rtol=1e-6)
    assert_close(err.rms_rel, rms(best.x), rtol=1e-5)
    assert_close(err.max_rel, np.max(np.abs(out / best.x - np.sin(theta))), rtol=1e-5)


def test_thesis_model_error_is_below_the_thesis_circuit_error():
    # Thesis 6.3.2: the PSPICE circuit was ~5 % RMS / ~8 % max from a sine; the large-signal
    # model itself is closer. Our model (same equation) gives 1.95 % / 2.90 %.
    for shaper in (SineShaper.thesis(), CosineShaper.thesis()):
        err = fitting_error(shaper)
        assert 0.015 < float(err.rms_rel) < 0.05
        assert 0.02 < float(err.max_rel) < 0.08


def test_cosine_needs_its_extra_pair():
    cosine = CosineShaper.thesis()
    theta = np.linspace(-2 * np.pi, -1.6 * np.pi, 50)
    without = cosine.replace(
        pairs=jax.tree.map(lambda x: x[1:], cosine.pairs),
        v_ref=cosine.v_ref[1:],
        signs=cosine.signs[1:],
        i_sink=0.0,
    )
    amp = float(fitting_error(cosine).amplitude_a)
    err_with = np.max(np.abs(cosine.of_angle(theta) / amp - np.cos(theta)))
    err_without = np.max(np.abs(without.of_angle(theta) / amp - np.cos(theta)))
    assert err_with < 0.05 < err_without


def test_bias_currents_are_counted_from_the_pairs():
    assert_close(SineShaper.thesis().bias_currents(), np.full(5, 100e-9))
    assert_close(CosineShaper.thesis().bias_currents(), np.full(7, 100e-9))  # 6 pairs + sink


@pytest.mark.parametrize("shaper_cls", [SineShaper, CosineShaper])
def test_tuning_holds_amplitude_and_power_and_reaches_the_target(shaper_cls):
    """Issue target: <= 0.1 % RMS of the amplitude for the ideal model after tuning.

    At the thesis's own bias budget tuning at least halves the error; the 0.1 %
    target needs twice the bias current (at the same output amplitude)."""
    thesis = shaper_cls.thesis()
    budget = float(jnp.sum(thesis.bias_currents()))
    start = fitting_error(thesis)
    for factor, bound in ((1.0, 0.5 * float(start.rms_rel)), (2.0, 1e-3)):
        result = tune_shaper(thesis, steps=3000, budget_a=factor * budget)
        err = fitting_error(result.model)
        assert float(err.rms_rel) < bound
        assert_close(err.amplitude_a, start.amplitude_a, rtol=1e-3)
        assert float(jnp.sum(result.model.bias_currents())) <= factor * budget * 1.001
        # References stay within a quarter period of their start, in order.
        assert np.all(np.abs(np.asarray(result.model.v_ref - thesis.v_ref)) < 0.25)


def test_trim_is_the_least_squares_tail_solution(key):
    die = analog.mismatch(key, SineShaper.thesis())
    theta = np.linspace(-2 * np.pi, 2 * np.pi, 801)
    v = 2.0 + theta / (2 * np.pi)
    slope = np.asarray(die.pairs.slope)
    basis = np.array([1, -1, 1, -1, 1.0]) * np.tanh(
        slope * (v[:, None] + np.asarray(die.pairs.v_offset) - np.asarray(die.v_ref))
    )
    amp = float(fitting_error(die).amplitude_a)
    tails, *_ = np.linalg.lstsq(basis, amp * np.sin(theta), rcond=None)
    trimmed = analog.trim_tail_currents(die)
    assert_close(trimmed.pairs.i_bias, tails, rtol=1e-7)
    assert float(fitting_error(trimmed).rms_rel) < float(fitting_error(die).rms_rel)


def test_grad_matches_finite_differences():
    shaper = SineShaper.thesis()

    def loss(s):
        return fitting_error(s).rms_rel

    grad = jax.grad(loss)(shaper)
    for i in range(5):
        step = 1e-6
        up = shaper.replace(v_ref=shaper.v_ref.at[i].add(step))
        down = shaper.replace(v_ref=shaper.v_ref.at[i].add(-step))
        fd = (loss(up) - loss(down)) / (2 * step)
        assert_close(grad.v_ref[i], fd, rtol=1e-6, atol=1e-9)


@pytest.mark.parametrize("shaper_cls", [SineShaper, CosineShaper])
def test_ideal_tail_path_and_its_derivative_equal_the_pairs_formula(shaper_cls, key):
    """With ideal tails the shaper sums (6.4) through its own derivative rule; values,
    reverse-mode and forward-mode derivatives must equal autodiff of the pairs' formula."""
    shaper = analog.mismatch(key, shaper_cls.thesis(kappa_slope=0.04, v_kappa_ref=1.8))
    v = jnp.linspace(0.9, 3.1, 41)

    def fast(s, x):
        return jnp.sum(jnp.sin(2e7 * s(x)))

    def formula(s, x):
        return jnp.sum(jnp.sin(2e7 * (jnp.sum(s.pair_currents(x), axis=-1) - s.i_sink)))

    assert_close(fast(shaper, v), formula(shaper, v), rtol=1e-12)
    g_fast, g_formula = (
        jax.grad(fast, argnums=(0, 1))(shaper, v),
        jax.grad(formula, argnums=(0, 1))(shaper, v),
    )
    for a, b in zip(jax.tree.leaves(g_fast), jax.tree.leaves(g_formula), strict=True):
        assert_close(a, b, rtol=1e-10, atol=1e-12 * float(jnp.max(jnp.abs(b))) + 1e-300)
    tangent = jnp.cos(3.0 * v)
    jvp_fast = jax.jvp(lambda x: shaper(x), (v,), (tangent,))[1]
    jvp_formula = jax.jvp(lambda x: jnp.sum(shaper.pair_currents(x), axis=-1), (v,), (tangent,))[1]
    assert_close(jvp_fast, jvp_formula, rtol=1e-10, atol=1e-20)
    modelled = shaper.with_early_voltage()  # V_A = inf
    assert_close(modelled(v), shaper(v), rtol=1e-12, atol=1e-20)


def test_jit_vmap_equal_eager(key):
    shaper = CosineShaper.thesis()
    v = jnp.linspace(1.0, 3.0, 7)
    assert_close(jax.jit(lambda s, x: s(x))(shaper, v), shaper(v), rtol=1e-14)
    batch = jax.vmap(lambda k: analog.mismatch(k, shaper))(jax.random.split(key, 3))
    outs = jax.vmap(lambda s: s(v))(batch)
    one = analog.mismatch(jax.random.split(key, 3)[1], shaper)
    assert_close(outs[1], one(v), rtol=1e-14)


def test_mismatch_changes_the_error_and_is_reproducible(key):
    shaper = SineShaper.thesis()
    keys = jax.random.split(key, 64)
    first = analog.mismatch_errors(shaper, keys)
    again = analog.mismatch_errors(shaper, keys)
    assert np.array_equal(np.asarray(first.rms_rel), np.asarray(again.rms_rel))
    assert float(jnp.median(first.rms_rel)) > float(fitting_error(shaper).rms_rel)


@pytest.mark.parametrize(
    "change, message",
    [
        (dict(v_ref=jnp.array([1.0, 1.5, 2.0, 2.5])), "v_ref"),
        (dict(v_ref=jnp.array([1.0, 2.0, 1.5, 2.5, 3.0])), "increasing"),
        (dict(v_ref=jnp.array([1.0, 1.5, np.nan, 2.5, 3.0])), "v_ref"),
        (dict(i_sink=-1e-9), "i_sink"),
        (dict(signs=(1, -1, 2, -1, 1)), "signs"),
    ],
)
def test_bad_parameters_raise(change, message):
    with pytest.raises(ValueError, match=message):
        SineShaper.thesis().replace(**change)
