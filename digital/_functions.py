"""Elementary functions as an MCU without an FPU computes them: sine and cosine (CORDIC,
a Taylor polynomial, or a table with linear interpolation), sinc, square root, and the
angle wrap an odometer needs.

They are written with the counted fixed-point operations of ``digital._fixed``, so their
cost is whatever they execute. Short conditionals (quadrant folding, a sign fix) are
written branch-free and charged their longer side. Internal additions use wrap-around
arithmetic: the working formats are chosen so that they cannot overflow, and an overflow
would still be flagged and tallied.
"""

import math

import jax.numpy as jnp
import numpy as np

from digital import _ledger
from digital._fixed import (
    DEFAULT_OVERFLOW,
    DEFAULT_ROUNDING,
    Fixed,
    _new,
    abs_,
    add,
    add_or_sub,
    cast,
    constant,
    greater,
    greater_equal,
    is_negative,
    less,
    mul,
    neg,
    select,
    shift_right,
    sub,
)
from digital._qformat import QFormat
from digital._rounding import Overflow, as_overflow, as_rounding, fit_word, shift_round

_WRAP = Overflow.WRAP
METHODS = ("cordic", "taylor", "table")
MAX_TABLE_LENGTH = 2**16


def _angle_format(word):
    """[-2, 2) rad in ``word`` bits: the reduced angle |z| <= pi/2."""
    return QFormat(word, word - 2)


def _fold(theta, work, rounding):
    """theta in [-pi, pi] -> z in [-pi/2, pi/2] (``work`` format) and whether cos flips.

    sin(pi - t) = sin t and cos(pi - t) = -cos t (and the same about -pi). Charged: two
    compares and one subtraction.
    """
    f = theta.fmt
    half_pi = constant(math.pi / 2, f)
    pi, minus_pi = constant(math.pi, f), constant(-math.pi, f)
    hi, lo = greater(theta, half_pi), less(theta, constant(-math.pi / 2, f))
    flip = hi | lo
    base = select(lo, minus_pi, pi)
    # unfolded elements subtract base from itself: the unused result must not overflow
    folded = sub(base, select(flip, theta, base), overflow=_WRAP)
    z = select(flip, folded, theta)
    return cast(z, work, rounding=rounding, overflow=_WRAP), flip


def cordic_steps(word):
    """Number of CORDIC rotations for a ``word``-bit result: one per fraction bit."""
    return _angle_format(word).frac


def _cordic(z, out, rounding):
    """CORDIC in rotation mode: (cos z, sin z) in ``z``'s format for |z| <= pi/2.

    (``out`` sets the number of steps.)

    Each step tests the sign of the residual angle, shifts x and y right by i bits (an
    arithmetic shift, i.e. floor) and adds or subtracts: no multiplier at all. The gain
    prod 1/sqrt(1 + 4**-i) is folded into the starting x.
    """
    fmt = z.fmt
    steps = cordic_steps(out.word)
    gain = math.prod(1.0 / math.sqrt(1.0 + 4.0**-i) for i in range(steps))
    x = constant(np.full(z.shape, gain), fmt)
    y = constant(np.zeros(z.shape), fmt)
    for i in range(steps):
        negative = is_negative(z)
        xs, ys = shift_right(x, i, rounding=rounding), shift_right(y, i, rounding=rounding)
        x, y = (
            add_or_sub(x, ys, ~negative, overflow=_WRAP),
            add_or_sub(y, xs, negative, overflow=_WRAP),
        )
        z = add_or_sub(z, constant(math.atan(2.0**-i), fmt), ~negative, overflow=_WRAP)
    return x, y


def taylor_terms(word):
    """Terms (after the leading one) of the sine and cosine series for a ``word``-bit
    result on |w| <= pi/4: the first term left out is below a quarter LSB."""
    tol = _angle_format(word).lsb / 4
    w = math.pi / 4
    n_sin = next(k for k in range(1, 20) if w ** (2 * k + 3) / math.factorial(2 * k + 3) < tol)
    n_cos = next(k for k in range(1, 20) if w ** (2 * k + 2) / math.factorial(2 * k + 2) < tol)
    return n_sin, n_cos


def _horner(u, coefs, rounding):
    """coefs[0] + u coefs[1] + u**2 coefs[2] + ... (Horner, every product rounded)."""
    fmt = QFormat(u.fmt.word, u.fmt.word)  # [-1/2, 1/2): every coefficient fits
    p = constant(coefs[-1], fmt, rounding="half_even")
    for c in reversed(coefs[:-1]):
        p = add(mul(u, p, fmt, rounding=rounding, overflow=_WRAP), constant(c, fmt), overflow=_WRAP)
    return p


def _taylor(z, out, rounding):
    """Taylor series on |w| <= pi/4 after the octant fold w = pi/2 - |z| (swapping sine and
    cosine): sin w = w + w**3 q_s(w**2), cos w = 1 + w**2 q_c(w**2), q by Horner.
    Returns (cos z, sin z) in ``out``."""
    word = out.word
    a = abs_(z, overflow=_WRAP)
    octant = greater(a, constant(math.pi / 4, z.fmt))
    a = select(octant, sub(constant(math.pi / 2, z.fmt), a, overflow=_WRAP), a)
    wf = QFormat(word, word - 1)  # [-1, 1): w <= pi/4, w**2 <= 0.62
    w = cast(a, wf, rounding=rounding, overflow=_WRAP)
    u = mul(w, w, wf, rounding=rounding, overflow=_WRAP)
    n_sin, n_cos = taylor_terms(word)
    q_s = _horner(u, [(-1) ** k / math.factorial(2 * k + 1) for k in range(1, n_sin + 1)], rounding)
    q_c = _horner(u, [(-1) ** k / math.factorial(2 * k) for k in range(1, n_cos + 1)], rounding)
    w3 = mul(w, u, QFormat(word, word), rounding=rounding, overflow=_WRAP)
    sin_w = add(
        cast(w, out, rounding=rounding, overflow=_WRAP),
        mul(w3, q_s, out, rounding=rounding, overflow=_WRAP),
        overflow=_WRAP,
    )
    cos_w = add(
        constant(np.ones(z.shape), out),
        mul(u, q_c, out, rounding=rounding, overflow=_WRAP),
        overflow=_WRAP,
    )
    cos_a, sin_a = select(octant, sin_w, cos_w), select(octant, cos_w, sin_w)
    negative = z.raw < 0  # the sign test was recorded by abs_
    return cos_a, select(negative, neg(sin_a, overflow=_WRAP), sin_a)


def table_error(table_length):
    """Worst error of linear interpolation of sin over a quarter wave cut into
    ``table_length`` intervals: h**2 / 8 with h = pi / (2 N) (max |sin''| = 1)."""
    return (math.pi / (2 * table_length)) ** 2 / 8


def shortest_table(word):
    """The shortest power-of-two quarter-wave table for a ``word``-bit sine: the
    interpolation error h**2/8 (:func:`table_error`) at most one LSB of Q2.(word-2)
    (8 bits: 8 intervals, 16 bits: 128, 24 bits: 2048, 32 bits: 32768)."""
    lsb = _angle_format(word).lsb
    n = 2
    while table_error(n) > lsb:
        n *= 2
    return n


def _word_bytes(bits):
    """Bytes of one value in the memory of a 16-bit MCU: whole 16-bit words."""
    return 2 * math.ceil(bits / 16)


def table_rom_bytes(table_length, word):
    """Flash bytes of the sine table: N + 3 entries (the quarter wave sin(k pi / (2N)),
    k = 0..N, and one guard entry at each end so both neighbours of every index exist)
    and the index scale 2N/pi, each in ``word``-bit values."""
    return (table_length + 4) * _word_bytes(word)


def check_table_length(table_length, word):
    """``table_length`` if it is a power of two from :func:`shortest_table` up to 2**16,
    else a ``ValueError``."""
    lo = shortest_table(word)
    ok = (
        isinstance(table_length, int)
        and not isinstance(table_length, bool)
        and lo <= table_length <= MAX_TABLE_LENGTH
        and table_length & (table_length - 1) == 0
    )
    if not ok:
        raise ValueError(
            f"table_length must be a power of two in [{lo}, {MAX_TABLE_LENGTH}] for a "
            f"{word}-bit sine (shorter tables interpolate with an error (pi/(2N))**2/8 "
            f"above one LSB); got {table_length!r}"
        )
    return table_length


def _table(z, out, rounding, table_length):
    """Quarter-wave table with linear interpolation: (cos z, sin z) for |z| <= pi/2.

    a = |z|, p = a 2N/pi (one product), i = floor(p) (a shift), f = p - i (a mask);
    sin a = T[i] + f (T[i+1] - T[i]) and, by the mirror sin(pi/2 - a) with the same i and
    f, cos a = T[N-i] + f (T[N-i-1] - T[N-i]): per value two table reads, one product and
    two additions. Worst error: h**2/8 (:func:`table_error`) plus the roundings of the
    entries, of p and of the product (about two LSB)."""
    word, n_tab = out.word, table_length
    fmt = _angle_format(word)
    levels = int(math.log2(n_tab))
    a = abs_(z, overflow=_WRAP)
    scale = constant(2 * n_tab / math.pi, QFormat.fit(2 * n_tab / math.pi, word))
    frac_p = min(word - 1, 30 - levels)  # p < N + 1 in at most 32 bits
    p = mul(a, scale, QFormat(frac_p + levels + 2, frac_p), rounding=rounding, overflow=_WRAP)
    n = math.prod(z.shape)
    _ledger.record_op("shift", n=n, word=p.fmt.word, bits=frac_p)  # i = p >> frac_p
    _ledger.record_op("add", n=n, word=p.fmt.word)  # f = p & mask
    _ledger.record_op("add", n=n, word=16)  # j = N - i
    i = p.raw >> frac_p
    f = Fixed(p.raw - (i << frac_p), jnp.zeros(z.shape, bool), QFormat(frac_p + 1, frac_p))
    k = np.arange(-1, n_tab + 2)
    table = jnp.asarray(np.asarray(constant(np.sin(k * math.pi / (2 * n_tab)), fmt).raw))
    _ledger.record_op("load", n=4 * n, word=word)

    def entry(idx):  # idx counts from k = -1
        return Fixed(table[idx], jnp.zeros(z.shape, bool), fmt)

    def interpolate(t0, t1):
        step = mul(f, sub(t1, t0, overflow=_WRAP), fmt, rounding=rounding, overflow=_WRAP)
        return add(t0, step, overflow=_WRAP)

    sin_a = interpolate(entry(i + 1), entry(i + 2))
    j = n_tab - i
    cos_a = interpolate(entry(j + 1), entry(j))
    negative = z.raw < 0  # the sign test was recorded by abs_
    return cos_a, select(negative, neg(sin_a, overflow=_WRAP), sin_a)


def sin_cos(theta, out=None, *, method="taylor", rounding=DEFAULT_ROUNDING, table_length=None):
    """(sin theta, cos theta) of an angle in rad with |theta| <= pi, in format ``out``.

    ``method``: ``"cordic"`` (shift-and-add rotations, one per fraction bit),
    ``"taylor"`` (octant fold and Taylor polynomials by Horner, the number of terms set by
    the word length) or ``"table"`` (a quarter-wave table of ``table_length`` intervals
    in flash, a power of two, by default :func:`shortest_table` of the word; linear
    interpolation, two reads, one product and two additions per value). The default
    ``out`` is [-2, 2) in ``theta``'s word length. The result is recorded as one call of
    ``sin_cos`` whose inner operations are counted too. Angles beyond pi fold wrongly:
    reduce them first (:func:`wrap_angle`).

    >>> import math
    >>> from digital import QFormat, quantize, sin_cos
    >>> t = quantize(math.pi / 6, QFormat(16, 13))
    >>> s, c = sin_cos(t)
    >>> round(float(s.value), 4), round(float(c.value), 4)
    (0.5, 0.866)
    >>> s, c = sin_cos(t, method="taylor")
    >>> round(float(s.value), 4), round(float(c.value), 4)
    (0.5, 0.866)
    """
    if not isinstance(theta, Fixed) or not theta.fmt.signed:
        raise ValueError("theta must be a digital.Fixed value in a signed format")
    if method not in METHODS:
        raise ValueError(f"method must be one of {', '.join(METHODS)}; got {method!r}")
    if theta.fmt.max_value < math.pi:
        raise ValueError(f"theta's format {theta.fmt} must hold +-pi (int_bits >= 3)")
    out = out or _angle_format(theta.fmt.word)
    if out.max_value < 1.0 or not out.signed:
        raise ValueError(f"out must be a signed format that holds +-1; got {out}")
    if method == "table":
        table_length = check_table_length(
            shortest_table(out.word) if table_length is None else table_length, out.word
        )
    elif table_length is not None:
        raise ValueError(f"table_length is for method='table' only; got method={method!r}")
    rounding = as_rounding(rounding)
    with _ledger.in_call("sin_cos", n=math.prod(theta.shape), word=out.word):
        z, flip = _fold(theta, _angle_format(out.word), rounding)
        if method == "cordic":
            c, s = _cordic(z, out, rounding)
        elif method == "table":
            c, s = _table(z, out, rounding, table_length)
        else:
            c, s = _taylor(z, out, rounding)
        c = select(flip, neg(c, overflow=_WRAP), c)
        return cast(s, out, rounding=rounding), cast(c, out, rounding=rounding)


def sinc_terms(word, x_max):
    """Terms (after the leading one) of sinc x = 1 - x**2/6 + x**4/120 - ... for a
    ``word``-bit result (Q2.(word-2)) on |x| <= ``x_max`` rad: the first term left out,
    x_max**(2n+2)/(2n+3)!, is below a quarter LSB."""
    if not (math.isfinite(x_max) and 0 <= x_max < 1):
        raise ValueError(f"x_max must be in [0, 1) rad for the sinc series; got {x_max!r}")
    tol = _angle_format(word).lsb / 4
    return next(k for k in range(1, 20) if x_max ** (2 * k + 2) / math.factorial(2 * k + 3) < tol)


def sinc(x, out, *, x_max, rounding=DEFAULT_ROUNDING):
    """sin(x)/x for |x| <= ``x_max`` < 1 rad by its even series, inline (no call):
    1 + u q(u), u = x**2, q by Horner with :func:`sinc_terms` coefficients
    (-1/6, 1/120, ...). Truncation below a quarter LSB of ``out``; no division, no x = 0
    case. The working formats cannot overflow (|u| < 1, |u q| < 1/6), so sums wrap.

    >>> from digital import QFormat, quantize, sinc
    >>> round(float(sinc(quantize(0.5, QFormat(16, 14)), QFormat(16, 14), x_max=0.5).value), 4)
    0.9589
    """
    if not isinstance(x, Fixed) or not x.fmt.signed:
        raise ValueError("x must be a digital.Fixed value in a signed format")
    if out.max_value < 1.0 or not out.signed:
        raise ValueError(f"out must be a signed format that holds 1; got {out}")
    rounding = as_rounding(rounding)
    n = sinc_terms(out.word, x_max)
    u = mul(x, x, QFormat(out.word, out.word - 1), rounding=rounding, overflow=_WRAP)
    q = _horner(u, [(-1) ** k / math.factorial(2 * k + 1) for k in range(1, n + 1)], rounding)
    return add(
        constant(np.ones(x.shape), out),
        mul(u, q, out, rounding=rounding, overflow=_WRAP),
        overflow=_WRAP,
    )


def wrap_angle(theta):
    """theta - 2 pi k in [-pi, pi) and the turn count k in {-1, 0, 1}: one reduction step,
    right for |theta| < 3 pi (two compares and one addition, charged always).

    >>> import math
    >>> from digital import QFormat, quantize, wrap_angle
    >>> t, k = wrap_angle(quantize([3.5, -3.5, 1.0], QFormat(16, 12)))
    >>> [round(v, 3) for v in t.value.tolist()], k.tolist()
    ([-2.783, 2.783, 1.0], [1, -1, 0])
    """
    f = theta.fmt
    if f.max_value < math.pi or not f.signed:
        raise ValueError(f"theta's format {f} must be signed and hold +-pi")
    up = greater_equal(theta, constant(math.pi, f))
    down = less(theta, constant(-math.pi, f))
    zero = constant(0.0, f)
    step = select(up, constant(-2 * math.pi, f), select(down, constant(2 * math.pi, f), zero))
    turns = up.astype(jnp.int64) - down.astype(jnp.int64)
    return add(theta, step, overflow=_WRAP), turns


def sqrt(a, out=None, *, rounding=DEFAULT_ROUNDING, overflow=DEFAULT_OVERFLOW):
    """Square root by the digit-by-digit (shift-and-subtract) method, rounded exactly.

    Two radicand bits per step; the exact remainder gives a sticky bit, so every rounding
    mode is exact. Negative inputs give 0 and count as overflows (out of range). Recorded
    as one ``sqrt`` operation (a software routine, like division).

    >>> from digital import QFormat, quantize, sqrt
    >>> float(sqrt(quantize(2.0, QFormat(16, 12))).value)
    1.414306640625
    >>> float(sqrt(quantize(2.0, QFormat(16, 12)), rounding="floor").value)
    1.4140625
    """
    if not isinstance(a, Fixed):
        raise ValueError("sqrt: a must be a digital.Fixed value")
    out = out or a.fmt
    rounding, overflow = as_rounding(rounding), as_overflow(overflow)
    n = math.prod(a.shape)
    _ledger.record_op("sqrt", n=n, word=max(a.fmt.word, out.word))
    if overflow is Overflow.SATURATE:
        _ledger.record_op("compare", n=2 * n, word=out.word)
    guard = max(2, -(-(a.fmt.frac - 2 * out.frac) // 2))
    e = 2 * (out.frac + guard) - a.fmt.frac  # radicand = raw 2**e, e >= 0
    negative = a.raw < 0
    r = jnp.where(negative, 0, a.raw)
    bits = a.fmt.word + e + (a.fmt.word + e) % 2
    root = jnp.zeros_like(r)
    rem = jnp.zeros_like(r)
    for j in range(bits // 2 - 1, -1, -1):
        pos = 2 * j - e  # radicand bit 2j is bit `pos` of raw
        pair = (r >> pos) & 3 if pos >= 0 else (r << -pos) & 3
        rem = (rem << 2) | pair
        trial = (root << 2) | 1
        take = rem >= trial
        rem = jnp.where(take, rem - trial, rem)
        root = (root << 1) | take.astype(jnp.int64)
    sticky = (rem != 0).astype(jnp.int64)
    q = shift_round((root << 1) | sticky, guard + 1, rounding)
    raw, flag = fit_word(q, out, overflow)
    return _new(raw, flag | negative, a.overflowed, out)
