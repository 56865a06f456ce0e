"""Fixed-point arithmetic: properties of rounding, overflow and the operations, for formats
and values drawn by hypothesis.

The oracles are independent of ``digital``: exact comparisons in float64 (every value of a
format of at most 32 bits, and its neighbours half an LSB away, are exact floats), Python
integers (``math.isqrt``, ``fractions``) and apytypes, an established arbitrary-precision
fixed-point library (its modes are the ones named in ``digital.Rounding``'s docstring).
Every example holds N values of one format, so arrays keep one shape.
"""

import math
from fractions import Fraction

import apytypes as apy
import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

import digital
from digital import Overflow, QFormat, Rounding

N = 16
SETTINGS = settings(max_examples=60, deadline=None)

NEAREST = {
    Rounding.HALF_UP,
    Rounding.HALF_DOWN,
    Rounding.HALF_AWAY,
    Rounding.HALF_TO_ZERO,
    Rounding.HALF_EVEN,
    Rounding.HALF_ODD,
}
ROUNDINGS = st.sampled_from(list(Rounding))
OVERFLOWS = st.sampled_from(list(Overflow))


@st.composite
def formats(draw, signed=None, max_word=None):
    """Any valid QFormat: signed words 1-32 or unsigned 1-31, any fraction length."""
    signed = draw(st.booleans()) if signed is None else signed
    top = 32 if signed else 31  # int64 words: a full product must fit 63 bits
    word = draw(st.integers(1, min(top, max_word or top)))
    return QFormat(word, draw(st.integers(0, word)), signed)


def raws(fmt, lo=None, hi=None):
    """N stored integers of ``fmt`` (in [lo, hi], default its whole word)."""
    lo = fmt.raw_min if lo is None else lo
    hi = fmt.raw_max if hi is None else hi
    return st.lists(st.integers(lo, hi), min_size=N, max_size=N)


def values(fmt, raw):
    return np.asarray(raw, dtype=float) * fmt.lsb  # exact: at most 32 significant bits


def tie_winner(k, mode, positive):
    """The stored integer a tie (k + 1/2) LSB rounds to under ``mode`` (for a directed
    mode: where anything strictly between k and k + 1 goes)."""
    up = {
        Rounding.FLOOR: False,
        Rounding.CEIL: True,
        Rounding.TO_ZERO: not positive,
        Rounding.AWAY: positive,
        Rounding.HALF_UP: True,
        Rounding.HALF_DOWN: False,
        Rounding.HALF_AWAY: positive,
        Rounding.HALF_TO_ZERO: not positive,
        Rounding.HALF_EVEN: k % 2 == 1,
        Rounding.HALF_ODD: k % 2 == 0,
    }[mode]
    return k + up


def round_exact(x, mode):
    """A Fraction rounded to an integer by ``mode`` (the Python oracle)."""
    k = math.floor(x)
    rest = x - k
    if rest == 0:
        return k
    if mode in NEAREST and rest != Fraction(1, 2):
        return k + (rest > Fraction(1, 2))
    return tie_winner(k, mode, x > 0)


def fit(q, fmt, overflow):
    """An unbounded integer into ``fmt``'s word: (raw, overflowed)."""
    flag = not fmt.raw_min <= q <= fmt.raw_max
    if overflow is Overflow.SATURATE:
        return min(max(q, fmt.raw_min), fmt.raw_max), flag
    span = 1 << fmt.word
    return (q - fmt.raw_min) % span + fmt.raw_min, flag


# -- quantize ---------------------------------------------------------------------------------


@st.composite
def on_grid(draw):
    fmt = draw(formats())
    return fmt, draw(raws(fmt))


@SETTINGS
@given(on_grid(), ROUNDINGS, OVERFLOWS)
def test_quantize_of_a_representable_value_is_exact(case, rounding, overflow):
    fmt, raw = case
    q = digital.quantize(values(fmt, raw), fmt, rounding=rounding, overflow=overflow)
    assert np.asarray(q.raw).tolist() == raw
    assert not np.any(q.overflowed)


@st.composite
def in_range(draw):
    fmt = draw(formats())
    # Subnormal floats are left out: see test_a_subnormal_rounds_like_any_tiny_value.
    x = st.floats(fmt.min_value, fmt.max_value, allow_subnormal=False)
    return fmt, np.array(draw(st.lists(x, min_size=N, max_size=N)))


@SETTINGS
@given(in_range(), ROUNDINGS)
def test_quantize_error_is_within_the_modes_bound_and_on_its_side(case, rounding):
    """Round to nearest: |q - x| <= LSB/2. Directed: within one LSB, on the mode's side
    (floor <= x, ceil >= x, toward zero |q| <= |x|, away |q| >= |x|). Both ends of the
    range lie on the grid, so an in-range x never overflows. Every bound is compared
    exactly: q +- LSB and q +- LSB/2 are floats."""
    fmt, x = case
    out = digital.quantize(x, fmt, rounding=rounding, overflow=Overflow.SATURATE)
    q, lsb = np.asarray(out.value), fmt.lsb
    assert not np.any(out.overflowed)
    below = (q <= x) & (x < q + lsb)  # q is x rounded down
    above = (q - lsb < x) & (x <= q)  # rounded up
    ok = {
        Rounding.FLOOR: below,
        Rounding.CEIL: above,
        Rounding.TO_ZERO: np.where(x >= 0, below, above),
        Rounding.AWAY: np.where(x >= 0, above, below),
    }.get(rounding, (q - lsb / 2 <= x) & (x <= q + lsb / 2))
    assert np.all(ok), f"{rounding}: x = {x[~ok]}, q = {q[~ok]}"


@pytest.mark.xfail(
    strict=True,
    reason="XLA on CPU flushes subnormal floats to zero, so quantize sees 0: a positive "
    "subnormal rounds to 0 under ceil and away (below x), a negative one to 0 under floor "
    "and away (above x), instead of one LSB",
)
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_a_subnormal_rounds_like_any_tiny_value(sign):
    """A subnormal x is a nonzero value below half an LSB of any format: the directed
    modes that round it away from zero must give one LSB (as they do for 1e-300)."""
    fmt = QFormat(8, 4)
    x = sign * np.array([5e-324, 2.2e-309, 1e-300])
    up = Rounding.CEIL if sign > 0 else Rounding.FLOOR
    for mode in (up, Rounding.AWAY):
        assert np.asarray(digital.quantize(x, fmt, rounding=mode).raw).tolist() == [sign] * 3


@st.composite
def ties(draw):
    fmt = draw(formats())
    return fmt, draw(raws(fmt, hi=fmt.raw_max - 1))


@SETTINGS
@given(ties(), ROUNDINGS)
def test_a_tie_goes_where_the_mode_says(case, rounding):
    """x = (k + 1/2) LSB exactly: each mode's tie rule (and the directed modes' side)."""
    fmt, k = case
    x = (2 * np.asarray(k, dtype=float) + 1) * (fmt.lsb / 2)
    got = digital.quantize(x, fmt, rounding=rounding).raw
    want = [tie_winner(ki, rounding, ki >= 0) for ki in k]
    assert np.asarray(got).tolist() == want


@st.composite
def anywhere(draw):
    """Values in and far outside the format (beyond 2**59 LSB too), and the extremes."""
    fmt = draw(formats())
    span = 4 * max(-fmt.min_value, fmt.max_value)
    x = st.one_of(st.floats(-span, span), st.floats(-1e30, 1e30))
    return fmt, np.array(draw(st.lists(x, min_size=N, max_size=N)))


@SETTINGS
@given(anywhere(), ROUNDINGS)
def test_quantize_is_monotonic(case, rounding):
    """x1 <= x2 implies q(x1) <= q(x2), for every mode, saturating overflow included."""
    fmt, x = case
    x = np.sort(x)
    q = np.asarray(digital.quantize(x, fmt, rounding=rounding, overflow="saturate").raw)
    assert np.all(np.diff(q) >= 0), (x, q)


@st.composite
def beyond(draw):
    """Values at least one LSB outside the format, on either side."""
    fmt = draw(formats())
    far = st.floats(1.0, 1e6)  # how many LSBs beyond
    n = np.array(draw(st.lists(far, min_size=N, max_size=N)))
    side = np.array(draw(st.lists(st.sampled_from([-1.0, 1.0]), min_size=N, max_size=N)))
    x = np.where(side > 0, fmt.max_value + n * fmt.lsb, fmt.min_value - n * fmt.lsb)
    return fmt, x


@SETTINGS
@given(beyond(), ROUNDINGS)
def test_saturation_clamps_to_the_range_and_flags(case, rounding):
    """x >= max + LSB rounds (monotonically) to at least max + LSB, a grid point outside
    the word, whatever the mode: the result is the format's max, flagged; likewise below."""
    fmt, x = case
    q = digital.quantize(x, fmt, rounding=rounding, overflow="saturate")
    want = np.where(x > 0, fmt.raw_max, fmt.raw_min)
    assert np.array_equal(np.asarray(q.raw), want)
    assert np.all(q.overflowed)


@st.composite
def wrapped(draw):
    """In-range values on a grid three bits finer than the format (ties and between-grid
    values included) and whole multiples m of the format's span 2**int_bits; x + m span
    stays exact in float64 (< 46 significant bits)."""
    fmt = draw(formats())
    r = draw(raws(fmt, 8 * fmt.raw_min, 8 * fmt.raw_max))
    m = draw(st.lists(st.integers(-1024, 1024), min_size=N, max_size=N))
    x = np.asarray(r, dtype=float) * (fmt.lsb / 8)
    return fmt, x, np.asarray(m, dtype=float)


SIGN_FREE = {r for r in Rounding} - {
    Rounding.TO_ZERO,
    Rounding.AWAY,
    Rounding.HALF_AWAY,
    Rounding.HALF_TO_ZERO,
}


@SETTINGS
@given(wrapped(), ROUNDINGS)
def test_wrap_is_modular(case, rounding):
    """Wrapping is two's complement: x + m 2**int_bits becomes its exact rounding (Python
    Fractions) modulo 2**word, flagged exactly where m != 0. Modes that do not look at
    the sign commute with the shift, so there it is the word x itself rounds to. In
    range, wrap and saturate agree."""
    fmt, x, m = case
    span = math.ldexp(1.0, fmt.int_bits)
    base = digital.quantize(x, fmt, rounding=rounding, overflow="wrap")
    sat = digital.quantize(x, fmt, rounding=rounding, overflow="saturate")
    moved = digital.quantize(x + m * span, fmt, rounding=rounding, overflow="wrap")
    assert np.array_equal(np.asarray(base.raw), np.asarray(sat.raw))
    assert not np.any(base.overflowed)
    scale = Fraction(2) ** fmt.frac
    want = [
        fit(round_exact(Fraction(v) * scale, rounding), fmt, Overflow.WRAP)[0] for v in x + m * span
    ]
    assert np.asarray(moved.raw).tolist() == want
    assert np.array_equal(np.asarray(moved.overflowed), m != 0)
    if rounding in SIGN_FREE:
        assert np.array_equal(np.asarray(moved.raw), np.asarray(base.raw))


# -- operations against apytypes (signed formats: apytypes has no unsigned ones) ---------------

APY_MODE = {
    Rounding.FLOOR: apy.QuantizationMode.TRN,
    Rounding.CEIL: apy.QuantizationMode.TRN_INF,
    Rounding.TO_ZERO: apy.QuantizationMode.TRN_ZERO,
    Rounding.AWAY: apy.QuantizationMode.TRN_AWAY,
    Rounding.HALF_UP: apy.QuantizationMode.RND,
    Rounding.HALF_DOWN: apy.QuantizationMode.RND_MIN_INF,
    Rounding.HALF_AWAY: apy.QuantizationMode.RND_INF,
    Rounding.HALF_TO_ZERO: apy.QuantizationMode.RND_ZERO,
    Rounding.HALF_EVEN: apy.QuantizationMode.RND_CONV,
    Rounding.HALF_ODD: apy.QuantizationMode.RND_CONV_ODD,
}
APY_OVERFLOW = {Overflow.WRAP: apy.OverflowMode.WRAP, Overflow.SATURATE: apy.OverflowMode.SAT}
SIGNED = formats(signed=True)


def to_apy(raw, fmt):
    bits = [int(v) % (1 << fmt.word) for v in raw]
    return apy.APyFixedArray(bits, int_bits=fmt.int_bits, frac_bits=fmt.frac)


def apy_ints(x):
    """The signed stored integers of an apytypes array."""
    return [b - (1 << x.bits) if b >> (x.bits - 1) else b for b in map(int, x.to_bits())]


def apy_cast(exact, fmt, rounding, overflow):
    """(raws, flags): ``exact`` rounded and fitted into ``fmt`` by apytypes; a flag where
    the value rounded to ``fmt.frac`` bits (in a word wide enough) lies outside ``fmt``."""
    q = APY_MODE[rounding]
    y = exact.cast(
        int_bits=fmt.int_bits, frac_bits=fmt.frac, quantization=q, overflow=APY_OVERFLOW[overflow]
    )
    wide = exact.cast(int_bits=exact.int_bits + 2, frac_bits=fmt.frac, quantization=q)
    flags = [not fmt.raw_min <= v <= fmt.raw_max for v in apy_ints(wide)]
    return apy_ints(y), flags


def fixed(raw, fmt):
    return digital.Fixed.from_raw(np.asarray(raw, dtype=np.int64), fmt)


def assert_matches(got, want, what):
    raw, flags = want
    assert np.asarray(got.raw).tolist() == raw, what
    assert np.asarray(got.overflowed).tolist() == flags, what


@st.composite
def two_formats(draw, same=False):
    fa = draw(SIGNED)
    fb = fa if same else draw(SIGNED)
    return fa, draw(raws(fa)), fb, draw(raws(fb)), draw(SIGNED)


@SETTINGS
@given(two_formats(), ROUNDINGS, OVERFLOWS)
def test_cast_matches_apytypes(case, rounding, overflow):
    fa, ra, _, _, out = case
    got = digital.cast(fixed(ra, fa), out, rounding=rounding, overflow=overflow)
    assert_matches(got, apy_cast(to_apy(ra, fa), out, rounding, overflow), f"{fa} -> {out}")


@SETTINGS
@given(two_formats(), ROUNDINGS, OVERFLOWS)
def test_mul_matches_apytypes_and_commutes(case, rounding, overflow):
    fa, ra, fb, rb, out = case
    a, b = fixed(ra, fa), fixed(rb, fb)
    got = digital.mul(a, b, out, rounding=rounding, overflow=overflow)
    # The exact oracle: the product of Python integers, rounded and fitted exactly.
    scale = Fraction(1 << out.frac, 1 << (fa.frac + fb.frac))
    exact = [
        fit(round_exact(x * y * scale, rounding), out, overflow)
        for x, y in zip(ra, rb, strict=True)
    ]
    want = ([r for r, _ in exact], [f for _, f in exact])
    assert_matches(got, want, f"{fa} * {fb} -> {out}")
    # apytypes too, where its cast stays within 64 bits: a wide product cast to more
    # fraction bits than it has overflows inside apytypes (sQ30.0 * sQ30.0 -> sQ2.6
    # saturates a positive 1.4e17 to -2), so it is no oracle there.
    if fa.word + fb.word + max(0, out.frac - fa.frac - fb.frac) <= 64:
        apy_want = apy_cast(to_apy(ra, fa) * to_apy(rb, fb), out, rounding, overflow)
        assert_matches(got, apy_want, f"{fa} * {fb} -> {out} (apytypes)")
    swapped = digital.mul(b, a, out, rounding=rounding, overflow=overflow)
    assert_matches(swapped, want, "mul commutes")


@SETTINGS
@given(two_formats(same=True), OVERFLOWS)
def test_add_matches_apytypes_and_commutes(case, overflow):
    fa, ra, _, rb, _ = case
    a, b = fixed(ra, fa), fixed(rb, fa)
    want = apy_cast(to_apy(ra, fa) + to_apy(rb, fa), fa, Rounding.FLOOR, overflow)
    assert_matches(digital.add(a, b, overflow=overflow), want, f"add {fa}")
    assert_matches(digital.add(b, a, overflow=overflow), want, "add commutes")
    exact = ~np.asarray(want[1])
    total = values(fa, ra) + values(fa, rb)  # exact: 33 significant bits at most
    assert np.array_equal(digital.add(a, b).value[exact], total[exact])


@st.composite
def short_operands(draw):
    fa, fb = draw(formats(signed=True, max_word=16)), draw(formats(signed=True, max_word=16))
    return fa, draw(raws(fa)), fb, draw(raws(fb))


@SETTINGS
@given(short_operands(), ROUNDINGS, OVERFLOWS)
def test_a_product_into_a_wide_enough_format_is_exact(case, rounding, overflow):
    """wa + wb bits with fa + fb fraction bits hold every product of the two formats
    (even (-2**(wa-1)) (-2**(wb-1)) = 2**(wa+wb-2)): no rounding, no overflow, any mode."""
    fa, ra, fb, rb = case
    out = QFormat(fa.word + fb.word, fa.frac + fb.frac)
    got = digital.mul(fixed(ra, fa), fixed(rb, fb), out, rounding=rounding, overflow=overflow)
    assert np.array_equal(np.asarray(got.value), values(fa, ra) * values(fb, rb))
    assert not np.any(got.overflowed)


# -- functions --------------------------------------------------------------------------------


@st.composite
def sqrt_cases(draw):
    fa, out = draw(formats()), draw(formats())
    return fa, draw(raws(fa)), out


@SETTINGS
@given(sqrt_cases(), ROUNDINGS, OVERFLOWS)
def test_sqrt_is_correctly_rounded_and_monotonic(case, rounding, overflow):
    """sqrt(raw 2**-fa) 2**fo rounded by the mode, from Python's exact integer square root
    (the halfway comparison 4 x vs (2 R + 1)**2 in Fractions); negatives give 0, flagged.
    Correct rounding of an increasing function is monotonic: sorted inputs, sorted roots
    (checked on its own under saturation, where fitting is monotonic too)."""
    fa, raw, out = case
    got = digital.sqrt(fixed(raw, fa), out, rounding=rounding, overflow=overflow)
    want_raw, want_flag = [], []
    for r in raw:
        if r < 0:
            want_raw.append(0)
            want_flag.append(True)
            continue
        x = Fraction(r) * Fraction(2) ** (2 * out.frac - fa.frac)  # (sqrt(value) 2**fo)**2
        root = math.isqrt(math.floor(x))
        exact = Fraction(root) ** 2 == x
        half = (4 * x > (2 * root + 1) ** 2) - (4 * x < (2 * root + 1) ** 2)
        if exact:
            q = root
        elif rounding in NEAREST and half != 0:
            q = root + (half > 0)
        elif rounding in NEAREST:
            q = tie_winner(root, rounding, True)
        else:
            q = root + (rounding in (Rounding.CEIL, Rounding.AWAY))
        v, flag = fit(q, out, overflow)
        want_raw.append(v)
        want_flag.append(flag)
    assert np.asarray(got.raw).tolist() == want_raw
    assert np.asarray(got.overflowed).tolist() == want_flag
    ordered = fixed(sorted(raw), fa)
    roots = np.asarray(digital.sqrt(ordered, out, rounding=rounding, overflow="saturate").raw)
    assert np.all(np.diff(roots) >= 0)


def pi_raws(fmt):
    """The stored pi and 2 pi of ``fmt`` (``digital.constant``'s rounding)."""
    return (int(digital.constant(c, fmt).raw) for c in (math.pi, 2 * math.pi))


@st.composite
def angles(draw, consistent=True):
    """Angles with |theta| < 3 pi (what one reduction step handles), the edges +-pi and
    +-2 pi and their neighbours among them, in signed formats that hold +-3 pi: 4-6
    integer bits, words 8-32. ``consistent``: only formats whose 2 pi is twice their pi
    (the others: test_wrap_angle_of_pi_in_a_format_whose_two_pi_is_not_twice_its_pi)."""
    word = draw(st.integers(8, 32))
    fmt = QFormat(word, word - draw(st.integers(4, 6)))
    pi, two_pi = pi_raws(fmt)
    if consistent:
        assume(two_pi == 2 * pi)
    bound = int(3 * math.pi / fmt.lsb) - 1
    lo, hi = max(-bound, fmt.raw_min), min(bound, fmt.raw_max)
    edges = [s * (c + d) for s in (-1, 1) for c in (pi, two_pi) for d in (-1, 0, 1)]
    edges = [e for e in edges if lo <= e <= hi]
    value = st.one_of(st.integers(lo, hi), st.sampled_from(edges))
    return fmt, draw(st.lists(value, min_size=N, max_size=N))


@SETTINGS
@given(angles(consistent=False))
def test_wrap_angle_subtracts_whole_turns(case):
    """theta - k 2pi_q with 2pi_q the format's 2 pi, exactly (the values are exact
    floats), k in {-1, 0, 1}, never flagged."""
    fmt, raw = case
    w, k = digital.wrap_angle(fixed(raw, fmt))
    two_pi = float(digital.constant(2 * math.pi, fmt).value)
    assert np.array_equal(np.asarray(w.value) + np.asarray(k) * two_pi, values(fmt, raw))
    assert set(np.asarray(k).tolist()) <= {-1, 0, 1}
    assert not np.any(w.overflowed)


@SETTINGS
@given(angles())
def test_wrap_angle_lands_in_one_period_and_is_idempotent(case):
    """The result lies in [-pi_q, pi_q), and a wrapped angle wraps to itself with k = 0."""
    fmt, raw = case
    w, _ = digital.wrap_angle(fixed(raw, fmt))
    pi = float(digital.constant(math.pi, fmt).value)
    assert np.all((-pi <= w.value) & (w.value < pi)), (pi, w.value)
    again, k2 = digital.wrap_angle(w)
    assert np.array_equal(np.asarray(again.raw), np.asarray(w.raw))
    assert not np.any(np.asarray(k2))


@pytest.mark.xfail(
    strict=True,
    reason="wrap_angle subtracts the format's own 2 pi, which in some formats is twice "
    "its pi plus one LSB (sQ4.4: pi = 50, 2 pi = 101 LSB); theta = pi_q then wraps to "
    "-pi_q - 1 LSB, outside [-pi, pi), and wrapping that again gives pi_q back",
)
@pytest.mark.parametrize("fmt", [QFormat(8, 4), QFormat(20, 16), QFormat(32, 27)], ids=str)
def test_wrap_angle_of_pi_in_a_format_whose_two_pi_is_not_twice_its_pi(fmt):
    pi, two_pi = pi_raws(fmt)
    assert two_pi == 2 * pi + 1  # the case in question
    w, _ = digital.wrap_angle(fixed([pi], fmt))
    again, _ = digital.wrap_angle(w)
    assert -pi <= int(w.raw[0]) < pi
    assert int(again.raw[0]) == int(w.raw[0])
