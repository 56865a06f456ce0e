"""ModulusReset (thesis 6.2) against a brute-force comparator + dead-time simulation."""

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import assert_close

import analog
from analog import RESIDUAL_FIRST_CUT_V, CapacitorIntegrator, ModulusReset, ModulusState, Process

K_B = analog.BOLTZMANN
Q = analog.ELECTRON_CHARGE


def brute_force(integ, reset, v0, di, t_total, n_sub):
    """Explicit Euler on the node with a comparator checked every substep (pure Python).

    A reset fires at the end of the substep that crossed a threshold; for the next
    ``spike_width_s`` (rounded up to whole substeps) the input is ignored, then the node
    is at its release level. Error per reset: a few substeps of slope.
    """
    c, g = float(integ.c_farad), float(integ.g_leak_s)
    i_leak, v_ref = float(integ.i_leak_a), float(integ.v_leak_ref)
    lo, hi = float(reset.threshold_low), float(reset.threshold_high)
    up, down = (float(x) for x in reset.release_levels)
    spike = float(reset.spike_width_s)
    h = t_total / n_sub
    v, hold, wraps = float(v0), 0.0, 0
    for _ in range(n_sub):
        if hold > 1e-3 * h:
            hold -= h
            continue
        v += h * (di + i_leak - g * (v - v_ref)) / c
        if v >= hi:
            v, hold, wraps = up, spike, wraps + 1
        elif v <= lo:
            v, hold, wraps = down, spike, wraps - 1
    return v, wraps, max(hold, 0.0)


def run_exact(integ, reset, v0, di, t_total, n_steps, *, smooth_width=None):
    dt = t_total / n_steps

    def body(state, _):
        if smooth_width is None:
            out = reset.step_exact(integ, state, di, dt)
        else:
            out = reset.step_smooth(integ, state, di, dt, width_v=smooth_width)
        return out.state, (out.wraps, out.overrun)

    state, (wraps, overrun) = jax.lax.scan(body, reset.init(v0), None, length=n_steps)
    return state, jnp.sum(wraps), jnp.any(overrun)


@pytest.mark.parametrize(
    ("di", "g_leak", "n_steps"),
    [
        (100e-9, 0.0, 50),  # dt = 0.5 us > spike: each dead time inside one step
        (100e-9, 1e-8, 400),  # dt = 62.5 ns < spike: dead time carried across steps
        (-80e-9, 2e-9, 37),  # ends inside a spike
    ],
)
def test_exact_form_matches_brute_force(di, g_leak, n_steps):
    integ = CapacitorIntegrator.thesis(g_leak_s=g_leak, i_leak_a=-1e-9, v_leak_ref=2.0)
    reset = ModulusReset.thesis(v_offset_max=0.01, v_offset_min=-0.02)
    t_total, n_sub = 25e-6, 400_000
    v_bf, wraps_bf, hold_bf = brute_force(integ, reset, 2.0, di, t_total, n_sub)
    state, wraps, overrun = run_exact(integ, reset, 2.0, di, t_total, n_steps)
    assert wraps_bf != 0 and float(wraps) == wraps_bf and not bool(overrun)
    assert_close(state.hold_s, hold_bf, atol=2.0 * t_total / n_sub)
    # Brute-force error: <= ~3 substeps of slope per reset (1e5 V/s * 6.25e-11 s = 6 uV).
    slope = abs(di) / 1e-12
    assert_close(state.v, v_bf, atol=3.0 * abs(wraps_bf) * slope * t_total / n_sub + 1e-6)


def test_dead_time_and_residual_by_hand():
    integ, reset = CapacitorIntegrator.thesis(), ModulusReset.thesis()
    # 0.5 us to reach 3 V, 80 ns ignored, 0.42 us from 2.05 V at 1e5 V/s.
    out = reset.step_exact(integ, reset.init(2.95), 100e-9, 1e-6)
    assert_close(out.state.v, 2.05 + 0.42e-6 * 1e5, rtol=1e-12)
    assert float(out.wraps) == 1.0 and not bool(out.overrun)
    # Downward: 0.5 us to 1 V, then 1.95 V.
    out = reset.step_exact(integ, reset.init(1.05), -100e-9, 1e-6)
    assert_close(out.state.v, 1.95 - 0.42e-6 * 1e5, rtol=1e-12)
    assert float(out.wraps) == -1.0


def test_unwrapped_angle_error_is_residual_minus_lost_charge():
    integ = CapacitorIntegrator.thesis()
    di, t_total, n = 100e-9, 47e-6, 94
    ramp_angle = 2.0 * math.pi * (di * t_total / 1e-12)  # 1 V per turn from theta = 0
    for v_res, spike in [(0.0, 0.0), (0.05, 0.0), (0.0, 80e-9), (RESIDUAL_FIRST_CUT_V, 80e-9)]:
        reset = ModulusReset.thesis(v_residual=v_res, spike_width_s=spike)
        state, wraps, _ = run_exact(integ, reset, 2.0, di, t_total, n)
        err_v = (float(reset.angle(state.v, wraps)) - ramp_angle) / (2.0 * math.pi)
        # Each reset adds the residual and loses di t_spike / C of the ramp.
        assert_close(err_v, float(wraps) * (v_res - di * spike / 1e-12), atol=1e-9)


def test_angle_map():
    reset = ModulusReset.thesis()
    assert_close(reset.angle(2.0), 0.0, atol=1e-15)
    assert_close(reset.angle(3.0), 2.0 * math.pi)
    assert_close(reset.angle(1.0), -2.0 * math.pi)
    assert_close(reset.angle(2.25, -2.0), 2.0 * math.pi * (0.25 - 2.0))


def test_start_beyond_threshold_resets_at_once_and_overrun_is_flagged():
    integ, reset = CapacitorIntegrator.thesis(), ModulusReset.thesis()
    # 30 us at 100 nA: one reset at 10 us, then 2.05 V + 1.992 V is past 3 V again.
    out = reset.step_exact(integ, reset.init(2.0), 100e-9, 30e-6)
    assert bool(out.overrun) and float(out.wraps) == 1.0
    assert_close(out.state.v, 2.05 + (30e-6 - 10e-6 - 80e-9) * 1e5, rtol=1e-12)
    # The next step starts beyond V_max and resets at t = 0.
    nxt = reset.step_exact(integ, out.state, 0.0, 1e-6)
    assert float(nxt.wraps) == 1.0 and not bool(nxt.overrun)
    assert_close(nxt.state.v, 2.05, rtol=1e-15)


def test_step_inside_the_dead_time_holds_and_carries_it():
    integ, reset = CapacitorIntegrator.thesis(), ModulusReset.thesis()
    # 3.00 V exactly at 10 ns: the step ends in the spike.
    out = reset.step_exact(integ, reset.init(2.999), 100e-9, 30e-9)
    assert float(out.wraps) == 1.0
    assert_close(out.state.v, 2.05, rtol=1e-15)
    assert_close(out.state.hold_s, 80e-9 - 20e-9, rtol=1e-9)
    held = reset.step_exact(integ, out.state, 100e-9, 50e-9)
    assert float(held.wraps) == 0.0
    assert_close(held.state.v, 2.05, rtol=1e-15)
    assert_close(held.state.hold_s, 10e-9, rtol=1e-6)
    free = reset.step_exact(integ, held.state, 100e-9, 30e-9)
    assert_close(free.state.v, 2.05 + 20e-9 * 1e5, rtol=1e-12)
    assert float(free.state.hold_s) == 0.0


def test_thresholds_beyond_the_rails_never_fire():
    integ = CapacitorIntegrator.thesis(v_rail_high=2.8)
    reset = ModulusReset.thesis()
    out = reset.step_exact(integ, reset.init(2.5), 100e-9, 10e-6)
    assert float(out.wraps) == 0.0 and bool(out.railed)
    assert float(out.state.v) == 2.8


def _exact_v(reset, integ, v0, di, dt):
    return reset.step_exact(integ, reset.init(v0), di, dt).state.v


def _central(f, x, rel=1e-6):
    """Central difference with a step ``rel`` relative to x (absolute where x = 0)."""
    h = rel * abs(x) if x != 0.0 else rel
    return (f(x + h) - f(x - h)) / (2.0 * h)


def test_exact_gradient_away_from_events():
    integ = CapacitorIntegrator.thesis(g_leak_s=1e-8, v_leak_ref=2.0)
    reset = ModulusReset.thesis()
    d_v0, d_di = jax.grad(lambda v, d: _exact_v(reset, integ, v, d, 2e-6), argnums=(0, 1))(
        2.2, 60e-9
    )
    assert_close(d_v0, _central(lambda v: _exact_v(reset, integ, v, 60e-9, 2e-6), 2.2), rtol=1e-6)
    assert_close(d_di, _central(lambda d: _exact_v(reset, integ, 2.2, d, 2e-6), 60e-9), rtol=1e-6)


def test_exact_gradient_through_an_event():
    integ = CapacitorIntegrator.thesis(g_leak_s=1e-8, v_leak_ref=2.0, i_leak_a=1e-9)
    reset = ModulusReset.thesis()
    v0, di, dt = 2.9, 100e-9, 3e-6  # crosses 3 V about 1 us in, released 80 ns later

    def v_end(r, v0=v0, di=di):
        return _exact_v(r, integ, v0, di, dt)

    assert float(reset.step_exact(integ, reset.init(v0), di, dt).wraps) == 1.0
    grads = eqx.filter_grad(v_end)(reset)
    for name in ("v_residual", "spike_width_s", "v_offset_max", "v_reset"):
        value = float(getattr(reset, name))
        fd = _central(lambda x, n=name: v_end(reset.replace(**{n: x})), value)
        assert_close(getattr(grads, name), fd, rtol=1e-5, what=name)
    d_di = jax.grad(lambda d: v_end(reset, di=d))(di)
    assert_close(d_di, _central(lambda d: v_end(reset, di=d), di), rtol=1e-6)
    d_v0 = jax.grad(lambda v: v_end(reset, v0=v))(v0)
    assert_close(d_v0, _central(lambda v: v_end(reset, v0=v), v0), rtol=1e-5)
    # Without leak: d v_end / d spike = -di/C, d v_end / d di = (dt - t_spike)/C.
    ideal = CapacitorIntegrator.thesis()
    g = eqx.filter_grad(lambda r: _exact_v(r, ideal, v0, di, dt))(reset)
    assert_close(g.spike_width_s, -di / 1e-12, rtol=1e-12)
    assert_close(
        jax.grad(lambda d: _exact_v(reset, ideal, v0, d, dt))(di), (dt - 80e-9) / 1e-12, rtol=1e-9
    )


def test_gradients_are_finite_everywhere():
    reset = ModulusReset.thesis()
    v0s = jnp.array([0.5, 1.0, 1.0 + 1e-12, 1.5, 2.0, 2.9, 3.0, 3.0 - 1e-12, 3.5])
    dis = jnp.array([-1e-7, 0.0, 1e-12, 1e-7])

    def loss(v0, di, r, integ, hold):
        state = ModulusState(v=v0, hold_s=hold)
        exact = r.step_exact(integ, state, di, 1e-6).state
        smooth = r.step_smooth(integ, state, di, 1e-6, width_v=1e-3).state
        return exact.v + exact.hold_s * 1e6 + smooth.v + smooth.hold_s * 1e6

    # Gradients with respect to v0, di, every reset parameter and every integrator one.
    grad = eqx.filter_grad(lambda p, r, integ, h: loss(p[0], p[1], r, integ, h))
    over_grid = jax.vmap(jax.vmap(grad, (0, None, None, None)), (0, None, None, None))
    over_grid = jax.jit(over_grid)
    points = jnp.stack(jnp.broadcast_arrays(v0s[:, None, None], dis[None, :, None]), -1)[:, :, 0]
    for integ in [CapacitorIntegrator.thesis(), CapacitorIntegrator.thesis(g_leak_s=1e-8)]:
        for hold in [0.0, 40e-9, 1e-5]:
            grads = over_grid(points, reset, integ, jnp.asarray(hold))
            for leaf in jax.tree_util.tree_leaves(grads):
                assert np.all(np.isfinite(np.asarray(leaf)))


def test_smooth_form_tends_to_exact_as_width_shrinks():
    integ, reset = CapacitorIntegrator.thesis(g_leak_s=5e-9, v_leak_ref=2.0), ModulusReset.thesis()
    v0s = jnp.linspace(0.6, 3.4, 281)
    dt, di = 1e-6, 40e-9  # free response moves the node ~0.04 V
    exact = jax.jit(jax.vmap(lambda v: reset.step_exact(integ, reset.init(v), di, dt)))(v0s)
    v_free = integ.free_response(v0s, di, dt)
    # Points whose free response passes no threshold within 5 mV.
    far = (jnp.abs(jnp.maximum(v0s, v_free) - 3.0) > 5e-3) & (
        jnp.abs(1.0 - jnp.minimum(v0s, v_free)) > 5e-3
    )
    smooth_batch = jax.jit(
        jax.vmap(lambda v, w: reset.step_smooth(integ, reset.init(v), di, dt, width_v=w), (0, None))
    )
    errors = []
    for width in [1e-2, 1e-3, 1e-4]:
        smooth = smooth_batch(v0s, width)
        errors.append(float(jnp.max(jnp.where(far, jnp.abs(smooth.state.v - exact.state.v), 0.0))))
    assert_close(jnp.where(far, smooth.wraps, 0.0), jnp.where(far, exact.wraps, 0.0), atol=1e-12)
    assert_close(
        jnp.where(far, smooth.state.hold_s, 0.0),
        jnp.where(far, exact.state.hold_s, 0.0),
        atol=1e-20,
    )
    assert errors[0] > errors[1] > errors[2]
    assert errors[2] < 1e-12


def test_smooth_gradient_at_the_threshold_is_finite_and_carries_the_jump():
    integ, reset = CapacitorIntegrator.thesis(), ModulusReset.thesis()
    width = 1e-3
    v_at = 3.0 - 100e-9 * 1e-6 / 1e-12  # the free response ends exactly on V_max

    def v_end(v0):
        return reset.step_smooth(integ, reset.init(v0), 100e-9, 1e-6, width_v=width).state.v

    g = float(jax.grad(v_end)(v_at))
    assert np.isfinite(g)
    # Slope 1 of the blend plus the jump (release level - no-reset level, about -0.95 V)
    # times the sigmoid's density 1/(4 w) at the threshold.
    jump = 2.05 - 3.0
    assert_close(g, 0.5 + jump / (4.0 * width), rtol=0.02)
    out = reset.step_smooth(integ, reset.init(v_at), 100e-9, 1e-6, width_v=width)
    assert_close(out.wraps, 0.5, rtol=1e-6)


def test_jit_and_vmap_match_eager():
    integ, reset = CapacitorIntegrator.thesis(g_leak_s=1e-9), ModulusReset.thesis()
    v0s = jnp.array([0.95, 1.02, 2.0, 2.97, 3.1])
    dis = jnp.array([-1e-7, -5e-8, 1e-8, 1e-7, 0.0])
    for form in (reset.step_exact, reset.step_smooth):
        eager = [form(integ, reset.init(v), d, 1e-6) for v, d in zip(v0s, dis, strict=True)]
        batched = jax.jit(jax.vmap(lambda v, d, f=form: f(integ, reset.init(v), d, 1e-6)))(v0s, dis)
        assert_close(batched.state.v, jnp.stack([e.state.v for e in eager]), rtol=1e-14)
        assert_close(batched.wraps, jnp.stack([e.wraps for e in eager]), rtol=1e-14)
        assert_close(batched.state.hold_s, jnp.stack([e.state.hold_s for e in eager]), atol=1e-22)


def test_noise_after_a_reset_is_shot_plus_ktc(key):
    integ, reset = CapacitorIntegrator.thesis(), ModulusReset.thesis()
    n = 20_000

    def draw(k):
        return reset.step_exact(integ, reset.init(2.95), 100e-9, 1e-6, key=k).state.v

    v = jax.vmap(draw)(jax.random.split(key, n))
    # Only the 0.42 us after the release count; the reset leaves kT/C.
    var = Q * 100e-9 * 0.42e-6 / 1e-24 + K_B * 300.0 / 1e-12
    assert_close(jnp.var(v), var, rtol=0.05)  # 5 sigma of a sample variance (1 % each)
    assert_close(jnp.mean(v), 2.092, atol=5.0 * math.sqrt(var / n))


def test_path_is_step_exact_at_every_time():
    # The reset event found once per interval gives what step_exact gives at each time:
    # before and after a crossing, with dead time carried in, from beyond a threshold;
    # 108 starts x drives at once, values and d/d(di).
    integ = CapacitorIntegrator.thesis(g_leak_s=1e-13, i_leak_a=1e-12)
    reset = ModulusReset.thesis()
    times = jnp.linspace(0.05e-6, 20e-6, 40)
    grid = np.array(
        np.meshgrid(
            [1.2, 2.0, 2.9, 2.99, 3.05, 0.98],  # V
            [0.0, 0.3e-6, 30e-6],  # s of dead time carried in
            [-2e-7, -3e-8, 0.0, 1e-9, 3e-8, 1e-7],  # A
            indexing="ij",
        )
    ).reshape(3, -1)
    v0, hold, di = (jnp.asarray(a) for a in grid)

    def exact(v, h, d):
        state = ModulusState(v=v, hold_s=h)
        return jax.vmap(lambda t: reset.step_exact(integ, state, d, t))(times)

    def path(v, h, d):
        return reset.path(integ, ModulusState(v=v, hold_s=h), d, times)

    def d_sum(f):
        return jax.jit(jax.vmap(jax.grad(lambda v, h, d: jnp.sum(f(v, h, d)), argnums=2)))

    ref = jax.jit(jax.vmap(exact))(v0, hold, di)
    one_reset = ~np.asarray(ref.overrun[:, -1])  # two resets: outside the method's promise
    fired = np.asarray(jnp.any(ref.wraps != 0, axis=1)) & one_reset
    assert fired.sum() >= 20 and one_reset.sum() >= 80
    got = jax.jit(jax.vmap(path))(v0, hold, di)
    assert_close(got[one_reset], ref.state.v[one_reset], rtol=0, atol=1e-14)
    grad_path = d_sum(path)(v0, hold, di)
    grad_exact = d_sum(lambda v, h, d: exact(v, h, d).state.v)(v0, hold, di)
    assert_close(grad_path[one_reset], grad_exact[one_reset], rtol=1e-9, atol=1e-6)


def test_caller_drawn_normals_are_the_keyed_noise(key):
    # (shot, kT/C) as the key draws them, for a step that resets and one that does not.
    integ, reset = CapacitorIntegrator.thesis(), ModulusReset.thesis()
    z = jax.random.normal(key, (2,))
    for v0 in (2.95, 2.5):
        keyed = reset.step_exact(integ, reset.init(v0), 100e-9, 1e-6, key=key)
        given = reset.step_exact(integ, reset.init(v0), 100e-9, 1e-6, normal=z)
        assert_close(given.state.v, keyed.state.v, rtol=1e-15)
    with pytest.raises(ValueError, match=r"normal must have shape \(2,\)"):
        reset.step_exact(integ, reset.init(2.5), 100e-9, 1e-6, normal=z[0])


def test_bias_currents():
    reset = ModulusReset.thesis()
    assert_close(reset.bias_currents(), jnp.full(4, 100e-9))
    custom = ModulusReset.thesis(i_bias_comparator=20e-9, i_bias_buffer=300e-9)
    assert_close(jnp.sum(custom.bias_currents()), 2 * 20e-9 + 2 * 300e-9)


def test_comparator_offset_mismatch_scales_as_inverse_root_area(key):
    process = Process.thesis()
    keys = jax.random.split(key, 4000)
    sigmas = []
    for side in [3.6e-6, 7.2e-6]:
        reset = ModulusReset.thesis(comparator_area_m2=side**2)
        drawn = jax.vmap(lambda k, r=reset: r.mismatch(process, key=k))(keys)
        # sqrt(2) sigma_VT = A_VT / sqrt(W L) per comparator; 5 % is over 4 sigma of an
        # estimate from 4000 draws.
        for offsets in (drawn.v_offset_min, drawn.v_offset_max):
            assert_close(jnp.std(offsets), 15e-9 / side, rtol=0.05)
        corr = np.corrcoef(np.asarray(drawn.v_offset_min), np.asarray(drawn.v_offset_max))[0, 1]
        assert abs(corr) < 4.0 / math.sqrt(4000)
        assert bool(jnp.all(drawn.v_residual == 0.05))  # deterministic by design
        sigmas.append(float(jnp.std(drawn.v_offset_max)))
    assert_close(sigmas[0] / sigmas[1], 2.0, rtol=1e-9)


@pytest.mark.parametrize(
    ("bad", "match"),
    [
        (dict(v_min=3.0, v_max=1.0), "v_reset"),
        (dict(v_min=2.0, v_max=2.0), "v_reset"),
        (dict(v_reset=3.5), "v_reset"),
        (dict(v_reset=1.0), "v_reset"),
        (dict(v_residual=1.0), "keep firing"),
        (dict(v_residual=-1.2), "keep firing"),
        (dict(v_offset_max=-0.96), "keep firing"),
        (dict(v_offset_min=0.97), "keep firing"),
        (dict(v_min=float("nan")), "v_min"),
        (dict(v_residual=float("nan")), "v_residual"),
        (dict(spike_width_s=-1e-9), "spike_width_s"),
        (dict(spike_width_s=float("inf")), "spike_width_s"),
        (dict(comparator_area_m2=0.0), "comparator_area_m2"),
        (dict(i_bias_comparator=0.0), "i_bias_comparator"),
        (dict(i_bias_buffer=-1e-9), "i_bias_buffer"),
    ],
)
def test_bad_parameters_raise(bad, match):
    with pytest.raises(ValueError, match=match):
        ModulusReset.thesis(**bad)


def test_bad_step_inputs_raise():
    integ, reset = CapacitorIntegrator.thesis(), ModulusReset.thesis()
    for dt in [0.0, -1e-6, float("nan")]:
        with pytest.raises(ValueError, match=r"^dt must"):
            reset.step_exact(integ, reset.init(2.0), 1e-7, dt)
        with pytest.raises(ValueError, match=r"^dt must"):
            reset.step_smooth(integ, reset.init(2.0), 1e-7, dt)
    with pytest.raises(ValueError, match="hold_s"):
        reset.step_exact(integ, ModulusState(jnp.asarray(2.0), jnp.asarray(-1e-9)), 1e-7, 1e-6)
    with pytest.raises(ValueError, match="width_v"):
        reset.step_smooth(integ, reset.init(2.0), 1e-7, 1e-6, width_v=0.0)
