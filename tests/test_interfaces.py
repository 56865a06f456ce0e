"""One interface per kind: every odometer and every range filter is called the same way and
returns the same result type, so a bench is a loop over implementations."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import digital
import robot
import system

DT = 0.5  # world s per command
U = jnp.array([[1.0, 1.0], [0.2, 0.9], [-0.3, 0.3], [0.6, 0.1]])

# (odometer, position accuracy against the exact arc over U, m): the float form is exact,
# the 16-bit twin is within a few position LSB (2**-12 m), the analog computer within its
# shapers' ~2 % of the 0.2 m travelled.
ODOMETERS = {
    "closed form": (robot.ClosedFormOdometer(), 1e-15),
    "fixed point 16": (digital.FixedPointOdometer.thesis(16), 2e-3),
    "analog": (system.AnalogOdometer.thesis(), 5e-3),
}


@pytest.mark.parametrize("name", list(ODOMETERS))
def test_every_odometer_runs_the_same_way(name):
    odo, accuracy = ODOMETERS[name]
    assert isinstance(odo, robot.AbstractOdometer)
    out = odo.run(U, DT, pose0=(0.1, -0.2, 0.3), key=None)
    assert isinstance(out, robot.OdometryResult)
    ideal = robot.odometry_closed_form(U, dt=DT, pose0=(0.1, -0.2, 0.3))
    assert out.pose.shape == (U.shape[0] + 1, 3)
    assert float(jnp.max(jnp.abs(out.pose[:, :2] - ideal[:, :2]))) <= accuracy
    for flag in ("saturated", "railed", "overrun", "overflowed"):
        assert int(getattr(out, flag)) == 0, flag
    assert not bool(out.flagged)


@pytest.mark.parametrize("name", list(ODOMETERS))
def test_every_odometer_refuses_bad_commands_alike(name):
    odo, _ = ODOMETERS[name]
    with pytest.raises(ValueError, match=r"u must have shape \(K, 2\)"):
        odo.run(jnp.zeros((3, 3)), DT)
    with pytest.raises(ValueError, match="at least one command"):
        odo.run(jnp.zeros((0, 2)), DT)
    with pytest.raises(ValueError, match="pose0 must have shape"):
        odo.run(U, DT, pose0=(0.0, 0.0))
    with pytest.raises(ValueError, match="pose0 must be finite"):
        odo.run(U, DT, pose0=(0.0, float("nan"), 0.0))


def test_shapes_are_checked_under_jit_too():
    odo = robot.ClosedFormOdometer()
    with pytest.raises(ValueError, match=r"u must have shape \(K, 2\)"):
        jax.jit(lambda u: odo.run(u, DT).pose)(jnp.zeros((3, 3)))


def test_the_fixed_point_twin_runs_only_its_own_period():
    odo = digital.FixedPointOdometer.thesis(16)
    with pytest.raises(ValueError, match=r"constants are for dt = 0\.5 s"):
        odo.run(U, 0.25)


def test_the_interfaces_are_abstract():
    with pytest.raises(TypeError):
        robot.AbstractOdometer()
    with pytest.raises(TypeError):
        robot.AbstractRangeFilter()


SCENARIO = robot.Scenario(n_commands=6)
FILTERS = {
    "hybrid": (system.HybridEKF, type(None)),
    "discrete": (system.DiscreteEKF, type(None)),
    "analog": (system.AnalogEKF, system.AnalogDiagnostics),
    "fixed point": (digital.FixedPointEKF, digital.FixedPointEKFDiagnostics),
}


@pytest.mark.parametrize("name", list(FILTERS))
def test_every_range_filter_runs_the_same_way(name):
    cls, diagnostics = FILTERS[name]
    filt = cls.from_scenario(SCENARIO)
    assert isinstance(filt, robot.AbstractRangeFilter)
    run = robot.simulate_scenario(jax.random.key(1), SCENARIO)
    est = eqx.filter_jit(lambda f, r: f.run(r))(filt, run)
    assert isinstance(est, robot.EKFResult)
    assert isinstance(est.diagnostics, diagnostics)
    assert est.x.shape == (SCENARIO.n_commands + 1, 3)
    assert est.p.shape == (SCENARIO.n_commands + 1, 3, 3)
    # One beacon at 2.7 mm, a handful of commands: every variant tracks within centimetres.
    assert float(robot.position_rmse(est, run.truth)) < 0.05
    assert np.all(np.isfinite(np.asarray(robot.nis(est))))
