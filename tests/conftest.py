"""Shared test setup: float64, strict dtype promotion, a seeded key, one tolerance helper."""

import jax
import numpy as np
import pytest
from hypothesis import settings

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_dtype_promotion", "strict")

# Property tests draw the same examples on every run (a failure reproduces, CI cannot turn
# red by chance) and keep no example database in the tree.
settings.register_profile("keplr", derandomize=True, database=None, deadline=None)
settings.load_profile("keplr")

SEED = 20261212


@pytest.fixture
def key():
    """A fresh, seeded PRNG key for each test (never shared, never defaulted in code)."""
    return jax.random.key(SEED)


def assert_close(actual, expected, *, rtol=1e-9, atol=0.0, what=""):
    """Elementwise |actual - expected| <= atol + rtol |expected|.

    Defaults suit comparisons of two float64 computations of the same closed form; tests
    against approximate references (Monte Carlo, fits, measured figures) pass their own
    tolerance and say why beside it.
    """
    np.testing.assert_allclose(
        np.asarray(actual), np.asarray(expected), rtol=rtol, atol=atol, err_msg=what
    )


def count_primitive(fn, *args, name="random_bits"):
    """How many ``name`` equations the jaxpr of ``fn(*args)`` holds, nested calls included."""

    def walk(jaxpr):
        n = 0
        for eqn in jaxpr.eqns:
            n += eqn.primitive.name == name
            for param in eqn.params.values():
                for sub in param if isinstance(param, tuple | list) else (param,):
                    inner = getattr(sub, "jaxpr", sub)
                    if hasattr(inner, "eqns"):
                        n += walk(inner)
        return n

    return walk(jax.make_jaxpr(fn)(*args).jaxpr)
