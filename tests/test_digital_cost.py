"""Operation counting and the cycle/energy model, against hand-checkable arithmetic."""

import math

import jax.numpy as jnp
import pytest

import digital
from digital import CycleModel, OpCount, PowerModel, QFormat

Q = QFormat(16, 12)


def _x(v=1.5):
    return digital.quantize(v, Q)


def test_thesis_figures_recomputed():
    """*(thesis 5.4.1)* 11 mul + 1 div + 12 add at 5 cycles = 120 cycles; at 100 uA/MHz and
    3 V one cycle is 300 pJ, so 36 nJ; 120 cycles at 32 MHz last 3.75 us."""
    count = OpCount.from_counts(digital.THESIS_ODOMETRY_OPS)
    cycles = count.cycles(CycleModel.thesis())
    assert cycles == 120.0
    assert count.energy_j(CycleModel.thesis(), PowerModel.thesis()) == pytest.approx(36e-9)
    assert cycles / 32e6 == pytest.approx(3.75e-6)


def test_datasheet_energy_per_cycle():
    assert PowerModel.datasheet().energy_per_cycle_j == pytest.approx(290e-6 * 3.0 / 1e6)


def test_counts_come_from_what_runs():
    def f(a, b):
        s = digital.add(a, b, overflow="wrap")
        return digital.mul(s, s, rounding="floor", overflow="wrap")

    n = digital.count_ops(f, _x(), _x()).by_kind()
    assert (n["add"], n["mul"], n["shift"], n["compare"]) == (1, 1, 1, 0)
    # arrays count one operation per element, as an MCU loops over them
    v = digital.quantize(jnp.ones(7), Q)
    assert digital.count_ops(f, v, v).by_kind()["mul"] == 7


def test_saturation_and_rounding_have_a_cost():
    def f(a, b):
        return digital.mul(a, b, rounding="half_even", overflow="saturate")

    n = digital.count_ops(f, _x(), _x()).by_kind()
    assert n["add"] == 1  # the rounding increment
    assert n["compare"] == 2 + 2  # tie and parity tests, then both saturation bounds


def test_branch_sides_are_labelled_and_selected_by_path():
    def f(a):
        return digital.branch(
            digital.is_negative(a),
            lambda v: digital.neg(v, overflow="wrap"),
            lambda v: digital.mul(v, v, rounding="floor", overflow="wrap"),
            a,
            names=("negative", "positive"),
        )

    n = digital.count_ops(f, _x())
    assert n.labels == ["negative", "positive"]
    assert n.path("negative").by_kind()["mul"] == 0
    assert n.path("negative").by_kind()["add"] == 1
    assert n.path("positive").by_kind()["mul"] == 1
    assert n.path().total() == 1  # only the sign test is unconditional
    with pytest.raises(ValueError, match="labels must be among"):
        n.path("zero")


def test_branch_reports_overflow_of_the_side_taken_only():
    big = digital.quantize(7.0, QFormat(8, 4))

    def f(a, take_first):
        with digital.overflow_tally() as tally:
            out = digital.branch(
                take_first,
                lambda v: digital.add(v, v),  # overflows
                lambda v: v,
                a,
            )
        return out, tally.total()

    assert int(f(big, jnp.array(True))[1]) == 1
    assert int(f(big, jnp.array(False))[1]) == 0


def test_inline_view_counts_calls_not_their_insides():
    t = digital.quantize(0.5, QFormat(16, 13))
    n = digital.count_ops(lambda t: digital.sin_cos(t, method="cordic"), t)
    inline = n.by_kind(inline=True)
    assert inline["call"] == 1 and inline["add"] == 0
    assert n.by_kind()["add"] > 20


def test_cycle_model_prices():
    m = CycleModel.msp430()
    mult = OpCount.from_counts({"mul": 1}, word=16)
    assert m.cycles(mult) == 14.0
    assert CycleModel.msp430(hardware_multiplier=False).cycles(mult) == 154.0
    assert m.cycles(OpCount.from_counts({"mul": 1}, word=32)) == 30.0
    assert m.cycles(OpCount.from_counts({"add": 3}, word=32)) == 6.0  # two words each
    shift = OpCount((digital.OpRecord("shift", 1, 32, bits=18),))
    assert m.cycles(shift) == 2 * 1.0 + 2 * 2 * 1.0  # one word move, two bits x two words
    assert CycleModel.thesis().cycles(shift) == 5.0


def test_fixed_price_for_a_library_call():
    t = digital.quantize(0.5, QFormat(16, 13))
    n = digital.count_ops(lambda t: digital.sin_cos(t), t)
    m = CycleModel("library sine", fixed_calls=(("sin_cos", 500.0),))
    assert m.cycles(n) == 500.0


@pytest.mark.parametrize(
    ("make", "match"),
    [
        (lambda: CycleModel("x", add=-1.0), "add must be a finite number of cycles"),
        (lambda: CycleModel("x", mul16=math.inf), "mul16 must be a finite number"),
        (lambda: PowerModel("x", 0.0, 3.0), r"current_per_mhz must be finite and > 0 \(A/MHz\)"),
        (lambda: PowerModel("x", 1e-4, math.nan), r"supply must be finite and > 0 \(V\)"),
    ],
)
def test_bad_model_parameters_raise(make, match):
    with pytest.raises(ValueError, match=match):
        make()
