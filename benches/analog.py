"""The analog block bench: shaper fitting error, tuning, mismatch; multiplier accuracy.

``python -m benches --only analog`` writes ``analog.json`` / ``analog.md`` / figures.
All ``_rel`` values are fractions of full scale (the fitted amplitude for the shapers,
dI_1,max dI_2,max / I_x for the multiplier), not percent.
"""

from dataclasses import dataclass

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax

import analog
from analog import (
    CapacitorIntegrator,
    CosineShaper,
    GilbertMultiplier,
    ModulusReset,
    SineShaper,
    angle_grid,
    fitting_error,
    mismatch_errors,
    moscap_side_m,
    size_capacitance,
    trimmed_mismatch_errors,
    tune_shaper,
    tune_shaper_robust,
)
from benches import published
from benches._report import At, BenchOutput, Column, Each, Row, TableSpec, render

THREE_SIGMA = 100 * (1 - 0.0013499)  # one-sided 3-sigma percentile, 99.865 %
FIT_TARGET_RMS_REL, MISMATCH_TARGET_RMS_REL = published.SHAPER_FIT_WANTED.value
SHAPERS = ("sine_shaper", "cosine_shaper")


@dataclass(frozen=True)
class Config:
    tune_steps: int = 3000
    mc_draws: int = 2048
    robust_draws: int = 64
    robust_steps: int = 60
    robust_lbfgs: bool = True
    power_factors: tuple = (1.0, 1.5, 2.0, 3.0)
    area_factors: tuple = (1, 4, 16, 256, 4096)
    seed: int = 0

    @classmethod
    def full(cls):
        return cls()

    @classmethod
    def quick(cls):
        """CI-sized: shorter fits and Monte Carlos; tuning at the thesis's power only
        (each fit is its own compiled program)."""
        return cls(
            tune_steps=400,
            mc_draws=256,
            robust_draws=8,
            robust_steps=5,
            power_factors=(1.0,),
            area_factors=(1, 16),
        )

    @classmethod
    def tiny(cls):
        """For tests: the bench's code paths at the smallest sizes."""
        return cls(
            tune_steps=100,
            mc_draws=64,
            robust_draws=4,
            robust_steps=3,
            robust_lbfgs=False,
            power_factors=(1.0, 2.0),
            area_factors=(1, 64),
        )


def _percentiles(x):
    x = np.asarray(x)
    return {
        "rms_rel_p50": float(np.percentile(x, 50)),
        "rms_rel_p99": float(np.percentile(x, 99)),
        "rms_rel_3sigma": float(np.percentile(x, THREE_SIGMA)),
        "rms_rel_mean": float(np.mean(x)),
    }


def _error_dict(err):
    return {
        "rms_rel": float(err.rms_rel),
        "max_rel": float(err.max_rel),
        "amplitude_a": float(err.amplitude_a),
    }


def _shaper_params(s):
    return {
        "i_bias_a": np.asarray(s.pairs.i_bias).tolist(),
        "v_ref_v": np.asarray(s.v_ref).tolist(),
        "kappa": np.asarray(s.pairs.kappa).tolist(),
    }


def _scaled_area(shaper, factor):
    side = jnp.sqrt(factor)
    return shaper.replace(
        pairs=shaper.pairs.replace(w_m=shaper.pairs.w_m * side, l_m=shaper.pairs.l_m * side)
    )


def _design(shaper, result=None):
    """Nominal error, bias budget and inversion level of one design."""
    total = float(jnp.sum(shaper.bias_currents()))
    out = {
        **_error_dict(fitting_error(shaper)),
        "total_bias_a": total,
        "max_inversion_coefficient": float(jnp.max(shaper.pairs.inversion_coefficient())),
        "params": _shaper_params(shaper),
    }
    if result is not None:
        out["converged"] = result.converged
    return out


def shaper_section(cls, config, key):
    """Thesis design, tuning at equal amplitude and power (and at more power), mismatch
    Monte Carlo raw and after an ideal per-die trim, robust tuning, and device area."""
    thesis = cls.thesis()
    budget = float(jnp.sum(thesis.bias_currents()))
    by_power = {}
    for factor in config.power_factors:
        result = tune_shaper(thesis, steps=config.tune_steps, budget_a=factor * budget)
        by_power[f"{factor:g}"] = (result.model, _design(result.model, result))
    tuned = by_power["1"][0]
    met = [f for f, (_, d) in by_power.items() if d["rms_rel"] <= FIT_TARGET_RMS_REL]
    # The design that meets the 0.1 % target at the least power (else the most precise).
    best = by_power[min(met, key=float) if met else max(by_power, key=float)][0]
    k_mc, k_robust = jax.random.split(key)
    mc_keys = jax.random.split(k_mc, config.mc_draws)
    optimizer = None if config.robust_lbfgs else optax.adam(1e-3)
    robust = tune_shaper_robust(
        thesis,
        key=k_robust,
        n_draws=config.robust_draws,
        steps=config.robust_steps,
        optimizer=optimizer,
    ).model
    designs = {"thesis": thesis, "tuned": tuned, "tuned_target": best, "robust": robust}
    raw = {n: _percentiles(mismatch_errors(s, mc_keys).rms_rel) for n, s in designs.items()}
    trimmed = {
        n: _percentiles(trimmed_mismatch_errors(s, mc_keys).rms_rel) for n, s in designs.items()
    }
    # Mismatch falls as 1/sqrt(area): the sweep shows which area each design needs for
    # 1 % at 3 sigma, as fabricated and after an ideal per-die trim of its tail currents.
    cases = {
        "thesis": (thesis, mismatch_errors),
        "tuned_target": (best, mismatch_errors),
        "tuned_target_trimmed": (best, trimmed_mismatch_errors),
    }
    area = {name: {} for name in cases}
    for name, (design, errors) in cases.items():
        for factor in config.area_factors:
            errs = errors(_scaled_area(design, factor), mc_keys).rms_rel
            area[name][str(factor)] = _percentiles(errs)
    meets = {
        name: [
            f
            for f in config.area_factors
            if area[name][str(f)]["rms_rel_3sigma"] <= MISMATCH_TARGET_RMS_REL
        ]
        for name in area
    }
    return {
        "thesis": {
            **_design(thesis),
            "inversion_coefficient": float(thesis.pairs.inversion_coefficient()[0]),
        },
        "tuned": by_power["1"][1],
        "tuned_by_power_budget": {f: d for f, (_, d) in by_power.items()},
        "target_0p1pct_met_at_power_factor": min(met, key=float) if met else None,
        "robust": {**_design(robust), **raw["robust"]},
        "mismatch": {**raw["tuned"], "draws": config.mc_draws},
        "mismatch_by_design": raw,
        "trimmed_mismatch_by_design": trimmed,
        "area_sweep": {
            "device_side_m_at_factor_1": float(thesis.pairs.w_m[0]),
            "by_area_factor": area,
            "min_area_factor_for_1pct_3sigma": {n: min(m) if m else None for n, m in meets.items()},
        },
    }, {
        "thesis": thesis,
        "tuned": tuned,
        "robust": robust,
        "tuned_target": best,
    }


DI_1_A = np.linspace(*published.GILBERT_DI1_RANGE_A.value, 81)  # the multiplier sweep: input 1
DI_2_A = np.array(published.GILBERT_DI2_A.value)  # ... one curve per input 2
DI_MAX_A = published.GILBERT_DI1_RANGE_A.value[1]  # A, each input's full scale
THESIS_GILBERT_RMS_REL = published.GILBERT_WORST_RMS_REL.value


def _gilbert_curves(m):
    """RMS error / full scale of each di_2 curve of the multiplier's static map."""
    exact = DI_1_A[:, None] * DI_2_A[None, :] / 100e-9
    out = m(DI_1_A[:, None], DI_2_A[None, :])
    return jnp.sqrt(jnp.mean((out - exact) ** 2, axis=0)) / m.full_scale(DI_MAX_A, DI_MAX_A)


# A compiled program: evaluated eagerly, every operation would compile on its own.
_curve_rms = eqx.filter_jit(_gilbert_curves)


def _worst(m):
    return float(np.max(np.asarray(_curve_rms(m))))


@eqx.filter_jit
def _gilbert_monte_carlo(nominal, keys):
    """Dies drawn from ``keys``; each one's worst curve as drawn and after a one-point trim
    of its output offset at zero input (what a designer would calibrate: the remainder is
    gain error and input-offset feedthrough)."""
    draws = jax.vmap(lambda k: analog.mismatch(k, nominal))(keys)
    raw = jax.vmap(lambda m: jnp.max(_gilbert_curves(m)))(draws)
    trimmed = jax.vmap(
        lambda m: jnp.max(_gilbert_curves(m.replace(i_offset_out=m.i_offset_out - m(0.0, 0.0))))
    )(draws)
    return draws, raw, trimmed


def gilbert_section(config, key):
    nominal = GilbertMultiplier.thesis()
    ratios = np.array([1.0, 0.998, 0.995, 0.99, 0.98, 0.95])
    body = {f"{r:.3f}": _worst(nominal.replace(kappa_core=0.7 * r)) for r in ratios}
    # Which kappa ratio reproduces the thesis's error (the error is linear in 1 - r here).
    per_unit = body["0.990"] / 0.01
    draws, raw, trimmed = _gilbert_monte_carlo(nominal, jax.random.split(key, config.mc_draws))
    return {
        "thesis_sweep": {
            "worst_rms_rel": _worst(nominal),
            "rms_rel_by_di2": np.asarray(_curve_rms(nominal)).tolist(),
            "di2_a": DI_2_A.tolist(),
            "thesis_worst_rms_rel": THESIS_GILBERT_RMS_REL,
            "full_scale_a": float(nominal.full_scale(DI_MAX_A, DI_MAX_A)),
        },
        "body_effect": {
            "worst_rms_rel_by_kappa_ratio": body,
            "kappa_ratio_for_thesis_error": 1.0 - THESIS_GILBERT_RMS_REL / per_unit,
        },
        "mismatch": {
            "worst_rms_rel_p50": float(np.percentile(raw, 50)),
            "worst_rms_rel_p99": float(np.percentile(raw, 99)),
            "trimmed_worst_rms_rel_p50": float(np.percentile(trimmed, 50)),
            "trimmed_worst_rms_rel_p99": float(np.percentile(trimmed, 99)),
            "draws": config.mc_draws,
        },
    }, {"nominal": nominal, "draws": draws, "raw": np.asarray(raw)}


def integrator_section():
    integ = CapacitorIntegrator.thesis()
    reset = ModulusReset.thesis()
    # The thesis's sizing (6.1): 1 V per turn, 100 nA <-> 2π rad/s, tau_scale 1e5.
    i_fs = published.OMEGA_FULL_SCALE_A.value
    c = size_capacitance(
        i_fs,
        published.V_PER_TURN.value / (2 * np.pi),
        published.OMEGA_FULL_SCALE_RAD_S.value,
        published.TAU_SCALE.value,
    )
    side = moscap_side_m(c, analog.Process.thesis().c_density)
    rad_per_v = 2 * np.pi / float(reset.period_v)
    lost_v = i_fs * float(reset.spike_width_s) / float(integ.c_farad)
    return {
        "c_farad": float(c),
        "thesis_c_farad": published.INTEGRATOR_C_F.value,
        "moscap_side_m": float(side),
        "tau_scale": float(integ.tau_scale),
        "ktc_noise_rms_v": float(integ.ktc_noise_rms()),
        "reset": {
            "spike_width_s": float(reset.spike_width_s),
            "dead_time_world_s": float(integ.world_time(reset.spike_width_s)),
            "angle_lost_per_wrap_at_full_scale_rad": lost_v * rad_per_v,
            "residual_v": float(reset.v_residual),
            "angle_error_per_wrap_from_residual_rad": float(reset.v_residual) * rad_per_v,
        },
    }


def run(config: Config) -> BenchOutput:
    key = jax.random.key(config.seed)
    k_sine, k_cos, k_gilbert = jax.random.split(key, 3)
    sine, sine_models = shaper_section(SineShaper, config, k_sine)
    cosine, cos_models = shaper_section(CosineShaper, config, k_cos)
    gilbert, gilbert_models = gilbert_section(config, k_gilbert)
    data = {
        "sine_shaper": sine,
        "cosine_shaper": cosine,
        "gilbert": gilbert,
        "integrator": integrator_section(),
        "bias_currents_a": {
            "sine_shaper": np.asarray(SineShaper.thesis().bias_currents()).tolist(),
            "cosine_shaper": np.asarray(CosineShaper.thesis().bias_currents()).tolist(),
            "gilbert": np.asarray(GilbertMultiplier.thesis().bias_currents()).tolist(),
            "integrator": np.asarray(CapacitorIntegrator.thesis().bias_currents()).tolist(),
            "modulus_reset": np.asarray(ModulusReset.thesis().bias_currents()).tolist(),
        },
    }
    return BenchOutput(
        data=data,
        tables=_tables(data),
        figures={
            "shaper_fit": lambda p: _plot_shapers(p, sine_models, cos_models),
            "gilbert_error": lambda p: _plot_gilbert(p, gilbert_models),
        },
    )


_FIT = published.SHAPER_FIT_ERROR.value


def _shaper_rows(name):
    """The shaper table's rows of one block: nominal designs, then mismatch raw and trimmed."""
    raw = [
        Row(
            name,
            f"{design}, mismatch p50 / 3σ",
            At("rms_rel_p50"),
            At("rms_rel_3sigma"),
            f"target {MISMATCH_TARGET_RMS_REL:g} at 3σ" if design == "robust" else "",
            base=f"{name}.mismatch_by_design.{design}",
        )
        for design in ("thesis", "tuned", "robust")
    ]
    trimmed = [
        Row(
            name,
            f"{design}, trimmed dies p50 / 3σ",
            At("rms_rel_p50"),
            At("rms_rel_3sigma"),
            "",
            base=f"{name}.trimmed_mismatch_by_design.{design}",
        )
        for design in ("tuned", "tuned_target")
    ]
    return (
        Row(
            name,
            "thesis design",
            At("rms_rel"),
            At("max_rel"),
            f"{_FIT['rms_rel']:g} / {_FIT['max_rel']:g} circuit vs sine (quoted)",
            base=f"{name}.thesis",
        ),
        Row(
            name,
            "tuned, equal amplitude and power",
            At("rms_rel"),
            At("max_rel"),
            f"target {FIT_TARGET_RMS_REL:g} RMS",
            base=f"{name}.tuned",
        ),
        *raw,
        *trimmed,
    )


SHAPER_TABLE = TableSpec(
    "Shaper sine-fitting error (fractions of the fitted amplitude)",
    tuple(Column(c) for c in ("block", "design", "RMS (or p50)", "max (or 3σ)", "thesis / target")),
    tuple(row for name in SHAPERS for row in _shaper_rows(name)),
)
POWER_TABLE = TableSpec(
    "Tuned shaper at the thesis amplitude vs bias budget",
    (
        Column("block"),
        Column("budget (x thesis)", "@"),
        Column("total bias (nA)", "total_bias_a", fmt=lambda a: a * 1e9),
        Column("RMS", "rms_rel"),
        Column("max", "max_rel"),
        Column("max IC", "max_inversion_coefficient"),
    ),
    tuple(Each(f"{name}.tuned_by_power_budget", Row(name)) for name in SHAPERS),
)


def _side_um(factor, side_m):
    """W = L at an area factor, um (the side grows as the square root of the area)."""
    return f"{side_m * np.sqrt(float(factor)) * 1e6:.1f}"


def _area_rows(name):
    side = At(("@", f"/{name}.area_sweep.device_side_m_at_factor_1"), fmt=_side_um)
    return Each(f"{name}.area_sweep.by_area_factor", Each("", Row(name, "{@@}", At("@"), side)))


AREA_TABLE = TableSpec(
    "Shaper under mismatch vs device area (W = L of every pair device)",
    (
        Column("block"),
        Column("design"),
        Column("area factor"),
        Column("W = L (um)"),
        Column("RMS p50", "rms_rel_p50"),
        Column("RMS 3σ", "rms_rel_3sigma"),
    ),
    tuple(_area_rows(name) for name in SHAPERS),
)
GILBERT_TABLE = TableSpec(
    "Gilbert multiplier on the thesis sweep (dI1 ±20 nA, dI2 in {{0, ±10, ±20}} nA)",
    (Column("case"), Column("worst RMS / full scale"), Column("thesis")),
    (
        Row(
            "nominal (matched kappa)",
            At("worst_rms_rel"),
            "{thesis_worst_rms_rel:g} (quoted)",
            base="gilbert.thesis_sweep",
        ),
        Each(
            "gilbert.body_effect.worst_rms_rel_by_kappa_ratio",
            Row("kappa_core/kappa_in = {@}", At(""), ""),
            where=lambda ratio, _: ratio != "1.000",
        ),
        Row("mismatch p50 (raw)", At("worst_rms_rel_p50"), "", base="gilbert.mismatch"),
        Row("mismatch p99 (raw)", At("worst_rms_rel_p99"), "", base="gilbert.mismatch"),
        Row(
            "mismatch p50 (output offset trimmed)",
            At("trimmed_worst_rms_rel_p50"),
            "",
            base="gilbert.mismatch",
        ),
        Row(
            "mismatch p99 (output offset trimmed)",
            At("trimmed_worst_rms_rel_p99"),
            "",
            base="gilbert.mismatch",
        ),
    ),
)
INTEGRATOR_TABLE = TableSpec(
    "Integrator sizing (6.1) and modulus reset (6.2)",
    (Column("quantity"), Column("computed"), Column("thesis")),
    (
        Row(
            "C for 100 nA <-> 2π rad/s at τ_scale 1e5 (F)",
            At("c_farad"),
            At("thesis_c_farad"),
            base="integrator",
        ),
        Row(
            "MOSCAP side at 2400 aF/um² (m)",
            At("moscap_side_m"),
            published.MOSCAP_SIDE_M.value,
            base="integrator",
        ),
        Row("kT/C noise (V rms)", At("ktc_noise_rms_v"), "", base="integrator"),
        Row(
            "reset dead time, world time (s)",
            At("dead_time_world_s"),
            published.RESET_DEAD_TIME_WORLD_S.value,
            base="integrator.reset",
        ),
        Row(
            "angle lost per wrap at 100 nA (rad)",
            At("angle_lost_per_wrap_at_full_scale_rad"),
            "",
            base="integrator.reset",
        ),
        Row(
            "angle error per wrap from residual (rad)",
            At("angle_error_per_wrap_from_residual_rad"),
            f"{published.RESET_RESIDUAL_V.value * 1e3:g} mV residual",
            base="integrator.reset",
        ),
    ),
)


def _tables(d):
    return render([SHAPER_TABLE, POWER_TABLE, AREA_TABLE, GILBERT_TABLE, INTEGRATOR_TABLE], d)


def _plot_shapers(path, sine_models, cos_models):
    from matplotlib import pyplot as plt

    theta = np.asarray(angle_grid())
    fig, axes = plt.subplots(2, 2, figsize=(11, 7), sharex=True)
    for col, (models, label) in enumerate(((sine_models, "sine"), (cos_models, "cosine"))):
        for name, style in (
            ("thesis", "-"),
            ("tuned", "--"),
            ("tuned_target", "-."),
            ("robust", ":"),
        ):
            s = models[name]
            err = fitting_error(s)
            out = np.asarray(s.of_angle(theta)) / float(err.amplitude_a)
            axes[0, col].plot(
                theta, out, style, label=f"{name} (A = {float(err.amplitude_a) * 1e9:.1f} nA)"
            )
            axes[1, col].plot(theta, 100 * (out - np.asarray(s.target(theta))), style, label=name)
        axes[0, col].plot(
            theta,
            np.asarray(models["thesis"].target(theta)),
            "k",
            lw=0.6,
            label=f"{label} (reference)",
        )
        axes[0, col].set_title(f"{label} shaper, output / fitted amplitude")
        axes[1, col].set_ylabel("error (% of amplitude)")
        axes[1, col].set_xlabel("theta (rad)")
        axes[0, col].legend(fontsize=7)
        axes[1, col].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def _plot_gilbert(path, models):
    from matplotlib import pyplot as plt

    d1 = np.linspace(*published.GILBERT_DI1_RANGE_A.value, 81)
    d2 = d1
    nominal = models["nominal"]
    fs = float(nominal.full_scale(DI_MAX_A, DI_MAX_A))
    median = int(np.argsort(models["raw"])[len(models["raw"]) // 2])
    instance = jax.tree.map(lambda x: x[median], models["draws"])
    cases = [
        ("kappa_core/kappa_in = 0.99", nominal.replace(kappa_core=0.693)),
        ("median mismatch instance", instance),
    ]
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.5))
    for ax, (title, m) in zip(axes, cases, strict=True):
        err = (np.asarray(m(d1[:, None], d2[None, :])) - d1[:, None] * d2[None, :] / 100e-9) / fs
        im = ax.pcolormesh(d2 * 1e9, d1 * 1e9, 100 * err, shading="auto", cmap="RdBu_r")
        fig.colorbar(im, ax=ax, label="error (% of full scale)")
        ax.set_xlabel("dI_in2 (nA)")
        ax.set_ylabel("dI_in1 (nA)")
        ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
