"""The scaling and throughput bench: cost of the batched analog simulation (issue #6).

``python -m benches --only throughput`` writes ``throughput.json`` / ``throughput.md`` and a
log-log figure. A *step* is one command interval (``n_substeps`` circuit substeps); an
*instance* is one mismatched die with its own transient-noise key. Every cost is split into
compile time (tracing, lowering and XLA compilation, timed on its own) and run time (calls
of the compiled executable), and compared with scipy's ``solve_ivp`` on the same circuit
equations (:func:`system._reference.simulate_scipy`), measured in the same run.

The Monte Carlo scales out over every JAX device without new code: :func:`sharded_monte_carlo`
places the die axis on a one-axis :class:`jax.sharding.Mesh` over ``jax.devices()``. The bench
shows it on forced host devices by running itself in a child process
(``python -m benches.throughput --sharded-probe CONFIG_JSON``) whose ``XLA_FLAGS`` ask for
them before JAX starts.
"""

import argparse
import json
import operator
import os
import resource
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from benches._machine import exclusive
from benches._report import At, BenchOutput, Column, Each, Row, TableSpec, render
from robot import odometry_closed_form
from system import (
    AnalogOdometer,
    command_sequences,
    device_mesh,
    draw_dies,
    monte_carlo_keys,
    shard_dies,
    sharded_monte_carlo,
    simulate_dies,
    simulate_scipy,
)

PROBE_FLAG = "--sharded-probe"
READY = "compiled"  # what the probe child prints before it waits to time


@dataclass(frozen=True)
class Config:
    instances: tuple = (1, 10, 100, 1000, 10_000)  # dies in the instance sweep
    instance_steps: int = 10  # commands per die in the instance sweep ...
    max_instance_steps: int = 20_000  # ... fewer for big batches, so a point costs at most this
    steps: tuple = (10, 100, 1000)  # commands in the steps sweep
    steps_instances: int = 10  # dies in the steps sweep
    scipy_sequences: int = 2  # solve_ivp runs of instance_steps commands (nominal die)
    grad_steps: int = 20  # commands of the forward / gradient timings
    grad_dies: int = 16  # batched gradient timing: dies (own parameters each) ...
    grad_sequences: int = 8  # ... x command sequences, the workload of tuning
    shard_devices: int = 2  # forced host devices of the sharded probe; 0 skips it
    shard_instances: int = 1000  # dies of the sharded probe (a multiple of shard_devices)
    shard_steps: int = 10
    min_run_s: float = 0.2  # short calls are repeated until this much run time, s
    grad_min_run_s: float = 0.5  # forward + gradient pairs: until 2x this much (a ratio)
    compile_workers: int = 2  # executables compiled at once (one per core)
    dt: float = 0.5  # world s per command
    seed: int = 0

    @classmethod
    def full(cls):
        return cls()

    @classmethod
    def quick(cls):
        # Compiling dominates (~5 s of CPU per executable, whatever its size), so quick keeps
        # two Monte Carlo executables (its steps sweep is the one shared point) and leaves
        # the two-device child, with its own compiles, out.
        return cls(
            instances=(1, 1000),
            steps=(10,),
            steps_instances=1,
            scipy_sequences=1,
            shard_devices=0,
            min_run_s=0.1,
            grad_min_run_s=0.15,
        )

    @classmethod
    def tiny(cls):
        return cls(
            instances=(1, 2),
            instance_steps=2,
            steps=(2,),
            steps_instances=1,
            scipy_sequences=1,
            grad_steps=2,
            grad_dies=2,
            grad_sequences=1,
            shard_devices=0,
            min_run_s=0.0,
            grad_min_run_s=0.0,
        )

    def steps_for(self, instances):
        """Commands per die at a batch of ``instances`` in the instance sweep."""
        return max(1, min(self.instance_steps, self.max_instance_steps // instances))

    def points(self):
        """Every (instances, steps) the two sweeps measure, each once."""
        grid = {(n, self.steps_for(n)) for n in self.instances}
        return sorted(grid | {(self.steps_instances, k) for k in self.steps})


# -- timing -------------------------------------------------------------------------------


def _compiled_mc(dies, u, dt, keys):
    """(a no-argument call of :func:`simulate_dies`, the Monte Carlo's kernel, compiled for
    these inputs, compile s).

    Compiling ahead of time also fills ``simulate_dies``'s own cache, so a later call with
    inputs of the same shapes and shardings (e.g. :func:`sharded_monte_carlo`) reuses it."""
    t0 = time.perf_counter()
    executable = simulate_dies.lower(dies, u, dt, keys=keys).compile()
    return (lambda: executable(dies, u, dt, keys=keys)), time.perf_counter() - t0


def _compiled(fn, *args):
    """(executable, compile s): ``fn`` of arrays traced, lowered and compiled for ``args``."""
    t0 = time.perf_counter()
    executable = jax.jit(fn).lower(*args).compile()
    return executable, time.perf_counter() - t0


def time_calls(call, min_run_s=0.0):
    """(first call s, median s of the calls after it, how many, last result); calls after
    the first repeat until they add up to ``min_run_s``. The median, not the mean: on a
    shared machine a few calls are slowed by other work."""
    t0 = time.perf_counter()
    out = jax.block_until_ready(call())
    first = time.perf_counter() - t0
    times = []
    while not times or sum(times) < min_run_s:
        t0 = time.perf_counter()
        out = jax.block_until_ready(call())
        times.append(time.perf_counter() - t0)
    return first, float(np.median(times)), len(times), out


def _measure(call, compile_s, instances, steps, min_run_s):
    first, run_s, reps, out = time_calls(call, min_run_s)
    point = {
        "instances": instances,
        "steps": steps,
        "compile_s": compile_s,
        "first_call_s": first,
        "run_s": run_s,
        "reps": reps,
        "instance_steps_per_s": instances * steps / run_s,
    }
    return point, out


def _point_inputs(odometer, key, u, dt, points, dies=None):
    """Inputs of each (instances, steps) point: the first dies of one batch drawn once (so
    every point sees the same dies) and their noise keys, as :func:`monte_carlo_keys` gives
    them for ``key``, and the first commands of one sequence."""
    n_max = max(n for n, _ in points)
    mismatch_keys, noise_keys = monte_carlo_keys(key, n_max)
    dies = draw_dies(odometer, mismatch_keys) if dies is None else dies
    return {
        (n, k): (jax.tree.map(lambda x, n=n: x[:n], dies), u[:, :k], dt, noise_keys[:n])
        for n, k in points
    }


def scaling(odometer, key, u, dt, points, *, min_run_s=0.2, workers=2):
    """Cost of :func:`monte_carlo` (its simulation; the dies are drawn once, outside the
    timing) at each (instances, steps) of ``points``.

    Args:
        odometer: the nominal computer the dies are drawn from.
        key: the Monte Carlo's key (mismatch and noise, see :func:`monte_carlo_keys`).
        u: (1, K, 2) duty cycles, K >= max(steps); a point uses the first ``steps``.
        dt: world s per command.
        points: (instances, steps) pairs.
        min_run_s: short calls are repeated until this much run time, s.
        workers: executables compiled at once (threads; XLA compiles outside the GIL).

    Returns:
        {(instances, steps): {instances, steps, compile_s, first_call_s, run_s, reps,
        instance_steps_per_s}} (s and 1/s);
        every executable is compiled before any is timed, so runs see an idle machine.
    """
    return _measure_points(_build_points(odometer, key, u, dt, points, workers), min_run_s)


def _build_points(odometer, key, u, dt, points, workers=2, pool=None, dies=None):
    inputs = _point_inputs(odometer, key, u, dt, sorted(set(points)), dies)
    if pool is None:
        with ThreadPoolExecutor(workers) as own:
            jobs = {p: own.submit(_compiled_mc, *a) for p, a in inputs.items()}
            return {p: job.result() for p, job in jobs.items()}
    return {p: pool.submit(_compiled_mc, *a) for p, a in inputs.items()}


def _measure_points(built, min_run_s):
    built = {p: b.result() if hasattr(b, "result") else b for p, b in built.items()}
    return {p: _measure(*built[p], *p, min_run_s)[0] for p in sorted(built)}


def scipy_rate(odometer, u, dt):
    """Instance-steps/s of :func:`simulate_scipy` (nominal die, no noise) over the sequences
    of ``u`` (sequences, K, 2); the first sequence is also run once before, timed apart (it
    compiles the vector field)."""
    t0 = time.perf_counter()
    simulate_scipy(odometer, u[0], dt)
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    for seq in u:
        simulate_scipy(odometer, seq, dt)
    run_s = time.perf_counter() - t0
    return {
        "sequences": int(u.shape[0]),
        "steps": int(u.shape[1]),
        "first_call_s": first,
        "run_s": run_s,
        "instance_steps_per_s": int(u.shape[0]) * int(u.shape[1]) / run_s,
    }


def _build_grad(odometer, u, dt, pool):
    """Futures of the compiled loss and its gradient (see :func:`grad_cost`), and the
    parameters they take."""
    ref = odometry_closed_form(u, dt=dt)
    params, static = eqx.partition(odometer, eqx.is_array)

    def loss(p):
        return jnp.mean((eqx.combine(p, static).run(u, dt).pose - ref) ** 2)

    return pool.submit(_compiled, loss, params), pool.submit(_compiled, jax.grad(loss), params)


def _measure_grad(fwd_job, grad_job, odometer, steps, min_run_s):
    params = eqx.partition(odometer, eqx.is_array)[0]
    (fwd, fwd_compile), (grad, grad_compile) = fwd_job.result(), grad_job.result()
    calls = (lambda: fwd(params), lambda: grad(params))
    for call in calls:
        jax.block_until_ready(call())
    # Forward and gradient alternate, so a change of machine load hits both alike.
    times = ([], [])
    while not times[0] or sum(times[0]) + sum(times[1]) < 2 * min_run_s:
        for call, t in zip(calls, times, strict=True):
            t0 = time.perf_counter()
            jax.block_until_ready(call())
            t.append(time.perf_counter() - t0)
    t_fwd, t_grad = (float(np.median(t)) for t in times)
    return {
        "steps": steps,
        "forward_compile_s": fwd_compile,
        "grad_compile_s": grad_compile,
        "forward_s": t_fwd,
        "grad_s": t_grad,
        "reps": len(times[0]),
        "grad_over_forward": t_grad / t_fwd,
    }


def grad_cost(odometer, u, dt, *, min_run_s=0.2, workers=2):
    """Forward and reverse-mode cost of one trajectory loss: the mean squared pose error of
    the nominal, noiseless die against the closed form (4.2) over ``u`` (K, 2), and its
    gradient with respect to every parameter of the computer. Times in s, compile apart."""
    with ThreadPoolExecutor(workers) as pool:
        jobs = _build_grad(odometer, u, dt, pool)
        return _measure_grad(*jobs, odometer, int(u.shape[0]), min_run_s)


def _build_batched_grad(dies, u, dt, pool):
    """Futures of the compiled loss and gradient of :func:`batched_grad_cost`."""
    refs = jax.vmap(lambda uu: odometry_closed_form(uu, dt=dt))(u)
    params, static = eqx.partition(dies, eqx.is_array)

    def loss(p):
        def one(o):
            poses = jax.vmap(lambda uu: o.run(uu, dt).pose)(u)
            return jnp.mean((poses - refs) ** 2)

        return jnp.sum(jax.vmap(one)(eqx.combine(p, static)))

    return pool.submit(_compiled, loss, params), pool.submit(_compiled, jax.grad(loss), params)


def _batched_grad_data(jobs, dies, u, min_run_s):
    out = _measure_grad(*jobs, dies, int(u.shape[1]), min_run_s)
    n_dies = int(jax.tree.leaves(eqx.filter(dies, eqx.is_array))[0].shape[0])
    return {
        **out,
        "dies": n_dies,
        "sequences": int(u.shape[0]),
        "instances": n_dies * int(u.shape[0]),
    }


def batched_grad_cost(dies, u, dt, *, min_run_s=0.2, workers=2):
    """:func:`grad_cost` of the workload of calibration and tuning: the loss summed over a
    batch of dies (leading axis), each on every sequence of ``u`` (S, K, 2)."""
    with ThreadPoolExecutor(workers) as pool:
        jobs = _build_batched_grad(dies, u, dt, pool)
        return _batched_grad_data(jobs, dies, u, min_run_s)


# -- the sharded probe (a child process with forced host devices) -------------------------


def sharded_probe(instances, steps, dt, seed, min_run_s=0.0, ready=None):
    """The Monte Carlo on the first device and sharded over all devices of this process,
    timed (compile apart) and compared; ``ready()``, if given, is called between compiling
    and timing. Returns plain data (the child's JSON)."""
    odometer = AnalogOdometer.thesis()
    k_u, k_dies = jax.random.split(jax.random.key(seed))
    u = command_sequences(k_u, 1, steps)
    mesh = device_mesh()
    # Drawn exactly as sharded_monte_carlo draws them, so its call below is a cache hit.
    mismatch_keys, noise_keys = shard_dies(monte_carlo_keys(k_dies, instances), mesh)
    spread = (shard_dies(draw_dies(odometer, mismatch_keys), mesh), noise_keys)
    one = jax.device_put(spread, jax.devices()[0])
    with ThreadPoolExecutor(2) as pool:
        jobs = [pool.submit(_compiled_mc, d, u, dt, k) for d, k in (one, spread)]
        built = [j.result() for j in jobs]
    if ready is not None:
        ready()
    (r_one, p_one), (r_all, p_all) = (_measure(*b, instances, steps, min_run_s) for b in built)
    p_api = sharded_monte_carlo(odometer, u, dt, key=k_dies, n_dies=instances, mesh=mesh)
    p_one = np.asarray(p_one)
    diffs = [float(np.max(np.abs(np.asarray(p) - p_one))) for p in (p_all, p_api)]
    return {
        "devices_seen": len(jax.devices()),
        "devices": [str(d) for d in jax.devices()],
        "output_devices": len(p_all.sharding.device_set),
        "api_output_devices": len(p_api.sharding.device_set),
        "instances": instances,
        "steps": steps,
        "one_device": r_one,
        "all_devices": r_all,
        "speedup": r_one["run_s"] / r_all["run_s"],
        "max_abs_diff": max(diffs),
        "identical": bool(max(diffs) == 0.0),
    }


class ShardedProbe:
    """:func:`sharded_probe` in a fresh interpreter that sees ``devices`` forced host devices
    (``XLA_FLAGS=--xla_force_host_platform_device_count``, set before JAX starts).

    With ``handshake=True`` the child compiles, says so, and waits for :meth:`result` before
    timing, so its compiling can overlap other work while its timing runs alone."""

    def __init__(self, instances, steps, dt, seed, *, devices=2, min_run_s=0.0, handshake=False):
        if devices < 1 or instances % devices:
            raise ValueError(
                f"instances must be a multiple of devices >= 1; got {instances} and {devices}"
            )
        flags = os.environ.get("XLA_FLAGS", "")
        root = str(Path(__file__).resolve().parents[1])
        self.env = {
            **os.environ,
            "XLA_FLAGS": f"{flags} --xla_force_host_platform_device_count={devices}".strip(),
            "JAX_PLATFORMS": "cpu",
            "PYTHONPATH": os.pathsep.join(filter(None, (root, os.environ.get("PYTHONPATH")))),
        }
        spec = dict(instances=instances, steps=steps, dt=dt, seed=seed, min_run_s=min_run_s)
        self.handshake = handshake
        self._ready = not handshake
        self._stderr = tempfile.TemporaryFile(mode="w+")  # a pipe could fill and block it
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "benches.throughput", PROBE_FLAG, json.dumps(spec)]
            + (["--handshake"] if handshake else []),
            env=self.env,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=self._stderr,
            text=True,
        )

    def close(self):
        """Stop the child (if it still runs) and wait for it."""
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait()

    def _fail(self):
        self.close()
        self.proc.wait()
        self._stderr.seek(0)
        tail = self._stderr.read()[-3000:]
        raise RuntimeError(f"sharded probe failed ({self.proc.returncode}):\n{tail}")

    def wait_ready(self):
        """Block until the child has compiled (at once without handshake)."""
        if not self._ready:
            if self.proc.stdout.readline().strip() != READY:
                self._fail()
            self._ready = True

    def result(self, timeout_s=600):
        """Let the child time and return its data."""
        self.wait_ready()
        try:
            out, _ = self.proc.communicate("go\n" if self.handshake else None, timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self._fail()
        lines = out.strip().splitlines()
        if self.proc.returncode != 0 or not lines:
            self._fail()
        data = json.loads(lines[-1])
        data["xla_flags"] = self.env["XLA_FLAGS"]
        return data


def run_sharded_probe(instances, steps, dt, seed, *, devices=2, min_run_s=0.0):
    """:class:`ShardedProbe` start to end: the child's data (devices seen, rates, diff)."""
    return ShardedProbe(instances, steps, dt, seed, devices=devices, min_run_s=min_run_s).result()


# -- the bench ----------------------------------------------------------------------------


def _cpu_s():
    """(this process, its finished children) user + system CPU s so far."""
    return tuple(
        r.ru_utime + r.ru_stime
        for r in (
            resource.getrusage(resource.RUSAGE_SELF),
            resource.getrusage(resource.RUSAGE_CHILDREN),
        )
    )


def run(config: Config) -> BenchOutput:
    load_before, cpu_before = os.getloadavg()[0], _cpu_s()
    probe = (
        ShardedProbe(
            config.shard_instances,
            config.shard_steps,
            config.dt,
            config.seed,
            devices=config.shard_devices,
            min_run_s=config.min_run_s,
            handshake=True,  # it compiles while this process compiles, then times alone
        )
        if config.shard_devices
        else None
    )
    try:
        data, odometer = _run(config, probe)
    except BaseException:
        if probe is not None:
            probe.close()
        raise
    data["substeps_per_step"] = odometer.n_substeps
    data["devices"] = [str(d) for d in jax.devices()]
    data["cpu_count"] = os.cpu_count()
    # Wall times on a shared machine are only as good as its load; CPU time tells them apart.
    data["load_average_1min"] = [load_before, os.getloadavg()[0]]
    cpu_self, cpu_probe = np.subtract(_cpu_s(), cpu_before).tolist()
    data["cpu_s"] = {"self": cpu_self, "probe": cpu_probe}
    return BenchOutput(data=data, tables=_tables(data), figures={"cost": lambda p: _plot(p, data)})


def _run(config, probe):
    key = jax.random.key(config.seed)
    k_u, k_dies, k_scipy, k_grad = jax.random.split(key, 4)
    odometer = AnalogOdometer.thesis()
    points = config.points()
    n_dies = max(config.grad_dies, *(n for n, _ in points))
    mismatch_keys, _ = monte_carlo_keys(k_dies, n_dies)
    u = command_sequences(k_u, 1, max(k for _, k in points))
    u_grad = command_sequences(k_grad, config.grad_sequences, config.grad_steps)
    # One draw (one compiled program) serves the sweep and the gradient's dies.
    dies = draw_dies(odometer, mismatch_keys)
    grad_dies = jax.tree.map(lambda x: x[: config.grad_dies], dies)
    t0 = time.perf_counter()
    with ThreadPoolExecutor(config.compile_workers) as pool:
        # The gradients compile first: they need no die sweep, so they overlap its draw.
        grad_jobs = _build_grad(odometer, u_grad[0], config.dt, pool)
        batched_jobs = _build_batched_grad(grad_dies, u_grad, config.dt, pool)
        built = _build_points(odometer, k_dies, u, config.dt, points, pool=pool, dies=dies)
        for job in [*built.values(), *grad_jobs, *batched_jobs]:
            job.result()
    compile_phase_s = time.perf_counter() - t0
    # Compiling shares the cores with the other benches; timing does not.
    with exclusive():
        if probe is not None:
            probe.wait_ready()
        measured = _measure_points(built, config.min_run_s)
        data = {
            "by_instances": {str(n): measured[(n, config.steps_for(n))] for n in config.instances},
            "by_steps": {str(k): measured[(config.steps_instances, k)] for k in config.steps},
            "grad": _measure_grad(*grad_jobs, odometer, config.grad_steps, config.grad_min_run_s),
            "grad_batched": _batched_grad_data(
                batched_jobs, grad_dies, u_grad, config.grad_min_run_s
            ),
            # Compiles run side by side (beside the probe child's and other benches'), so one
            # compile's wall s is longer than alone; the phase is what a user waits for.
            "compile_phase_s": compile_phase_s,
            "compile_workers": config.compile_workers,
        }
        u_scipy = command_sequences(k_scipy, config.scipy_sequences, config.instance_steps)
        data["scipy"] = scipy_rate(odometer, u_scipy, config.dt)
        sharded = None if probe is None else probe.result()
    best = max(v["instance_steps_per_s"] for v in data["by_instances"].values())
    data["instance_steps_per_s"] = best
    data["scipy_instance_steps_per_s"] = data["scipy"]["instance_steps_per_s"]
    data["ratio_vs_scipy"] = best / data["scipy_instance_steps_per_s"]
    # The headline is the batched workload (what tuning and calibration run); one sequence
    # is beside it, where the backward loop's overhead weighs more.
    data["grad_over_forward"] = data["grad_batched"]["grad_over_forward"]
    data["grad_over_forward_single"] = data["grad"]["grad_over_forward"]
    data["sharded"] = sharded
    return data, odometer


_SWEEP_COLUMNS = (
    Column("instances", "instances"),
    Column("steps", "steps"),
    Column("compile (s)", "compile_s"),
    Column("first call (s)", "first_call_s"),
    Column("run (s)", "run_s"),
    Column("instance-steps/s", "instance_steps_per_s"),
    Column(
        "x scipy", ("instance_steps_per_s", "/scipy_instance_steps_per_s"), fmt=operator.truediv
    ),
)
INSTANCES_TABLE = TableSpec(
    "Monte Carlo cost vs instances (mismatched dies, noise on; "
    "a step is {substeps_per_step} substeps)",
    _SWEEP_COLUMNS,
    (Each("by_instances"),),
)
STEPS_TABLE = TableSpec("Monte Carlo cost vs steps", _SWEEP_COLUMNS, (Each("by_steps"),))
COST_TABLE = TableSpec(
    "JAX against scipy, gradient against forward",
    (Column("quantity"), Column("value")),
    (
        Row("instance-steps/s, JAX (best of the instance sweep)", At("instance_steps_per_s")),
        Row(
            "instance-steps/s, scipy solve_ivp ({scipy.sequences} x {scipy.steps})",
            At("scipy_instance_steps_per_s"),
        ),
        Row("ratio JAX / scipy", At("ratio_vs_scipy")),
        Row("forward s (one die, {grad.steps} steps)", At("grad.forward_s")),
        Row("gradient s (every parameter)", At("grad.grad_s")),
        Row("gradient / forward, one die", At("grad.grad_over_forward")),
        Row(
            "gradient / forward, {grad_batched.dies} dies x {grad_batched.sequences} sequences "
            "(target <= 3)",
            At("grad_batched.grad_over_forward"),
        ),
        Row("compile s, forward", At("grad.forward_compile_s")),
        Row("compile s, gradient", At("grad.grad_compile_s")),
        Row("compile phase s ({compile_workers} at once, wall)", At("compile_phase_s")),
    ),
)
SHARDED_TABLE = TableSpec(
    "Sharded Monte Carlo, {sharded.instances} dies x {sharded.steps} steps (forced host devices)",
    (
        Column("devices seen", "devices_seen"),
        Column("1 device (inst-steps/s)", "one_device.instance_steps_per_s"),
        Column("all devices", "all_devices.instance_steps_per_s"),
        Column("speed-up", "speedup"),
        Column("max |diff|", "max_abs_diff"),
    ),
    (Row(base="sharded"),),
    when="sharded.instances",  # the probe ran (configs may leave it out)
)


def _tables(d):
    return render([INSTANCES_TABLE, STEPS_TABLE, COST_TABLE, SHARDED_TABLE], d)


def _plot(path, d):
    from matplotlib import pyplot as plt

    scipy = d["scipy_instance_steps_per_s"]
    by_n, by_k = list(d["by_instances"].values()), list(d["by_steps"].values())
    k_ref = max(r["steps"] for r in by_n)  # big batches ran fewer steps: scale them to k_ref
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    panels = (
        (axes[0], by_n, "instances", "instances (dies)", [k_ref / r["steps"] for r in by_n]),
        (axes[1], by_k, "steps", "steps (commands)", [1.0] * len(by_k)),
    )
    for ax, rows, xkey, label, scale in panels:
        x = np.array([r[xkey] for r in rows], float)
        work = np.array([r["instances"] * r["steps"] for r in rows], float) * scale
        ax.loglog(x, np.array([r["run_s"] for r in rows]) * scale, "o-", label="JAX, compiled run")
        ax.loglog(x, work / scipy, "k:", label="scipy solve_ivp, at its measured rate")
        ax.loglog(x, [r["compile_s"] for r in rows], "s--", label="JAX, compile (once per shape)")
        ax.set_xlabel(label)
        ax.set_ylabel("s")
        ax.legend(fontsize=8)
    axes[0].set_title(f"cost of {k_ref} steps vs instances (fewer steps run, scaled)", fontsize=9)
    axes[1].set_title(f"cost vs steps, {by_k[0]['instances']} dies", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def _main(argv=None):
    parser = argparse.ArgumentParser(prog="python -m benches.throughput")
    parser.add_argument(PROBE_FLAG, dest="probe", metavar="SPEC_JSON", required=True)
    parser.add_argument("--handshake", action="store_true", help="wait for 'go' before timing")
    args = parser.parse_args(argv)

    def ready():
        print(READY, flush=True)
        sys.stdin.readline()

    data = sharded_probe(**json.loads(args.probe), ready=ready if args.handshake else None)
    print(json.dumps(data), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(_main())
