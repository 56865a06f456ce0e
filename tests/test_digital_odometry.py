"""Closed-form odometry (4.2): the float64 reference against independent references
(the literal (4.2) in numpy, RK4 integration of (4.1), closed-form lines and circles), and
the fixed-point twin against the reference."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import assert_close

import digital
import robot
from digital import FixedPointOdometer
from robot import odometry_closed_form

C = np.array(robot.THESIS_MOTOR_MAP)
DT = robot.THESIS_DT
K = 40


def _commands(seed, k=K):
    return np.random.default_rng(seed).uniform(-1.0, 1.0, (k, 2))


def literal_42(u, c, dt, pose0):
    """(4.2) exactly as printed, numpy float64, for omega != 0 everywhere."""
    x, y, th = pose0
    out = [(x, y, th)]
    for v, w in u @ c.T:
        th1 = th + w * dt
        x += v / w * (math.sin(th1) - math.sin(th))
        y += v / w * (math.cos(th) - math.cos(th1))
        th = th1
        out.append((x, y, th))
    return np.array(out)


def rk4_41(u, c, dt, pose0, substeps=200):
    """(4.1) integrated by classical RK4 with ``substeps`` steps per command."""
    state = np.array(pose0, dtype=float)
    out = [state.copy()]
    h = dt / substeps
    for v, w in u @ c.T:

        def f(s, v=v, w=w):
            return np.array([v * math.cos(s[2]), v * math.sin(s[2]), w])

        for _ in range(substeps):
            k1 = f(state)
            k2 = f(state + h / 2 * k1)
            k3 = f(state + h / 2 * k2)
            k4 = f(state + h * k3)
            state = state + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        out.append(state.copy())
    return np.array(out)


def test_reference_equals_the_literal_formula():
    u = _commands(1)
    u[:, 1] = np.where(np.abs(u[:, 1] - u[:, 0]) < 0.05, u[:, 0] + 0.3, u[:, 1]).clip(-1, 1)
    pose0 = (0.3, -0.2, 2.5)
    # two float64 evaluations of one function; cumulative sums over 40 steps: 1e-12 abs
    assert_close(odometry_closed_form(u, C, DT, pose0), literal_42(u, C, DT, pose0), atol=1e-12)


def test_reference_solves_the_equations_of_motion():
    u = _commands(2, k=8)
    # RK4 global error ~ (dt/200)**4 * t: below 1e-10 here
    assert_close(odometry_closed_form(u, C, DT), rk4_41(u, C, DT, (0, 0, 0)), atol=1e-10)


def test_reference_straight_line_and_circle():
    line = odometry_closed_form(np.full((5, 2), 0.6), C, DT, (1.0, 2.0, math.pi / 3))
    t = np.arange(6) * DT
    v = 0.06
    assert_close(line[:, 0], 1.0 + v * t * math.cos(math.pi / 3), atol=1e-15)
    assert_close(line[:, 1], 2.0 + v * t * math.sin(math.pi / 3), atol=1e-15)
    # constant (v, omega) from the origin heading 0: a circle of radius v/omega about (0, R)
    u = np.tile([0.2, 0.6], (12, 1))
    v, w = C @ u[0]
    pose = odometry_closed_form(u, C, DT)
    assert_close(np.hypot(pose[:, 0], pose[:, 1] - v / w), v / w, atol=1e-14)
    assert_close(pose[:, 2], w * np.arange(13) * DT, atol=1e-14)


def test_reference_jit_vmap_and_gradients():
    u = jnp.asarray(np.stack([_commands(3, 6), _commands(4, 6)]))
    f = jax.jit(jax.vmap(lambda u: odometry_closed_form(u, C, DT)))
    assert_close(f(u)[1], odometry_closed_form(u[1], C, DT), rtol=1e-14)
    # d x_K / d u by central differences, including omega = 0 exactly (u_L = u_R)
    for commands in (np.asarray(u[0]), np.full((6, 2), 0.4)):

        def x_end(u):
            return odometry_closed_form(u, C, DT)[-1, 0] + odometry_closed_form(u, C, DT)[-1, 1]

        g = jax.grad(x_end)(jnp.asarray(commands))
        eps = 1e-6
        fd = np.zeros_like(commands)
        for idx in np.ndindex(commands.shape):
            up, dn = commands.copy(), commands.copy()
            up[idx] += eps
            dn[idx] -= eps
            fd[idx] = (x_end(up) - x_end(dn)) / (2 * eps)
        assert bool(jnp.all(jnp.isfinite(g)))
        assert_close(g, fd, atol=1e-8)  # central differences: O(eps**2) + roundoff/eps


def test_reference_gradient_with_respect_to_the_motor_map():
    u = _commands(5, 6)
    g = jax.grad(lambda c: odometry_closed_form(u, c, DT)[-1, 1])(jnp.asarray(C))
    eps = 1e-6
    for idx in np.ndindex(2, 2):
        up, dn = C.copy(), C.copy()
        up[idx] += eps
        dn[idx] -= eps
        fd = (odometry_closed_form(u, up, DT)[-1, 1] - odometry_closed_form(u, dn, DT)[-1, 1]) / (
            2 * eps
        )
        assert_close(g[idx], fd, atol=1e-8)


TWIN_WORDS = (8, 12, 16, 24, 32)
SEEDS = range(6, 14)  # eight command sequences: one SIMD register of int64 lanes


@pytest.fixture(scope="module")
def twin_runs():
    """Each word length's twin on eight random command sequences, compiled once, batched."""
    u = np.stack([_commands(seed) for seed in SEEDS])
    run = jax.jit(jax.vmap(lambda o, u: o.run(u, o.dt), in_axes=(None, 0)))
    odos = {w: FixedPointOdometer.thesis(w, position_range=2.0) for w in TWIN_WORDS}
    ref = jax.vmap(lambda u: odometry_closed_form(u, C, DT))(u)
    return u, ref, odos, {w: run(odo, u) for w, odo in odos.items()}


@pytest.mark.parametrize("word", TWIN_WORDS)
def test_twin_tracks_the_reference_within_its_lsb(word, twin_runs):
    """Every step rounds its increment into the position word (1/2 LSB) and carries the
    rounding of r, the sines and v dt (each ~1/2 LSB of its own word): over 40 random
    commands the worst error measured is 4-6 LSB of position; 12 LSB allowed."""
    _, ref, odos, runs = twin_runs
    r, f = runs[word], odos[word].formats
    assert float(jnp.abs(r.pose[..., :2] - ref[..., :2]).max()) <= 12 * f.pos.lsb
    assert float(jnp.abs(r.pose[..., 2] - ref[..., 2]).max()) <= K * f.theta.lsb
    assert int(r.diagnostics.overflows.sum()) == 0 and not bool(r.diagnostics.flagged.any())


def test_snr_grows_with_word_length_below_the_thesis_bound(twin_runs):
    _, ref, _, runs = twin_runs
    snr = {w: float(jnp.median(robot.position_snr(runs[w].pose, ref))) for w in runs}
    for w, s in snr.items():
        assert s < digital.thesis_snr(w)  # 2**M is a best case: rounding accumulates
    assert snr[16] > 4 * snr[12] and snr[24] > 64 * snr[16]  # ~2**M growth (16x, 256x)


def test_batched_compiled_twin_matches_single_runs(twin_runs):
    """The eight sequences run as one batch (fused kernels over SIMD lanes of int64) give
    the words that each sequence gives compiled on its own, overflow counts included."""
    u, _, odos, runs = twin_runs
    single = jax.jit(lambda o, u: o.run(u, o.dt))
    for i in range(len(u)):
        one = single(odos[16], u[i])
        np.testing.assert_array_equal(one.pose, runs[16].pose[i])
        np.testing.assert_array_equal(one.diagnostics.overflows, runs[16].diagnostics.overflows[i])


def test_both_branches_agree_at_the_threshold():
    odo = FixedPointOdometer.thesis(24)
    w_min = float(odo.omega_min.value)
    run = jax.jit(lambda o, u: o.run(u, o.dt).pose)
    errs = []
    for w in (0.97 * w_min, 1.03 * w_min, 0.0):
        u = np.tile([0.5 - w / 2, 0.5 + w / 2], (6, 1))  # omega = w, v = 0.05 m/s
        errs.append(
            float(jnp.abs(run(odo, u)[:, :2] - odometry_closed_form(u, C, DT)[:, :2]).max())
        )
    assert max(errs) <= 12 * odo.formats.pos.lsb


def test_position_overflow_is_counted_and_saturates():
    u = np.tile([1.0, 1.0], (50, 1))  # 0.1 m/s for 25 s: 2.5 m straight ahead
    odo = FixedPointOdometer.thesis(16, position_range=1.0)
    assert str(odo.formats.pos) == "sQ2.14"  # holds [-2, 2)
    sat = odo.run(u, odo.dt)
    assert int(sat.diagnostics.overflows.sum()) > 0 and bool(sat.diagnostics.flagged[-1])
    assert float(sat.pose[-1, 0]) == 2.0 - 2.0**-14  # held at the top of the word


def test_arc_step_counts():
    """The arc path runs (4.2) literally: one division; 4 products for the motor map, one
    for omega dt, two for r (sin - sin), r (cos - cos), the rest inside sin_cos."""
    odo = FixedPointOdometer.thesis(16)
    n = odo.step_ops()
    assert n.labels == ["arc", "straight"]
    arc, straight = n.path("arc").by_kind(inline=True), n.path("straight").by_kind(inline=True)
    assert (arc["div"], arc["mul"], arc["call"]) == (1, 7, 1)
    assert straight["div"] == 0
    n_s, n_c = digital.taylor_terms(16)
    assert n.path("arc").by_kind()["mul"] == 7 + n_s + n_c + 2


@pytest.mark.parametrize(
    ("make", "match"),
    [
        (lambda: odometry_closed_form(np.zeros((3, 3))), r"u must have shape \(K, 2\)"),
        (lambda: odometry_closed_form(np.full((3, 2), 1.5)), r"duty cycles in \[-1, 1\]"),
        (lambda: odometry_closed_form([[np.nan, 0.0]]), "u must be finite"),
        (lambda: odometry_closed_form([[0.0, 0.0]], dt=0.0), r"dt must be a finite scalar > 0"),
        (
            lambda: odometry_closed_form([[0.0, 0.0]], motor_map=np.eye(3)),
            "motor_map must have shape",
        ),
        (lambda: FixedPointOdometer.thesis(6), r"word must be an int in \[8, 32\]"),
        (lambda: FixedPointOdometer.thesis(16, trig="lut"), "trig must be one of"),
        (lambda: FixedPointOdometer.thesis(16, position_range=-1.0), "position_range must be"),
        (lambda: FixedPointOdometer.thesis(16, rounding="round"), "rounding must be one of"),
        (lambda: FixedPointOdometer.thesis(16).initial_state((0.0, 0.0)), "pose0 must"),
    ],
)
def test_bad_input_raises(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def test_step_rejects_commands_in_another_format():
    odo = FixedPointOdometer.thesis(16)
    with pytest.raises(ValueError, match=r"u must be in formats\.u"):
        odo.step(odo.initial_state(), digital.quantize(np.zeros(2), digital.QFormat(16, 8)))
