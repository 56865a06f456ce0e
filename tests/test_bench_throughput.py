"""The throughput bench: its Monte Carlo against per-die runs, the sharded run against the
unsharded one (one device here, two forced host devices in a child), and its tiny run's
numbers against direct computation from the same data. Timings are never asserted."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import assert_close
from jax.sharding import Mesh

from benches import throughput as bench
from benches._report import write_outputs  # harness internals (benches has no public API)
from system import AnalogOdometer, monte_carlo, monte_carlo_keys, sharded_monte_carlo

DT = 0.5  # world s per command


@pytest.fixture(scope="module")
def odometer():
    return AnalogOdometer.thesis()


@pytest.fixture(scope="module")
def tiny():
    # Runs first in the module: its (2 dies, 2 steps) executable is then cached for the
    # Monte Carlo tests below, which use the same shapes.
    return bench.run(bench.Config.tiny())


@pytest.fixture(scope="module")
def batch(odometer, tiny):
    key = jax.random.key(3)
    u = bench.command_sequences(jax.random.key(4), 1, 2)
    return key, u, monte_carlo(odometer, u, DT, key=key, n_dies=2)


def test_tiny_run_has_the_documented_keys(tiny, tmp_path):
    d = tiny.data
    for key in (
        "by_instances",
        "by_steps",
        "grad",
        "grad_batched",
        "compile_phase_s",
        "compile_workers",
        "scipy",
        "instance_steps_per_s",
        "scipy_instance_steps_per_s",
        "ratio_vs_scipy",
        "grad_over_forward",
        "grad_over_forward_single",
        "sharded",
        "substeps_per_step",
        "devices",
        "cpu_count",
        "load_average_1min",
        "cpu_s",
    ):
        assert key in d, key
    assert list(d["by_instances"]) == ["1", "2"] and list(d["by_steps"]) == ["2"]
    point_keys = {"instances", "steps", "compile_s", "first_call_s", "run_s", "reps"}
    for p in [*d["by_instances"].values(), *d["by_steps"].values()]:
        assert point_keys | {"instance_steps_per_s"} == set(p)
    assert d["sharded"] is None  # the tiny config leaves the child process out
    assert d["substeps_per_step"] == AnalogOdometer.thesis().n_substeps
    names = [p.name for p in write_outputs("throughput", tiny, tmp_path)]
    assert names == ["throughput.json", "throughput.md", "throughput_cost.png"]


def test_tiny_run_rates_follow_from_its_own_timings(tiny):
    # Every derived number is arithmetic on the recorded times: equal to rounding.
    d = tiny.data
    for p in [*d["by_instances"].values(), *d["by_steps"].values()]:
        assert_close(p["instance_steps_per_s"], p["instances"] * p["steps"] / p["run_s"])
    # The steps sweep at 1 die and 2 steps is the instance sweep's point, measured once.
    assert d["by_steps"]["2"] == d["by_instances"]["1"]
    best = max(p["instance_steps_per_s"] for p in d["by_instances"].values())
    assert d["instance_steps_per_s"] == best
    s = d["scipy"]
    assert_close(d["scipy_instance_steps_per_s"], s["sequences"] * s["steps"] / s["run_s"])
    assert_close(d["ratio_vs_scipy"], best / d["scipy_instance_steps_per_s"])
    g, b = d["grad"], d["grad_batched"]
    assert_close(d["grad_over_forward_single"], g["grad_s"] / g["forward_s"])
    assert_close(d["grad_over_forward"], b["grad_s"] / b["forward_s"])
    assert (b["dies"], b["sequences"], b["instances"]) == (2, 1, 2)
    table = tiny.tables[0].rows
    assert [r[0] for r in table] == [1, 2]
    assert_close(
        table[1][6], d["by_instances"]["2"]["instance_steps_per_s"] / s["instance_steps_per_s"]
    )


def test_time_calls_counts_the_first_call_apart():
    calls = []
    first, run_s, reps, out = bench.time_calls(lambda: calls.append(len(calls)) or len(calls), 0.0)
    # One first call, then one timed call when no minimum run time is asked for.
    assert (reps, out, len(calls)) == (1, 2, 2) and first >= 0 and run_s >= 0


def test_configs_cap_the_work_of_big_batches():
    full = bench.Config.full()
    assert full.steps_for(10_000) == 2 and full.steps_for(1000) == 10
    assert (10_000, 2) in full.points() and (10, 1000) in full.points()
    assert len(full.points()) == len(set(full.points())) == 7  # (10, 10) is in both sweeps
    assert full.shard_instances % full.shard_devices == 0
    assert bench.Config.quick().shard_devices == 0  # quick leaves the child process out


def test_monte_carlo_is_each_die_run_alone(odometer, batch):
    key, u, poses = batch
    assert poses.shape == (2, 1, 3, 3)
    mismatch_keys, noise_keys = monte_carlo_keys(key, 2)
    alone = eqx.filter_jit(
        lambda km, kn: odometer.mismatch(key=km).run(u[0], DT, key=jax.random.fold_in(kn, 0))
    )
    for i in range(2):
        # Batched and single graphs compile to different kernels: rounding only (m, rad).
        assert_close(poses[i, 0], alone(mismatch_keys[i], noise_keys[i]).pose, rtol=0, atol=1e-12)
    # Noise and mismatch are on: the two dies differ from each other.
    assert float(np.max(np.abs(poses[0] - poses[1]))) > 1e-9


def test_monte_carlo_splits_mismatch_from_noise(odometer, batch):
    key, u, poses = batch
    mismatch_keys, noise_keys = monte_carlo_keys(key, 2)
    pairs = zip(jax.random.key_data(mismatch_keys), jax.random.key_data(noise_keys), strict=True)
    assert not any(np.array_equal(m, n) for m, n in pairs)  # two streams per die
    # Dies drawn by the caller from the mismatch keys run under the same noise.
    dies = bench.draw_dies(odometer, mismatch_keys)
    given = monte_carlo(odometer, u, DT, key=key, dies=dies)
    assert_close(given, poses, rtol=0, atol=1e-12)
    # The nominal die repeated: noise alone, one stream per die.
    nominal = jax.tree.map(lambda x: jnp.stack([x, x]), odometer)
    noise_only = monte_carlo(odometer, u, DT, key=key, dies=nominal)
    assert float(np.max(np.abs(noise_only[0] - noise_only[1]))) > 0.0


def test_monte_carlo_needs_one_die_count(odometer, batch):
    key, u, _ = batch
    with pytest.raises(ValueError, match="n_dies"):
        monte_carlo(odometer, u, DT, key=key)
    with pytest.raises(ValueError, match="n_dies"):
        monte_carlo(odometer, u, DT, key=key, n_dies=0)
    dies = bench.draw_dies(odometer, monte_carlo_keys(key, 2)[0])
    with pytest.raises(ValueError, match="leading axis"):
        monte_carlo(odometer, u, DT, key=key, n_dies=3, dies=dies)


def test_sharded_run_equals_unsharded_on_one_device(odometer, batch):
    key, u, poses = batch
    mesh = bench.device_mesh()
    sharded = sharded_monte_carlo(odometer, u, DT, key=key, n_dies=2, mesh=mesh)
    # The same per-die arithmetic on one device: equal to rounding (expected bit for bit).
    assert_close(sharded, poses, rtol=0, atol=1e-12)
    assert sharded.sharding.device_set == set(jax.devices())


def test_sharding_rejects_a_mesh_without_the_die_axis(odometer, batch):
    key, u, _ = batch
    mesh = Mesh(np.array(jax.devices()), ("x",))
    with pytest.raises(ValueError, match="'dies' axis"):
        sharded_monte_carlo(odometer, u, DT, key=key, n_dies=2, mesh=mesh)
    with pytest.raises(ValueError, match="multiple of devices"):
        bench.ShardedProbe(3, 2, DT, 0, devices=2)


@pytest.mark.slow  # a fresh interpreter that compiles the Monte Carlo twice: ~20-40 s
def test_two_forced_host_devices_give_the_unsharded_poses():
    d = bench.run_sharded_probe(4, 2, DT, 0, devices=2)
    assert d["devices_seen"] == 2 and d["output_devices"] == d["api_output_devices"] == 2
    # Each die's arithmetic is the same on either device: equal to rounding (m, rad).
    assert d["max_abs_diff"] <= 1e-12
    for r in (d["one_device"], d["all_devices"]):
        assert_close(r["instance_steps_per_s"], 4 * 2 / r["run_s"])
    assert_close(d["speedup"], d["one_device"]["run_s"] / d["all_devices"]["run_s"])
