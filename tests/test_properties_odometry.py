"""Odometry is equivariant under rigid motions of the start pose.

The unicycle (4.1) has no preferred origin or direction: the run from pose0 = (x0, y0,
theta0) is the run from the origin rotated by theta0 and translated by (x0, y0), its
heading shifted by theta0. The closed form (4.2) keeps this to float64 precision. The
analog computer keeps translation to rounding (the x and y nodes integrate currents that
do not depend on them, between rails it never reaches here) and rotation only as well as
its shapers make (cos, sin); the fixed-point twin keeps translation exactly once the start
position is quantised. Commands, start poses and motor maps are drawn by hypothesis,
shapes fixed so that each runner compiles once.
"""

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from conftest import assert_close
from hypothesis import given, settings
from hypothesis import strategies as st

import digital
import robot
import system

K = 4  # commands per run
DT = 0.5  # s per command (the thesis's)
SETTINGS = settings(max_examples=40, deadline=None)

duty = st.floats(-1.0, 1.0)
commands = st.lists(st.tuples(duty, duty), min_size=K, max_size=K).map(np.array)


def rigid(pose0, trajectory):
    """``trajectory`` (from the origin) rotated by pose0's heading and moved to pose0."""
    x0, y0, th0 = pose0
    c, s = np.cos(th0), np.sin(th0)
    t = np.asarray(trajectory)
    return np.stack(
        [x0 + c * t[:, 0] - s * t[:, 1], y0 + s * t[:, 0] + c * t[:, 1], th0 + t[:, 2]], -1
    )


# -- closed form (4.2) ------------------------------------------------------------------------


@settings(max_examples=100, deadline=None)
@given(
    st.lists(st.tuples(duty, duty), min_size=8, max_size=8).map(np.array),
    st.tuples(
        st.floats(-0.2, 0.2), st.floats(-0.2, 0.2), st.floats(-2.0, 2.0), st.floats(-2.0, 2.0)
    ),
    st.floats(0.05, 2.0),
    st.tuples(st.floats(-10.0, 10.0), st.floats(-10.0, 10.0), st.floats(-20.0, 20.0)),
)
def test_closed_form_is_equivariant_under_rigid_motions(u, c, dt, pose0):
    """Any motor map, hold time and start pose. Positions reach ~17 m and angles ~50 rad:
    each step's rounding is a few ulps of those (~1e-14), over 8 steps well below 1e-12."""
    c = np.reshape(c, (2, 2))
    moved = robot.odometry_closed_form(u, motor_map=c, dt=dt, pose0=pose0)
    origin = robot.odometry_closed_form(u, motor_map=c, dt=dt)
    assert_close(moved, rigid(pose0, origin), rtol=0, atol=1e-12)


# -- the analog computer ----------------------------------------------------------------------

ODOMETER = system.AnalogOdometer.thesis()
simulate = eqx.filter_jit(lambda odo, u, pose0: odo.run(u, DT, pose0=pose0))


def direction_error(odo, n=4001):
    """Largest |(dx/dt, dy/dt) - v (cos, sin)| / v of the computer over theta in
    [-2 pi, 2 pi] (its shapers' range), from its own netlist at full forward duty.

    The multipliers are linear in the v current and omega does not enter these rates, so
    the same fraction of |v| holds for every command. Between samples the error moves by
    at most about its largest change between neighbours, which is added.
    """
    theta = jnp.linspace(-2 * jnp.pi, 2 * jnp.pi, n)
    sig = odo.evaluate(
        {"u_left": 1.0, "u_right": 1.0, "v_theta": odo.sine.angle_map.voltage(theta)}
    )
    per_m = odo.x.c_farad * odo.x.tau_scale * odo.volts_per_m  # A per (m/s)
    v = odo.motor_map()[0].sum()
    err = jnp.hypot(
        sig["i_xdot"] / per_m - v * jnp.cos(theta), sig["i_ydot"] / per_m - v * jnp.sin(theta)
    )
    err = np.asarray(err / jnp.abs(v))
    return float(err.max() + np.abs(np.diff(err)).max())


def check_in_range(run):
    """No multiplier input out of range, no x or y node at a rail."""
    assert int(run.saturated) == 0 and int(run.railed) == 0


@SETTINGS
@given(
    commands,
    st.tuples(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0), st.floats(-np.pi, np.pi)),
)
def test_analog_computer_is_translation_invariant(u, pose0):
    """The x, y nodes start at 2.5 V + 1 V/m (x0, y0), |x0|, |y0| <= 1 m, and move by at
    most 0.2 m here: inside the 0-5 V rails, where their currents do not depend on them
    (no leak in the thesis design). The difference is rounding of the node voltages
    (~4 V, ulp 4e-16) over 64 substeps: below 1e-13; 1e-12 m."""
    moved = simulate(ODOMETER, u, jnp.asarray(pose0))
    here = simulate(ODOMETER, u, jnp.array([0.0, 0.0, pose0[2]]))
    check_in_range(moved)
    shift = np.array([pose0[0], pose0[1], 0.0])
    assert_close(moved.pose, np.asarray(here.pose) + shift, rtol=0, atol=1e-12)


EPSILON = direction_error(ODOMETER)


@SETTINGS
@given(
    commands,
    st.tuples(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0), st.floats(-2.0, 2.0)),
)
def test_analog_computer_is_rotation_invariant_to_its_shapers_accuracy(u, pose0):
    """Heading: theta0 + the origin run's heading, to rounding (the theta node integrates
    the same omega current; |theta0| <= 2 and at most 4 rad of turning keep it short of
    the +-2 pi resets, whose residual would move it).

    Position: both runs take the same speeds; each moves in the computer's direction
    g(theta), |g - v (cos, sin)| <= EPSILON |v| (``direction_error``: the shapers' ~2.9 %
    ripple), and rotating the ideal direction is exact, so the two differ by at most
    2 EPSILON times the path length so far (plus 1e-9 m for the substep integration,
    which matches scipy to 1e-9 in test_odometer). The bound is nearly reached (~0.9 of it
    in sampled runs), while a wrong rotation of the start would miss it by the path
    length times |theta0| or so.
    """
    moved = simulate(ODOMETER, u, jnp.asarray(pose0))
    origin = simulate(ODOMETER, u, jnp.zeros(3))
    for run in (moved, origin):
        check_in_range(run)
        assert float(jnp.max(jnp.abs(run.pose[:, 2]))) < 2 * np.pi - 0.2
    want = rigid(pose0, origin.pose)
    got = np.asarray(moved.pose)
    assert_close(got[:, 2], want[:, 2], rtol=0, atol=1e-12)
    speed = np.abs(np.asarray(robot.body_velocities(u, np.asarray(ODOMETER.motor_map()))[:, 0]))
    path = np.concatenate([[0.0], np.cumsum(speed * DT)])
    miss = np.hypot(*(got[:, :2] - want[:, :2]).T)
    assert np.all(miss <= 2 * EPSILON * path + 1e-9), (miss, 2 * EPSILON * path)


# -- the fixed-point twin ---------------------------------------------------------------------

TWIN = digital.FixedPointOdometer.thesis(16)  # x, y in sQ4.12 (|x| < 8 m), theta sQ4.12
run_twin = eqx.filter_jit(lambda odo, u, pose0: odo.run(u, odo.dt, pose0=pose0))


@SETTINGS
@given(
    commands,
    st.tuples(st.floats(-3.0, 3.0), st.floats(-3.0, 3.0), st.floats(-3.0, 3.0)),
)
def test_fixed_point_twin_translates_and_turns_exactly(u, pose0):
    """The twin adds each step's (dx, dy) to x and y, and those depend only on the
    heading: from (x0, y0, theta0) the trajectory is the one from (0, 0, theta0) moved by
    the quantised (x0, y0), bit for bit. Its heading is the quantised theta0 plus the
    same sum of quantised omega dt (wraps subtract the format's 2 pi, which the pose adds
    back): the one from (x0, y0, 0) shifted by quantised theta0, exactly. |x0|, |y0| <= 3
    m and 0.2 m of travel stay inside sQ4.12, |theta0| <= 3 < pi needs no start turn."""
    f, q = TWIN.formats, {"rounding": TWIN.rounding}
    moved = run_twin(TWIN, u, jnp.asarray(pose0))
    here = run_twin(TWIN, u, jnp.array([0.0, 0.0, pose0[2]]))
    straight = run_twin(TWIN, u, jnp.array([pose0[0], pose0[1], 0.0]))
    for run in (moved, here, straight):
        assert int(run.overflowed) == 0
    x0, y0 = (float(digital.quantize(p, f.pos, **q).value) for p in pose0[:2])
    th0 = float(digital.quantize(pose0[2], f.theta, **q).value)
    t, t_here, t_straight = (np.asarray(r.pose) for r in (moved, here, straight))
    assert np.array_equal(t[:, :2], t_here[:, :2] + [x0, y0])
    assert np.array_equal(t[:, 2], t_here[:, 2])
    assert np.array_equal(t[:, 2], t_straight[:, 2] + th0)
