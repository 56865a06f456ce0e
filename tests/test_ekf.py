"""The float64 reference EKFs against filterpy, scipy, Van Loan's exact discretisation,
Monte Carlo consistency, finite differences, and their bad inputs."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.integrate
import scipy.linalg
from conftest import SEED, assert_close
from filterpy.kalman import ExtendedKalmanFilter

from robot import (
    Scenario,
    ScenarioRun,
    arc_step,
    chi2_interval,
    nees,
    nis,
    pack_covariance,
    position_rmse,
    simulate_scenario,
    unpack_covariance,
)
from system import (
    DiscreteEKF,
    HybridEKF,
    arc_jacobians,
    covariance_rate,
)

SHORT = Scenario(n_commands=40, measure_every=2)
# Linear regime for the consistency check: heading known to 0.02 rad at the start and motor
# noise of 0.02 duty/sqrt(Hz), so the heading std stays ~0.06 rad (0.13 on the default
# scenario) and the second-order terms the EKF drops stay small (over 2000 runs the average
# NEES is 3.01 +- 0.03). With the default 0.05 it is not: the EKF grows overconfident along
# the unobservable rotation about the beacon (test_default_scenario_overconfident_...).
LINEAR = Scenario(n_commands=100, p0_std=(0.01, 0.01, 0.02), sigma_motor=(0.02, 0.02))


# One compile per scenario shape and filter configuration, shared by the tests.
_simulate = jax.jit(simulate_scenario, static_argnums=1)


@eqx.filter_jit
def _run_batch(filt, runs):
    return jax.vmap(filt.run)(runs)


@pytest.fixture(scope="module")
def short_run():
    return _simulate(jax.random.key(7), SHORT)


def _random_spd(rng, scale=1e-3):
    a = rng.normal(size=(3, 3))
    return scale * (a @ a.T + 0.5 * np.eye(3))


# --- model pieces ------------------------------------------------------------------------


def test_hybrid_jacobians_and_riccati_rate_match_autodiff():
    filt = HybridEKF.from_scenario(Scenario())
    x, u = jnp.array([0.3, -0.1, 2.2]), jnp.array([0.7, -0.2])
    a, b = filt.jacobians(x, u)
    c = filt.motor_map
    # Autodiff of f is independent of the hand-written A, B; equal up to round-off.
    assert_close(a, jax.jacfwd(filt.dynamics)(x, u), rtol=1e-13, atol=1e-16)
    assert_close(b @ c, jax.jacfwd(filt.dynamics, argnums=1)(x, u), rtol=1e-13, atol=1e-16)
    q = filt.process_noise(x)
    m = c @ jnp.diag(filt.sigma_motor**2) @ c.T
    assert_close(q, b @ m @ b.T, rtol=1e-13, atol=1e-18)
    p = jnp.asarray(_random_spd(np.random.default_rng(0)))
    v, _ = c @ u
    rate = covariance_rate(pack_covariance(p), x[2], v, m)
    assert_close(rate, pack_covariance(a @ p + p @ a.T + q), rtol=1e-12, atol=1e-18)
    assert_close(unpack_covariance(pack_covariance(p)), p, rtol=0)


@pytest.mark.parametrize("omega", [0.0, 1e-2, -0.3999, 0.4001, 2.0, -7.0])
def test_arc_jacobians_match_autodiff(omega):
    # omega * dt / 2 straddles the series switch at 0.1 (dt = 0.5) and the omega = 0 limit
    # (closer to 0 autodiff of jnp.sinc itself loses digits: see the next test).
    pose, v, dt = jnp.array([0.2, 0.1, -1.3]), 0.07, 0.5
    f, g = arc_jacobians(pose, v, omega, dt)
    f_ad = jax.jacfwd(arc_step)(pose, v, omega, dt)
    g_ad = jnp.stack(jax.jacfwd(arc_step, argnums=(1, 2))(pose, v, omega, dt), axis=-1)
    # Same derivatives by two routes; the series branch is accurate to ~1e-16 absolute.
    assert_close(f, f_ad, rtol=1e-12, atol=1e-15)
    assert_close(g, g_ad, rtol=1e-11, atol=1e-15)


def test_arc_jacobians_are_continuous_through_straight_driving():
    # Autodiff of jnp.sinc loses ~1e-6 relative for 0 < |omega dt| << 1 (cancellation in
    # its quotient rule), so the reference for tiny omega is omega = 0 itself: G changes
    # by ~v dt^3 omega / 12 ~ 1e-12 between 0 and 1e-9 rad/s.
    pose, v, dt = jnp.array([0.2, 0.1, -1.3]), 0.07, 0.5
    g_ad = jnp.stack(jax.jacfwd(arc_step, argnums=(1, 2))(pose, v, 0.0, dt), axis=-1)
    for omega in (1e-9, -1e-6):
        _, g = arc_jacobians(pose, v, omega, dt)
        assert_close(g, g_ad, rtol=0, atol=1e-12 + abs(omega) * dt**2)


# --- discrete EKF against filterpy -------------------------------------------------------


def _filterpy_discrete(scenario, run, n_substeps):
    """The ch. 5 discrete EKF written with filterpy, F and G from autodiff of arc_step."""
    c = np.asarray(scenario.motor_map)
    sigma = np.diag(np.asarray(scenario.sigma_motor) ** 2)
    b = np.asarray(scenario.beacon)
    t = scenario.dt / n_substeps
    jac_pose = jax.jit(jax.jacfwd(arc_step))
    jac_vw = jax.jit(jax.jacfwd(arc_step, argnums=(1, 2)))

    def h_jacobian(x):
        d = x[:2] - b
        return np.array([[*(d / np.hypot(*d)), 0.0]])

    def hx(x):
        return np.array([np.hypot(*(x[:2] - b))])

    ekf = ExtendedKalmanFilter(dim_x=3, dim_z=1)
    ekf.x = np.asarray(run.x0, dtype=float).copy()
    ekf.P = np.asarray(run.p0, dtype=float).copy()
    xs, ps = [ekf.x.copy()], [ekf.P.copy()]
    inputs = zip(np.asarray(run.u), np.asarray(run.z), np.asarray(run.measured), strict=True)
    for u, z, measured in inputs:
        v, omega = c @ u
        for _ in range(n_substeps):
            x = ekf.x.copy()
            g = np.stack([np.asarray(j) for j in jac_vw(x, v, omega, t)], axis=-1) @ c
            ekf.F = np.asarray(jac_pose(x, v, omega, t))
            ekf.Q = g @ (sigma / t) @ g.T
            ekf.predict()  # P <- F P F' + Q; its x <- F x is replaced by the arc below
            ekf.x = np.asarray(arc_step(x, v, omega, t))
        if measured and np.isfinite(z):
            ekf.update(z, h_jacobian, hx, R=scenario.sigma_range**2)
        xs.append(ekf.x.copy())
        ps.append(ekf.P.copy())
    return np.array(xs), np.array(ps)


@pytest.mark.parametrize("n_substeps", [1, 3])
def test_discrete_matches_filterpy(short_run, n_substeps):
    # A NaN at a measured index (odd k) is skipped and counted; at an unmeasured one ignored.
    run = short_run._replace(z=short_run.z.at[5].set(jnp.nan).at[6].set(jnp.nan))
    result = DiscreteEKF.from_scenario(SHORT, n_substeps=n_substeps).run(run)
    x_ref, p_ref = _filterpy_discrete(SHORT, run, n_substeps)
    # filterpy's update is also the Joseph form (its source); the only differences are
    # our symmetrisation and closed-form vs autodiff Jacobians, both at round-off, grown
    # by at most a few orders through 40 commands of gains.
    assert_close(result.x, x_ref, rtol=1e-9, atol=1e-12)
    scale = float(np.max(np.abs(p_ref)))
    assert_close(result.p, p_ref, rtol=1e-9, atol=1e-9 * scale)
    assert int(result.skipped) == 1 and int(result.updated.sum()) == 19


# --- hybrid propagation: order, limits, exact linear case --------------------------------


def _scipy_hybrid_propagate(filt, x0, p0, u):
    """xdot = f, Pdot = A P + P A' + Q on the full 3x3 P, DOP853 at tight tolerance."""
    c = np.asarray(filt.motor_map)
    m = c @ np.diag(np.asarray(filt.sigma_motor) ** 2) @ c.T
    v, omega = c @ np.asarray(u)

    def rhs(_, y):
        th, p = y[2], y[3:].reshape(3, 3)
        s, co = np.sin(th), np.cos(th)
        a = np.array([[0, 0, -v * s], [0, 0, v * co], [0, 0, 0]])
        b = np.array([[co, 0], [s, 0], [0, 1]])
        return np.concatenate([[v * co, v * s, omega], (a @ p + p @ a.T + b @ m @ b.T).ravel()])

    y0 = np.concatenate([np.asarray(x0), np.asarray(p0).ravel()])
    sol = scipy.integrate.solve_ivp(rhs, (0, filt.dt), y0, method="DOP853", rtol=1e-13, atol=1e-18)
    return sol.y[:3, -1], sol.y[3:, -1].reshape(3, 3)


def test_hybrid_propagation_is_fourth_order():
    # A 2 s command turning 1.6 rad: the RK4 error is well above round-off for n <= 8.
    base = HybridEKF.from_scenario(Scenario(dt=2.0))
    x0, u = jnp.array([0.1, -0.2, 0.3]), jnp.array([0.2, 1.0])
    p0 = jnp.asarray(_random_spd(np.random.default_rng(1), 1e-4))
    x_ref, p_ref = _scipy_hybrid_propagate(base, x0, p0, u)
    errors = []
    for n in (1, 2, 4, 8):
        x, p = base.replace(n_substeps=n).propagate(x0, p0, u)
        assert_close(x, x_ref, rtol=1e-11, atol=1e-13)  # the arc is exact; DOP853 ~1e-13
        errors.append(float(jnp.max(jnp.abs(p - p_ref))))
    ratios = np.array(errors[:-1]) / np.array(errors[1:])
    # Fourth order: halving the step divides the error by 2^4 = 16.
    assert np.all((ratios > 12) & (ratios < 20)), (errors, ratios)
    assert errors[-1] < 1e-6 * float(jnp.max(jnp.abs(p_ref))), errors  # 8 steps: ~1.4e-7


def test_discrete_tends_to_hybrid_as_one_over_n_squared(short_run):
    hybrid = HybridEKF.from_scenario(SHORT, n_substeps=16).run(short_run)  # RK4: ~1e-9 off
    diffs = []
    for n in (1, 2, 4):
        disc = DiscreteEKF.from_scenario(SHORT, n_substeps=n).run(short_run)
        diffs.append(float(jnp.max(jnp.abs(disc.p - hybrid.p))))
    ratios = np.array(diffs[:-1]) / np.array(diffs[1:])
    # F P F' is the exact linearised transition; G (Sigma/T) G' replaces the integral of
    # (Phi B) M (Phi B)' over the step by the outer product of its mean, which differs by
    # T x the variance of a linear function over the step: O(T^3) locally, O(T^2) over a
    # run. So the difference falls by 4 per doubling of n (faster than the O(1/n) one
    # might guess from a first-order scheme).
    assert np.all((ratios > 3.6) & (ratios < 4.4)), (diffs, ratios)


def test_straight_driving_matches_van_loan_kalman_filter(key):
    # u_L = u_R: omega = 0 exactly, so over each command A and Q are constant at the prior
    # heading and the EKF prediction is the exact linear one; Van Loan's matrix exponential
    # gives Phi and Q_d independently of any ODE solver.
    scenario = Scenario(n_commands=40)
    duty = jax.random.uniform(key, (40, 1), minval=-1.0, maxval=1.0)
    run = _simulate(jax.random.key(3), scenario, u=jnp.concatenate([duty, duty], axis=1))
    result = HybridEKF.from_scenario(scenario, n_substeps=2).run(run)

    c = np.asarray(scenario.motor_map)
    m = c @ np.diag(np.asarray(scenario.sigma_motor) ** 2) @ c.T
    b, big_r, dt = np.asarray(scenario.beacon), scenario.sigma_range**2, scenario.dt
    x, p = np.asarray(run.x0), np.asarray(run.p0)
    xs, ps = [x], [p]
    for u, z in zip(np.asarray(run.u), np.asarray(run.z), strict=True):
        v, omega = c @ u
        assert omega == 0.0
        s, co = np.sin(x[2]), np.cos(x[2])
        a = np.array([[0, 0, -v * s], [0, 0, v * co], [0, 0, 0]])
        bb = np.array([[co, 0], [s, 0], [0, 1]])
        van_loan = np.block([[-a, bb @ m @ bb.T], [np.zeros((3, 3)), a.T]]) * dt
        e = scipy.linalg.expm(van_loan)
        phi = e[3:, 3:].T
        x = x + dt * np.array([v * co, v * s, 0.0])
        p = phi @ p @ phi.T + phi @ e[:3, 3:]
        d = x[:2] - b
        h = np.array([*(d / np.hypot(*d)), 0.0])
        s_inn = h @ p @ h + big_r
        k = p @ h / s_inn
        x = x + k * (z - np.hypot(*d))
        p = p - np.outer(k, k) * s_inn  # the textbook form (not Joseph): independent route
        xs.append(x)
        ps.append(p)
    # RK4 is exact here (P(t) is a cubic in t); what remains is expm and round-off.
    assert_close(result.x, np.array(xs), rtol=1e-10, atol=1e-12)
    ps = np.array(ps)
    assert_close(result.p, ps, rtol=1e-8, atol=1e-10 * float(np.max(np.abs(ps))))


# --- consistency -------------------------------------------------------------------------


@pytest.fixture(scope="module")
def linear_runs():
    keys = jax.random.split(jax.random.key(SEED), 100)
    return jax.vmap(lambda k: _simulate(k, LINEAR))(keys)


def test_hybrid_is_consistent_in_the_linear_regime(linear_runs):
    filt = HybridEKF.from_scenario(LINEAR)
    results = _run_batch(filt, linear_runs)
    n_runs = linear_runs.u.shape[0]
    eps = np.asarray(jax.vmap(nees)(results, linear_runs.truth))[:, 1:].mean(axis=0)
    nu2 = np.asarray(jax.vmap(nis)(results)).mean(axis=0)
    assert bool(jnp.all(results.updated))
    lo3, hi3 = chi2_interval(3, n_runs)
    lo1, hi1 = chi2_interval(1, n_runs)
    # At each time the 100-run average NEES (NIS) is in its 95 % interval; times are
    # correlated, so ask for 85 % of them, and the time average inside the interval.
    assert np.mean((eps > lo3) & (eps < hi3)) >= 0.85, eps
    assert np.mean((nu2 > lo1) & (nu2 < hi1)) >= 0.85, nu2
    assert lo3 < eps.mean() < hi3, eps.mean()
    assert lo1 < nu2.mean() < hi1, nu2.mean()


@pytest.mark.slow
def test_default_scenario_overconfident_along_rotation_about_beacon():
    # One range to one beacon cannot see a rotation of the whole run about the beacon
    # (position and heading together). Linearised at moving estimates, the EKF gains
    # spurious information along that direction (the known EKF inconsistency on
    # unobservable modes), so on the default scenario (heading std ~0.13 rad) the NEES
    # exceeds 3 there and only there: this documents why LINEAR is used above.
    scenario = Scenario()
    keys = jax.random.split(jax.random.key(1), 64)
    runs = jax.vmap(lambda k: _simulate(k, scenario))(keys)
    res = _run_batch(HybridEKF.from_scenario(scenario), runs)
    e = np.array(res.x - runs.truth)
    e[..., 2] = (e[..., 2] + np.pi) % (2 * np.pi) - np.pi
    p_inv = np.linalg.inv(np.asarray(res.p))
    truth, b = np.asarray(runs.truth), np.asarray(scenario.beacon)
    w = np.stack([b[1] - truth[..., 1], truth[..., 0] - b[0], np.ones(truth.shape[:2])], -1)
    # NEES split into its part along w (1 dof, in the P^-1 metric) and the rest (2 dof).
    along = np.einsum("nki,nkij,nkj->nk", w, p_inv, e) ** 2
    along /= np.einsum("nki,nkij,nkj->nk", w, p_inv, w)
    total = np.einsum("nki,nkij,nkj->nk", e, p_inv, e)
    late = slice(100, None)  # the overconfidence builds up over the run
    assert along[:, late].mean() > 2.0, along[:, late].mean()  # chi2(1) would average 1
    rest = (total - along)[:, late].mean()
    assert 1.6 < rest < 2.4, rest  # the observable part stays consistent


# --- long runs: P stays symmetric positive definite --------------------------------------


@pytest.mark.parametrize(
    "n_commands", [10_000, pytest.param(100_000, marks=pytest.mark.slow)], ids=["1e4", "1e5"]
)
@pytest.mark.parametrize("cls", [HybridEKF, DiscreteEKF])
def test_covariance_stays_positive_definite(cls, n_commands):
    scenario = Scenario(n_commands=n_commands, truth_substeps=1)  # truth accuracy irrelevant
    run = _simulate(jax.random.key(11), scenario)
    result = cls.from_scenario(scenario).run(run)
    eig = np.linalg.eigvalsh(np.asarray(result.p))
    assert int(result.updated.sum()) == n_commands
    # Steady state: the smallest eigenvalue stays ~1e-6 (cm^2-level position variance);
    # the arithmetic leaves round-off-level asymmetry before each symmetrisation.
    assert float(result.min_eig) > 1e-7
    assert eig.min() >= float(result.min_eig) * (1 - 1e-9)  # priors included; eigvalsh ~1e-13
    assert float(result.max_asymmetry) < 1e-15
    assert_close(result.p, np.swapaxes(np.asarray(result.p), 1, 2), rtol=0)


# --- gradients -----------------------------------------------------------------------------


def _losses(theta, base, run):
    """(negative log-likelihood of the innovations, position RMSE) at noise ``theta``."""
    filt = eqx.tree_at(lambda f: (f.sigma_motor, f.sigma_range), base, (theta[:2], theta[2]))
    res = filt.run(run)
    s, nu = res.innovation_var, res.innovation
    nll = jnp.sum(jnp.where(res.updated, 0.5 * (jnp.log(2 * jnp.pi * s) + nu**2 / s), 0.0))
    return jnp.stack([nll, position_rmse(res, run.truth)])


_losses_jit = jax.jit(_losses)
_losses_jacobian = jax.jit(jax.jacrev(_losses))  # reverse mode, as jax.grad in a fit


def _noise_parameters(filt):
    return jnp.concatenate([filt.sigma_motor, filt.sigma_range[None]])


@pytest.mark.parametrize("cls", [HybridEKF, DiscreteEKF])
def test_grad_matches_central_differences(short_run, cls):
    base = cls.from_scenario(SHORT, n_substeps=2)
    theta = _noise_parameters(base)
    jac = _losses_jacobian(theta, base, short_run)
    fd = []
    for i in range(3):
        step = 1e-5 * theta[i]
        e = jnp.zeros(3).at[i].set(step)
        up, down = _losses_jit(theta + e, base, short_run), _losses_jit(theta - e, base, short_run)
        fd.append((up - down) / (2 * step))
    # Central differences: O(step^2) ~ 1e-10 relative truncation, round-off ~1e-9.
    assert_close(jac, jnp.stack(fd, axis=1), rtol=1e-5, atol=1e-9)
    assert np.all(np.abs(np.asarray(jac)) > 0)


# --- jit, vmap, skipped and on-beacon updates ---------------------------------------------


def test_jit_and_vmap_over_runs_agree_with_single_runs():
    keys = jax.random.split(jax.random.key(5), 3)
    runs = jax.vmap(lambda k: _simulate(k, SHORT))(keys)
    filt = HybridEKF.from_scenario(SHORT, n_substeps=2)
    batched = _run_batch(filt, runs)
    for i in range(3):
        single = filt.run(jax.tree.map(lambda a, i=i: a[i], runs))
        # Same arithmetic batched or not; XLA may reorder a few sums.
        assert_close(batched.x[i], single.x, rtol=1e-12, atol=1e-15)
        assert_close(batched.p[i], single.p, rtol=1e-12, atol=1e-18)


def test_nan_ranges_are_skipped_like_missing_ones(short_run):
    filt = DiscreteEKF.from_scenario(SHORT)
    bad = [3, 9, 21]  # measured indices (odd)
    with_nan = filt.run(short_run._replace(z=short_run.z.at[jnp.array(bad)].set(jnp.nan)))
    dropped = short_run.measured.at[jnp.array(bad)].set(False)
    missing = filt.run(short_run._replace(measured=dropped))
    assert int(with_nan.skipped) == 3 and int(missing.skipped) == 0
    assert not np.any(np.asarray(with_nan.updated)[bad])
    assert_close(with_nan.x, missing.x, rtol=0)
    assert_close(with_nan.p, missing.p, rtol=0)
    assert np.all(np.asarray(with_nan.innovation)[bad] == 0)


def test_estimate_on_the_beacon_is_not_updated_and_gradients_stay_finite():
    run = _simulate(jax.random.key(2), SHORT, u=jnp.zeros((40, 2)))
    run = run._replace(x0=jnp.array([*SHORT.beacon, 0.3]))  # and the robot never moves
    filt = HybridEKF.from_scenario(SHORT, n_substeps=2)
    res = filt.run(run)
    assert int(res.near_beacon) == 20 and not np.any(np.asarray(res.updated))
    assert int(res.skipped) == 0
    assert_close(res.x, np.broadcast_to(np.asarray(run.x0), (41, 3)), rtol=0)
    # P grows by the integrated heading noise only: Ptt(t) = Ptt(0) + M_ww t.
    m_ww = float(filt.motor_noise[1, 1])
    assert_close(res.p[:, 2, 2], run.p0[2, 2] + m_ww * SHORT.dt * np.arange(41), rtol=1e-12)
    jac = np.asarray(_losses_jacobian(_noise_parameters(filt), filt, run))
    assert np.all(np.isfinite(jac)) and np.all(jac[0] == 0)  # no update: no likelihood


# --- bad inputs ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("changes", "name"),
    [
        ({"sigma_motor": jnp.array([0.05, -0.01])}, "sigma_motor"),
        ({"sigma_motor": jnp.array([0.05, 0.05, 0.05])}, "sigma_motor"),
        ({"sigma_range": 0.0}, "sigma_range"),
        ({"sigma_range": -1e-3}, "sigma_range"),
        ({"beacon": jnp.array([jnp.nan, 0.0])}, "beacon"),
        ({"beacon": jnp.array([0.0, 0.0, 0.0])}, "beacon"),
        ({"motor_map": jnp.eye(3)}, "motor_map"),
        ({"dt": 0.0}, "dt"),
        ({"n_substeps": 0}, "n_substeps"),
        ({"n_substeps": 2.0}, "n_substeps"),
        ({"min_range": -1.0}, "min_range"),
    ],
)
@pytest.mark.parametrize("cls", [HybridEKF, DiscreteEKF])
def test_bad_parameters_raise(cls, changes, name):
    with pytest.raises(ValueError, match=name):
        cls.from_scenario(SHORT).replace(**changes)


@pytest.mark.parametrize(
    ("changes", "name"),
    [
        ({"p0": jnp.array([[1e-4, 1e-5, 0], [0, 1e-4, 0], [0, 0, 1e-2]])}, "symmetric"),
        ({"p0": jnp.diag(jnp.array([1e-4, 0.0, 1e-2]))}, "positive definite"),
        ({"p0": jnp.array([[1e-4, 2e-4, 0], [2e-4, 1e-4, 0], [0, 0, 1e-2]])}, "positive def"),
        ({"p0": jnp.eye(2)}, "p0"),
        ({"u": jnp.zeros((39, 2))}, "z"),
        ({"u": jnp.zeros((40, 3))}, "u"),
        ({"z": jnp.zeros(41)}, "z"),
        ({"measured": jnp.ones(39, bool)}, "measured"),
        ({"x0": jnp.array([0.0, jnp.nan, 0.0])}, "x0"),
        ({"u": jnp.full((40, 2), jnp.inf)}, "u"),
    ],
)
def test_bad_runs_raise(short_run, changes, name):
    with pytest.raises(ValueError, match=name):
        HybridEKF.from_scenario(SHORT).run(short_run._replace(**changes))


def test_key_is_accepted_and_unused(short_run):
    filt = DiscreteEKF.from_scenario(SHORT)
    assert_close(filt.run(short_run, key=jax.random.key(0)).x, filt.run(short_run).x, rtol=0)
    assert isinstance(short_run, ScenarioRun)
