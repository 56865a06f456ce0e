"""Checks of what a user hands the problem's functions (commands, poses, runs).

They look at concrete values only: under ``jit``/``vmap``/``grad`` values are tracers and
are skipped (shapes, which are static, are always checked). Every error names the
argument, its unit and what is valid.
"""

import jax
import numpy as np

# |P - P'| allowed in a user's initial covariance, relative to max |P|.
SYMMETRY_RTOL = 1e-9


def concrete(value):
    """``value`` as a float NumPy array, or ``None`` while it is traced."""
    if isinstance(value, jax.core.Tracer):
        return None
    return np.asarray(value, dtype=float)


def check_shape(name, value, shape):
    """``value`` has exactly ``shape`` (static, so checked under jit too)."""
    got = tuple(np.shape(value))
    if got != tuple(shape):
        raise ValueError(f"{name} must have shape {tuple(shape)}; got {got}")


def check_finite(name, value, unit=""):
    v = concrete(value)
    if v is not None and not np.all(np.isfinite(v)):
        raise ValueError(f"{name} must be finite ({unit}); got NaN or inf")


def check_commands(u, name="u"):
    """Duty cycles (K, 2), K >= 1, finite, in [-1, 1]."""
    shape = np.shape(u)
    if len(shape) != 2 or shape[1] != 2:
        raise ValueError(f"{name} must have shape (K, 2) (duty cycles u_L, u_R); got {shape}")
    if shape[0] < 1:
        raise ValueError(f"{name} must hold at least one command")
    v = concrete(u)
    if v is None:
        return
    if not np.all(np.isfinite(v)):
        raise ValueError(f"{name} must be finite (got NaN or inf duty cycles)")
    if np.any(np.abs(v) > 1.0):
        raise ValueError(
            f"{name} must be duty cycles in [-1, 1]; got max |{name}| = {np.abs(v).max():g}"
        )


def check_dt(dt, name="dt"):
    """A finite scalar > 0, s."""
    v = concrete(dt)
    if v is not None and (v.shape != () or not np.isfinite(v) or v <= 0):
        raise ValueError(f"{name} must be a finite scalar > 0 (s); got {v}")


def check_motor_map(c, name="motor_map"):
    """C: a finite 2x2 ((m/s, rad/s) per unit duty)."""
    check_shape(name, c, (2, 2))
    check_finite(name, c, "(m/s, rad/s) per unit duty")


def check_pose(pose, name="pose0"):
    """(x m, y m, theta rad), finite."""
    check_shape(name, pose, (3,))
    check_finite(name, pose, "m, m, rad")


def check_covariance(p, name="p0"):
    """A finite, symmetric, positive definite 3x3 covariance ((m, m, rad)^2)."""
    check_shape(name, p, (3, 3))
    v = concrete(p)
    if v is None:
        return
    check_finite(name, v, "(m, m, rad)^2")
    asym = np.max(np.abs(v - v.T))
    if asym > SYMMETRY_RTOL * np.max(np.abs(v)):
        raise ValueError(
            f"{name} must be symmetric (|P - P'| <= {SYMMETRY_RTOL:g} max|P|); "
            f"got max |P - P'| = {asym:.3g}"
        )
    low = np.linalg.eigvalsh((v + v.T) / 2)[0]
    if not low > 0:
        raise ValueError(
            f"{name} must be positive definite (smallest eigenvalue > 0, (m, m, rad)^2); "
            f"got smallest eigenvalue {low:.3g}"
        )


def check_run(run):
    """A :class:`robot.ScenarioRun` a filter can take: shapes always, values when concrete."""
    check_commands(run.u, "u")
    n = np.shape(run.u)[0]
    check_shape("z", run.z, (n,))
    check_shape("measured", run.measured, (n,))
    check_pose(run.x0, "x0")
    check_covariance(run.p0, "p0")
