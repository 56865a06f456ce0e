"""Fixed-point values and their arithmetic, bit-exact and usable under jit/vmap.

A :class:`Fixed` is an int64 array of stored words, a boolean array of sticky overflow flags
and a static :class:`QFormat`. Arithmetic is explicit, as on an MCU: add and subtract need
operands of one format (mixing formats without a cast is an error), a product is formed at
full precision (``frac_a + frac_b`` fraction bits, at most 62 magnitude bits) and then cast
once to the output format, a quotient is generated bit by bit and rounded exactly. Every
operation reports what it costs (``digital.count_ops``) and how many elements overflowed
(``digital.overflow_tally``); overflowed elements are also flagged on the result, and the
flag is inherited by everything computed from them.
"""

import functools
import math
from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from digital import _ledger
from digital._qformat import QFormat
from digital._rounding import (
    Overflow,
    Rounding,
    as_overflow,
    as_rounding,
    fit_word,
    record_fit,
    requantize,
    shift_round,
)

DEFAULT_ROUNDING = Rounding.HALF_EVEN
DEFAULT_OVERFLOW = Overflow.SATURATE


def _is_traced(x):
    return isinstance(x, jax.core.Tracer)


def _check_format(fmt, name="fmt"):
    if not isinstance(fmt, QFormat):
        raise ValueError(f"{name} must be a digital.QFormat; got {type(fmt).__name__}")


class Fixed(eqx.Module):
    """Fixed-point values: stored words ``raw`` (int64) in the static format ``fmt``.

    The value is ``raw * 2**-fmt.frac``. ``overflowed`` flags, per element, that an
    overflow happened in this value or anything it was computed from.

    Attributes:
        raw: stored integers, int64, within ``fmt``'s word.
        overflowed: bool, same shape as ``raw``.
        fmt: static :class:`QFormat`.

    >>> from digital import QFormat, quantize
    >>> a = quantize(1.3, QFormat(8, 5))
    >>> int(a.raw), float(a.value), str(a.fmt)
    (42, 1.3125, 'sQ3.5')
    """

    raw: jax.Array
    overflowed: jax.Array
    fmt: QFormat = eqx.field(static=True)

    @classmethod
    def from_raw(cls, raw, fmt):
        """Values from stored integers, checked (outside jit) to lie within the word.

        >>> from digital import Fixed, QFormat
        >>> float(Fixed.from_raw(-3, QFormat(8, 2)).value)
        -0.75
        """
        _check_format(fmt)
        if not _is_traced(raw):
            arr = np.asarray(raw)
            if arr.dtype.kind not in "iu":
                raise ValueError(f"raw must be integers; got dtype {arr.dtype}")
            if arr.size and (arr.min() < fmt.raw_min or arr.max() > fmt.raw_max):
                raise ValueError(
                    f"raw must be in [{fmt.raw_min}, {fmt.raw_max}] for {fmt}; "
                    f"got values in [{arr.min()}, {arr.max()}]"
                )
        raw = jnp.asarray(raw, dtype=jnp.int64)
        return cls(raw, jnp.zeros(raw.shape, dtype=bool), fmt)

    @property
    def shape(self):
        return self.raw.shape

    @property
    def value(self):
        """The values as float64 (exact: a word has at most 32 bits)."""
        return self.raw.astype(jnp.float64) * self.fmt.lsb

    def __getitem__(self, index):
        return Fixed(self.raw[index], self.overflowed[index], self.fmt)

    def __len__(self):
        if not self.raw.ndim:
            raise TypeError("len() of a scalar Fixed")
        return self.raw.shape[0]

    def __iter__(self):  # explicit: jnp indexing never raises IndexError to end a loop
        return (self[i] for i in range(len(self)))

    def __repr__(self):
        if _is_traced(self.raw):
            return f"Fixed({self.fmt}, shape={self.shape})"
        return f"Fixed({self.fmt}, value={np.asarray(self.value)!r})"


def _n(*shapes):
    return math.prod(jnp.broadcast_shapes(*shapes))


def _new(raw, flag, inherited, fmt):
    _ledger.record_overflow(flag)
    return Fixed(raw, flag | inherited, fmt)


def _same_format(a, b, op):
    if not isinstance(a, Fixed) or not isinstance(b, Fixed):
        raise ValueError(f"{op}: both operands must be digital.Fixed values")
    if a.fmt != b.fmt:
        raise ValueError(
            f"{op}: operands have formats {a.fmt} and {b.fmt}; mixing Q formats needs an "
            f"explicit digital.cast of one of them"
        )


class _Word(NamedTuple):
    """A format's word length and integer bounds as data (int64), for :func:`fit_word`."""

    word: jax.Array
    raw_min: jax.Array
    raw_max: jax.Array


def _quantize_raw(x, fmt, rounding, overflow):
    """Float64 ``x`` -> (raw, overflowed) in ``fmt``; NaN -> 0, +-inf -> saturated."""
    word = _Word(*(jnp.asarray(v, jnp.int64) for v in (fmt.word, fmt.raw_min, fmt.raw_max)))
    return _quantize_core(x, jnp.asarray(fmt.frac, jnp.int64), word, rounding, overflow)


# Jitted, with the format as data and the modes static: one compiled program per shape
# and modes serves every format (constants quantised at set-up come in dozens of formats),
# and a constant costs one dispatch instead of a score of eager ops.
@functools.partial(jax.jit, static_argnums=(3, 4))
def _quantize_core(x, frac, fmt, rounding, overflow):
    x = jnp.asarray(x, dtype=jnp.float64)
    finite = jnp.isfinite(x)
    xs = jnp.where(finite, x, 0.0)
    # |x 2**frac| >= 2**59 lies far outside any word: keep only its exact low bits.
    big = jnp.abs(xs) >= jnp.ldexp(1.0, 59 - frac)
    # Otherwise x 2**(frac + 2) (exact: a power of two) to an integer with a sticky bit:
    # m = 2 floor(x 2**(frac+2)) + inexact, |m| < 2**62, then one biased shift by 3.
    y = jnp.where(big, 0.0, xs) * jnp.ldexp(1.0, frac + 2)
    y_floor = jnp.floor(y)
    m = 2 * y_floor.astype(jnp.int64) + (y != y_floor).astype(jnp.int64)
    q = shift_round(m, 3, rounding)
    # Low bits of a huge (integer-valued) x 2**frac = m 2**(e + frac - 53), m < 2**53.
    m, e = jnp.frexp(xs)
    mant = (m * 2.0**53).astype(jnp.int64)
    sh = e.astype(jnp.int64) + (frac - 53)
    low = jnp.where(sh >= 64, 0, mant << jnp.clip(sh, 0, 63))
    q = jnp.where(big, low, q)
    raw, flag = fit_word(q, fmt, overflow, big=big, big_positive=xs > 0)
    # Not finite: no fixed-point value. Saturate (NaN -> 0) and flag, whatever the mode.
    raw = jnp.where(
        finite, raw, jnp.where(jnp.isnan(x), 0, jnp.where(x > 0, fmt.raw_max, fmt.raw_min))
    )
    return raw, flag | ~finite


def quantize(x, fmt, *, rounding=DEFAULT_ROUNDING, overflow=DEFAULT_OVERFLOW):
    """Float64 values to fixed point in ``fmt``, rounded and fitted by the given modes.

    NaN or infinite inputs raise a ``ValueError`` outside jit; traced ones (no check is
    possible) become 0 (NaN) or the saturated extreme (+-inf) and count as overflows.

    >>> from digital import QFormat, quantize
    >>> q = QFormat(8, 4)
    >>> [float(quantize(v, q).value) for v in (0.03125, 0.09375, 100.0)]
    [0.0, 0.125, 7.9375]
    >>> float(quantize(100.0, q, overflow="wrap").value), bool(quantize(100.0, q).overflowed)
    (4.0, True)
    >>> quantize(float("nan"), q)
    Traceback (most recent call last):
    ValueError: x must be finite to quantise (NaN and inf have no fixed-point value); got [nan]
    """
    _check_format(fmt)
    rounding, overflow = as_rounding(rounding), as_overflow(overflow)
    if not _is_traced(x):
        arr = np.asarray(x, dtype=float)
        if not np.all(np.isfinite(arr)):
            bad = np.array2string(arr[~np.isfinite(arr)], threshold=6)
            raise ValueError(
                f"x must be finite to quantise (NaN and inf have no fixed-point value); got {bad}"
            )
    raw, flag = _quantize_raw(x, fmt, rounding, overflow)
    return _new(raw, flag, jnp.zeros_like(flag), fmt)


def constant(x, fmt, *, rounding=DEFAULT_ROUNDING):
    """A constant (as an MCU holds it in flash): quantised now, even under jit; no ops.

    Raises a ``ValueError`` if ``x`` does not fit ``fmt``.

    >>> from digital import QFormat, constant
    >>> float(constant(3.14159, QFormat(16, 13)).value)
    3.1416015625
    """
    _check_format(fmt)
    rounding = as_rounding(rounding)
    arr = np.asarray(x, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"x must be finite for a constant; got {arr}")
    _ledger.record_constant(n=arr.size, word=fmt.word)
    with jax.ensure_compile_time_eval():
        raw, flag = _quantize_raw(arr, fmt, rounding, Overflow.SATURATE)
        if bool(np.any(np.asarray(flag))):
            raise ValueError(
                f"x = {np.array2string(arr, threshold=6)} does not fit {fmt} "
                f"(range [{fmt.min_value:g}, {fmt.max_value:g}])"
            )
        return Fixed(raw, jnp.zeros(raw.shape, dtype=bool), fmt)


def cast(a, fmt, *, rounding=DEFAULT_ROUNDING, overflow=DEFAULT_OVERFLOW):
    """``a`` in another format: drop or add fraction bits, then fit the word.

    >>> from digital import QFormat, cast, quantize
    >>> a = quantize(2.375, QFormat(16, 8))
    >>> float(cast(a, QFormat(8, 2)).value), float(cast(a, QFormat(8, 2), rounding="floor").value)
    (2.5, 2.25)
    """
    _check_format(fmt)
    rounding, overflow = as_rounding(rounding), as_overflow(overflow)
    if fmt == a.fmt:
        return a
    raw, flag = requantize(a.raw, a.fmt.frac, a.fmt.word, fmt, rounding, overflow, n=_n(a.shape))
    return _new(raw, flag, a.overflowed, fmt)


def add(a, b, *, overflow=DEFAULT_OVERFLOW):
    """``a + b`` for operands of one format, fitted by ``overflow``.

    >>> from digital import QFormat, add, quantize
    >>> q = QFormat(8, 4)
    >>> float(add(quantize(5.0, q), quantize(4.0, q)).value)  # saturates at 7.9375
    7.9375
    >>> float(add(quantize(5.0, q), quantize(4.0, q), overflow="wrap").value)
    -7.0
    """
    _same_format(a, b, "add")
    overflow = as_overflow(overflow)
    n = _n(a.shape, b.shape)
    _ledger.record_op("add", n=n, word=a.fmt.word)
    record_fit(a.fmt, overflow, n, tests=1)
    raw, flag = fit_word(a.raw + b.raw, a.fmt, overflow)
    return _new(raw, flag, a.overflowed | b.overflowed, a.fmt)


def sub(a, b, *, overflow=DEFAULT_OVERFLOW):
    """``a - b`` for operands of one format, fitted by ``overflow``.

    >>> from digital import QFormat, quantize, sub
    >>> q = QFormat(8, 4)
    >>> float(sub(quantize(1.0, q), quantize(2.5, q)).value)
    -1.5
    """
    _same_format(a, b, "sub")
    overflow = as_overflow(overflow)
    n = _n(a.shape, b.shape)
    _ledger.record_op("add", n=n, word=a.fmt.word)
    record_fit(a.fmt, overflow, n, tests=1)
    raw, flag = fit_word(a.raw - b.raw, a.fmt, overflow)
    return _new(raw, flag, a.overflowed | b.overflowed, a.fmt)


def add_or_sub(a, b, subtract, *, overflow=DEFAULT_OVERFLOW):
    """``a - b`` where ``subtract`` is True, else ``a + b``: one add or one subtract.

    (What a CORDIC step executes after testing a sign.)

    >>> import jax.numpy as jnp
    >>> from digital import QFormat, add_or_sub, quantize
    >>> q = QFormat(8, 4)
    >>> add_or_sub(quantize(1.0, q), quantize(0.5, q), jnp.array([True, False])).value.tolist()
    [0.5, 1.5]
    """
    _same_format(a, b, "add_or_sub")
    overflow = as_overflow(overflow)
    n = _n(a.shape, b.shape, jnp.shape(subtract))
    _ledger.record_op("add", n=n, word=a.fmt.word)
    record_fit(a.fmt, overflow, n, tests=1)
    raw, flag = fit_word(jnp.where(subtract, a.raw - b.raw, a.raw + b.raw), a.fmt, overflow)
    return _new(raw, flag, a.overflowed | b.overflowed, a.fmt)


def neg(a, *, overflow=DEFAULT_OVERFLOW):
    """``-a`` (the most negative word has no negation and overflows).

    >>> from digital import QFormat, neg, quantize
    >>> q = QFormat(8, 4)
    >>> float(neg(quantize(-8.0, q)).value), bool(neg(quantize(-8.0, q)).overflowed)
    (7.9375, True)
    """
    overflow = as_overflow(overflow)
    n = _n(a.shape)
    _ledger.record_op("add", n=n, word=a.fmt.word)
    record_fit(a.fmt, overflow, n, tests=1)
    raw, flag = fit_word(-a.raw, a.fmt, overflow)
    return _new(raw, flag, a.overflowed, a.fmt)


def mul(a, b, out=None, *, rounding=DEFAULT_ROUNDING, overflow=DEFAULT_OVERFLOW):
    """``a * b``: the full-precision product, then one cast to ``out``.

    ``out`` defaults to the operands' format when they share one; with two formats it must
    be given.

    >>> from digital import QFormat, mul, quantize
    >>> q = QFormat(8, 6)
    >>> a, b = quantize(0.515625, q), quantize(0.75, q)  # product 0.38671875 exactly
    >>> float(mul(a, b).value), float(mul(a, b, rounding="floor").value)
    (0.390625, 0.375)
    >>> float(mul(a, b, QFormat(16, 14)).value)
    0.38671875
    """
    if not isinstance(a, Fixed) or not isinstance(b, Fixed):
        raise ValueError("mul: both operands must be digital.Fixed values")
    if out is None:
        _same_format(a, b, "mul (give out= for a product of two formats)")
        out = a.fmt
    _check_format(out, "out")
    rounding, overflow = as_rounding(rounding), as_overflow(overflow)
    n = _n(a.shape, b.shape)
    _ledger.record_op("mul", n=n, word=max(a.fmt.word, b.fmt.word))
    v = a.raw * b.raw  # |v| <= 2**62: words hold at most 31 magnitude bits
    raw, flag = requantize(
        v, a.fmt.frac + b.fmt.frac, a.fmt.word + b.fmt.word, out, rounding, overflow, n=n
    )
    return _new(raw, flag, a.overflowed | b.overflowed, out)


_BIG = 1 << 40  # a quotient beyond this lies outside every word (at most 32 bits)


def _division_step(_, carry):
    """One restoring-division step: bring down a zero bit, subtract d if it fits."""
    n, rem, big, d = carry
    rem2 = rem * 2
    bit = rem2 >= d
    rem = jnp.where(bit, rem2 - d, rem2)
    n = n * 2 + bit.astype(jnp.int64)
    return n, rem, big | (n > _BIG) | (n < -_BIG), d


def _long_division(p, d, s):
    """floor(p 2**s / d) and its remainder for d > 0, s >= 0, bit by bit.

    Restoring division keeps the remainder below 2 d (< 2**33), so any ``s`` is fine; the
    quotient wraps modulo 2**64 once it is huge (its low bits stay exact), and ``big``
    records that it passed 2**40.
    """
    n = p // d
    rem = p - n * d
    big = (n > _BIG) | (n < -_BIG)
    n, rem, big, _ = jax.lax.fori_loop(0, s, _division_step, (n, rem, big, d))
    return n, rem, big


def div(a, b, out=None, *, rounding=DEFAULT_ROUNDING, overflow=DEFAULT_OVERFLOW):
    """``a / b`` rounded exactly by ``rounding`` into ``out`` (a software division).

    The quotient ``raw_a 2**s / raw_b``, ``s = out.frac - a.frac + b.frac``, is generated
    by restoring long division two bits beyond the output's LSB; its remainder gives a
    sticky bit, so every rounding mode is exact.
    Division by zero saturates to the extreme of the dividend's sign (0 / 0 gives 0) and
    counts as an overflow, whatever the overflow mode.

    >>> from digital import QFormat, div, quantize
    >>> q = QFormat(16, 12)
    >>> float(div(quantize(1.0, q), quantize(3.0, q)).value)
    0.333251953125
    >>> float(div(quantize(-1.0, q), quantize(3.0, q), rounding="floor").value)
    -0.333496094
    """
    if not isinstance(a, Fixed) or not isinstance(b, Fixed):
        raise ValueError("div: both operands must be digital.Fixed values")
    if out is None:
        _same_format(a, b, "div (give out= for a quotient of two formats)")
        out = a.fmt
    _check_format(out, "out")
    rounding, overflow = as_rounding(rounding), as_overflow(overflow)
    n = _n(a.shape, b.shape)
    _ledger.record_op("div", n=n, word=max(a.fmt.word, b.fmt.word, out.word))
    record_fit(out, overflow, n)
    pa, pb = jnp.broadcast_arrays(a.raw, b.raw)
    zero = pb == 0
    p = jnp.where(pb < 0, -pa, pa)
    d = jnp.where(zero, 1, jnp.abs(pb))
    # floor(p 2**g / d) with g >= s + 2, plus a sticky bit: the quotient to two or more
    # bits beyond the output's LSB, rounded to odd; then one biased shift.
    s = out.frac - a.fmt.frac + b.fmt.frac
    g = max(s + 2, 0)
    n_floor, rem, big = _long_division(p, d, g)
    q = shift_round(2 * n_floor + (rem != 0).astype(jnp.int64), g + 1 - s, rounding)
    raw, flag = fit_word(q, out, overflow, big=big, big_positive=p > 0)
    raw = jnp.where(zero, jnp.where(pa > 0, out.raw_max, jnp.where(pa < 0, out.raw_min, 0)), raw)
    flag = flag | (zero & (pa != 0))
    return _new(raw, flag, a.overflowed | b.overflowed, out)


def _check_shift(n, op):
    if not isinstance(n, int) or isinstance(n, bool) or not 0 <= n <= 62:
        raise ValueError(f"{op}: n must be an int in [0, 62] bits; got {n!r}")


def shift_left(a, n, *, overflow=DEFAULT_OVERFLOW):
    """``a * 2**n`` in ``a``'s format (an arithmetic left shift by ``n`` bits).

    >>> from digital import QFormat, quantize, shift_left
    >>> float(shift_left(quantize(0.75, QFormat(8, 4)), 2).value)
    3.0
    """
    _check_shift(n, "shift_left")
    overflow = as_overflow(overflow)
    if n == 0:
        return a
    raw, flag = requantize(
        a.raw, a.fmt.frac - n, a.fmt.word, a.fmt, Rounding.FLOOR, overflow, n=_n(a.shape)
    )
    return _new(raw, flag, a.overflowed, a.fmt)


def shift_right(a, n, *, rounding=Rounding.FLOOR):
    """``a / 2**n`` in ``a``'s format; ``FLOOR`` is the plain arithmetic shift.

    >>> from digital import QFormat, quantize, shift_right
    >>> a = quantize(-0.75, QFormat(8, 4))
    >>> float(shift_right(a, 3).value), float(shift_right(a, 3, rounding="half_up").value)
    (-0.125, -0.0625)
    """
    _check_shift(n, "shift_right")
    rounding = as_rounding(rounding)
    if n == 0:
        return a
    raw, flag = requantize(
        a.raw,
        a.fmt.frac + n,
        a.fmt.word,
        a.fmt,
        rounding,
        Overflow.SATURATE,
        n=_n(a.shape),
        may_overflow=False,
    )
    return _new(raw, flag, a.overflowed, a.fmt)


def _compare(a, b, op, fn):
    _same_format(a, b, op)
    _ledger.record_op("compare", n=_n(a.shape, b.shape), word=a.fmt.word)
    return fn(a.raw, b.raw)


def less(a, b):
    """``a < b`` (bool array) for operands of one format: one compare per element."""
    return _compare(a, b, "less", jnp.less)


def less_equal(a, b):
    """``a <= b`` (bool array) for operands of one format."""
    return _compare(a, b, "less_equal", jnp.less_equal)


def greater(a, b):
    """``a > b`` (bool array) for operands of one format."""
    return _compare(a, b, "greater", jnp.greater)


def greater_equal(a, b):
    """``a >= b`` (bool array) for operands of one format.

    >>> from digital import QFormat, greater_equal, quantize
    >>> q = QFormat(8, 4)
    >>> greater_equal(quantize([0.5, 1.0], q), quantize(0.75, q)).tolist()
    [False, True]
    """
    return _compare(a, b, "greater_equal", jnp.greater_equal)


def is_negative(a):
    """``a < 0`` (a sign-bit test: one compare per element)."""
    _ledger.record_op("compare", n=_n(a.shape), word=a.fmt.word)
    return a.raw < 0


def abs_(a, *, overflow=DEFAULT_OVERFLOW):
    """``|a|``: a sign test and a conditional negation.

    >>> from digital import QFormat, abs_, quantize
    >>> abs_(quantize([-1.5, 2.0], QFormat(8, 4))).value.tolist()
    [1.5, 2.0]
    """
    overflow = as_overflow(overflow)
    n = _n(a.shape)
    _ledger.record_op("compare", n=n, word=a.fmt.word)
    _ledger.record_op("add", n=n, word=a.fmt.word)
    record_fit(a.fmt, overflow, n, tests=1)
    raw, flag = fit_word(jnp.abs(a.raw), a.fmt, overflow)
    return _new(raw, flag, a.overflowed, a.fmt)


def select(pred, a, b):
    """``a`` where ``pred`` else ``b`` (one format): a data move, no operation recorded.

    >>> import jax.numpy as jnp
    >>> from digital import QFormat, quantize, select
    >>> q = QFormat(8, 4)
    >>> select(jnp.array([True, False]), quantize(1.0, q), quantize(2.0, q)).value.tolist()
    [1.0, 2.0]
    """
    _same_format(a, b, "select")
    return Fixed(jnp.where(pred, a.raw, b.raw), jnp.where(pred, a.overflowed, b.overflowed), a.fmt)


def branch(pred, true_fn, false_fn, *operands, names=("true", "false")):
    """``true_fn(*operands)`` if ``pred`` else ``false_fn(*operands)``, as an MCU branches.

    ``pred`` is a scalar bool (under ``vmap`` both sides run and one is selected). The
    operations of each side are recorded under its label in ``names``, so an operation
    count can follow one path (``OpCount.path``); only the side taken reports overflows.
    Both sides must return the same structure of values and formats.

    >>> import jax.numpy as jnp
    >>> from digital import QFormat, branch, neg, quantize
    >>> x = quantize(-1.25, QFormat(8, 4))
    >>> float(branch(x.raw < 0, neg, lambda v: v, x, names=("negative", "positive")).value)
    1.25
    """
    if len(names) != 2 or not all(isinstance(s, str) for s in names):
        raise ValueError(f"names must be two labels (taken, not taken); got {names!r}")

    def side(fn, label):
        def run(ops):
            with _ledger.in_branch(label), _ledger.overflow_tally() as tally:
                out = fn(*ops)
            return out, tally.total()

        return run

    out, events = jax.lax.cond(pred, side(true_fn, names[0]), side(false_fn, names[1]), operands)
    _ledger.forward_overflow(events)
    return out
