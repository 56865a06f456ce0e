"""Gilbert multiplier against its transistor equations and the exact product."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import assert_close
from scipy.optimize import brentq

import analog
from analog import GilbertMultiplier, thermal_voltage

SWEEP_1 = np.linspace(-20e-9, 20e-9, 81)  # thesis Fig. 6.9
SWEEP_2 = np.array([-20e-9, -10e-9, 0.0, 10e-9, 20e-9])


def transistor_level(m, di_1, di_2):
    """Solve the cell device by device (weak inversion, saturation, I_s = 1 fA).

    Input diodes: V_g = V_T + (U_T/kappa_in) ln(x/I_s). Each core pair: find its common
    source V_s with brentq so that I_s exp((kappa_core V_g - V_s)/U_T) summed over its
    two devices equals its tail (y+ or y-). Independent of the model's tanh reduction.
    """
    u_t = float(thermal_voltage(m.temperature_k))
    i_s = 1e-15
    xp = 0.5 * (float(m.i_x) + di_1 + float(m.i_offset_1))
    xm = 0.5 * (float(m.i_x) - di_1 - float(m.i_offset_1))
    yp = 0.5 * (float(m.i_y) + di_2 + float(m.i_offset_2))
    ym = 0.5 * (float(m.i_y) - di_2 - float(m.i_offset_2))
    k_in, k_core = float(m.kappa_in), float(m.kappa_core)
    vg_p = (u_t / k_in) * np.log(xp / i_s) + float(m.v_offset_in)
    vg_m = (u_t / k_in) * np.log(xm / i_s)

    def pair(tail, vt_offset):
        ga, gb = vg_p - vt_offset, vg_m

        def residual(vs):
            return (
                i_s * (np.exp((k_core * ga - vs) / u_t) + np.exp((k_core * gb - vs) / u_t)) - tail
            )

        vs = brentq(residual, -10, 10, xtol=1e-15)
        return i_s * np.exp((k_core * ga - vs) / u_t), i_s * np.exp((k_core * gb - vs) / u_t)

    a_plus, a_minus = pair(yp, float(m.v_offset_core[0]))
    b_plus, b_minus = pair(ym, float(m.v_offset_core[1]))
    # Cross-coupled output: pair A's first device and pair B's second go to out+.
    return (a_plus + b_minus) - (a_minus + b_plus) + float(m.i_offset_out)


def test_matched_cell_is_the_exact_product():
    m = GilbertMultiplier.thesis()
    out = m(SWEEP_1[:, None], SWEEP_2[None, :])
    assert_close(out, SWEEP_1[:, None] * SWEEP_2[None, :] / 100e-9, rtol=1e-9, atol=1e-21)


@pytest.mark.parametrize(
    "params",
    [
        dict(),
        dict(kappa_core=0.66),
        dict(kappa_in=0.72, kappa_core=0.69, v_offset_in=1e-3, v_offset_core=(2e-3, -1.5e-3)),
        dict(i_offset_1=2e-9, i_offset_2=-1e-9, i_offset_out=0.3e-9, i_x=80e-9, i_y=60e-9),
    ],
)
def test_model_matches_transistor_level_solution(params):
    m = GilbertMultiplier.thesis(**params)
    for d1 in np.linspace(-20e-9, 20e-9, 9):
        for d2 in SWEEP_2:
            assert_close(m(d1, d2), transistor_level(m, d1, d2), rtol=1e-8, atol=1e-20)


def test_kappa_mismatch_error_is_worst_at_the_largest_second_input():
    """Thesis 6.4: worst RMS error at dI_in2 = +-20 nA. A kappa ratio r gives
    dI_out = dI_2 tanh(r atanh(dI_1/I_x)), so the error grows in proportion to |dI_2|."""
    m = GilbertMultiplier.thesis(kappa_core=0.693)  # r = 0.99
    out = np.asarray(m(SWEEP_1[:, None], SWEEP_2[None, :]))
    exact = SWEEP_1[:, None] * SWEEP_2[None, :] / 100e-9
    full_scale = float(m.full_scale(20e-9, 20e-9))
    rms = np.sqrt(np.mean((out - exact) ** 2, axis=0)) / full_scale
    r = 0.693 / 0.7
    closed = SWEEP_2[None, :] * np.tanh(r * np.arctanh(SWEEP_1[:, None] / 100e-9))
    assert_close(out, closed, rtol=1e-9, atol=1e-21)
    assert np.argmax(rms) in (0, 4) and rms[2] == 0.0
    assert_close(rms[0], rms[4], rtol=1e-9)
    assert rms.max() < 0.01  # the thesis's 1 % specification


def test_saturation_flag_and_compression():
    m = GilbertMultiplier.thesis()
    assert not bool(m.saturated(20e-9, 20e-9))
    assert bool(m.saturated(99e-9, 0.0))
    # Beyond full imbalance the branch hits the floor and the output clips at +-dI_2.
    assert_close(m(150e-9, 10e-9), 10e-9, rtol=1e-3)


def test_grad_and_transforms():
    m = GilbertMultiplier.thesis(kappa_core=0.68)
    grads = jax.grad(lambda q: q(12e-9, -7e-9))(m)
    for name, step in [("kappa_core", 1e-6), ("i_x", 1e-12), ("i_offset_out", 1e-12)]:
        base = getattr(m, name)
        fd = (
            m.replace(**{name: base + step})(12e-9, -7e-9)
            - m.replace(**{name: base - step})(12e-9, -7e-9)
        ) / (2 * step)
        assert_close(getattr(grads, name), fd, rtol=1e-6, atol=1e-15)
    d1 = jnp.asarray(SWEEP_1)
    assert_close(jax.jit(lambda q, a: q(a, 5e-9))(m, d1), m(d1, 5e-9), rtol=1e-12)
    assert_close(jax.vmap(m, in_axes=(0, None))(d1, 5e-9), m(d1, 5e-9), rtol=1e-12)


def test_bias_currents():
    assert_close(GilbertMultiplier.thesis().bias_currents(), [100e-9, 100e-9])


@pytest.mark.parametrize(
    "params, message",
    [
        (dict(i_x=-1e-9), "i_x"),
        (dict(i_y=float("nan")), "i_y"),
        (dict(kappa_core=0.0), "kappa_core"),
        (dict(i_floor=5e-9), "i_floor"),
        (dict(v_offset_core=(0.0, 0.0, 0.0)), "v_offset_core"),
        (dict(i_x=5e-6), "strong inversion"),
    ],
)
def test_bad_parameters_raise(params, message):
    with pytest.raises(ValueError, match=message):
        GilbertMultiplier.thesis(**params)


def test_trim_restores_an_offset_and_gain_error_exactly():
    # Offsets and a gain error are what the four knobs can undo: the trimmed cell is the
    # ideal product again (Gauss-Newton on an exactly solvable problem: to rounding).
    ideal = GilbertMultiplier.thesis()
    die = ideal.replace(i_offset_1=3e-9, i_offset_2=-2e-9, i_offset_out=1e-9, i_x=102e-9)
    trimmed = analog.trim_multiplier(die, 70e-9, 70e-9, i_x_nominal=ideal.i_x)
    d1 = jnp.linspace(-60e-9, 60e-9, 7)[:, None]
    d2 = jnp.linspace(-60e-9, 60e-9, 5)[None, :]
    assert_close(trimmed(d1, d2), ideal(d1, d2), atol=1e-6 * 36e-9)


def test_trim_reduces_a_mismatched_cells_error(key):
    ideal = GilbertMultiplier.thesis()
    dies = jax.vmap(lambda k: analog.mismatch(k, ideal))(jax.random.split(key, 16))
    trim = jax.jit(jax.vmap(lambda m: analog.trim_multiplier(m, 70e-9, 70e-9, i_x_nominal=1e-7)))
    trimmed = trim(dies)
    d1, d2 = jnp.meshgrid(jnp.linspace(-70e-9, 70e-9, 9), jnp.linspace(-70e-9, 70e-9, 9))
    target = ideal(d1, d2)

    def rms(m):
        return jnp.sqrt(jnp.mean((m(d1, d2) - target) ** 2))

    before, after = jax.vmap(rms)(dies), jax.vmap(rms)(trimmed)
    # Least squares over these knobs cannot be worse than leaving them (z = 0 is feasible).
    assert np.all(np.asarray(after) <= np.asarray(before) * (1 + 1e-9))
    assert float(jnp.median(after)) < 0.5 * float(jnp.median(before))
