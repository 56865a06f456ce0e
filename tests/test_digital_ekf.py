"""The fixed-point range EKF against a brute-force float64 EKF written here in numpy
(finite-difference Jacobians, matrix Joseph update) and against ``system.DiscreteEKF``;
its flags at short words, its symmetry and definiteness over long runs, its operation
counts against a hand count, jit/vmap, and bad input.

Compiles dominate the run time, so the tests share a few compiled batches (module-scoped).
"""

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import assert_close

import digital  # noqa: F401  (float64 on)
from digital import FixedPointEKF
from robot import Scenario, circling_commands, position_rmse, simulate_scenario

SCENARIO = Scenario()
K = SCENARIO.n_commands
N_RUNS = 4
LONG = 10_000


# -- the independent reference ---------------------------------------------------------


def _arc(pose, v, w, t):
    """The exact unicycle step (4.2), written afresh: a chord of the arc, straight at w = 0."""
    a = w * t / 2
    chord = v * t * (math.sin(a) / a if a != 0 else 1.0)
    mid = pose[2] + a
    x, y, th = pose
    return np.array([x + chord * math.cos(mid), y + chord * math.sin(mid), th + 2 * a])


def _jacobians(pose, u, c, t, h=1e-6):
    """F = d arc / d pose and G = d arc / d u by central differences (error ~h^2 ~ 1e-12)."""

    def arc_of(p, uu):
        v, w = c @ uu
        return _arc(p, v, w, t)

    f = np.stack([(arc_of(pose + h * e, u) - arc_of(pose - h * e, u)) / (2 * h) for e in np.eye(3)])
    g = np.stack([(arc_of(pose, u + h * e) - arc_of(pose, u - h * e)) / (2 * h) for e in np.eye(2)])
    return f.T, g.T


def reference_ekf(scenario, run, n=None, min_range=1e-3):
    """The discrete EKF of one prediction per command, brute force in numpy float64."""
    c = np.asarray(scenario.motor_map, float)
    sig = np.diag(np.asarray(scenario.sigma_motor, float) ** 2)
    t, rr, b = scenario.dt, scenario.sigma_range**2, np.asarray(scenario.beacon, float)
    x, p = np.asarray(run.x0, float).copy(), np.asarray(run.p0, float).copy()
    xs, ps = [x.copy()], [p.copy()]
    u_all, z_all, meas = np.asarray(run.u), np.asarray(run.z), np.asarray(run.measured)
    for k in range(len(u_all) if n is None else n):
        v, w = c @ u_all[k]
        f, g = _jacobians(x, u_all[k], c, t)
        x, p = _arc(x, v, w, t), f @ p @ f.T + g @ (sig / t) @ g.T
        d = x[:2] - b
        r = math.hypot(*d)
        if meas[k] and np.isfinite(z_all[k]) and r > min_range:
            hh = np.array([d[0] / r, d[1] / r, 0.0])
            gain = p @ hh / (hh @ p @ hh + rr)
            x = x + gain * (z_all[k] - r)
            a = np.eye(3) - np.outer(gain, hh)
            p = a @ p @ a.T + rr * np.outer(gain, gain)
            p = (p + p.T) / 2
        xs.append(x.copy())
        ps.append(p.copy())
    return np.array(xs), np.array(ps)


# -- shared compiled batches -------------------------------------------------------------


def _runs(scenario, seed, n):
    return jax.vmap(lambda k: simulate_scenario(k, scenario))(
        jax.random.split(jax.random.key(seed), n)
    )


def _take(runs, i):
    return jax.tree.map(lambda a: a[i], runs)


def _batch(filt, runs):
    return eqx.filter_jit(jax.vmap(lambda f, r: f.run(r), in_axes=(None, 0)))(filt, runs)


@pytest.fixture(scope="module")
def runs():
    """N_RUNS default-scenario runs; run 1 has NaN ranges at three measured steps, run 3
    starts its estimate on the beacon and stands still for three commands (the filters see
    that; its truth is left as drawn), then goes unmeasured for 20 commands, away from where
    the range's curvature (1/r) amplifies any rounding."""
    r = _runs(SCENARIO, 5, N_RUNS)
    x0 = r.x0.at[3, :2].set(jnp.asarray(SCENARIO.beacon))
    return r._replace(
        z=r.z.at[1, jnp.array([10, 50, 51])].set(jnp.nan),
        u=r.u.at[3, :3].set(0.0),
        x0=x0,
        measured=r.measured.at[3, 3:23].set(False),
    )


@pytest.fixture(scope="module")
def references(runs):
    out = [reference_ekf(SCENARIO, _take(runs, i)) for i in range(N_RUNS)]
    return np.stack([o[0] for o in out]), np.stack([o[1] for o in out])


@pytest.fixture(scope="module")
def results(runs):
    """The twin at 8 and 32 bits on the default runs (one compile each)."""
    return {w: _batch(FixedPointEKF.from_scenario(SCENARIO, w), runs) for w in (8, 32)}


def _circling(seed, n, n_runs):
    """Runs whose commands keep the robot circling (radius ~0.1 m) near the start, so
    that a long run stays within the position range; the default scenario otherwise."""
    sc = Scenario(n_commands=n)
    keys = jax.random.split(jax.random.key(seed), n_runs)

    def one(k):
        k_u, k_run = jax.random.split(k)
        return simulate_scenario(k_run, sc, u=circling_commands(k_u, n))

    return sc, jax.vmap(one)(keys)


@pytest.fixture(scope="module")
def long16():
    """Two long circling runs at 16 bits (one compile), their float reference over the
    first K commands, and the first run filtered alone (a second compile, unbatched)."""
    sc, runs = _circling(7, LONG, 2)
    filt = FixedPointEKF.from_scenario(sc, 16)
    batched = _batch(filt, runs)
    single = eqx.filter_jit(lambda f, r: f.run(r))(filt, _take(runs, 0))
    ref = np.stack([reference_ekf(sc, _take(runs, i), n=K)[0] for i in range(2)])
    return filt, runs, batched, single, ref


def _rmse(x, truth):
    """(runs,) RMS position error after the initial boundary, m (position_rmse per run)."""
    return np.sqrt(np.mean(np.sum((x[:, 1:, :2] - np.asarray(truth)[:, 1:, :2]) ** 2, -1), 1))


def _lsb(filt):
    """Position (m), heading (rad) and P (3x3, SI units) resolution of a filter."""
    f = filt.formats
    d = np.array([filt.lam, filt.lam, filt.tau])
    return f.pos.lsb, f.theta.lsb, f.cov.lsb * np.outer(d, d)


# -- agreement with float ------------------------------------------------------------------


def test_32_bits_agree_with_the_float_discrete_ekf(results, references, runs):
    filt = FixedPointEKF.from_scenario(SCENARIO, 32)
    pos_lsb, th_lsb, p_lsb = _lsb(filt)
    res, (xr, pr) = results[32], references
    # every command rounds each stored result (a few roundings of <= 1/2 LSB); the filter
    # is stable, so the errors of K commands add at most linearly: 2 K LSB of the state.
    # A P entry takes about four roundings a command (F P F', + Q, Joseph's two terms)
    # and inherits the state's error through F and the gain: 4 K LSB
    n = 2 * K
    assert_close(res.x[..., :2], xr[..., :2], rtol=0, atol=n * pos_lsb, what="position")
    assert_close(res.x[..., 2], xr[..., 2], rtol=0, atol=n * th_lsb, what="heading")
    assert_close((np.asarray(res.p) - pr) / p_lsb, 0.0, rtol=0, atol=2 * n, what="P in LSB")
    assert (
        int(jnp.sum(res.diagnostics.overflow_total)) == 0
        and int(jnp.sum(res.diagnostics.not_pd)) == 0
    )
    # the NaN ranges of run 1 were skipped and counted; so were run 3's on-beacon updates
    assert res.skipped.tolist() == [0, 3, 0, 0]
    assert not bool(res.updated[1, 50]) and bool(res.updated[1, 49])
    assert res.near_beacon.tolist() == [0, 0, 0, 3]
    assert not np.any(np.asarray(res.updated[3, :23])) and bool(res.updated[3, 23])
    assert_close(res.innovation_var[3, :3], SCENARIO.sigma_range**2, what="S = R on the beacon")


def test_32_bits_agree_with_system_discrete_ekf(results, runs, references):
    from system import DiscreteEKF

    float_filt = DiscreteEKF.from_scenario(SCENARIO, n_substeps=1)
    ref = jax.vmap(float_filt.run)(runs)
    # two float64 EKFs of one algorithm; finite-difference Jacobians (error ~1e-10) in mine
    assert_close(ref.x, references[0], rtol=0, atol=1e-8, what="reference vs DiscreteEKF")
    pos_lsb, th_lsb, _ = _lsb(FixedPointEKF.from_scenario(SCENARIO, 32))
    res = results[32]
    # the tolerance of the test above
    assert_close(res.x[..., :2], ref.x[..., :2], rtol=0, atol=2 * K * pos_lsb)
    assert_close(res.x[..., 2], ref.x[..., 2], rtol=0, atol=2 * K * th_lsb)
    assert res.skipped.tolist() == ref.skipped.tolist()
    assert res.near_beacon.tolist() == ref.near_beacon.tolist()
    assert res.updated.tolist() == ref.updated.tolist()


def test_16_bits_within_a_factor_of_float(long16):
    _, runs, res, _, ref = long16
    x16 = np.asarray(res.x[:, : K + 1])
    rmse = float(np.mean(_rmse(x16, runs.truth[:, : K + 1])))
    rmse_float = float(np.mean(_rmse(ref, runs.truth[:, : K + 1])))
    # 16-bit positions resolve 0.12 mm, far below the cm the filter achieves: within 10 %
    assert rmse <= 1.10 * rmse_float, (rmse, rmse_float)
    # the shared measure reads the twin's result as it reads an EKFResult
    whole = np.asarray(res.x)
    assert_close(position_rmse(_take(res, 0), runs.truth[0]), _rmse(whole, runs.truth)[0])


def test_8_bits_reports_overflow_and_lost_definiteness(results, references):
    res = results[8]
    filt = FixedPointEKF.from_scenario(SCENARIO, 8)
    # the answer is poor, but it is flagged, not silently wrong: every run counts overflows
    # and covariances that lost definiteness, and every value stays a finite word
    assert np.all(np.asarray(res.diagnostics.overflow_total) > 0)
    assert np.all(np.asarray(res.diagnostics.not_pd) > 0)
    assert np.all(np.isfinite(np.asarray(res.x)))
    pos = np.asarray(res.x[..., :2])
    assert filt.formats.pos.min_value <= pos.min() and pos.max() <= filt.formats.pos.max_value
    # and the filter says so before it runs: its words cannot hold the range noise
    assert not filt.resolves_noise
    assert filt.resolution()["variance_lsb_p"] < 1.0
    # flags come early, not only once the run has gone wrong: within the first 30 commands
    first_flag = np.argmax(np.cumsum(np.asarray(res.diagnostics.overflows), axis=1) > 0, axis=1)
    assert np.all(first_flag < 30), first_flag


def test_noise_resolution_flag():
    res = {16: FixedPointEKF.from_scenario(SCENARIO, 16).resolution()}
    # R~ = (2.7 mm / 62.5 mm)^2 = 1.87e-3 against the P word's LSB 2**-(w-2)
    assert_close(res[16]["variance_lsb_p"], (0.0027 / 0.0625) ** 2 * 2**14, rtol=1e-12)
    assert_close(res[16]["range_lsb"], 0.0027 * 2**12, rtol=1e-12)  # range word sQ4.12
    resolved = {w: FixedPointEKF.from_scenario(SCENARIO, w).resolves_noise for w in (12, 16)}
    assert resolved == {12: False, 16: True}


def test_errors_shrink_as_words_grow(results, references, long16):
    err = {
        w: float(np.max(np.abs(np.asarray(res.x[..., :2]) - references[0][..., :2])))
        for w, res in results.items()
    }
    _, _, res16, _, ref16 = long16  # 16 bits on the circling runs, against their float
    err[16] = float(np.max(np.abs(np.asarray(res16.x[:, : K + 1, :2]) - ref16[..., :2])))
    # the resolution improves 2**8 per 8 bits; ask for a factor 10 per step
    assert err[32] < err[16] / 10 < err[8] / 100, err


# -- covariance ------------------------------------------------------------------------------


def _float_x(scenario, runs):
    from system import DiscreteEKF

    return np.asarray(jax.vmap(DiscreteEKF.from_scenario(scenario, n_substeps=1).run)(runs).x)


def _check_long_run(res, truth, x_float):
    """Symmetric always; positive definite at every step before the first overflow (after
    it the twin has flagged itself); an RMSE within 20 % of float's. Returns whether the
    run stayed free of overflows."""
    p = np.asarray(res.p)
    assert np.array_equal(p, np.swapaxes(p, -1, -2)), "P is stored as six entries"
    assert np.all(np.asarray(res.max_asymmetry) == 0.0)
    eig = np.linalg.eigvalsh(p)[..., 0]  # (runs, K+1)
    events = np.cumsum(np.asarray(res.diagnostics.overflows), axis=-1)
    clean = np.concatenate([np.ones_like(events[:, :1], bool), events == 0], axis=-1)
    print(f"{p.shape[-3] - 1} commands at 16 bits: min eigenvalue of P {eig.min():.3e}", end="")
    print(f" ({eig[clean].min():.3e} before any overflow), ", end="")
    assert np.all(eig[clean] > 0)
    # as good as float: one range beacon loses track of a circling robot now and then
    # (float RMSE 0.16 and 0.29 m over 1e4 commands); fixed point must add at most 20 %
    rmse, rmse_float = _rmse(np.asarray(res.x), truth), _rmse(x_float, truth)
    print(f"position RMSE {rmse} m, float {rmse_float} m")
    assert np.all(rmse <= 1.2 * rmse_float), (rmse, rmse_float)
    return bool(np.all(clean))


def test_p_symmetric_and_positive_definite_over_a_long_run(long16):
    _, runs, res, _, _ = long16
    assert _check_long_run(res, runs.truth, _float_x(Scenario(n_commands=LONG), runs))
    assert int(jnp.sum(res.diagnostics.overflow_total)) == 0
    assert (
        int(jnp.sum(res.diagnostics.not_pd)) == 0
        and int(jnp.sum(res.diagnostics.nonpositive_diag)) == 0
    )
    assert float(jnp.min(res.min_eig)) > 0


@pytest.mark.slow
def test_p_positive_definite_over_a_very_long_run():
    sc, runs = _circling(8, 10 * LONG, 1)
    res = _batch(FixedPointEKF.from_scenario(sc, 16), runs)
    # over 1e5 commands the float filter too loses the robot (RMSE ~3 m here) and the
    # estimate leaves the position range: the twin counts the overflows, and P stays
    # positive definite up to them
    _check_long_run(res, runs.truth, _float_x(sc, runs))


# -- jit / vmap ------------------------------------------------------------------------------


def test_vmap_equals_single_runs(long16):
    _, _, batched, single, _ = long16
    # bit-exact: one computation, batched or not
    for a, b in zip(jax.tree.leaves(single), jax.tree.leaves(_take(batched, 0)), strict=True):
        assert np.array_equal(np.asarray(a), np.asarray(b))


# -- cost ------------------------------------------------------------------------------------


def test_update_op_count_matches_a_hand_count():
    # floor rounding and wrap-around: no rounding increments or bound checks, so the
    # counts are the algorithm's own operations
    filt = FixedPointEKF.from_scenario(SCENARIO, 16, rounding="floor", overflow="wrap")
    count = filt.update_ops()
    ops = count.path("update").by_kind()
    # d'd 2, g = P h 6, S 2, x/y/theta correction 3, m = S K - g 3, Joseph 6 x 2
    assert ops["mul"] == 2 + 6 + 2 + 3 + 3 + 12
    assert ops["div"] == 2 + 3  # h = d / r, K = g / S
    assert ops["sqrt"] == 1
    # d 2, d'd 1, g 3, S 2, nu 1, x/y/theta 3, wrap 1, m 3, Joseph 6 x 2, turn counter 1
    assert ops["add"] == 2 + 1 + 3 + 2 + 1 + 3 + 1 + 3 + 12 + 1
    assert ops["compare"] == 1 + 2  # near the beacon; the wrap's two bounds
    near = count.path().by_kind()
    assert near["div"] == 0 and near["sqrt"] == 1  # the range is computed before the test


def test_prediction_op_count_matches_a_hand_count():
    filt = FixedPointEKF.from_scenario(SCENARIO, 16, rounding="floor", overflow="wrap")
    assert len(filt.sinc_coefs) == 3 and len(filt.slope_coefs) == 3  # at |a| <= 0.5 rad
    ops = filt.step_ops().by_kind(inline=True)
    # v, omega 4; a, a^2 2; sinc 1 + 1; sinc'/a 2; vT, chord, dx, dy, omega T 5; a sigma,
    # eta, eta c, eta s 4; sinc c, sinc s 2; W 6; Q 10; F P F' 6
    assert ops["mul"] == 4 + 2 + 2 + 2 + 5 + 4 + 2 + 6 + 10 + 6
    assert ops["div"] == 0 and ops["sqrt"] == 0 and ops["call"] == 1  # one sin_cos
    # v, omega 2; m and its wrap 2; sinc 2; sinc'/a 2; x, y 2; theta and its wrap 2; psi 2;
    # W 2; Q 5; F P F' 8; + Q 6; turn counter 1
    assert ops["add"] == 2 + 2 + 2 + 2 + 2 + 2 + 2 + 2 + 5 + 8 + 6 + 1


def test_cost_per_prediction_update_and_second():
    filt = FixedPointEKF.from_scenario(SCENARIO, 16)
    cost = filt.cost(SCENARIO)
    n_pred = sum(cost["prediction"]["ops"].values())
    n_upd = sum(cost["update"]["ops"].values())
    assert n_pred > 100 and n_upd > 100
    # the thesis model: 5 cycles an operation at 300 pJ a cycle
    assert cost["prediction"]["cycles"]["thesis"] == 5 * n_pred
    assert_close(cost["update"]["energy_j"]["thesis"], 5 * n_upd * 300e-12, rtol=1e-12)
    assert cost["rates"] == {"predictions_per_s": 2.0, "updates_per_s": 2.0}
    for name in ("thesis", "datasheet"):
        e_pred, e_upd = cost["prediction"]["energy_j"][name], cost["update"]["energy_j"][name]
        assert_close(cost["energy_j_per_s"][name], 2.0 * e_pred + 2.0 * e_upd, rtol=1e-12)
    with pytest.raises(ValueError, match="dt"):
        filt.cost(Scenario(dt=0.25))


# -- bad input -------------------------------------------------------------------------------


@pytest.mark.parametrize("word_bits", [7, 33, 16.0, True, "16"])
def test_word_bits_out_of_range(word_bits):
    with pytest.raises(ValueError, match=r"word_bits must be an int in \[8, 32\]"):
        FixedPointEKF.from_scenario(SCENARIO, word_bits)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"std_max": (0.0, 0.1)}, "std_max"),
        ({"std_max": (0.1,)}, "std_max"),
        ({"std_max": (0.1, 1e-3)}, "heading noise"),
        ({"position_range": 0.4}, "position_range"),
        ({"position_range": float("inf")}, "position_range"),
        ({"min_range": -1.0}, "min_range"),
        ({"trig": "lookup"}, "trig"),
        ({"rounding": "nearest"}, "rounding"),
        ({"overflow": "clip"}, "overflow"),
    ],
)
def test_bad_parameters(kwargs, match):
    with pytest.raises(ValueError, match=match):
        FixedPointEKF.from_scenario(SCENARIO, 16, **kwargs)


def test_half_angle_beyond_the_series():
    with pytest.raises(ValueError, match="dt / 2 must be <= 1"):
        FixedPointEKF.from_scenario(Scenario(dt=1.5), 16)


def test_bad_runs(runs):
    filt = FixedPointEKF.from_scenario(SCENARIO, 16)
    run = _take(runs, 0)
    with pytest.raises(ValueError, match=r"z must have shape"):
        filt.run(run._replace(z=run.z[:-1]))
    with pytest.raises(ValueError, match=r"duty cycles in \[-1, 1\]"):
        filt.run(run._replace(u=run.u * 2))
