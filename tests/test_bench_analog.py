"""The analog bench on its tiny configuration: it runs, and its numbers are the blocks'."""

import json

import jax
import numpy as np
import pytest
from conftest import assert_close

from analog import CosineShaper, GilbertMultiplier, SineShaper, fitting_error
from benches import analog as bench
from benches._report import lookup, write_outputs  # harness internals (benches has no public API)

REQUIRED_KEYS = [
    "sine_shaper.thesis.rms_rel",
    "sine_shaper.thesis.max_rel",
    "sine_shaper.tuned.rms_rel",
    "sine_shaper.tuned.max_rel",
    "sine_shaper.mismatch.rms_rel_p50",
    "sine_shaper.mismatch.rms_rel_p99",
    "gilbert.thesis_sweep.worst_rms_rel",
    "integrator.c_farad",
]


@pytest.fixture(scope="module")
def output():
    return bench.run(bench.Config.tiny())


def test_bench_has_the_documented_keys(output, tmp_path):
    paths = write_outputs("analog", output, tmp_path)
    data = json.loads((tmp_path / "analog.json").read_text())
    for key in REQUIRED_KEYS:
        assert isinstance(lookup(data, key), float), key
    assert {p.suffix for p in paths} == {".json", ".md", ".png"}
    assert "Shaper sine-fitting error" in (tmp_path / "analog.md").read_text()


def test_bench_numbers_agree_with_direct_computation(output):
    d = output.data
    err = fitting_error(SineShaper.thesis())
    assert_close(d["sine_shaper"]["thesis"]["rms_rel"], err.rms_rel, rtol=1e-12)
    assert_close(
        d["cosine_shaper"]["thesis"]["max_rel"],
        fitting_error(CosineShaper.thesis()).max_rel,
        rtol=1e-12,
    )
    assert d["sine_shaper"]["tuned"]["rms_rel"] < d["sine_shaper"]["thesis"]["rms_rel"]
    assert_close(d["integrator"]["c_farad"], 1e-12, rtol=1e-12)  # thesis (6.1)
    assert d["gilbert"]["thesis_sweep"]["worst_rms_rel"] < 1e-12  # matched cell: exact product
    # The error is linear in 1 - r for a small kappa ratio error r (tanh(r atanh a) ~ r a).
    body = d["gilbert"]["body_effect"]["worst_rms_rel_by_kappa_ratio"]
    assert_close(body["0.980"], 2 * body["0.990"], rtol=0.01)
    assert len(d["bias_currents_a"]["sine_shaper"]) == 5


def test_mismatch_percentiles_come_from_the_draws(output):
    d = output.data["sine_shaper"]
    p = d["mismatch"]
    assert p["rms_rel_p50"] <= p["rms_rel_p99"] <= p["rms_rel_3sigma"]
    # More area, less mismatch (Pelgrom): the 64x area shaper is about 8x better where the
    # nominal error is far below the mismatch error (the design tuned to the target).
    sweep = d["area_sweep"]["by_area_factor"]["tuned_target"]
    ratio = sweep["1"]["rms_rel_p50"] / sweep["64"]["rms_rel_p50"]
    assert 5.0 < ratio < 10.0


def test_gilbert_mismatch_is_reproducible():
    m = GilbertMultiplier.thesis()
    keys = jax.random.split(jax.random.key(3), 4)
    cfg = bench.Config.tiny()
    a, _ = bench.gilbert_section(cfg, jax.random.key(3))
    b, _ = bench.gilbert_section(cfg, jax.random.key(3))
    assert a == b
    assert np.all(np.isfinite([m(1e-9, 1e-9) for _ in keys]))
