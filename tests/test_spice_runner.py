"""The ngspice runner: sweeps that obey circuit physics, and every failure named.

Tests that simulate need ngspice (CI installs it); without it they skip, saying so.
"""

import dataclasses
import shutil
import subprocess

import numpy as np
import pytest
from conftest import assert_close

from analog import CosineShaper, DiffPair, GilbertMultiplier, SineShaper, thermal_voltage
from analog.spice import (
    MODEL_CARD,
    NETLIST_DIR,
    NgspiceNotFound,
    SpiceConvergenceError,
    SpiceError,
    SpiceRunError,
    find_ngspice,
    netlist_for,
    read_csv,
    run_netlist,
    simulate,
)

requires_ngspice = pytest.mark.skipif(
    shutil.which("ngspice") is None,
    reason="ngspice is not installed (CI installs it; locally: apt-get install ngspice)",
)
U_T = float(thermal_voltage(300.0))


def centre_slope(sweep, v0):
    v, i = sweep.inputs[:, 0], sweep.output_a
    k = int(np.argmin(np.abs(v - v0)))
    return (i[k + 1] - i[k - 1]) / (v[k + 1] - v[k - 1])


def test_missing_ngspice_is_named_with_the_fix():
    with pytest.raises(NgspiceNotFound, match=r"ngspice was not found.*apt-get install ngspice"):
        find_ngspice("/nonexistent/ngspice")
    with pytest.raises(SpiceError):  # the family callers catch
        simulate(DiffPair.thesis(), ngspice="no-such-ngspice-here")


@requires_ngspice
def test_pair_is_odd_and_saturates_at_the_tail_current():
    pair = DiffPair.thesis(degenerated=False)
    sweep = simulate(pair)  # V+ over 2 +- 0.3 V, V- = 2 V
    i = sweep.output_a
    assert sweep.inputs.shape == (401, 1)
    assert_close(sweep.inputs[[0, -1], 0], [1.7, 2.3], rtol=1e-12)
    # A matched pair is odd about V+ = V- up to the devices' output conductance: V- stays
    # at 2 V while V+ moves, so the common mode (and every V_ds) differs at +-x (~1e-4).
    assert_close(i, -i[::-1], atol=1e-3 * 100e-9, what="odd symmetry")
    assert abs(i[200]) < 1e-6 * 100e-9
    assert 0.97 * 100e-9 < i[-1] < 100e-9  # tanh(>= 2.5) of the whole tail, never more
    assert np.all(np.diff(i) > 0)


@requires_ngspice
def test_weak_inversion_gain_plain_and_degenerated():
    """Deep in weak inversion (1 nA) the plain pair's gain is the card's kappa (n = 1.43,
    kappa = 0.70), and degeneration lowers it to about kappa^2/(1 + kappa) (6.3)."""
    sweep = (1.99, 2.01, 5e-4)
    plain = simulate(DiffPair.thesis(degenerated=False, i_bias=1e-9), sweep=sweep)
    deg = simulate(DiffPair.thesis(i_bias=1e-9), sweep=sweep)
    kappa = 2 * U_T * centre_slope(plain, 2.0) / 1e-9
    kappa_deg = 2 * U_T * centre_slope(deg, 2.0) / 1e-9
    assert_close(kappa, 0.7, rtol=0.1, what="card's weak-inversion kappa")
    # (6.3) is bulk-referenced; BSIM3's slope factor falls with the input device's V_sb,
    # which puts the gain ~15 % above it (the thesis: the map holds only approximately).
    assert_close(kappa_deg, kappa**2 / (1 + kappa), rtol=0.2, what="(6.3)")


@requires_ngspice
def test_mismatch_offset_moves_the_zero_crossing():
    sweep = simulate(DiffPair.thesis(v_offset=10e-3))
    v, i = sweep.inputs[:, 0], sweep.output_a
    crossing = np.interp(0.0, i, v)
    assert_close(crossing, 2.0 - 10e-3, atol=1e-4)  # psi(V+ + v_offset) = psi(V-)


@requires_ngspice
@pytest.mark.parametrize("cls", [SineShaper, CosineShaper])
def test_shaper_is_the_signed_sum_of_its_pairs(cls):
    """Independent pairs on held outputs superpose: the shaper's sweep is the sum of each
    pair simulated alone (at its reference), signed, less the sink."""
    shaper = cls.thesis()
    sweep = simulate(shaper)
    total = -float(shaper.i_sink) * np.ones(len(sweep))
    for k, (sign, ref) in enumerate(zip(shaper.signs, np.asarray(shaper.v_ref), strict=True)):
        pair = DiffPair.thesis(i_bias=float(shaper.pairs.i_bias[k]))
        alone = simulate(pair, v_minus=float(ref), sweep=(1.0, 3.0, 0.005))
        assert_close(alone.inputs, sweep.inputs, rtol=1e-12)
        total += sign * alone.output_a
    assert_close(sweep.output_a, total, atol=1e-6 * 100e-9)
    assert set(sweep.probes) == {f"v(cs{k})" for k in range(shaper.n_pairs)}


@requires_ngspice
def test_gilbert_cell_multiplies():
    mult = GilbertMultiplier.thesis()
    sweep = simulate(mult)
    d1, d2 = sweep.inputs[:, 0], sweep.inputs[:, 1]
    out = sweep.output_a
    assert sweep.inputs.shape == (405, 2)
    assert sorted(np.unique(np.round(d2 * 1e9, 6))) == [-20, -10, 0, 10, 20]
    full = 20e-9 * 20e-9 / 100e-9
    zero = (d1 == 0) | (d2 == 0)
    assert np.max(np.abs(out[zero])) < 1e-3 * full  # no output without both inputs
    assert out[(d1 == 20e-9) & (d2 == 20e-9)][0] > 0.95 * full  # four-quadrant sign
    assert_close(out, d1 * d2 / 100e-9, atol=0.02 * full, what="translinear product")


@requires_ngspice
def test_netlist_errors_and_non_convergence_are_named():
    net = netlist_for(DiffPair.thesis())
    looped = dataclasses.replace(net, elements=(*net.elements, "Vclash vin 0 dc 1.5"))
    with pytest.raises(SpiceConvergenceError, match="ngspice did not converge"):
        run_netlist(looped)  # two sources force one node: no operating point exists
    broken = dataclasses.replace(net, elements=(*net.elements, "Mx a b c d nosuchmodel w=1u l=1u"))
    with pytest.raises(SpiceRunError, match="ngspice"):
        run_netlist(broken)


@requires_ngspice
def test_keep_dir_keeps_the_deck_and_csv_round_trips(tmp_path):
    sweep = simulate(GilbertMultiplier.thesis(), keep_dir=tmp_path / "run")
    assert {p.name for p in (tmp_path / "run").iterdir()} == {
        "gilbert.cir",
        "gilbert.dat",
        "gilbert.log",
        "generic05.lib",
    }
    back = read_csv(sweep.to_csv(tmp_path / "g.csv"), "gilbert")
    assert_close(back.inputs, sweep.inputs, rtol=1e-11)
    assert_close(back.output_a, sweep.output_a, rtol=1e-11)


@requires_ngspice
def test_kept_netlist_runs_on_its_own(tmp_path):
    proc = subprocess.run(
        ["ngspice", "-b", "-n", str(NETLIST_DIR / "diff_pair_degenerated.cir")],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        check=True,
        timeout=60,
    )
    assert "error" not in (proc.stdout + proc.stderr).lower()
    table = np.loadtxt(tmp_path / "diff_pair_degenerated.dat", skiprows=1)
    assert table.shape == (401, 5)  # the sweep scale, v(vin), i(Vmp), i(Vmn), v(cs0)


@requires_ngspice
def test_written_netlist_runs_from_anywhere(tmp_path):
    deck = netlist_for(SineShaper.thesis()).write(tmp_path / "shaper.cir")
    assert f".include {MODEL_CARD.resolve().as_posix()}" in deck.read_text()
    subprocess.run(
        ["ngspice", "-b", "-n", deck.name],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        check=True,
        timeout=60,
    )
    assert np.loadtxt(tmp_path / "shaper.dat", skiprows=1).shape == (401, 9)
