"""What every block promises: bias currents, keyed mismatch, jit/vmap/grad, validation."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import assert_close, count_primitive

import analog

BLOCKS = {
    "DiffPair": analog.DiffPair.thesis,
    "SineShaper": analog.SineShaper.thesis,
    "CosineShaper": analog.CosineShaper.thesis,
    "GilbertMultiplier": analog.GilbertMultiplier.thesis,
    "CapacitorIntegrator": analog.CapacitorIntegrator.thesis,
    "ModulusReset": analog.ModulusReset.thesis,
    "ThermalNoiseRNG": analog.ThermalNoiseRNG.thesis,
    "AnalogShiftRegister": analog.AnalogShiftRegister.thesis,
    "ModeConverter": analog.ModeConverter.thesis,
    "ScaledSum": lambda: analog.ScaledSum(ratio=(0.5, -0.16)),
}


@pytest.fixture(params=sorted(BLOCKS))
def block(request):
    return BLOCKS[request.param]()


def _leaves(tree):
    return [np.asarray(x) for x in jax.tree.leaves(eqx.filter(tree, eqx.is_array))]


def test_every_block_is_exported_and_an_analog_block(block):
    assert isinstance(block, analog.Block)
    assert type(block).__name__ in analog.__all__


def test_bias_currents_are_positive_currents(block):
    currents = np.asarray(block.bias_currents())
    # Current mirrors (ScaledSum) carry the signal and draw no bias of their own.
    assert currents.ndim == 1 and (currents.size >= 1 or isinstance(block, analog.ScaledSum))
    assert np.all(np.isfinite(currents)) and np.all(currents > 0)
    assert np.all(currents < 1e-5)  # subthreshold: well below 10 uA per source


def test_mismatch_is_a_pure_function_of_the_key(block, key):
    a = analog.mismatch(key, block)
    b = analog.mismatch(key, block)
    c = analog.mismatch(jax.random.fold_in(key, 1), block)
    assert jax.tree.structure(a) == jax.tree.structure(block)
    assert all(np.array_equal(x, y) for x, y in zip(_leaves(a), _leaves(b), strict=True))
    assert any(not np.array_equal(x, y) for x, y in zip(_leaves(a), _leaves(c), strict=True))
    assert any(not np.array_equal(x, y) for x, y in zip(_leaves(a), _leaves(block), strict=True))


def test_mismatch_under_jit_and_vmap_matches_eager(block, key):
    keys = jax.random.split(key, 3)
    batch = jax.vmap(lambda k: analog.mismatch(k, block))(keys)
    jitted = eqx.filter_jit(lambda k: analog.mismatch(k, block))(keys[2])
    eager = analog.mismatch(keys[2], block)
    for b, j, e in zip(_leaves(batch), _leaves(jitted), _leaves(eager), strict=True):
        assert_close(b[2], e, rtol=1e-13)
        assert_close(j, e, rtol=1e-13)


def test_mismatch_is_one_random_draw_dealt_out(block, key):
    # One jax.random call per die (each call compiles its own hash): the die equals the
    # block's mismatch_from on one vector of exactly the counted standard normals.
    assert count_primitive(lambda k: analog.mismatch(k, block), key) == 1
    process = analog.Process.thesis()
    n = analog.count_normals(lambda z: block.mismatch_from(z, process))
    assert n >= 1
    dealt = block.mismatch_from(analog.Normals(jax.random.normal(key, (n,))), process)
    for d, e in zip(_leaves(dealt), _leaves(analog.mismatch(key, block)), strict=True):
        assert np.array_equal(d, e)


def test_normals_deal_in_order_and_refuse_to_overdraw():
    normals = analog.Normals(jnp.arange(6.0))
    assert_close(normals.take((2,)), [0.0, 1.0], rtol=0)
    assert_close(normals.take((2, 2)), [[2.0, 3.0], [4.0, 5.0]], rtol=0)
    with pytest.raises(ValueError, match="7 numbers taken from a draw of 6"):
        normals.take(1)


def test_normals_map_gives_each_cell_its_own_numbers():
    # Two cells of a batched block: under vmap each takes the next block of numbers, as
    # dealing to the cells one after the other does.
    cell = analog.GilbertMultiplier.thesis()
    cells = jax.tree.map(lambda a, b: jnp.stack([a, b]), cell, cell.replace(i_x=2 * cell.i_x))
    process = analog.Process.thesis()
    z = jax.random.normal(jax.random.key(3), (64,))
    mapped = analog.Normals(z).map(2, lambda n, b: b.mismatch_from(n, process), cells)
    one_by_one = analog.Normals(z)
    for i in range(2):
        cell = jax.tree.map(lambda a, i=i: a[i], cells)
        expected = cell.mismatch_from(one_by_one, process)
        got = jax.tree.map(lambda a, i=i: a[i], mapped)
        for g, e in zip(_leaves(got), _leaves(expected), strict=True):
            assert_close(g, e, rtol=1e-15)


@pytest.mark.parametrize("name", sorted(set(BLOCKS) - {"ScaledSum"}))  # mirrors: no bias
def test_gradient_of_total_bias_current_is_defined(name):
    block = BLOCKS[name]()
    grads = jax.grad(lambda b: jnp.sum(b.bias_currents()) * 1e7)(block)
    flat = _leaves(grads)
    assert all(np.all(np.isfinite(g)) for g in flat)
    assert any(np.any(g != 0) for g in flat)


# One out-of-range value per block: a negative current.
NEGATIVE_CURRENT = {
    "DiffPair": "i_bias",
    "SineShaper": "i_sink",
    "CosineShaper": "i_sink",
    "GilbertMultiplier": "i_x",
    "CapacitorIntegrator": "i_bias_amp",
    "ModulusReset": "i_bias_comparator",
    "ThermalNoiseRNG": "i_bias_comparator",
    "AnalogShiftRegister": "i_bias_buffer",
    "ModeConverter": "i_full_scale",
    "ScaledSum": "ratio",
}


def test_replace_validates_like_construction(block):
    name = NEGATIVE_CURRENT[type(block).__name__]
    bad = (1e3, 0.0) if name == "ratio" else -1e-9  # a mirror ratio beyond any layout
    with pytest.raises(ValueError, match=name):
        block.replace(**{name: bad})
