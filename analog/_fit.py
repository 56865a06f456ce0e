"""The one fitting loop: optax over a chosen subset of a model's physical parameters.

Physical parameters differ by many orders of magnitude (100e-9 A next to 2 V), so the
optimiser works on dimensionless deviations z, starting at z = 0, per selected leaf:
``"relative"``: p = p0 (1 + z); ``"log"``: p = p0 exp(z) (keeps the sign, e.g. currents
stay positive); ``(low, high)``: p = low + (high - low) sigmoid(z + z0), which keeps p
inside the bounds (e.g. a reference voltage within a quarter period of where it was).
Shaper tuning, SPICE fitting, odometer and EKF tuning are all calls of :func:`fit` with
their own loss.
"""

from collections.abc import Callable
from typing import Any, NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax


class FitResult(NamedTuple):
    """The fitted model, the loss after each step, and whether the loss settled."""

    model: Any
    history: np.ndarray
    converged: bool


def _transform(spec, p0):
    """The map z -> p of one leaf (see the module docstring), with z = 0 giving p0."""
    if isinstance(spec, str):
        if spec == "relative":
            if not isinstance(p0, jax.core.Tracer) and np.any(np.asarray(p0) == 0):
                raise ValueError("a 'relative' parameter is 0; use 'log' or bounds for it")
            return lambda z: p0 * (1.0 + z)
        if spec == "log":
            return lambda z: p0 * jnp.exp(z)
        raise ValueError(f"scale must be 'relative', 'log' or (low, high); got {spec!r}")
    low, high = (jnp.asarray(b, dtype=float) for b in spec)
    frac = (p0 - low) / (high - low)
    if not isinstance(frac, jax.core.Tracer) and not np.all((frac > 0) & (frac < 1)):
        raise ValueError("a bounded parameter starts outside its (low, high) bounds")
    z0 = jnp.log(frac) - jnp.log1p(-frac)
    return lambda z: low + (high - low) * jax.nn.sigmoid(z + z0)


def fit(
    model,
    loss: Callable[[Any], jax.Array],
    where: Callable[[Any], tuple],
    *,
    steps: int = 500,
    optimizer: optax.GradientTransformation | None = None,
    scale="relative",
    rtol: float = 1e-9,
    atol: float = 1e-24,
    progress: bool = False,
) -> FitResult:
    """Minimise ``loss(model)`` over the leaves that ``where(model)`` selects.

    Args:
        model: any pytree of parameters (a block, a composed system).
        loss: scalar loss of a model; must be differentiable.
        where: picks the trainable leaves, as for ``eqx.tree_at`` (a tuple of arrays).
        steps: optimiser steps.
        optimizer: an optax transformation; L-BFGS with a zoom line search when omitted.
            Any optax optimiser works (``optax.adam(1e-2)`` for stochastic losses).
        scale: ``"relative"``, ``"log"`` or ``(low, high)`` for every leaf, or a tuple
            with one such spec per leaf of ``where(model)``.
        rtol, atol: the fit counts as converged when the loss changed by less than
            ``atol + rtol * loss`` over the last 10 steps.
        progress: show a tqdm bar.

    >>> import jax.numpy as jnp
    >>> from analog import DiffPair
    >>> target = DiffPair.thesis(i_bias=80e-9)
    >>> v = jnp.linspace(1.8, 2.2, 21)
    >>> loss = lambda m: jnp.mean(((m(v, 2.0) - target(v, 2.0)) / 1e-7) ** 2)
    >>> result = fit(DiffPair.thesis(), loss, lambda m: (m.i_bias,), steps=30)
    >>> round(float(result.model.i_bias) * 1e9, 6)
    80.0
    """
    if steps < 1:
        raise ValueError(f"steps must be >= 1; got {steps}")
    p0 = tuple(jnp.asarray(p, dtype=float) for p in where(model))
    per_leaf = isinstance(scale, tuple | list) and not (
        len(scale) == 2 and not isinstance(scale[0], str | tuple | list)
    )
    specs = tuple(scale) if per_leaf else (scale,) * len(p0)
    if len(specs) != len(p0):
        raise ValueError(f"scale has {len(specs)} specs for {len(p0)} selected parameters")
    maps = tuple(_transform(spec, p) for spec, p in zip(specs, p0, strict=True))

    def rebuild(z):
        return eqx.tree_at(where, model, tuple(m(d) for m, d in zip(maps, z, strict=True)))

    def objective(z):
        return loss(rebuild(z))

    opt = optimizer if optimizer is not None else optax.lbfgs()
    opt = optax.with_extra_args_support(opt)
    z = tuple(jnp.zeros_like(p) for p in p0)
    state = opt.init(z)
    # Line-search optimisers (L-BFGS) keep the last value and gradient in their state.
    if optax.tree_utils.tree_get(state, "value", default=None) is not None:
        value_and_grad = optax.value_and_grad_from_state(objective)
    else:
        plain = jax.value_and_grad(objective)

        def value_and_grad(z, state):
            return plain(z)

    @jax.jit
    def step(z, state):
        value, grad = value_and_grad(z, state=state)
        # optax's L-BFGS mixes int32 and int64 counters, which strict promotion rejects.
        with jax.numpy_dtype_promotion("standard"):
            updates, state = opt.update(grad, state, z, value=value, grad=grad, value_fn=objective)
        return optax.apply_updates(z, updates), state, value

    # Give the initial state the exact types the step returns (optax initialises some
    # counters weakly typed), so that the second step reuses the first one's executable.
    out_state = jax.eval_shape(step, z, state)[1]
    state = jax.tree.map(
        lambda x, s: jax.lax.convert_element_type(x, s.dtype) if not s.weak_type else x,
        state,
        out_state,
    )
    history = []
    iterator = range(steps)
    if progress:
        from tqdm import tqdm

        iterator = tqdm(iterator, desc="fit", leave=False)
    for _ in iterator:
        z, state, value = step(z, state)
        history.append(float(value))
    final = float(objective(z))
    history.append(final)
    history = np.asarray(history)
    tail = history[-11:]
    converged = bool(np.isfinite(final) and np.ptp(tail) <= atol + rtol * abs(final))
    return FitResult(model=rebuild(z), history=history, converged=converged)
