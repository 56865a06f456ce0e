"""The tanh-sum kernel of the trigonometric shapers, with derivative rules for both modes.

    out(v) = sum_i w_i tanh(a_i),  a_i = c0_i + c1_i u_i + c2_i u_i^2,  u_i = v - centre_i

over the last axis of the (N,) pair parameters, for v of any shape.

Why its own rules: a gradient with respect to every pair parameter is five contractions
of the (samples x pairs) terms over the samples. Transposing a JVP makes each its own
pass over stored (samples x pairs) tensors; a batched odometer gradient spent a third of
its time there. So the JVP's part in the pair parameters is one linear primitive,
:data:`pair_tangent_p`, whose transpose recomputes the terms once and reduces all five in
one variadic reduction (one pass, nothing stored but v). Forward mode evaluates the same
primitive, so ``jvp``, ``jacfwd``, ``grad`` and their compositions all work.
"""

from functools import partial

import jax
import jax.numpy as jnp
from jax.extend.core import Primitive
from jax.interpreters import ad, batching, mlir


def _pair_axes(p, n_sample):
    """(B..., N) pair parameters shaped to broadcast against (B..., S..., N) terms."""
    return p.reshape(p.shape[:-1] + (1,) * n_sample + p.shape[-1:])


def _terms(v, centre, c0, c1, c2, n_batch):
    """(u, tanh(a), d a / d u) on the (B..., S..., N) grid, and the broadcast reshaper."""
    expand = partial(_pair_axes, n_sample=v.ndim - n_batch)
    u = v[..., None] - expand(centre)
    c1, c2 = expand(c1), expand(c2)
    t = jnp.tanh(expand(c0) + u * (c1 + u * c2))
    return u, t, c1 + 2.0 * c2 * u, expand


def _pair_tangent(v, centre, c0, c1, c2, w, d_centre, d_c0, d_c1, d_c2, d_w, *, n_batch):
    """d out from the pair parameters' tangents (linear in the last five arguments)."""
    u, t, da_du, expand = _terms(v, centre, c0, c1, c2, n_batch)
    d_arg = expand(d_c0) + u * (expand(d_c1) + u * expand(d_c2)) - da_du * expand(d_centre)
    return jnp.sum((1.0 - t * t) * expand(w) * d_arg + t * expand(d_w), axis=-1)


pair_tangent_p = Primitive("tanh_sum_pair_tangent")
_N_PRIMAL = 6  # v, centre, c0, c1, c2, w; then the five tangents


def _bind(*args, n_batch=0):
    return pair_tangent_p.bind(*args, n_batch=n_batch)


pair_tangent_p.def_impl(partial(jax.jit, static_argnames="n_batch")(_pair_tangent))
pair_tangent_p.def_abstract_eval(lambda v, *_, n_batch: v.update(weak_type=False))
mlir.register_lowering(pair_tangent_p, mlir.lower_fun(_pair_tangent, multiple_results=False))


def _sum_together(xs, axes):
    """Each of ``xs`` summed over ``axes``, as one reduction (one pass over the inputs)."""
    if not axes:
        return xs
    zeros = tuple(jnp.zeros((), x.dtype) for x in xs)
    return jax.lax.reduce(tuple(xs), zeros, lambda a, b: tuple(map(jnp.add, a, b)), axes)


def _pair_tangent_transpose(ct, *args, n_batch):
    v, centre, c0, c1, c2, w = args[:_N_PRIMAL]
    tangents = args[_N_PRIMAL:]
    if type(ct) is ad.Zero:
        return (None,) * len(args)
    u, t, da_du, expand = _terms(v, centre, c0, c1, c2, n_batch)
    ct = ct[..., None]
    g_slope = ct * (1.0 - t * t) * expand(w)
    sums = _sum_together(
        (-g_slope * da_du, g_slope, g_slope * u, g_slope * u * u, ct * t),
        tuple(range(n_batch, v.ndim)),
    )
    cts = [s if ad.is_undefined_primal(x) else None for s, x in zip(sums, tangents, strict=True)]
    return (None,) * _N_PRIMAL + tuple(cts)


def _pair_tangent_jvp(primals, tangents, *, n_batch):
    # Second order: the formula differentiated as it stands (rare; speed matters less).
    tangents = tuple(ad.instantiate_zeros(t) for t in tangents)
    return jax.jvp(partial(_pair_tangent, n_batch=n_batch), tuple(primals), tangents)


def _pair_tangent_batch(args, dims, *, n_batch):
    # Every operand gets the new batch axis in front; one more leading axis to broadcast over.
    size = next(a.shape[d] for a, d in zip(args, dims, strict=True) if d is not None)
    args = [
        jnp.broadcast_to(a, (size, *a.shape)) if d is None else jnp.moveaxis(a, d, 0)
        for a, d in zip(args, dims, strict=True)
    ]
    return _bind(*args, n_batch=n_batch + 1), 0


ad.primitive_transposes[pair_tangent_p] = _pair_tangent_transpose
ad.primitive_jvps[pair_tangent_p] = _pair_tangent_jvp
batching.primitive_batchers[pair_tangent_p] = _pair_tangent_batch


@jax.custom_jvp
def tanh_sum(v, centre, c0, c1, c2, weights):
    """sum_i weights_i tanh(c0_i + c1_i u_i + c2_i u_i^2), u_i = v - centre_i, over the
    last axis of the (N,) pair parameters; v any shape."""
    u = v[..., None] - centre
    return jnp.tanh(c0 + u * (c1 + u * c2)) @ weights


@tanh_sum.defjvp
def _tanh_sum_jvp(primals, tangents):
    v, centre, c0, c1, c2, weights = primals
    dv = tangents[0]
    n = centre.shape[-1]
    params = [jnp.broadcast_to(p, (n,)) for p in (centre, c0, c1, c2, weights)]
    u = v[..., None] - params[0]
    t = jnp.tanh(params[1] + u * (params[2] + u * params[3]))
    w = params[4]
    # The output and d out / d v (kept: its cotangent is then one product) in one pass
    # over the (samples x pairs) terms, nothing of that size stored.
    out, dout_dv = _sum_together(
        (t * w, (1.0 - t * t) * (params[2] + 2.0 * params[3] * u) * w), (u.ndim - 1,)
    )
    d_params = [jnp.broadcast_to(d, (n,)) for d in tangents[1:]]
    return out, dv * dout_dv + _bind(v, *params, *d_params)
