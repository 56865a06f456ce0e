"""The base class every analog block derives from.

A block is an immutable equinox Module: its array fields are physical parameters (A, V, F,
K, kappa), its static fields are topology (number of pairs, flags). ``jit``, ``vmap`` and
``grad`` see the array fields as leaves, so a Monte Carlo over mismatch is a ``vmap`` over a
batch of blocks and a fit is a ``grad`` with respect to the block itself.
"""

import abc
import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp


def field_array(**kwargs):
    """A parameter field stored as a float64 array (so ``grad`` and ``vmap`` reach it)."""
    return eqx.field(converter=lambda x: jnp.asarray(x, dtype=float), **kwargs)


class Block(eqx.Module):
    """An analog block: physical parameters plus behaviour as pure methods."""

    @abc.abstractmethod
    def bias_currents(self):
        """Every bias current the block draws from the supply, as a flat array in A.

        Energy is counted from these (``sum * V_DD * t``), never typed in by hand.
        """

    @abc.abstractmethod
    def mismatch_from(self, normals, process):
        """A copy of the block with device mismatch from standard normals (Pelgrom scaling).

        ``normals`` is an :class:`analog.Normals` the block takes its numbers from, in a
        fixed order; ``process`` an :class:`analog.Process` giving the matching
        coefficients. Composites pass one ``normals`` through all their blocks.
        """

    def mismatch(self, process=None, *, key):
        """A copy of the block with device mismatch drawn from ``key`` (one random draw).

        ``process`` as in :func:`analog.mismatch` (:meth:`analog.Process.thesis` when omitted).
        """
        from analog._process import mismatch  # analog._process imports this module

        return mismatch(key, self, process)

    def replace(self, **changes):
        """A copy with some parameters replaced (validated like a new block).

        >>> from analog import DiffPair
        >>> float(DiffPair.thesis().replace(i_bias=50e-9).i_bias)
        5e-08
        """
        fields = {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.init}
        fields.update(changes)
        return type(self)(**fields)


def total_bias_current(*blocks):
    """Sum of every bias current of ``blocks`` in A."""
    return sum(jnp.sum(b.bias_currents()) for b in blocks)


def validate(tree):
    """Run every module's construction checks (``__check_init__``) over ``tree``, blocks
    nested in composites included, and return ``tree``.

    ``eqx.tree_at`` and the design transforms change leaves without constructing anew, so
    they skip the checks; this is how such a path validates what it built (concrete values
    only: traced values are skipped, as at construction).
    """
    modules = jax.tree.leaves(tree, is_leaf=lambda x: isinstance(x, eqx.Module))
    for module in modules:
        if not isinstance(module, eqx.Module):
            continue
        for cls in reversed(type(module).__mro__):
            check = cls.__dict__.get("__check_init__")
            if check is not None:
                check(module)
        for f in dataclasses.fields(module):
            validate(getattr(module, f.name, None))
    return tree
