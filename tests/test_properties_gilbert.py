"""Gilbert multiplier: properties that hold for every input and every offset-free design.

The cell computes dI_out = y+ t_A - y- t_B with t = tanh(kappa_core (V+ - V-) / 2 U_T)
(see ``analog.GilbertMultiplier``). Without offsets t_A = t_B = t is an odd, increasing
function of dI_1 (tanh((r/2) ln(x+/x-)), r = kappa_core / kappa_in, whatever r) and
y+ - y- = dI_2, so the output is odd in each input, signed as their product, monotonic in
each and never larger than |dI_2|, for any kappa ratio and common-mode currents. Designs
and inputs are drawn by hypothesis; one compiled program serves every example (the
multiplier is a pytree of fixed-shape leaves, the inputs scalars).
"""

import jax
import jax.numpy as jnp
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

import analog
from analog import GilbertMultiplier

SETTINGS = settings(max_examples=150, deadline=None)
# Mirrored evaluations are the same float64 operations on swapped operands: they agree to
# a few ulps of the largest current involved (the tail, ~1e-7 A), so 1e-15 of it.
ULPS = 1e-15

evaluate = jax.jit(lambda m, a, b: m(a, b))
branches = jax.jit(lambda m, a, b: jnp.stack(m.branches(a, b)))


@st.composite
def ideal_cells(draw):
    """Offset-free cells: common modes 50-150 nA, kappas 0.6-0.8 (any ratio)."""
    return GilbertMultiplier.thesis(
        i_x=draw(st.floats(50e-9, 150e-9)),
        i_y=draw(st.floats(50e-9, 150e-9)),
        kappa_in=draw(st.floats(0.6, 0.8)),
        kappa_core=draw(st.floats(0.6, 0.8)),
    )


# Inputs as fractions of the common mode: the valid range is |dI| < 0.95 I (``saturated``
# flags a branch below 5 % of its share); +-3 reaches far into saturation.
IN_RANGE = st.floats(-0.95, 0.95)
ANY = st.floats(-3.0, 3.0)
# Nonzero and resolvable: below ~1e-9 of the common mode the branch currents x+- round to
# the same float and the product is (correctly) 0.
MAGNITUDE = st.floats(1e-9, 0.95)
SIGN = st.sampled_from([-1.0, 1.0])


def f(m, a, b):
    return float(evaluate(m, a, b))


@SETTINGS
@given(ideal_cells(), ANY, ANY)
def test_odd_in_each_input(m, fa, fb):
    """f(-a, b) = -f(a, b) and f(a, -b) = -f(a, b), in range or saturated."""
    a, b = fa * float(m.i_x), fb * float(m.i_y)
    out = f(m, a, b)
    atol = ULPS * float(m.i_y)
    assert abs(f(m, -a, b) + out) <= atol
    assert abs(f(m, a, -b) + out) <= atol
    assert abs(f(m, -a, -b) - out) <= atol


@SETTINGS
@given(ideal_cells(), MAGNITUDE, SIGN, MAGNITUDE, SIGN)
def test_sign_is_the_product_of_the_input_signs(m, ma, sa, mb, sb):
    a, b = sa * ma * float(m.i_x), sb * mb * float(m.i_y)
    assert np.sign(f(m, a, b)) == sa * sb


@SETTINGS
@given(ideal_cells(), IN_RANGE, IN_RANGE, IN_RANGE)
def test_monotonic_in_each_input(m, f1, f2, fb):
    """At fixed dI_2 the output rises with dI_1 where dI_2 > 0 and falls where dI_2 < 0;
    at fixed dI_1 likewise in dI_2 (there it is linear: dI_2 t(dI_1))."""
    lo, hi = sorted((f1, f2))
    for scale_lo, scale_hi, fixed, first in (
        (lo * float(m.i_x), hi * float(m.i_x), fb * float(m.i_y), True),
        (lo * float(m.i_y), hi * float(m.i_y), fb * float(m.i_x), False),
    ):
        args_lo = (scale_lo, fixed) if first else (fixed, scale_lo)
        args_hi = (scale_hi, fixed) if first else (fixed, scale_hi)
        rise = f(m, *args_hi) - f(m, *args_lo)
        # exact ties (lo == hi) may differ by rounding only
        assert np.sign(fixed) * rise >= -ULPS * float(m.i_y)


@SETTINGS
@given(ideal_cells(), ANY, ANY)
def test_bounded_by_the_second_input_and_the_tail(m, fa, fb):
    """|f(a, b)| <= |b|: the core steers dI_2 by |tanh| <= 1, and the leakage floor on
    the branches is increasing with slope < 1, so it can only shrink y+ - y-. In range
    (|b| < I_y) that is within the tail current I_y."""
    a, b = fa * float(m.i_x), fb * float(m.i_y)
    out = abs(f(m, a, b))
    # y+ t - y- t is rounded (possibly as one fused multiply-add): an ulp of y-, which
    # the relative slack cannot cover at b = 0
    assert out <= abs(b) * (1 + 1e-12) + ULPS * float(m.i_y)
    if abs(fb) < 1.0:
        assert out <= float(m.i_y)


@SETTINGS
@given(ideal_cells(), IN_RANGE, IN_RANGE)
def test_matched_kappas_give_the_exact_product(m, fa, fb):
    """kappa_core = kappa_in balances the translinear loop: dI_1 dI_2 / I_x exactly in
    range (rtol 1e-9 for the log/tanh round trip, atol 1e-21 A for the floor's ~1e-12
    A softplus tail and rounding near 0)."""
    m = m.replace(kappa_core=m.kappa_in)
    a, b = fa * float(m.i_x), fb * float(m.i_y)
    want = a * b / float(m.i_x)
    assert abs(f(m, a, b) - want) <= 1e-9 * abs(want) + 1e-21


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**32 - 1), IN_RANGE, IN_RANGE)
def test_mismatch_breaks_odd_symmetry_only_by_its_offsets(seed, fa, fb):
    """A die's odd-symmetry defects are bounded by its threshold offsets.

    Sum of the mirrored inputs (about the input offset currents, output offset removed):
    with e_i = v_offset_in - v_offset_core[i], g = kappa_core / 2 U_T and the floored
    branches y+-,

        f(a, b) + f(-a, b) = y+ [tanh(g(L + e_0)) + tanh(g(-L + e_0))] - y- [same, e_1]

    and |tanh(u + e) + tanh(-u + e)| <= 2 |tanh(e)| for every u, so the sum is within
    2 (y+ + y-) max_i |tanh(g e_i)|. For dI_2: f(a, b) + f(a, -b) = (y+ + y-)(t_A - t_B),
    within (y+ + y-) g |v_offset_core[0] - v_offset_core[1]| (tanh is 1-Lipschitz). The
    floored branch is at most max(i, 0) + i_floor.
    """
    nominal = GilbertMultiplier.thesis()
    die = analog.mismatch(jax.random.key(seed), nominal)
    o1, o2, oo = (float(getattr(die, n)) for n in ("i_offset_1", "i_offset_2", "i_offset_out"))
    a, b = fa * float(nominal.i_x), fb * float(nominal.i_y)
    g = float(die.kappa_core) / (2 * float(analog.thermal_voltage(die.temperature_k)))
    e = float(die.v_offset_in) - np.asarray(die.v_offset_core)
    _, _, yp, ym = np.asarray(branches(die, a - o1, b - o2))
    tails = max(yp, 0.0) + max(ym, 0.0) + 2 * float(die.i_floor)
    slack = ULPS * float(die.i_y) * 10  # rounding of four evaluations and the bound

    odd_1 = f(die, a - o1, b - o2) + f(die, -a - o1, b - o2) - 2 * oo
    assert abs(odd_1) <= 2 * tails * np.max(np.abs(np.tanh(g * e))) + slack
    odd_2 = f(die, a - o1, b - o2) + f(die, a - o1, -b - o2) - 2 * oo
    assert abs(odd_2) <= tails * g * abs(e[0] - e[1]) + slack
