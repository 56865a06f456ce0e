"""The odometry bench: the analog computer against the exact closed form (4.2).

``python -m benches --only odometry`` writes ``odometry.json`` / ``odometry.md`` / figures.
SNR = position full scale / RMS position error (the definition of :func:`position_snr`,
shared with the fixed-point twin), over random piecewise-constant command sequences.
"""

from dataclasses import dataclass

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from analog import fit, tune_shaper
from benches._report import BenchOutput, Table
from system import AnalogOdometer, odometry_closed_form, position_snr
from system._calibration import (
    calibrate_dies,
    compensate_residual,
    scaled_area,
    scaled_currents,
    scaled_energy,
    trim_die,
)
from system._montecarlo import command_sequences, monte_carlo, monte_carlo_keys

V_DD = 5.0  # V (thesis 6.3.1)
THESIS_BIAS_COUNT = 14  # Table 5.1
THESIS_ENERGY_J = (70e-12, 7e-9)  # 5.4.1, quoted
THESIS_SNR_ESTIMATE = 45.0  # 5.4.2, quoted (2.2 % over 5 stages)
THESIS_SNR_SPEC = 100.0


NEEDS = ("throughput",)  # its cost figures are the throughput bench's, from the same run


@dataclass(frozen=True)
class Config:
    n_sequences: int = 8  # random command sequences
    n_commands: int = 20  # commands per sequence
    dt: float = 0.5  # world s per command
    n_dies: int = 128  # mismatch Monte Carlo
    area_factors: tuple = (1, 16, 64, 256)
    energy_scales: tuple = (0.01, 0.1, 1.0)
    current_scales: tuple = (0.1, 1.0, 10.0)  # currents at fixed capacitance
    design_area: float = 64.0  # shaper/multiplier area factor of the design point
    substep_counts: tuple = (8, 16, 32)  # convergence of the time stepping
    calibration_dies: int = 4  # per-die gradient calibration of the design point (0: off)
    calibration_sequences: int = 4  # calibration commands, drawn apart from the test ones
    calibration_steps: int = 5
    tune_dies: int = 2  # noise draws of the end-to-end loss
    tune_steps: int = 10
    seed: int = 0

    @classmethod
    def full(cls):
        return cls()

    @classmethod
    def quick(cls):
        """CI-sized: few dies and short sequences; block-level tuning only (the end-to-end
        compile takes minutes)."""
        return cls(
            n_sequences=2,
            n_commands=10,
            n_dies=16,
            area_factors=(1,),
            energy_scales=(1.0,),
            current_scales=(10.0,),
            substep_counts=(8,),
            calibration_dies=0,
            tune_dies=1,
            tune_steps=0,
        )

    @classmethod
    def tiny(cls):
        return cls(
            n_sequences=2,
            n_commands=6,
            n_dies=4,
            area_factors=(1,),
            energy_scales=(1.0,),
            current_scales=(10.0,),
            substep_counts=(4,),
            calibration_dies=2,
            calibration_sequences=1,
            calibration_steps=1,
            tune_dies=1,
            tune_steps=0,
        )


@jax.jit
def snr_of(poses, refs):
    """SNR per die over all its sequences (errors pooled, full scale per sequence)."""
    per_seq = jax.vmap(jax.vmap(position_snr), in_axes=(0, None))(poses, refs)
    return 1.0 / jnp.sqrt(jnp.mean(1.0 / per_seq**2, axis=-1))


def _stats(snr):
    snr = np.asarray(snr)
    return {
        "p50": float(np.median(snr)),
        "p5": float(np.percentile(snr, 5)),
        "p95": float(np.percentile(snr, 95)),
        "mean": float(np.mean(snr)),
    }


def tuned_odometer(odometer, u, refs, dt, config, key):
    """Residual-compensated thresholds, shapers tuned at equal amplitude and power, then
    (``tune_steps`` > 0) an end-to-end L-BFGS descent through the whole computer of the
    shapers' tails and references and the x, y capacitors on the trajectory error of the
    nominal die under transient noise (fixed noise keys). Mismatch is left to the Monte
    Carlo: a random die error is not something one nominal design can tune away."""
    o = compensate_residual(odometer)
    o = eqx.tree_at(
        lambda m: (m.sine, m.cosine), o, (tune_shaper(o.sine).model, tune_shaper(o.cosine).model)
    )
    if config.tune_steps == 0:
        return o, None

    def loss(m):
        batch = jax.tree.map(lambda x: jnp.broadcast_to(x, (config.tune_dies, *jnp.shape(x))), m)
        err = monte_carlo(m, u, dt, key=key, dies=batch)[..., :2] - refs[None, :, :, :2]
        return jnp.mean(err**2) / jnp.mean(refs[..., :2] ** 2)

    def where(m):
        return (
            m.sine.pairs.i_bias,
            m.sine.v_ref,
            m.cosine.pairs.i_bias,
            m.cosine.v_ref,
            m.x.c_farad,
            m.y.c_farad,
        )

    q_sin, q_cos = 0.02 * o.sine.angle_map.v_per_turn, 0.02 * o.cosine.angle_map.v_per_turn
    scale = (
        "log",
        (o.sine.v_ref - q_sin, o.sine.v_ref + q_sin),
        "log",
        (o.cosine.v_ref - q_cos, o.cosine.v_ref + q_cos),
        "log",
        "log",
    )
    result = fit(o, loss, where, steps=config.tune_steps, scale=scale)
    return result.model, result


def test_commands(config):
    """The bench's random command sequences, (n_sequences, n_commands, 2): the first of
    four keys split from the seed (what other benches use to score on the same task)."""
    k_u = jax.random.split(jax.random.key(config.seed), 4)[0]
    return command_sequences(k_u, config.n_sequences, config.n_commands)


@eqx.filter_jit
def _trimmed_dies(nominal, keys):
    """Dies drawn from ``nominal`` and trimmed (:func:`system.trim_die`), one per key."""
    return jax.vmap(lambda k: trim_die(nominal.mismatch(key=k), nominal))(keys)


def calibrated_snr(design, u, refs, key, config):
    """Per-die gradient calibration (:func:`system.calibrate_dies`) of ``calibration_dies``
    trimmed dies of the Monte Carlo seeded ``key`` on their own calibration commands (not
    the test sequences), and their SNR on the test sequences before and after."""
    n = config.calibration_dies
    dies = _trimmed_dies(design, monte_carlo_keys(key, n)[0])
    u_cal = command_sequences(
        jax.random.key(config.seed + 1), config.calibration_sequences, config.n_commands
    )
    calibrated, result = calibrate_dies(dies, u_cal, config.dt, steps=config.calibration_steps)
    before = snr_of(monte_carlo(design, u, config.dt, key=key, dies=dies), refs)
    after = snr_of(monte_carlo(design, u, config.dt, key=key, dies=calibrated), refs)
    return {
        "dies": config.calibration_dies,
        "steps": config.calibration_steps,
        "calibration_sequences": config.calibration_sequences,
        "trimmed": _stats(before),
        "calibrated": _stats(after),
        "calibration_loss_history": result.history.tolist(),
    }


def step_convergence(odometer, u, config):
    """Max position and heading error of the noiseless circuit against the same circuit at
    8x the finest substep count: the time stepping's own error. Between resets the scheme
    is 4th order; a reset costs O(h) (its crossing is located exactly, but the x, y
    Simpson rule straddles the jump in V_theta), so with wraps the error is 1st order."""
    counts = sorted(config.substep_counts)
    fine = _poses(odometer.replace_substeps(8 * counts[-1]), u, config.dt)
    out = {
        "reference_substeps": 8 * counts[-1],
        "wraps": int(np.max(np.abs(fine[:, 2])) // (2 * np.pi)),
    }
    for n in counts:
        run = _poses(odometer.replace_substeps(n), u, config.dt)
        out[str(n)] = {
            "position_m": float(np.max(np.abs(run[:, :2] - fine[:, :2]))),
            "heading_rad": float(np.max(np.abs(run[:, 2] - fine[:, 2]))),
        }
    return out


@eqx.filter_jit  # one program per substep count, not the netlist's operations one by one
def _poses(odometer, u, dt):
    return odometer.simulate(u, dt).pose


def throughput_summary(measured):
    """The odometry computer's cost figures, as the throughput bench measured them in the
    same run (one measurement, one number): instance-steps (commands) per second of the
    batched simulation, compile apart, against scipy's solve_ivp on the same circuit
    equations; gradient over forward time for dies x sequences and for one sequence."""
    keys = (
        "instance_steps_per_s",
        "scipy_instance_steps_per_s",
        "ratio_vs_scipy",
        "grad_over_forward",
        "grad_over_forward_single",
    )
    return {
        **{k: measured[k] for k in keys},
        "grad_cost": {"batched": measured["grad_batched"], "single": measured["grad"]},
        "source": "throughput bench (results/throughput.json)",
    }


def run(config: Config, inputs) -> BenchOutput:
    """``inputs``: bench name -> {"config": ..., "data": ...} for every name in NEEDS."""
    if inputs is None or any(n not in inputs for n in NEEDS):
        raise ValueError(f"odometry needs the results of {NEEDS} from the same run")
    key = jax.random.key(config.seed)
    _, k_dies, k_tune, k_noise = jax.random.split(key, 4)
    u = test_commands(config)
    refs = jax.vmap(lambda uu: odometry_closed_form(uu, dt=config.dt))(u)
    thesis = AnalogOdometer.thesis()
    mismatch_keys, _ = monte_carlo_keys(k_dies, config.n_dies)

    def nominal(o):  # the nominal die alone, for a Monte Carlo over noise only
        return jax.tree.map(lambda x: x[None], o)

    def nominal_snr(o):
        poses = monte_carlo(o, u, config.dt, key=k_noise, dies=nominal(o))
        return float(snr_of(poses, refs)[0])

    def mc_snr(o, trim=False):
        dies = _trimmed_dies(o, mismatch_keys) if trim else None  # the same draws, trimmed
        poses = monte_carlo(o, u, config.dt, key=k_dies, n_dies=config.n_dies, dies=dies)
        return _stats(snr_of(poses, refs))

    tuned, tune_result = tuned_odometer(thesis, u, refs, config.dt, config, k_tune)
    snr = {
        "thesis": nominal_snr(thesis),
        "tuned": nominal_snr(tuned),
        "thesis_mismatch": mc_snr(thesis),
        "tuned_mismatch": mc_snr(tuned),
        "tuned_mismatch_trimmed": mc_snr(tuned, trim=True),
        "thesis_estimate_quoted": THESIS_SNR_ESTIMATE,
        "specification_quoted": THESIS_SNR_SPEC,
    }
    area = {
        str(f): {
            "thesis": mc_snr(scaled_area(thesis, f)),
            "tuned": mc_snr(scaled_area(tuned, f)),
            "tuned_trimmed": mc_snr(scaled_area(tuned, f), trim=True),
        }
        for f in config.area_factors
    }
    t_op = config.n_commands * config.dt / float(thesis.theta.tau_scale)
    design = scaled_area(tuned, config.design_area)
    snr["design_area_factor"] = config.design_area
    snr["design_mismatch_trimmed"] = mc_snr(design, trim=True)
    if config.calibration_dies:
        snr["design_calibrated"] = calibrated_snr(design, u, refs, k_dies, config)
    energy = {}
    for s in config.energy_scales:
        o = scaled_energy(design, s)
        energy[f"{s:g}"] = {
            "energy_j": float(o.energy_per_computation(V_DD, t_op)),
            "snr_nominal": nominal_snr(o),
            "snr_mismatch_trimmed": mc_snr(o, trim=True),
        }
    # A spin at full omega (2 rad/s for K dt s) wraps theta every pi s: the random
    # sequences above rarely wrap, so this is where the reset's fixed dead time shows.
    # Shaped like the test commands (every sequence the spin), so that it runs on the
    # nominal SNR's compiled program; sequence 0 is read.
    spin = jnp.broadcast_to(jnp.array([-1.0, 1.0]), u.shape)
    spin_ref = odometry_closed_form(spin[0], dt=config.dt)

    def spin_error(o):
        pose = monte_carlo(o, spin, config.dt, key=k_noise, dies=nominal(o))
        return float(jnp.abs(pose[0, 0, -1, 2] - spin_ref[-1, 2]))

    currents = {}
    for s in config.current_scales:
        o = scaled_currents(design, s)
        t = t_op / s
        currents[f"{s:g}"] = {
            "operation_time_s": t,
            "sum_bias_currents_a": float(jnp.sum(o.bias_currents())),
            "energy_j": float(o.energy_per_computation(V_DD, t)),
            "snr_nominal": nominal_snr(o),
            "snr_mismatch_trimmed": mc_snr(o, trim=True),
            "spin_heading_error_rad": spin_error(o),
        }
    bias = np.asarray(thesis.bias_currents())
    data = {
        "snr": snr,
        "snr_by_area_factor": area,
        "snr_by_energy_scale": energy,
        "snr_by_current_scale": currents,
        "step_convergence": step_convergence(tuned, u[0], config),
        "tuning": {
            "end_to_end_steps": config.tune_steps,
            "loss_history": [] if tune_result is None else tune_result.history.tolist(),
            "noise_draws": config.tune_dies,
        },
        "bias_currents": bias.tolist(),
        "bias_current_count": int(bias.size),
        "bias_currents_by_block": thesis.bias_current_table(),
        "thesis_bias_current_count_quoted": THESIS_BIAS_COUNT,
        "energy_j": {
            "min": float(thesis.energy_per_computation(V_DD, 10e-6)),
            "max": float(thesis.energy_per_computation(V_DD, 1e-3)),
            "this_run": float(thesis.energy_per_computation(V_DD, t_op)),
            "thesis_quoted": list(THESIS_ENERGY_J),
        },
        "operation_time_s": t_op,
        "throughput": throughput_summary(inputs["throughput"]["data"]),
    }
    return BenchOutput(
        data=data,
        tables=_tables(data),
        figures={
            "fig6_11": lambda p: _plot_fig611(p, thesis, tuned),
            "snr_energy": lambda p: _plot_energy(p, data),
        },
    )


def _tables(d):
    s = d["snr"]
    acc = Table(
        "Odometry SNR (position full scale / RMS error), random command sequences",
        ["design", "nominal die (noise)", "mismatch p50", "mismatch p5", "thesis"],
        [
            [
                "thesis blocks",
                s["thesis"],
                s["thesis_mismatch"]["p50"],
                s["thesis_mismatch"]["p5"],
                "45:1 estimate, 100:1 spec (quoted)",
            ],
            [
                "tuned",
                s["tuned"],
                s["tuned_mismatch"]["p50"],
                s["tuned_mismatch"]["p5"],
                "target 100:1",
            ],
            [
                "tuned, dies trimmed (motor map, shaper tails, multiplier offsets and gain)",
                "",
                s["tuned_mismatch_trimmed"]["p50"],
                s["tuned_mismatch_trimmed"]["p5"],
                "",
            ],
            [
                f"tuned, {s['design_area_factor']:g}x area, dies trimmed (thesis energy)",
                "",
                s["design_mismatch_trimmed"]["p50"],
                s["design_mismatch_trimmed"]["p5"],
                "target 100:1",
            ],
            *(
                [
                    [
                        f"the same, {c['dies']} dies after a per-die gradient calibration "
                        f"({c['steps']} L-BFGS steps; trimmed: p50 {c['trimmed']['p50']:.3g})",
                        "",
                        c["calibrated"]["p50"],
                        c["calibrated"]["p5"],
                        "",
                    ]
                    for c in [s["design_calibrated"]]
                ]
                if "design_calibrated" in s
                else []
            ),
        ],
    )
    area = Table(
        "SNR under mismatch vs shaper/multiplier device area (p50 over dies)",
        ["area factor", "thesis", "tuned", "tuned, trimmed", "tuned, trimmed p5"],
        [
            [
                f,
                v["thesis"]["p50"],
                v["tuned"]["p50"],
                v["tuned_trimmed"]["p50"],
                v["tuned_trimmed"]["p5"],
            ]
            for f, v in d["snr_by_area_factor"].items()
        ],
    )
    area_note = f"tuned design, {s['design_area_factor']:g}x shaper/multiplier area, dies trimmed"
    en = Table(
        f"Energy per odometry computation vs current and capacitor scale ({area_note})",
        ["scale", "energy (J)", "SNR nominal", "SNR mismatch p50", "SNR mismatch p5"],
        [
            [
                f,
                v["energy_j"],
                v["snr_nominal"],
                v["snr_mismatch_trimmed"]["p50"],
                v["snr_mismatch_trimmed"]["p5"],
            ]
            for f, v in d["snr_by_energy_scale"].items()
        ],
    )
    cur = Table(
        f"Currents scaled at fixed capacitance: operation time at equal energy ({area_note}; "
        "the spin: full omega for the whole sequence, nominal die with noise, where the "
        "reset's fixed 80 ns dead time costs more of a faster computation)",
        [
            "current scale",
            "sum of bias currents (A)",
            "operation time (s)",
            "energy (J)",
            "SNR nominal",
            "SNR mismatch p50",
            "heading error after the spin (rad)",
        ],
        [
            [
                f,
                v["sum_bias_currents_a"],
                v["operation_time_s"],
                v["energy_j"],
                v["snr_nominal"],
                v["snr_mismatch_trimmed"]["p50"],
                v["spin_heading_error_rad"],
            ]
            for f, v in d["snr_by_current_scale"].items()
        ],
    )
    conv = d["step_convergence"]
    steps = Table(
        f"Time-stepping error vs substeps per command (reference: {conv['reference_substeps']}"
        f" substeps; {conv['wraps']} full turns in the sequence; 4th order between resets, "
        "1st through one)",
        ["substeps", "max position error (m)", "max heading error (rad)"],
        [[n, v["position_m"], v["heading_rad"]] for n, v in conv.items() if isinstance(v, dict)],
    )
    e = d["energy_j"]
    t = d["throughput"]
    cost = Table(
        "Bias currents, energy and throughput",
        ["quantity", "computed", "thesis (quoted)"],
        [
            [
                "bias currents counted from the blocks",
                d["bias_current_count"],
                d["thesis_bias_current_count_quoted"],
            ],
            ["energy at 5 V, 10 us (J)", e["min"], THESIS_ENERGY_J[0]],
            ["energy at 5 V, 1 ms (J)", e["max"], THESIS_ENERGY_J[1]],
            ["instance-steps/s (JAX, batched)", t["instance_steps_per_s"], ""],
            ["instance-steps/s (scipy solve_ivp)", t["scipy_instance_steps_per_s"], ""],
            ["ratio vs scipy", t["ratio_vs_scipy"], "target >= 300"],
            [
                "grad / forward time, dies x sequences"
                + (
                    f" ({t['grad_cost']['batched']['instances']})" if t["grad_over_forward"] else ""
                ),
                t["grad_over_forward"],
                "target <= 3",
            ],
            ["grad / forward time, one sequence", t["grad_over_forward_single"], ""],
        ],
    )
    return [acc, area, en, cur, steps, cost]


def _plot_fig611(path, thesis, tuned):
    from matplotlib import pyplot as plt

    u = jnp.array([[0.5, 1.0]] * 30)  # v = 0.075 m/s, omega = 0.5 rad/s
    ideal = np.asarray(odometry_closed_form(u, dt=1.0))
    t = np.arange(31)
    fig, axes = plt.subplots(1, 3, figsize=(13, 4))
    for name, o, style in (("thesis", thesis, "-"), ("tuned", tuned, "--")):
        run = o.simulate(u, 1.0)
        pose = np.asarray(run.pose)
        for i in range(2):
            axes[i].plot(t, pose[:, i], style, label=f"analog, {name}")
        axes[2].plot(
            t, 2 * np.pi * (np.asarray(run.v_theta) - 2.0), style, label=f"{name}: 2π(V_θ - 2 V)"
        )
    for i, label in enumerate(("x (m)", "y (m)")):
        axes[i].plot(t, ideal[:, i], "k:", label="ideal (4.2)")
        axes[i].set_ylabel(label)
    # Theta only rises here, so the circuit's wrap (at +2 pi, back to 0) is a mod 2 pi.
    axes[2].plot(t, np.mod(ideal[:, 2], 2 * np.pi), "k:", label="ideal, mod 2π")
    axes[2].set_ylabel("theta node (rad)")
    for ax in axes:
        ax.set_xlabel("world time (s)")
        ax.legend(fontsize=7)
    fig.suptitle("Constant (v, ω): x, y sinusoids in quadrature, θ a wrapped ramp (Fig. 6.11)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def _plot_energy(path, d):
    from matplotlib import pyplot as plt

    rows = d["snr_by_energy_scale"]
    e = [v["energy_j"] for v in rows.values()]
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.loglog(e, [v["snr_nominal"] for v in rows.values()], "o-", label="nominal die (noise only)")
    ax.loglog(
        e,
        [v["snr_mismatch_trimmed"]["p50"] for v in rows.values()],
        "s-",
        label="mismatch p50, trimmed dies",
    )
    ax.axhline(THESIS_SNR_SPEC, color="k", ls=":", label="100:1 specification")
    ax.axhline(THESIS_SNR_ESTIMATE, color="grey", ls="--", label="45:1 thesis estimate")
    ax.set_xlabel("energy per odometry computation (J)")
    ax.set_ylabel("SNR")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
