"""The base of every composite: a block made of blocks.

A composite's blocks are its fields that are blocks (or composites), so what every
composite needs is derived once, here, from those fields: ``blocks``, ``bias_currents``,
``bias_current_table``, ``mismatch_from`` (each block in turn from one
:class:`analog.Normals`, cells of a cellwise block each their own devices) and ``replace``
(a validated copy, nested blocks included).
"""

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp

import analog


class Composite(analog.Block):
    """Derives the block bookkeeping from the fields. A subclass may override:

    - ``_block_names()``: which fields are blocks, in the order mismatch is dealt (default:
      every block-valued field in declaration order);
    - ``_cellwise()``: the blocks that are n parallel cells with their own devices;
    - ``_own_bias_currents()`` (name -> currents, A) / ``_own_mismatch(normals, process)``:
      the composite's own parameters that draw supply current or mismatch (default: none).
    """

    def _block_names(self):
        return tuple(
            f.name
            for f in dataclasses.fields(self)
            if isinstance(getattr(self, f.name, None), analog.Block)
        )

    def _cellwise(self):
        return frozenset()

    def _own_bias_currents(self):
        return {}

    def _own_mismatch(self, normals, process):
        return self

    @property
    def blocks(self):
        """Block name -> block, each once, in mismatch order."""
        return {name: getattr(self, name) for name in self._block_names()}

    def bias_currents(self):
        """Every bias current of every block (then the composite's own), flat, A."""
        parts = [b.bias_currents() for b in self.blocks.values()]
        parts += list(self._own_bias_currents().values())
        return jnp.concatenate([jnp.ravel(p) for p in parts])

    def bias_current_table(self):
        """Block name -> number of bias currents it draws (``outer.inner`` for a block of a
        nested composite), then the composite's own."""
        table = {}
        for name, block in self.blocks.items():
            if isinstance(block, Composite):
                table |= {f"{name}.{n}": c for n, c in block.bias_current_table().items()}
            else:
                table[name] = int(jnp.size(block.bias_currents()))
        table |= {n: int(jnp.size(c)) for n, c in self._own_bias_currents().items()}
        return table

    def mismatch(self, process=None, *, key):
        """A die drawn from ``key`` in one random draw (see :meth:`mismatch_from`)."""
        return analog.mismatch(key, self, process)

    def mismatch_from(self, normals, process):
        """A die: every block's mismatch (Pelgrom) in turn, the wiring unchanged."""
        cellwise = self._cellwise()
        changes = {}
        for name, block in self.blocks.items():
            if name in cellwise:  # n cells, each its own devices
                cells = jnp.shape(jax.tree.leaves(block)[0])[0]
                changes[name] = normals.map(cells, lambda z, b: b.mismatch_from(z, process), block)
            else:
                changes[name] = block.mismatch_from(normals, process)
        out = _with_fields(self, changes)
        return out._own_mismatch(normals, process)

    def replace(self, **changes):
        """A copy with fields replaced, validated like a new composite, the blocks passed in
        included (one built by ``eqx.tree_at`` was never checked)."""
        unknown = set(changes) - {f.name for f in dataclasses.fields(self)}
        if unknown:
            raise ValueError(f"{type(self).__name__} has no field(s) {sorted(unknown)}")
        analog.validate(list(changes.values()))
        return _with_fields(self, changes, construct=True)


def _with_fields(module, changes, *, construct=False):
    """``module`` with some fields changed: through the constructor (``construct``: runs the
    composite's own checks) or by ``eqx.tree_at`` (inside a traced die draw)."""
    if construct:
        fields = {f.name: getattr(module, f.name) for f in dataclasses.fields(module) if f.init}
        return type(module)(**{**fields, **changes})
    names = list(changes)
    return eqx.tree_at(
        lambda m: [getattr(m, n) for n in names], module, [changes[n] for n in names]
    )
