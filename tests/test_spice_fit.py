"""Fitting behavioural blocks to sweeps: known parameters come back, SPICE is matched,
and a fit that does not converge or does not describe the data is refused."""

import shutil

import equinox as eqx
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import assert_close

from analog import CosineShaper, GilbertMultiplier, SineShaper
from analog.spice import (
    FitError,
    Knob,
    Sweep,
    default_knobs,
    fit_data,
    fit_sweep,
    simulate,
)
from analog.spice._fitting import TINY_CONDUCTANCE, _physical  # white-box: knob reparametrisation

requires_ngspice = pytest.mark.skipif(
    shutil.which("ngspice") is None,
    reason="ngspice is not installed (CI installs it; locally: apt-get install ngspice)",
)


def gilbert_sweep(mult, d1_max=30e-9):
    d1, d2 = np.meshgrid(np.linspace(-d1_max, d1_max, 31), np.linspace(-20e-9, 20e-9, 5))
    x = np.column_stack([d1.ravel(), d2.ravel()])
    return Sweep("gilbert", x, np.asarray(mult(x[:, 0], x[:, 1])))


def test_knob_maps_keep_parameters_valid():
    unit = Knob("kappa", None, "unit")
    assert_close(_physical(unit, jnp.asarray(0.7), 1.0), 0.7, rtol=1e-12)
    assert 0.0 < float(_physical(unit, jnp.asarray(0.7), 40.0)) <= 1.0
    positive = Knob("i", None, "positive")
    assert float(_physical(positive, jnp.asarray(1e-7), -50.0)) > 0.0
    early = Knob("va", None, "conductance", 1e-2)
    assert_close(_physical(early, jnp.asarray(jnp.inf), 1.0), 1.0 / TINY_CONDUCTANCE, rtol=1e-12)
    assert_close(_physical(early, jnp.asarray(jnp.inf), 2.0), 1.0 / (TINY_CONDUCTANCE + 1e-2))


def test_recovers_a_known_multiplier_from_its_own_curves():
    truth = GilbertMultiplier.thesis(i_x=120e-9, kappa_core=0.66, i_offset_out=5e-11)
    report = fit_data(gilbert_sweep(truth))
    p = report.params
    assert_close(p["i_x_a"], 120e-9, rtol=1e-4)
    assert_close(p["kappa_core"], 0.66, rtol=1e-4)
    # An output offset and a core-offset imbalance look nearly alike, and the offsets'
    # weak prior (0.1 % of full scale per prior width) shares the 50 pA between them.
    assert_close(report.after(0.0, 0.0), 5e-11, rtol=0.2)
    assert report.errors_after.rms_rel < 1e-3
    assert report.converged
    # The damped Newton steps never go uphill (the last entry is re-evaluated outside jit).
    assert np.all(np.diff(report.history) <= 1e-12 * report.history[:-1])


def test_non_convergence_is_refused_not_reported():
    truth = GilbertMultiplier.thesis(i_x=150e-9, kappa_core=0.6)
    with pytest.raises(FitError, match=r"did not converge in 3 steps.*is not a result"):
        fit_data(gilbert_sweep(truth), steps=3)


def test_data_the_model_cannot_describe_is_refused():
    rng = np.random.default_rng(1)
    v = np.linspace(1.5, 2.5, 60)
    noise = Sweep("diff_pair", v[:, None], 1e-8 * rng.standard_normal(60))
    with pytest.raises(FitError, match="does not describe this data"):
        fit_data(noise, v_ref=2.0, steps=60)


@pytest.mark.slow
@requires_ngspice
@pytest.mark.parametrize("cls", [SineShaper, CosineShaper])
def test_fits_the_transistor_level_shapers_to_spec(cls):
    shaper = cls.thesis()
    shaper = eqx.tree_at(lambda s: s.pairs.v_kappa_ref, shaper, shaper.v_ref)
    report = fit_sweep(shaper, simulate(shaper), steps=200)
    assert report.errors_after.rms_rel <= 0.01
    assert report.errors_after.max_rel <= 0.01
    assert len(report.params["i_bias_a"]) == shaper.n_pairs


def test_default_knobs_cover_the_issue_terms():
    names = {k.name for k in default_knobs(SineShaper.thesis())}
    assert names == {"i_bias_a", "kappa", "v_offset_v", "kappa_slope_per_v", "early_voltage_v"}
    assert "i_sink_a" in {k.name for k in default_knobs(CosineShaper.thesis())}
