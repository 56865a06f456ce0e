"""The shapers' tanh-sum kernel: its derivative rules against JAX's own differentiation of
the plain formula, in every mode and under every transformation a user composes."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import assert_close

from analog._tanh_sum import tanh_sum  # white-box: the kernel's own derivative rules

N = 5


def plain(v, centre, c0, c1, c2, w):
    """The kernel as plain jnp, differentiated by JAX's rules for tanh, + and *."""
    u = jnp.asarray(v)[..., None] - centre
    return jnp.sum(w * jnp.tanh(c0 + u * (c1 + u * c2)), axis=-1)


def args(seed=0, v_shape=(7,), lead=()):
    """Kernel arguments of the shapers' scale: u ~ 1 V, slopes ~ 1/V, weights ~ 100 nA."""
    k = jax.random.split(jax.random.key(seed), 6)
    v = 2.0 + jax.random.uniform(k[0], lead + v_shape, minval=-1.2, maxval=1.2)
    centre = jnp.linspace(1.0, 3.0, N) + 0.01 * jax.random.normal(k[1], (*lead, N))
    c0 = 0.1 * jax.random.normal(k[2], (*lead, N))
    c1 = 4.0 + 0.3 * jax.random.normal(k[3], (*lead, N))
    c2 = 0.2 * jax.random.normal(k[4], (*lead, N))
    signs = (-1.0) ** jnp.arange(N, dtype=float)
    w = 1e-7 * (1.0 + 0.1 * jax.random.normal(k[5], (*lead, N))) * signs
    return v, centre, c0, c1, c2, w


def loss(kernel):
    """A scalar of every output, weighted so that no derivative cancels by symmetry."""

    def f(*a):
        out = kernel(*a)
        return jnp.sum(jnp.sin(1e7 * out + jnp.arange(out.size, dtype=float).reshape(out.shape)))

    return f


def close_trees(a, b, rtol=1e-10):
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        assert_close(x, y, rtol=rtol, atol=rtol * float(jnp.max(jnp.abs(y))) + 1e-300)


ALL = tuple(range(6))


@pytest.mark.parametrize("v_shape", [(), (7,), (3, 4)])
def test_value_jvp_and_grad_match_the_plain_formula(v_shape):
    a = args(v_shape=v_shape)
    assert_close(tanh_sum(*a), plain(*a), rtol=1e-12, atol=1e-22)
    tangents = args(seed=1, v_shape=v_shape)
    jvp = jax.jit(jax.jvp, static_argnums=0)
    close_trees(jvp(tanh_sum, a, tangents), jvp(plain, a, tangents))
    close_trees(
        jax.jit(jax.grad(loss(tanh_sum), argnums=ALL))(*a),
        jax.jit(jax.grad(loss(plain), argnums=ALL))(*a),
    )


def test_forward_and_reverse_jacobians_agree():
    a = args(v_shape=(6,))
    want = jax.jit(jax.jacrev(plain, argnums=ALL))(*a)
    close_trees(jax.jit(jax.jacfwd(tanh_sum, argnums=ALL))(*a), want)
    close_trees(jax.jit(jax.jacrev(tanh_sum, argnums=ALL))(*a), want)


def test_second_order_matches_the_plain_formula():
    # Hessians (forward over reverse and reverse over reverse) go through the rules' own
    # derivatives: the kernel's transpose differentiated, and the tangent map's JVP.
    a = args(v_shape=(4,))
    for argnums in [(0,), (1, 3, 5)]:
        want = jax.jit(jax.hessian(loss(plain), argnums=argnums))(*a)
        close_trees(jax.jit(jax.hessian(loss(tanh_sum), argnums=argnums))(*a), want, rtol=1e-9)
        rev_rev = jax.jacrev(jax.grad(loss(tanh_sum), argnums=argnums), argnums=argnums)
        close_trees(
            jax.jit(rev_rev)(*a),
            want,
            rtol=1e-9,
        )


@pytest.mark.parametrize(
    "in_axes",
    [
        (0, None, None, None, None, None),  # samples batched: one shaper, many sweeps
        (None, 0, 0, 0, 0, 0),  # parameters batched: a Monte Carlo of dies on one sweep
        (0, 0, 0, 0, 0, 0),  # both: each die its own sweep
        (1, None, 0, None, 0, None),  # mixed, with the batch axis not in front
    ],
)
def test_vmap_of_value_and_gradient_equal_the_loop(in_axes):
    batch = 3
    a = list(args(v_shape=(5,)))
    for i, ax in enumerate(in_axes):
        if ax is not None:
            stacked = jnp.stack([args(seed=s, v_shape=(5,))[i] for s in range(batch)])
            a[i] = jnp.moveaxis(stacked, 0, ax)
    grad = jax.grad(loss(tanh_sum), argnums=ALL)

    def one(b):
        pairs = zip(a, in_axes, strict=True)
        return [x if ax is None else jnp.take(x, b, axis=ax) for x, ax in pairs]

    loop_val = jnp.stack([tanh_sum(*one(b)) for b in range(batch)])
    loop_grad = [jax.jit(grad)(*one(b)) for b in range(batch)]
    assert_close(jax.vmap(tanh_sum, in_axes)(*a), loop_val, rtol=1e-12, atol=1e-22)
    got = jax.jit(jax.vmap(grad, in_axes))(*a)
    for b in range(batch):
        close_trees([g[b] for g in got], loop_grad[b])
    # The gradient of a loss summed over the batch: the transpose of the batched kernel.
    summed = jax.grad(lambda *x: jnp.sum(jax.vmap(loss(tanh_sum), in_axes)(*x)), argnums=ALL)
    want = jax.grad(lambda *x: jnp.sum(jax.vmap(loss(plain), in_axes)(*x)), argnums=ALL)
    close_trees(jax.jit(summed)(*a), jax.jit(want)(*a))


def test_nested_vmap_inside_scan_under_jit():
    # The odometer's pattern: dies x sequences, inside a loop, differentiated as a whole.
    v, *params = args(v_shape=(4, 3), lead=(2,))  # 2 dies, 4 sequences of 3 points

    def total(kernel, params, v):
        def die(p, vs):
            per_seq = jax.vmap(lambda x: kernel(x, *p))(vs)

            def step(c, x):
                return c + jnp.sum(jnp.sin(1e7 * x)), None

            return jax.lax.scan(step, 0.0, per_seq)[0]

        return jnp.sum(jax.vmap(die)(params, v))

    got = jax.jit(jax.grad(partial_total(total, tanh_sum), argnums=(0, 1)))(params, v)
    want = jax.jit(jax.grad(partial_total(total, plain), argnums=(0, 1)))(params, v)
    close_trees(got, want)


def partial_total(total, kernel):
    return lambda params, v: total(kernel, params, v)


def test_shape_only_evaluation():
    a = args(v_shape=(3, 2))
    shapes = jax.eval_shape(jax.grad(loss(tanh_sum), argnums=ALL), *a)
    assert [s.shape for s in shapes] == [x.shape for x in a]
    assert np.all([s.dtype == jnp.float64 for s in shapes])
