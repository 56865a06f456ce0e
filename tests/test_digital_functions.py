"""Elementary functions against float64 (numpy) and exact integer references, and the
operation counts they report against counts derived from their algorithms."""

import math

import apytypes as apy
import jax
import numpy as np
import pytest
from test_digital_fixed import APY_MODE, from_apy

import digital
from digital import QFormat, Rounding, cordic_steps, taylor_terms

WORDS = (8, 12, 16, 24, 32)


def _angles(word):
    fmt = QFormat(word, word - 3)
    theta = np.linspace(-math.pi, math.pi, 1001)
    return digital.quantize(theta, fmt)


def _errors_lsb(word, method):
    t = _angles(word)
    s, c = digital.sin_cos(t, method=method, rounding="half_up")
    exact = np.asarray(t.value)  # error of the function alone, not of quantising theta
    err = max(
        np.max(np.abs(np.asarray(s.value) - np.sin(exact))),
        np.max(np.abs(np.asarray(c.value) - np.cos(exact))),
    )
    return err / s.fmt.lsb, s, c


@pytest.mark.parametrize("word", WORDS)
def test_taylor_sin_cos_within_two_lsb(word):
    # Bound: series cut below 1/4 LSB, ~8 roundings of 1/2 LSB each in w, w**2 and Horner
    # products weighted by |w|**k <= 0.79**k: measured <= 1.5 LSB; 2 LSB allowed.
    err, s, c = _errors_lsb(word, "taylor")
    assert err <= 2.0
    assert not bool(s.overflowed.any() | c.overflowed.any())


@pytest.mark.parametrize("word", WORDS)
def test_cordic_sin_cos_within_its_error_bound(word):
    # Bound: each of the n rotations adds its rounded arctangent (1/2 LSB of angle) and a
    # rounded shift; residual angle after n steps <= 2**-(n-1) rad: (n/2 + 3) LSB.
    err, _, _ = _errors_lsb(word, "cordic")
    assert err <= cordic_steps(word) / 2 + 3


def test_function_error_shrinks_with_word_length():
    """Doubling 16 -> 32 bits cuts the absolute error by at least 2**12 (ideal: 2**16)."""
    for method in ("taylor", "cordic"):
        e16 = _errors_lsb(16, method)[0] * QFormat(16, 14).lsb
        e32 = _errors_lsb(32, method)[0] * QFormat(32, 30).lsb
        assert e32 < e16 / 2**12


def test_taylor_sine_is_odd_and_cosine_even_bit_for_bit():
    t = _angles(16)
    s, c = digital.sin_cos(t)
    s_neg, c_neg = digital.sin_cos(digital.neg(t))
    np.testing.assert_array_equal(np.asarray(s_neg.raw), -np.asarray(s.raw))
    np.testing.assert_array_equal(np.asarray(c_neg.raw), np.asarray(c.raw))


def test_sin_cos_under_jit_and_vmap():
    t = _angles(24)
    eager = digital.sin_cos(t, method="cordic")[0].raw
    jitted = jax.jit(lambda t: digital.sin_cos(t, method="cordic")[0].raw)(t)
    mapped = jax.vmap(lambda t: digital.sin_cos(t, method="cordic")[0].raw)(t)
    np.testing.assert_array_equal(jitted, eager)
    np.testing.assert_array_equal(mapped, eager)


@pytest.mark.parametrize("rounding", list(Rounding), ids=lambda r: r.value)
@pytest.mark.parametrize("word", (8, 13, 16, 24, 32))
def test_sqrt_is_exactly_rounded(word, rounding):
    """Against Python's exact integer square root (math.isqrt) with 40 extra bits and a
    sticky bit, rounded by apytypes."""
    rng = np.random.default_rng(word)
    for frac in (0, word // 2, word - 1):
        fin = QFormat(word, frac)
        out = QFormat(word, int(rng.integers(word // 3, word)))
        raw = rng.integers(0, fin.raw_max, 200, endpoint=True)
        raw[:3] = [0, 1, fin.raw_max]
        got = digital.sqrt(
            digital.Fixed.from_raw(raw, fin), out, rounding=rounding, overflow="saturate"
        )
        extra = out.frac + 40
        stand_in = []
        for r in raw.tolist():
            big = r << (2 * extra - frac)  # the value times 2**(2 extra), an integer
            root = math.isqrt(big)
            stand_in.append(2 * root + (root * root != big))  # sticky bit where inexact
        exact = apy.APyFixedArray(stand_in, int_bits=40, frac_bits=extra + 1)
        rounded = exact.cast(
            int_bits=out.int_bits + 20, frac_bits=out.frac, quantization=APY_MODE[rounding]
        )
        want = [min(v, out.raw_max) for v in from_apy(rounded)]
        np.testing.assert_array_equal(np.asarray(got.raw), np.array(want), err_msg=f"{fin}->{out}")


def test_sqrt_of_negative_is_zero_and_counted():
    with digital.overflow_tally() as tally:
        r = digital.sqrt(digital.quantize([-1.0, 4.0], QFormat(16, 8)))
    assert r.value.tolist() == [0.0, 2.0]
    assert r.overflowed.tolist() == [True, False]
    assert int(tally.total()) == 1


def test_wrap_angle_reduces_one_turn():
    q = QFormat(16, 12)
    theta = np.array([3.2, -3.2, 0.5, math.pi - 0.01, -math.pi])
    t, k = digital.wrap_angle(digital.quantize(theta, q))
    two_pi = digital.constant(2 * math.pi, q).value
    np.testing.assert_allclose(
        np.asarray(t.value) + np.asarray(k) * float(two_pi),
        np.asarray(digital.quantize(theta, q).value),
        atol=1e-12,
    )
    pi = float(digital.constant(math.pi, q).value)  # the bounds as the MCU holds them
    assert np.all(np.asarray(t.value) < pi) and np.all(np.asarray(t.value) >= -pi)
    assert k.tolist() == [1, -1, 0, 0, 0]


@pytest.mark.parametrize("word", WORDS)
def test_taylor_count_follows_the_algorithm(word):
    """Horner with n_s and n_c coefficients: (n_s - 1) + (n_c - 1) products, plus w**2,
    w**3, w**3 q_s and w**2 q_c; one call; adds: the Horner sums, the two final sums, the
    fold subtraction, |z|, the octant subtraction and two sign fixes."""
    n_s, n_c = taylor_terms(word)
    t = digital.quantize(0.3, QFormat(word, word - 3))
    n = digital.count_ops(lambda t: digital.sin_cos(t, rounding="floor"), t).by_kind()
    assert n["mul"] == n_s + n_c + 2
    assert n["add"] == (n_s - 1) + (n_c - 1) + 2 + 5
    assert n["call"] == 1 and n["div"] == 0


@pytest.mark.parametrize("word", WORDS)
def test_cordic_count_follows_the_algorithm(word):
    """n rotations: a sign test, two shifts (none at i = 0) and three add/subtracts each,
    no multiplier; plus the fold (two compares, one subtraction) and the cosine sign fix."""
    steps = cordic_steps(word)
    t = digital.quantize(0.3, QFormat(word, word - 3))
    n = digital.count_ops(lambda t: digital.sin_cos(t, method="cordic", rounding="floor"), t)
    k = n.by_kind()
    assert k["mul"] == 0
    assert k["compare"] == steps + 2
    assert k["shift"] == 2 * (steps - 1) + 1  # + the cast of the folded angle
    assert k["add"] == 3 * steps + 2
    shifted = sum(r.bits * r.count for r in n.records if r.kind == "shift")
    assert shifted == 2 * sum(range(steps)) + 1


def test_sin_cos_bad_input():
    with pytest.raises(ValueError, match="method must be one of"):
        digital.sin_cos(digital.quantize(0.1, QFormat(16, 13)), method="lut")
    with pytest.raises(ValueError, match=r"must hold \+-pi"):
        digital.sin_cos(digital.quantize(0.1, QFormat(16, 14)))
    with pytest.raises(ValueError, match="holds"):
        digital.sin_cos(digital.quantize(0.1, QFormat(16, 13)), QFormat(16, 16))
