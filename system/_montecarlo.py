"""Monte Carlo over dies of the analog odometry computer, on one device or many.

``monte_carlo(dies, u, dt, keys)`` runs every die (a computer batched over a leading axis,
e.g. :func:`draw_dies`) on every command sequence, each die with its own transient-noise
key. :func:`sharded_monte_carlo` does the same with the die axis spread over a
:class:`jax.sharding.Mesh` of all JAX devices, so a user with many devices scales out
without new code; each die is computed as in the unsharded run.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

DIE_AXIS = "dies"  # the mesh axis the instances are spread over


@eqx.filter_jit
def draw_dies(odometer, keys):
    """A batch of mismatched dies, one per key (leaves get a leading die axis)."""
    return jax.vmap(lambda k: odometer.mismatch(key=k))(keys)


def command_sequences(key, n_sequences, n_commands):
    """Duty cycles uniform in [-1, 1], (n_sequences, n_commands, 2)."""
    return jax.random.uniform(key, (n_sequences, n_commands, 2), minval=-1.0, maxval=1.0)


def _poses(dies, u, dt, keys):
    """(dies, sequences, K+1, 3) poses; die ``i`` runs every sequence ``j`` of ``u``
    (sequences, K, 2) under transient noise keyed ``fold_in(keys[i], j)``."""

    def die(o, k):
        return jax.vmap(lambda uu, j: o.simulate(uu, dt, key=jax.random.fold_in(k, j)).pose)(
            u, jnp.arange(u.shape[0])
        )

    return jax.vmap(die)(dies, keys)


@eqx.filter_jit
def monte_carlo(dies, u, dt, keys):
    """Jitted Monte Carlo: ``dies`` (batched over a leading axis, e.g. from :func:`draw_dies`),
    ``u`` (sequences, K, 2) duty cycles, ``dt`` world s per command, one key per die ->
    (dies, sequences, K+1, 3) world poses (m, m, rad). See :func:`_poses` for the keys."""
    return _poses(dies, u, dt, keys)


def device_mesh(devices=None):
    """A one-axis mesh (axis ``"dies"``) over ``devices`` (default: all of ``jax.devices()``)."""
    devices = jax.devices() if devices is None else list(devices)
    return Mesh(np.array(devices), (DIE_AXIS,))


def shard_dies(tree, mesh):
    """``tree`` (dies and/or keys, leading die axis on every leaf) spread over ``mesh``."""
    return jax.device_put(tree, NamedSharding(mesh, PartitionSpec(DIE_AXIS)))


def sharded_monte_carlo(odometer, u, dt, keys, mesh=None):
    """:func:`monte_carlo` of the dies ``odometer.mismatch(k)`` for ``k`` in ``keys``, with the
    die axis sharded over ``mesh`` (default: every JAX device), so many devices share the
    batch with no other change of code. Each die is computed as in the unsharded run.

    Args:
        odometer: the nominal (unbatched) computer; dies are drawn from it.
        u: duty cycles (sequences, K, 2), the same for every die.
        dt: world s per command.
        keys: (dies,) keys, mismatch and noise of each die; dies a multiple of the mesh size.
        mesh: a :class:`jax.sharding.Mesh` with a ``"dies"`` axis (see :func:`device_mesh`).

    Returns:
        (dies, sequences, K+1, 3) poses, sharded over the mesh along the die axis.
    """
    mesh = device_mesh() if mesh is None else mesh
    if DIE_AXIS not in mesh.axis_names:
        raise ValueError(f"mesh must have a {DIE_AXIS!r} axis; got axes {mesh.axis_names}")
    n, size = int(keys.shape[0]), int(mesh.shape[DIE_AXIS])
    if n % size:
        raise ValueError(f"keys must hold a multiple of the {size} devices of the mesh; got {n}")
    keys = shard_dies(keys, mesh)
    dies = shard_dies(draw_dies(odometer, keys), mesh)
    return monte_carlo(dies, jnp.asarray(u, float), dt, keys)
