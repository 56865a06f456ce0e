"""The netlist as data: validated at construction, walked by the composites, and a wiring
change is a table change (the odometer rewired gives the trajectory the new wiring
computes)."""

import jax.numpy as jnp
import numpy as np
import pytest
from conftest import assert_close

import robot
import system
from system import Bundle, Connection, Junction, Netlist, Node, tap

DT = 0.5  # world s per command


def _small(**changes):
    parts = {
        "inputs": ("a",),
        "entries": (Connection("b", "amp", ("a",)), Connection("c", "amp", ("b",))),
        "nodes": (Node("v", "cap", "c"),),
    }
    return Netlist(**{**parts, **changes})


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        (
            {"entries": (Connection("b", "amp", ("a",)), Connection("b", "amp", ("a",)))},
            "'b' is driven twice",
        ),
        ({"inputs": ("a", "v")}, "'v' is driven twice"),
        (
            {"entries": (Connection("c", "amp", ("b",)), Connection("b", "amp", ("a",)))},
            "'c' reads 'b', which nothing drives before it",
        ),
        ({"entries": (Connection("b", "amp", ("x",)),)}, "'b' reads 'x'"),
        ({"nodes": (Node("v", "cap", "missing"),)}, "integrates 'missing'"),
        (
            {"entries": (Connection("b", "amp", ("a",)), Junction("c", "b", ((2,),)))},
            "rows of -1, 0, 1",
        ),
    ],
)
def test_a_netlist_refuses_what_no_circuit_can_be(changes, match):
    with pytest.raises(ValueError, match=match):
        _small(**changes)


def test_what_a_netlist_implies():
    net = _small()
    assert net.blocks == ("amp", "cap")
    assert net.signals_from(("a",)) == ("b", "c")
    assert net.depends_on("c") == {"a", "b"}
    assert net.node("v").integrator == "cap"
    assert hash(net) == hash(_small())  # a static field: equal tables, one compiled program


def test_taps_bundles_and_junctions_are_wires():
    class Gain:
        def __call__(self, x):
            return 2.0 * x

    class Host:
        gain = Gain()

    net = Netlist(
        inputs=("x",),
        entries=(
            Connection("y", "gain", ("x",)),
            Bundle("z", (tap("y", 2), "x", tap("y", 0))),  # one index: a scalar wire
            Junction("w", "z", ((1, -1, 0), (0, 1, 1))),
            Connection("t", "gain", (tap("z", 0, 2),)),
        ),
        nodes=(),
    )
    sig = net.evaluate(Host(), {"x": jnp.array([1.0, 2.0, 3.0])})
    assert_close(sig["z"], [[6.0, 1.0, 2.0], [6.0, 2.0, 2.0], [6.0, 3.0, 2.0]], rtol=0)
    assert_close(sig["w"], [[5.0, 3.0], [4.0, 4.0], [3.0, 5.0]], rtol=0)
    assert_close(sig["t"], [[12.0, 4.0], [12.0, 4.0], [12.0, 4.0]], rtol=0)


def test_a_missing_input_is_an_error_not_a_skip():
    odo = system.AnalogOdometer.thesis()
    with pytest.raises(ValueError, match="needs"):
        odo.evaluate({"u_left": jnp.ones(2), "u_right": jnp.ones(2)})  # no v_theta
    drive = odo.evaluate({"u_left": 1.0, "u_right": 1.0}, only=odo.drive_signals)
    assert set(odo.drive_signals) <= set(drive)


def test_the_odometer_derives_its_stages_from_the_table():
    odo = system.AnalogOdometer.thesis()
    assert odo.drive_signals == ("i_left", "i_right", "i_v", "i_omega")
    assert set(odo.blocks) == set(system.NETLIST.blocks)
    loop = system.NETLIST.replace(
        system.NETLIST.connection("i_cos"), Connection("i_cos", "cosine", ("v_x",))
    )
    with pytest.raises(ValueError, match="depends on a position node"):
        odo.replace(netlist=loop)


def test_a_netlist_naming_a_block_the_computer_lacks_is_refused():
    odo = system.AnalogOdometer.thesis()
    net = system.NETLIST
    typo = net.replace(net.connection("i_sin"), Connection("i_sin", "sinus", ("v_theta",)))
    with pytest.raises(ValueError, match="names block 'sinus'"):
        odo.replace(netlist=typo)


def test_swapping_the_shapers_into_the_multipliers_swaps_x_and_y():
    """mult_x fed by the sine and mult_y by the cosine compute xdot = v sin(theta),
    ydot = v cos(theta): the path mirrored in the line y = x (about the start), exactly what
    the closed form gives with x and y exchanged. The shapers' amplitudes differ by a few
    per cent, within the computer's own error against the ideal."""
    odo = system.AnalogOdometer.thesis()
    net = system.NETLIST
    swapped = net.replace(
        net.connection("i_xdot"), Connection("i_xdot", "mult_x", ("i_sin", "i_v"))
    )
    swapped = swapped.replace(
        swapped.connection("i_ydot"), Connection("i_ydot", "mult_y", ("i_cos", "i_v"))
    )
    rewired = odo.replace(netlist=swapped)
    u = jnp.array([[1.0, 1.0], [0.2, 0.9], [0.6, 0.3], [-0.4, 0.4], [1.0, 0.8]])
    ideal = robot.odometry_closed_form(u, dt=DT)
    got = rewired.run(u, DT).pose
    want = ideal[:, [1, 0, 2]]
    plain = odo.run(u, DT).pose
    # The rewired computer is as close to the mirrored path as the original is to its own.
    error_plain = float(jnp.max(jnp.abs(plain[:, :2] - ideal[:, :2])))
    error_swapped = float(jnp.max(jnp.abs(got[:, :2] - want[:, :2])))
    assert error_swapped < 2 * error_plain + 1e-4
    assert float(jnp.max(jnp.abs(got[:, :2] - plain[:, :2]))) > 10 * error_plain  # it moved
    assert np.array_equal(np.asarray(got[:, 2]), np.asarray(plain[:, 2]))  # heading unchanged
