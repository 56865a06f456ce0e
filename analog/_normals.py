"""Standard normal numbers dealt out from one ``jax.random`` call: mismatch and noise."""

import math

import jax
import jax.numpy as jnp


class Normals:
    """Standard normal numbers dealt out in order, all from one ``jax.random`` call.

    Each ``jax.random`` call compiles its own counter-based hash, so a die drawn call by
    call (a few per block, dozens per computer) compiles for seconds; drawn as one vector
    and dealt out, it compiles once. A block's :meth:`~analog.Block.mismatch_from` takes its
    numbers with :meth:`take`; :func:`draw_normals` counts them first (by tracing the same code
    with a counting source, no arithmetic) and then draws exactly that many.

    Built with ``z=None`` it only counts, handing out zeros.
    """

    def __init__(self, z=None):
        self._z = z
        self.used = 0

    def take(self, shape):
        """The next ``prod(shape)`` numbers, in ``shape``."""
        shape = tuple(map(int, shape)) if isinstance(shape, tuple | list) else (int(shape),)
        size = math.prod(shape)
        start, self.used = self.used, self.used + size
        if self._z is None:
            return jnp.zeros(shape)
        if self.used > self._z.shape[0]:
            drawn = self._z.shape[0]
            raise ValueError(f"Normals: {self.used} numbers taken from a draw of {drawn}")
        return self._z[start : self.used].reshape(shape)

    def map(self, n, deal, *batched):
        """``deal(normals_i, *batched_i)`` for i < n under ``vmap``, each with its own numbers.

        ``batched`` are pytrees with a leading axis of n (blocks drawn one per cell).
        """
        first = jax.tree.map(lambda a: a[0], batched)
        per = count_normals(lambda normals: deal(normals, *first))
        z = self.take((n, per))
        return jax.vmap(lambda zz, *b: deal(Normals(zz), *b))(z, *batched)


def count_normals(deal):
    """How many numbers ``deal(normals)`` takes (traced with a counting source, not run)."""
    counter = Normals()
    jax.eval_shape(lambda: deal(counter))
    return counter.used


def draw_normals(key, deal):
    """``deal(normals)`` with :class:`Normals` drawn from ``key`` in one call.

    The stream is a function of ``key`` and of the order ``deal`` takes its numbers in, so
    a seed reproduces a die bit for bit.
    """
    n = count_normals(deal)
    normals = Normals(jax.random.normal(key, (n,)))
    out = deal(normals)
    if normals.used != n:
        raise RuntimeError(f"draw_normals: {normals.used} numbers taken where {n} were counted")
    return out


def step_normals(key, normal, shape):
    """The standard normals of one noisy step: ``normal`` as given, or drawn from ``key``.

    A caller that advances many steps can draw all their numbers in one call and pass
    each step its share as ``normal`` (one compiled hash instead of one per call site).
    Returns ``None`` for a noiseless step (neither given).
    """
    if key is not None and normal is not None:
        raise ValueError("give a noise key or standard normals, not both")
    if normal is not None:
        normal = jnp.asarray(normal, dtype=float)
        if normal.shape != tuple(shape):
            raise ValueError(f"normal must have shape {tuple(shape)}; got {normal.shape}")
        return normal
    return None if key is None else jax.random.normal(key, shape)
