"""The mixed-signal hybrid EKF against a brute-force float64 hybrid EKF, and its contracts."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from analog import fitting_error
from robot import Scenario, arc_step, position_rmse, simulate_scenario
from robot import pack_covariance as pack
from robot import unpack_covariance as unpack
from system import CONVERSIONS_PER_UPDATE, AnalogEKF, HybridEKF
from tests.conftest import assert_close, count_primitive

SHORT = Scenario(n_commands=40)
N_SUB = 4


@pytest.fixture(scope="module")
def filt():
    return AnalogEKF.from_scenario(SHORT, n_substeps=N_SUB)


@pytest.fixture(scope="module")
def runs():
    keys = jax.random.split(jax.random.key(11), 4)
    return jax.vmap(lambda k: simulate_scenario(k, SHORT))(keys)


def _one(runs, i):
    return jax.tree.map(lambda a: a[i], runs)


# -- the independent reference: brute-force float64 hybrid EKF ---------------------------


def _rate(p6, theta, v, m):
    """(7.1) written out on the full 3x3 matrices (not entrywise, to be independent)."""
    s, c = jnp.sin(theta), jnp.cos(theta)
    a = jnp.zeros((3, 3)).at[0, 2].set(-v * s).at[1, 2].set(v * c)
    b = jnp.array([[c, 0.0], [s, 0.0], [0.0, 1.0]])
    p = unpack(p6)
    return pack(a @ p + p @ a.T + b @ m @ b.T)


def _propagate(x, p6, v, omega, t, m, n=64):
    """x on the exact arc, P by RK4 with theta(t) in closed form, n steps over t."""
    h = t / n

    def rk4(p6, j):
        th = x[2] + omega * h * j
        k1 = _rate(p6, th, v, m)
        k2 = _rate(p6 + h / 2 * k1, th + omega * h / 2, v, m)
        k3 = _rate(p6 + h / 2 * k2, th + omega * h / 2, v, m)
        k4 = _rate(p6 + h * k3, th + omega * h, v, m)
        return p6 + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4), None

    p6, _ = jax.lax.scan(rk4, p6, jnp.arange(n, dtype=float))
    return arc_step(x, v, omega, t), p6


@jax.jit
def _float_ekf(run):
    c = jnp.asarray(SHORT.motor_map)
    m = c @ SHORT.sigma_motor_matrix @ c.T
    beacon, r_var = jnp.asarray(SHORT.beacon), SHORT.range_variance

    def command(carry, inputs):
        x, p6 = carry
        u, z, meas = inputs
        v, omega = c @ u
        x, p6 = _propagate(x, p6, v, omega, SHORT.dt, m)
        d = x[:2] - beacon
        r = jnp.sqrt(jnp.sum(d**2))
        h = jnp.concatenate([d / r, jnp.zeros(1)])
        p = unpack(p6)
        s = h @ p @ h + r_var
        k = p @ h / s
        ikh = jnp.eye(3) - jnp.outer(k, h)
        x = jnp.where(meas, x + k * (z - r), x)
        p6 = jnp.where(meas, pack(ikh @ p @ ikh.T + r_var * jnp.outer(k, k)), p6)
        return (x, p6), (x, unpack(p6))

    _, (xs, ps) = jax.lax.scan(command, (run.x0, pack(run.p0)), (run.u, run.z, run.measured))
    return jnp.concatenate([run.x0[None], xs]), jnp.concatenate([run.p0[None], ps])


# -- the covariance computer alone -----------------------------------------------------


def test_covariance_computer_integrates_riccati_with_exact_signals():
    # Exact trig signals in, so only the computer's wiring, scales and quadrature are
    # tested; a 5 mV transconductor span keeps its tanh compression below 3e-4.
    f = AnalogEKF.from_scenario(SHORT, n_substeps=N_SUB, span_gm=0.005)
    cov, odo = f.covariance, f.odometer
    amp_c = fitting_error(odo.cosine).amplitude_a
    amp_s = fitting_error(odo.sine).amplitude_a
    g = 1.0 / (odo.x.c_farad * odo.x.tau_scale * odo.volts_per_m)
    v, omega, theta0, t_world, n = 0.08, 1.3, 0.4, 1.0, 64
    p0 = jnp.array([[2e-3, 4e-4, 3e-3], [4e-4, 1.5e-3, -2e-3], [3e-3, -2e-3, 0.04]])
    h_world = t_world / n
    h = h_world / odo.theta.tau_scale

    def step(v6, j):
        th = theta0 + omega * h_world * (j + jnp.array([0.0, 0.5, 1.0]))
        sig = (amp_c * jnp.cos(th), amp_s * jnp.sin(th), v * jnp.cos(th) / g, v * jnp.sin(th) / g)
        return cov.step(v6, sig, h).v, None

    v6, _ = jax.lax.scan(step, cov.voltages(pack(p0)), jnp.arange(n, dtype=float))
    m = jnp.asarray(SHORT.motor_map) @ SHORT.sigma_motor_matrix @ jnp.asarray(SHORT.motor_map).T
    _, want = _propagate(jnp.array([0.0, 0.0, theta0]), pack(p0), v, omega, t_world, m, n=256)
    # 1e-3 of each entry's full scale: tanh compression (3e-4) plus the three-sweep
    # quadrature at 64 steps (its error is ~1e-5 here).
    assert_close(cov.entries(v6), want, rtol=0, atol=1e-3 * np.asarray(cov.p_full_scale).min())
    change = np.abs(np.asarray(want - pack(p0)))
    assert change.max() > 1e-3  # P moved by far more than the tolerance


# -- the filter ------------------------------------------------------------------------


def test_ideal_limit_tracks_float_hybrid_ekf(runs):
    # Noise off, nominal die, ideal converters, 16 substeps: what is left is the thesis
    # blocks' own error (shapers fit sin/cos to 2-3 %, each reset drops 8 ms of turning).
    filt = AnalogEKF.from_scenario(SHORT, n_substeps=16, adc_bits=None)
    res = jax.vmap(filt.run)(runs)
    xs, ps = jax.vmap(_float_ekf)(runs)
    ref = jax.vmap(HybridEKF.from_scenario(SHORT).run)(runs)
    # The project's float filter is the same algorithm as the brute force here.
    assert_close(ref.x, xs, rtol=0, atol=1e-6)
    rmse_a = jax.vmap(position_rmse)(res, runs.truth)
    rmse_f = jax.vmap(position_rmse)(ref, runs.truth)
    # Mean RMSE within 10 % (single 40-command runs differ more: the start dominates them);
    # estimates within 2 cm (the filters' own RMSE is 1-5 cm).
    assert_close(jnp.mean(rmse_a), jnp.mean(rmse_f), rtol=0.1)
    assert np.abs(np.asarray(res.x[..., :2] - xs[..., :2])).max() < 0.02
    # P entries within 20 % of sqrt(max P_ii max P_jj) (|P_ij| <= sqrt(P_ii P_jj)): the
    # block errors move the estimate, hence H and the gains (seen: 12 %, in P_tt).
    diag = np.asarray(ps)[..., [0, 1, 2], [0, 1, 2]].max(axis=1)
    scale = np.sqrt(diag[:, None, :, None] * diag[:, None, None, :])
    err = (np.abs(np.asarray(res.p - ps)) / scale).max()
    assert err < 0.2, err
    assert np.all(np.asarray(res.updated) == np.asarray(runs.measured))


def test_p_symmetric_and_positive_definite(filt, runs):
    res = filt.run(_one(runs, 0))
    p = np.asarray(res.p)
    assert np.array_equal(p, np.swapaxes(p, -1, -2))  # six nodes: symmetric by construction
    assert float(res.max_asymmetry) == 0.0
    assert float(res.min_eig) > 0  # the Gershgorin write margin keeps quantised P PD
    assert_close(res.min_eig, np.linalg.eigvalsh(p).min(), rtol=1.0)  # priors can be lower


@pytest.mark.slow
def test_p_positive_definite_long_run():
    # 1e5 circuit steps (12 500 commands at 8 substeps). Each random command is followed by
    # its negative, which retraces the arc, so the robot stays within the x, y nodes' range
    # (+-2.5 m) and P within its design full scale: the claim is PD while in range (out of
    # range the converters clip P entries independently, which can make it indefinite).
    sc = Scenario(n_commands=12_500)
    # Full scales 4x the default ones: over 12 500 commands P_tt has rare excursions past
    # 0.1 rad^2 (which clip at the default scale).
    f = AnalogEKF.from_scenario(sc, n_substeps=8, p_pos=0.02, p_theta=0.4)
    half = jax.random.uniform(jax.random.key(9), (sc.n_commands // 2, 2), minval=-1, maxval=1)
    u = jnp.stack([half, -half], axis=1).reshape(-1, 2)
    res = f.run(simulate_scenario(jax.random.key(5), sc, u=u))
    diag = res.diagnostics
    assert int(diag.railed) == 0 and int(diag.clipped) == 0 and int(diag.cov_railed) == 0
    assert float(res.min_eig) > 0


def test_noise_and_mismatch_reproducible_from_keys(filt, runs, key):
    run = _one(runs, 1)
    k1, k2 = jax.random.split(key)
    a, b, c = filt.run(run, key=k1), filt.run(run, key=k1), filt.run(run, key=k2)
    assert np.array_equal(np.asarray(a.x), np.asarray(b.x))
    assert not np.array_equal(np.asarray(a.x), np.asarray(c.x))
    quiet = filt.run(run)
    # Shot and kT/C noise moves the estimate: by under 1 cm, as a perturbation flips ADC
    # codes (1.2 mm LSB on x, y) and the filter carries that on (range noise: 2.7 mm).
    assert 0 < np.abs(np.asarray(a.x - quiet.x))[:, :2].max() < 1e-2
    die1, die2 = filt.mismatch(key=k1), filt.mismatch(key=k1)
    leaves = zip(jax.tree.leaves(die1), jax.tree.leaves(die2), strict=True)
    assert all(np.array_equal(np.asarray(x), np.asarray(y)) for x, y in leaves)
    assert float(die1.covariance.mult_ap.v_offset_in[0]) != float(
        die1.covariance.mult_ap.v_offset_in[1]
    )  # each cell its own numbers
    assert count_primitive(lambda k: filt.mismatch(key=k), k1) == 1  # one draw for the die
    assert count_primitive(lambda k: filt.run(run, key=k).x, k1) == 1  # ... and for the noise


def test_vmap_over_runs_equals_single_runs(filt, runs):
    batched = jax.vmap(filt.run)(runs)
    for i in (0, 3):
        single = filt.run(_one(runs, i))
        assert_close(batched.x[i], single.x, rtol=1e-12, atol=1e-15)
        assert_close(batched.p[i], single.p, rtol=1e-12, atol=1e-18)


def _cov_loss(f, n=16):
    """A smooth loss of the covariance computer over n steps of a turn at constant speed."""
    cov, odo = f.covariance, f.odometer
    h = 0.5 / n / odo.theta.tau_scale
    v6 = cov.voltages(pack(jnp.diag(jnp.array([1e-3, 1e-3, 0.03]))))

    def step(v6, j):
        th = 0.3 + 0.05 * (j + jnp.array([0.0, 0.5, 1.0]))
        lines = ("i_cos", "i_sin", "i_xdot", "i_ydot")
        given = {"i_v": jnp.full(3, 50e-9), "v_theta": odo.sine.angle_map.voltage(th)}
        sig = odo.evaluate(given, only=lines)
        return cov.step(v6, tuple(sig[k] for k in lines), h).v, None

    v6, _ = jax.lax.scan(step, v6, jnp.arange(n, dtype=float))
    return jnp.sum(cov.entries(v6) ** 2)


def test_grad_wrt_block_parameters_matches_finite_difference(filt):
    def loss(scales):
        c = filt.covariance
        c = eqx.tree_at(lambda o: o.nodes.c_farad, c, c.nodes.c_farad * scales[:6])
        c = eqx.tree_at(lambda o: o.mult_ap.i_x, c, c.mult_ap.i_x * scales[6:])
        return _cov_loss(eqx.tree_at(lambda o: o.covariance, filt, c))

    one = jnp.ones(12)
    grad = jax.jit(jax.grad(loss))(one)
    loss = jax.jit(loss)
    eps = 1e-5
    idx = (2, 4, 6, 9)  # xt and yt capacitors, two multipliers' input-1 ranges
    fd = jnp.stack(
        [(loss(one.at[i].add(eps)) - loss(one.at[i].add(-eps))) / (2 * eps) for i in idx]
    )
    # Central differences of a smooth float64 function at eps = 1e-5: truncation ~1e-10
    # relative; round-off of the loss (~1e-16 of 1e-3) over 2 eps ~1e-14.
    assert_close(grad[jnp.array(idx)], fd, rtol=1e-5, atol=1e-14)
    assert np.abs(np.asarray(fd)).min() > 1e-9  # every chosen parameter does matter


@pytest.mark.slow
def test_grad_through_whole_filter_matches_finite_difference(runs):
    sc = Scenario(n_commands=6)
    f = AnalogEKF.from_scenario(sc, n_substeps=2, adc_bits=None)
    run = jax.tree.map(lambda a: a[:6] if a.ndim and a.shape[0] == 40 else a, _one(runs, 2))
    run = run._replace(truth=run.truth[:7])

    def loss(scale):
        g = eqx.tree_at(lambda o: o.covariance.nodes.c_farad, f, f.covariance.nodes.c_farad * scale)
        res = g.run(run)
        return jnp.sum(jnp.diagonal(res.p[-1])) + jnp.sum(res.x[-1, :2])

    one = jnp.ones(6)
    grad = jax.grad(loss)(one)
    eps = 1e-5
    fd = jnp.stack(
        [(loss(one.at[i].add(eps)) - loss(one.at[i].add(-eps))) / (2 * eps) for i in (2, 5)]
    )
    # As above; the update's square root and division are smooth away from the beacon.
    assert_close(grad[jnp.array([2, 5])], fd, rtol=1e-5, atol=1e-12)


def test_trim_cancels_offsets_and_leaves_the_nominal_design_alone(filt, key):
    same = filt.trim(filt)
    leaves = zip(jax.tree.leaves(same), jax.tree.leaves(filt), strict=True)
    # The nominal design has no offsets and nominal gains: trimming it is the identity, up
    # to the least-squares tail fit (its residual is the shapers' 2 % model error, so the
    # tails move by under 2 %); offsets that were 0 stay below 1 pA (the multiplier fit
    # of an ideal cell moves them only by its leakage floor's curvature).
    assert all(np.allclose(np.asarray(a), np.asarray(b), rtol=2e-2, atol=1e-12) for a, b in leaves)
    die = filt.mismatch(key=key)
    trimmed = die.trim(filt)
    zero = jnp.zeros(6)
    before = jax.vmap(lambda m, a, b: m(a, b))(die.covariance.mult_ap, zero, zero)
    after = jax.vmap(lambda m, a, b: m(a, b))(trimmed.covariance.mult_ap, zero, zero)
    assert np.abs(np.asarray(before)).min() > 1e-12  # a die's offsets are ~0.1-1 nA
    assert_close(after, zero, rtol=0, atol=1e-20)
    gm = trimmed.covariance.transconductor
    assert_close(
        gm(trimmed.covariance.v_zero[jnp.array([2, 4, 5])], gm_ref(trimmed)), 0.0, atol=1e-20
    )
    # The odometer is trimmed as the odometry computer's dies are (system.trim_die): its
    # rate chain (shaper into multiplier) moves towards the nominal one over the range.
    n_x = filt.odometer.mult_x
    theta = jnp.linspace(-jnp.pi, jnp.pi, 9)
    i_v = jnp.linspace(-0.6, 0.6, 5)[:, None] * n_x.i_y
    want = n_x(filt.odometer.cosine.of_angle(theta), i_v)

    def err(o):
        return float(jnp.sqrt(jnp.mean((o.mult_x(o.cosine.of_angle(theta), i_v) - want) ** 2)))

    assert err(trimmed.odometer) < 0.5 * err(die.odometer)


def gm_ref(f):
    return f.covariance.v_ref_gm


def test_nan_range_is_skipped_and_counted(filt, runs):
    run = _one(runs, 0)
    run = run._replace(z=run.z.at[5].set(jnp.nan))
    res = filt.run(run)
    assert int(res.skipped) == 1 and not bool(res.updated[5]) and bool(res.updated[4])
    assert float(res.innovation[5]) == 0.0


def test_energy_and_bias_currents(filt):
    table = filt.bias_current_table()
    n = int(filt.bias_currents().size)
    assert n == sum(table.values()) == 25 + 28  # odometer 25; 3 pairs, 9 cells x 2, 6 amps, 1
    i_total = float(jnp.sum(filt.bias_currents()))
    per_command = 5.0 * i_total * SHORT.dt / 1e5
    assert_close(filt.energy_per_command(), per_command)
    e = filt.energy_per_update(measure_every=3)
    assert_close(e["analog_j"], 3 * per_command)
    assert_close(e["conversion_j"], CONVERSIONS_PER_UPDATE * 31e-12 / 2**8 * 2**12)
    assert_close(e["total_j"], e["analog_j"] + e["conversion_j"] + e["digital_j"])
    sc = Scenario(measure_every=3)
    assert_close(filt.energy_per_second(sc), e["total_j"] / (3 * sc.dt))


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(adc_bits=3), "adc_bits"),
        (dict(p_pos=-1.0), "p_pos"),
        (dict(span_gm=3.0), "span_gm"),
        (dict(q_scale=0.0), "q_scale"),
    ],
)
def test_bad_construction_raises(kwargs, match):
    with pytest.raises(ValueError, match=match):
        AnalogEKF.from_scenario(SHORT, **kwargs)


def test_bad_inputs_raise(filt, runs):
    run = _one(runs, 0)
    with pytest.raises(ValueError, match="p0"):
        filt.run(run._replace(p0=-jnp.eye(3)))
    with pytest.raises(ValueError, match="u must"):
        filt.run(run._replace(u=run.u * 3.0))
    with pytest.raises(ValueError, match="z must"):
        filt.run(run._replace(z=run.z[:-1]))
    with pytest.raises(ValueError, match="digital_preset"):
        filt.replace(digital_preset="abacus")
    with pytest.raises(ValueError, match="measure_every"):
        filt.energy_per_update(0)
