"""The range-filter interface, what every filter returns, and its measures.

The float, analog and fixed-point filters implement :class:`AbstractRangeFilter`:

    Filter.from_scenario(scenario, ...) -> filter
    filt.run(run: ScenarioRun, *, key=None) -> EKFResult

so the benches compare like with like, scored by the functions below. NEES and NIS are
the standard consistency statistics (Bar-Shalom, Li and Kirubarajan, ch. 5.4): for a
consistent filter the NEES of an n-state estimate is chi-square with n degrees of
freedom, the NIS of a scalar innovation chi-square with 1, and their Monte Carlo
averages over N runs lie in the two-sided chi-square interval of N n degrees of freedom
divided by N.
"""

import abc
from typing import Any, NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
from scipy import stats


class EKFResult(NamedTuple):
    """A filtered run of K commands.

    ``x``/``p`` are the estimate after each command boundary's update (index 0: the
    initial estimate). An update happens where the run is ``measured`` and the range is
    finite; a NaN range is skipped and counted in ``skipped`` (documented behaviour), as
    is an estimate within ``min_range`` of the beacon, where the range Jacobian is
    undefined (counted in ``near_beacon``).
    """

    x: jax.Array  # (K+1, 3) posterior mean (x m, y m, theta rad)
    p: jax.Array  # (K+1, 3, 3) posterior covariance
    innovation: jax.Array  # (K,) z - h(x_prior), m (0 where no update)
    innovation_var: jax.Array  # (K,) S = H P_prior H' + R, m^2
    updated: jax.Array  # (K,) bool
    skipped: jax.Array  # measured ranges that were NaN, count
    near_beacon: jax.Array  # updates skipped because the estimate sat on the beacon
    min_eig: jax.Array  # smallest eigenvalue of any P (prior or posterior) in the run
    max_asymmetry: jax.Array  # max |P - P'| over the run
    diagnostics: Any = None  # what a variant adds (out-of-range counts, overflows), or None


class AbstractRangeFilter(eqx.Module):
    """A filter of range measurements to one beacon (thesis 7.4): float, analog or fixed
    point. ``from_scenario`` builds it matched to a :class:`robot.Scenario`; ``run`` filters
    one :class:`robot.ScenarioRun`. ``key`` turns on a variant's transient noise (ignored by
    deterministic filters); inputs are validated when concrete and, under ``jit``/``vmap``,
    reported through the result's counts."""

    @classmethod
    @abc.abstractmethod
    def from_scenario(cls, scenario, **options):
        """The filter matched to ``scenario`` (its motor map, noises, beacon and dt)."""

    @abc.abstractmethod
    def run(self, run, *, key=None) -> EKFResult:
        """Filter ``run`` -> :class:`EKFResult` (x, P after each command boundary)."""


def pack_covariance(p):
    """The six unique entries (xx, xy, xt, yy, yt, tt) of a 3x3 P, the mean of its two
    triangles (so a P that lost its symmetry to rounding is read symmetric)."""
    s = 0.5 * (p + p.T)
    return jnp.stack([s[0, 0], s[0, 1], s[0, 2], s[1, 1], s[1, 2], s[2, 2]])


def unpack_covariance(p6):
    """The symmetric 3x3 P of its six unique entries (xx, xy, xt, yy, yt, tt)."""
    xx, xy, xt, yy, yt, tt = p6
    return jnp.stack([jnp.stack([xx, xy, xt]), jnp.stack([xy, yy, yt]), jnp.stack([xt, yt, tt])])


def position_rmse(result, truth):
    """RMS position error over the boundaries after the initial one, m."""
    err = result.x[1:, :2] - truth[1:, :2]
    return jnp.sqrt(jnp.mean(jnp.sum(err**2, axis=-1)))


def _wrap(a):
    return (a + jnp.pi) % (2 * jnp.pi) - jnp.pi


def nees(result, truth):
    """(K+1,) normalised estimation error squared e' P^-1 e, heading error wrapped."""
    e = result.x - truth
    e = e.at[:, 2].set(_wrap(e[:, 2]))
    return jnp.einsum("ki,ki->k", e, jnp.linalg.solve(result.p, e[..., None])[..., 0])


def nis(result):
    """(K,) normalised innovation squared nu^2 / S (0 where no update)."""
    return jnp.where(result.updated, result.innovation**2 / result.innovation_var, 0.0)


def chi2_interval(dof, n_runs, probability=0.95):
    """Two-sided interval for the average of ``n_runs`` chi-square(dof) statistics."""
    lo, hi = stats.chi2.interval(probability, dof * n_runs)
    return lo / n_runs, hi / n_runs
