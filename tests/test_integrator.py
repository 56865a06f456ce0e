"""CapacitorIntegrator (thesis 6.1) against closed forms, scipy and Monte Carlo."""

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import assert_close
from scipy.integrate import solve_ivp

import analog
from analog import (
    CapacitorIntegrator,
    Process,
    moscap_side_m,
    size_capacitance,
)

Q = analog.ELECTRON_CHARGE
K_B = analog.BOLTZMANN
N_MC = 20_000  # Monte Carlo draws: a sample variance is then within ~1 % (sqrt(2/N)) per sigma


def test_thesis_capacitance_is_one_picofarad():
    # (6.1): 100 nA <-> 2 pi rad/s, 1 V per 2 pi rad, tau_scale = 1e5 -> C = 1 pF.
    c = size_capacitance(100e-9, 1.0 / (2.0 * math.pi), 2.0 * math.pi, 1e5)
    assert_close(c, 1e-12, rtol=1e-12)
    assert_close(CapacitorIntegrator.thesis().c_farad, 1e-12, rtol=1e-12)
    # Twice the time scaling halves the capacitor (thesis 6.1.1).
    assert_close(size_capacitance(100e-9, 1.0 / (2.0 * math.pi), 2.0 * math.pi, 2e5), 0.5e-12)


def test_moscap_side_is_about_twenty_microns():
    # 1 pF at 2400 aF/um^2 is 416.7 um^2: sqrt gives 20.41 um ("W = L = 20 um", 6.1.1).
    side = moscap_side_m(1e-12, Process.thesis().c_density)
    assert_close(side, 20.412e-6, rtol=1e-4)


def test_ktc_noise_is_64_microvolts_at_one_picofarad():
    integ = CapacitorIntegrator.thesis()
    assert_close(integ.ktc_noise_rms(), 64.4e-6, rtol=1e-3, what="published kT/C figure")
    big = integ.replace(c_farad=4e-12)
    assert_close(big.ktc_noise_rms(), integ.ktc_noise_rms() / 2.0, rtol=1e-12)


def test_reset_noise_has_ktc_variance(key):
    integ = CapacitorIntegrator.thesis()
    draws = jax.vmap(lambda k: integ.reset_noise(key=k))(jax.random.split(key, N_MC))
    # 5 sigma of a sample standard deviation (relative sigma 1/sqrt(2N) = 0.5 %).
    assert_close(jnp.std(draws), integ.ktc_noise_rms(), rtol=0.025)
    assert abs(float(jnp.mean(draws))) < 5.0 * float(integ.ktc_noise_rms()) / math.sqrt(N_MC)


def test_time_scaling_round_trip():
    integ = CapacitorIntegrator.thesis()
    assert_close(integ.world_time(1e-5), 1.0)
    assert_close(integ.circuit_time(integ.world_time(3.7e-6)), 3.7e-6, rtol=1e-15)
    # 1 V per 2 pi rad, the inverse of the sizing rule.
    assert_close(integ.volts_per_world_unit(100e-9, 2.0 * math.pi), 1.0 / (2.0 * math.pi))


@pytest.mark.parametrize("di", [-50e-9, 0.0, 1e-9, 20e-9, 100e-9])
def test_ideal_step_is_the_analytic_ramp(di):
    integ = CapacitorIntegrator.thesis()
    out = integ.step(1.3, di, 3e-6)
    assert_close(out.v, 1.3 + di * 3e-6 / 1e-12, rtol=1e-13)
    assert not bool(out.railed)
    assert_close(integ.derivative(1.3, di), di / 1e-12)


# a = g/C spans the series switch of phi at a*dt = 1e-3 and the strongly leaky regime.
@pytest.mark.parametrize("g_leak", [1e-19, 1e-15, 0.9999e-10, 1.0001e-10, 1e-8, 5e-7])
def test_leaky_step_matches_solve_ivp(g_leak):
    integ = CapacitorIntegrator.thesis(g_leak_s=g_leak, i_leak_a=-2e-10, v_leak_ref=1.0)
    v0, di, dt = 2.4, 30e-9, 1e-5

    def rhs(_, v):
        return (di - 2e-10 - g_leak * (v - 1.0)) / 1e-12

    ref = solve_ivp(rhs, (0.0, dt), [v0], method="DOP853", rtol=1e-13, atol=1e-15).y[0, -1]
    # The reference is good to ~1e-12 relative; compare the change of the node.
    assert_close(integ.step(v0, di, dt).v - v0, ref - v0, rtol=1e-9, atol=1e-13)


def test_leak_to_zero_is_continuous():
    ideal = CapacitorIntegrator.thesis()
    tiny = ideal.replace(g_leak_s=1e-30)
    assert_close(tiny.step(1.0, 5e-8, 2e-5).v, ideal.step(1.0, 5e-8, 2e-5).v, rtol=1e-15)


@pytest.mark.parametrize("g_leak", [1e-14, 1e-12, 1e-10 * (1 - 1e-6), 1e-10 * (1 + 1e-6), 1e-8])
def test_leak_closed_form_is_accurate_across_the_series_switch(g_leak):
    # phi switches from its series to -expm1(-x)/x at a dt = 1e-3 (g = 1e-10 S here);
    # reference: v_inf + (v0 - v_inf) e^{-a t} in extended precision.
    integ = CapacitorIntegrator.thesis(g_leak_s=g_leak)
    v0, di, dt = 2.0, 1e-7, 1e-5
    ld = np.longdouble
    a = ld(g_leak) / ld(1e-12)
    v_inf = ld(di) / ld(g_leak)
    change = (v_inf - ld(v0)) * -np.expm1(-a * ld(dt))
    assert_close(integ.free_response(v0, di, dt) - v0, float(change), rtol=1e-13)


@pytest.mark.parametrize("g_leak", [0.0, 1e-15, 1e-10, 3e-8])
def test_time_to_reach_inverts_the_free_response(g_leak):
    integ = CapacitorIntegrator.thesis(g_leak_s=g_leak, v_leak_ref=2.0)
    for t in [1e-9, 3e-7, 4e-6]:
        v_end = integ.free_response(2.1, 80e-9, t)
        assert_close(integ.time_to_reach(2.1, 80e-9, v_end), t, rtol=1e-9)


def test_time_to_reach_is_inf_when_never_and_gradients_stay_finite():
    integ = CapacitorIntegrator.thesis(g_leak_s=1e-8, v_leak_ref=2.0)
    # Behind the node, at zero slope, and beyond the leak's asymptote (2 + 1e-8/1e-8 = 3 V).
    for v, di, target in [(2.5, 1e-8, 2.4), (2.0, 0.0, 2.5), (2.5, 1e-8, 3.2)]:
        assert math.isinf(float(integ.time_to_reach(v, di, target)))
    grads = jax.grad(
        lambda v, di: jnp.minimum(integ.time_to_reach(v, di, 3.2), 1.0), argnums=(0, 1)
    )
    for v, di in [(2.5, 1e-8), (2.0, 0.0), (2.0, -1e-8), (3.2, 5e-8)]:
        assert all(np.isfinite(float(g)) for g in grads(v, di))


def test_hard_rails_clip_and_flag():
    integ = CapacitorIntegrator.thesis()
    up = integ.step(4.9, 100e-9, 2e-6)  # would reach 5.1 V
    assert float(up.v) == 5.0 and bool(up.railed)
    down = integ.step(0.05, -100e-9, 1e-6)
    assert float(down.v) == 0.0 and bool(down.railed)
    # A saturated node pushed back inward leaves the rail at once (monotone free response).
    back = integ.step(5.0, -100e-9, 1e-6)
    assert_close(back.v, 4.9, rtol=1e-12)
    assert not bool(back.railed)


def test_steps_are_repeated_steps_noise_and_rails_included(key):
    integ = CapacitorIntegrator.thesis(g_leak_s=1e-13, i_leak_a=1e-12)
    di = jnp.concatenate([jnp.full(40, 2e-7), jnp.linspace(-5e-7, 5e-7, 40)])
    keys = jax.random.split(key, di.shape[0])
    run = integ.steps(4.0, di, 1e-6, keys=keys)
    v, expected, railed = 4.0, [], []
    for d, k in zip(di, keys, strict=True):
        out = integ.step(v, d, 1e-6, key=k)
        v = out.v
        expected.append(v)
        railed.append(out.railed)
    assert_close(run.v, jnp.stack(expected), rtol=1e-15, atol=1e-15)
    assert np.array_equal(run.railed, np.stack(railed)) and np.any(run.railed)
    v = 4.0
    for d in di:
        v = integ.step(v, d, 1e-6).v
    assert_close(integ.steps(4.0, di, 1e-6).v[-1], v, rtol=1e-15)


def test_steps_derivatives_are_those_of_repeated_steps(key):
    # The hard-rail path's own derivative rule against autodiff of the plain step loop,
    # in reverse and forward mode, through leak, noise and both rails.
    di = jnp.concatenate([jnp.full(30, 2e-7), jnp.full(30, -4e-7), jnp.linspace(-1e-7, 3e-7, 30)])
    z = jax.random.normal(key, di.shape)
    weights = jnp.linspace(1.0, 2.0, di.shape[0])
    integ = CapacitorIntegrator.thesis(g_leak_s=2e-8, i_leak_a=1e-12)
    params, static = eqx.partition(integ, eqx.is_array)

    def by_steps(p, di, v0):
        return weights @ eqx.combine(p, static).steps(v0, di, 1e-6, normals=z).v

    def by_step(p, di, v0):  # a loop of the single step, differentiated by autodiff
        node = eqx.combine(p, static)

        def one(v, inputs):
            d, zz = inputs
            v = node.step(v, d, 1e-6, normal=zz).v
            return v, v

        return weights @ jax.lax.scan(one, jnp.asarray(v0, dtype=float), (di, z))[1]

    assert np.any(np.asarray(integ.steps(4.0, di, 1e-6, normals=z).railed))
    got, want = (
        jax.jit(jax.grad(f, argnums=(0, 1, 2)))(params, di, 4.0) for f in (by_steps, by_step)
    )
    for g, w in zip(jax.tree.leaves(got), jax.tree.leaves(want), strict=True):
        assert_close(g, w, rtol=1e-9, atol=1e-9 * float(jnp.max(jnp.abs(w))))
    tangent = jnp.linspace(-1e-8, 1e-8, di.shape[0])
    jvp_got = jax.jvp(lambda d: by_steps(params, d, 4.0), (di,), (tangent,))[1]
    jvp_want = jax.jvp(lambda d: by_step(params, d, 4.0), (di,), (tangent,))[1]
    assert_close(jvp_got, jvp_want, rtol=1e-9)


def test_caller_drawn_normals_are_the_keyed_noise(key):
    # ``normal`` is the draw ``key`` would make: a caller can draw many steps at once.
    integ = CapacitorIntegrator.thesis(g_leak_s=1e-13)
    z = jax.random.normal(key, ())
    keyed = integ.step(2.0, 1e-7, 1e-6, key=key)
    assert_close(integ.step(2.0, 1e-7, 1e-6, normal=z).v, keyed.v, rtol=1e-15)
    di = jnp.full(5, 1e-7)
    keys = jax.random.split(key, 5)
    zs = jax.vmap(lambda k: jax.random.normal(k, ()))(keys)
    assert_close(integ.steps(2.0, di, 1e-6, normals=zs).v, integ.steps(2.0, di, 1e-6, keys=keys).v)
    with pytest.raises(ValueError, match="not both"):
        integ.step(2.0, 1e-7, 1e-6, key=key, normal=z)
    with pytest.raises(ValueError, match=r"normal must have shape \(\)"):
        integ.step(2.0, 1e-7, 1e-6, normal=jnp.zeros(2))


def test_smooth_rails_are_close_and_differentiable():
    integ = CapacitorIntegrator.thesis(smooth_rails=True, rail_width_v=0.01)
    hard = CapacitorIntegrator.thesis()
    # Well inside, the softplus rails are the identity to double precision.
    assert_close(integ.step(2.0, 1e-7, 1e-6).v, hard.step(2.0, 1e-7, 1e-6).v, rtol=1e-13)
    # On a rail they read within w ln 2 of it.
    v_sat = float(integ.step(4.9, 100e-9, 3e-6).v)
    assert 5.0 - 0.01 * math.log(2.0) - 1e-12 <= v_sat <= 5.0
    g = jax.grad(lambda di: integ.step(4.99, di, 1e-6).v)(100e-9)
    assert np.isfinite(float(g)) and float(g) > 0.0
    g_hard = jax.grad(lambda di: hard.step(4.99, di, 1e-6).v)(100e-9)
    assert float(g_hard) == 0.0


@pytest.mark.parametrize(
    ("g_leak", "i_shot", "dt"),
    [
        (0.0, 100e-9, 1e-6),  # pure shot noise: q I dt / C^2
        (1e-7, 0.0, 5e-6),  # leak thermal noise, 2 a dt = 1
        (1e-7, 0.0, 5e-4),  # long after: equipartition, kT/C
        (2e-8, 40e-9, 1e-5),  # both
    ],
)
def test_integrated_noise_variance_by_monte_carlo(key, g_leak, i_shot, dt):
    integ = CapacitorIntegrator.thesis(g_leak_s=g_leak, v_leak_ref=2.0)
    c, t_k = 1e-12, 300.0
    draws = jax.vmap(lambda k: integ.step(2.0, 0.0, dt, key=k, i_shot_a=i_shot).v)(
        jax.random.split(key, N_MC)
    )
    a = g_leak / c
    diffusion = Q * i_shot + 2.0 * K_B * t_k * g_leak
    if a == 0.0:
        var = diffusion * dt / c**2
    else:  # Ornstein-Uhlenbeck: sigma^2 (1 - e^{-2at}) / (2a)
        var = diffusion / c**2 * (1.0 - math.exp(-2.0 * a * dt)) / (2.0 * a)
    # 5 sigma of a sample variance (relative sigma sqrt(2/N) = 1 %).
    assert_close(jnp.var(draws), var, rtol=0.05)
    assert_close(integ.noise_rms(dt, i_shot) ** 2, var, rtol=1e-9)
    if dt == 5e-4:
        assert_close(var, K_B * t_k / c, rtol=1e-9, what="equipartition")


def test_default_shot_current_is_the_input_magnitude(key):
    integ = CapacitorIntegrator.thesis(i_leak_a=1e-9)
    k = jax.random.split(key)[0]
    implicit = integ.step(2.0, -50e-9, 1e-6, key=k).v
    explicit = integ.step(2.0, -50e-9, 1e-6, key=k, i_shot_a=51e-9).v
    assert_close(implicit, explicit, rtol=1e-15)
    assert float(integ.step(2.0, -50e-9, 1e-6).v) != float(implicit)


def test_jit_and_vmap_match_eager():
    integ = CapacitorIntegrator.thesis(g_leak_s=1e-9)
    di = jnp.linspace(-100e-9, 100e-9, 7)
    eager = jnp.stack([integ.step(2.5, d, 2e-6).v for d in di])
    jitted = jax.jit(lambda d: integ.step(2.5, d, 2e-6).v)
    assert_close(jax.vmap(jitted)(di), eager, rtol=1e-15)
    # A batch of mismatched integrators is a vmap over the block itself.
    blocks = jax.vmap(lambda c: integ.replace(c_farad=c))(jnp.array([1e-12, 2e-12]))
    batch = eqx.filter_vmap(lambda b: b.step(2.5, 1e-7, 2e-6).v)(blocks)
    one_by_one = [integ.replace(c_farad=c).step(2.5, 1e-7, 2e-6).v for c in [1e-12, 2e-12]]
    assert_close(batch, jnp.stack(one_by_one), rtol=1e-15)


def test_gradients_match_finite_differences():
    integ = CapacitorIntegrator.thesis(g_leak_s=2e-8, i_leak_a=1e-10, v_leak_ref=1.0)

    def v_end(block, v0, di):
        return block.step(v0, di, 1e-5).v

    grads = eqx.filter_grad(v_end)(integ, 2.2, 40e-9)
    d_v0, d_di = jax.grad(v_end, argnums=(1, 2))(integ, 2.2, 40e-9)
    for name, value, got in [
        ("c_farad", 1e-12, grads.c_farad),
        ("g_leak_s", 2e-8, grads.g_leak_s),
        ("i_leak_a", 1e-10, grads.i_leak_a),
    ]:
        h = 1e-6 * value
        fd = (
            v_end(integ.replace(**{name: value + h}), 2.2, 40e-9)
            - v_end(integ.replace(**{name: value - h}), 2.2, 40e-9)
        ) / (2 * h)
        assert_close(got, fd, rtol=1e-6, what=name)
    fd_di = (v_end(integ, 2.2, 40e-9 * (1 + 1e-6)) - v_end(integ, 2.2, 40e-9 * (1 - 1e-6))) / (
        2 * 40e-9 * 1e-6
    )
    assert_close(d_di, fd_di, rtol=1e-6)
    assert_close(d_v0, math.exp(-2e-8 / 1e-12 * 1e-5), rtol=1e-12)


def test_bias_currents_and_thesis_defaults():
    integ = CapacitorIntegrator.thesis()
    assert_close(integ.bias_currents(), jnp.array([100e-9]))
    assert float(integ.g_leak_s) == 0.0 and float(integ.i_leak_a) == 0.0
    assert (float(integ.v_rail_low), float(integ.v_rail_high)) == (0.0, 5.0)
    assert_close(integ.tau_scale, 1e5)


def test_capacitor_mismatch_scales_as_inverse_root_area(key):
    process = Process.thesis()
    keys = jax.random.split(key, 4000)
    sigmas = []
    for c in [1e-12, 4e-12]:
        integ = CapacitorIntegrator.thesis(c_farad=c)
        rel = jax.vmap(lambda k, b=integ: b.mismatch(process, key=k).c_farad)(keys) / c - 1.0
        area = c / float(process.c_density)
        # Relative sigma of a sample std over 4000 draws is 1.1 %; 5 % is over 4 sigma.
        assert_close(jnp.std(rel), 0.005e-6 / math.sqrt(2.0 * area), rtol=0.05)
        sigmas.append(float(jnp.std(rel)))
    # Same keys, 4x area: exactly half the spread.
    assert_close(sigmas[0] / sigmas[1], 2.0, rtol=1e-9)


@pytest.mark.parametrize(
    "bad",
    [
        dict(c_farad=-1e-12),
        dict(c_farad=0.0),
        dict(c_farad=float("nan")),
        dict(c_farad=float("inf")),
        dict(tau_scale=0.0),
        dict(tau_scale=-1e5),
        dict(tau_scale=float("nan")),
        dict(g_leak_s=-1e-9),
        dict(i_leak_a=float("nan")),
        dict(v_rail_low=5.0),
        dict(v_rail_low=3.0, v_rail_high=2.0),
        dict(v_rail_high=float("nan")),
        dict(temperature_k=0.0),
        dict(i_bias_amp=0.0),
        dict(rail_width_v=0.0),
    ],
)
def test_bad_parameters_raise(bad):
    name = next(iter(bad))
    with pytest.raises(ValueError, match=name):
        CapacitorIntegrator.thesis(**bad)


@pytest.mark.parametrize("dt", [0.0, -1e-6, float("nan"), float("inf")])
def test_bad_step_raises(dt):
    with pytest.raises(ValueError, match=r"^dt must"):
        CapacitorIntegrator.thesis().step(2.0, 1e-7, dt)


def test_bad_sizing_inputs_raise():
    with pytest.raises(ValueError, match="tau_scale"):
        size_capacitance(100e-9, 1.0, 1.0, 0.0)
    with pytest.raises(ValueError, match="i_full_scale_a"):
        size_capacitance(-1e-9, 1.0, 1.0, 1e5)
    with pytest.raises(ValueError, match="c_density"):
        moscap_side_m(1e-12, 0.0)
