"""The analog covariance computer of the hybrid EKF (thesis 7.4.1, eq. 7.1).

The six unique entries of P, in the order (xx, xy, xt, yy, yt, tt), are the voltages of six
capacitor nodes, V_ij = v_zero_ij + a_ij P_ij, and integrate Pdot = A P + P A' + Q entrywise:

    Pxx' = -2 vs Pxt + c^2 Mvv     Pxy' = vc Pxt - vs Pyt + s c Mvv    Pxt' = -vs Ptt + c Mvw
    Pyy' =  2 vc Pyt + s^2 Mvv     Pyt' = vc Ptt + s Mvw               Ptt' = Mww

(s, c = sin, cos theta; M = C Sigma_motor C'). The blocks, all from :mod:`analog`:

The wiring is :data:`NETLIST` (a :class:`system.Netlist` of vector signals: ``v_p`` the
six node voltages, taps select components), held as the computer's ``netlist`` field:

- A: its only nonzero entries, A13 = -v s and A23 = v c, are the odometer's own multiplier
  currents i_ydot and i_xdot, copied by ``fanout`` mirrors to six Gilbert multipliers
  (``mult_ap``: the six products {vs, vc} x {Pxt, Pyt, Ptt}, each used once; a junction
  sums them into the nodes' A P currents).
- The P entries that A multiplies (Pxt, Pyt, Ptt) become currents in ``transconductor``,
  three degenerated differential pairs against reference voltages ``v_ref_gm``.
- Q = B M B': B's entries are the shapers' cos and sin, so c^2, s c, s^2 are three more
  Gilbert multipliers (``mult_q``), c and s are the shaper currents themselves, and
  Mww is the constant current ``i_q33``.
- ``node_in``: per node, a mirror pair that scales the A P current and the Q current into
  the node (the signs are crossed wires); ``nodes``: six capacitor integrators.

Scales. Each entry gets its own volts per unit, a_ij = span_ij / P_fs,ij, with P_fs the
design full scale: p_pos for xx, yy, p_theta for tt, and sqrt(P_fs,ii P_fs,jj) for the
cross terms, since |P_ij| <= sqrt(P_ii P_jj) for any covariance: an off-diagonal node is in
range whenever its two diagonal nodes are. x and y share one scale because the heading is
arbitrary (the P ellipse turns with the robot); that also lets Pxy's two products sum on
one wire. The nodes only the ADC reads (xx, xy, yy) swing ``span_read`` volts; the nodes a
transconductor reads (xt, yt, tt) swing only ``span_gm`` volts, because a differential
pair is linear over a few U_T / kappa only (tanh compression 2.5 % at 50 mV, 9 % at 100 mV
for the degenerated pair). Each capacitor is sized (6.1) so the A P mirror ratio is the
entry's coefficient (2 or 1); the Q mirrors are then whatever ratio the noise level needs.

Time stepping. The node currents depend on theta(t) through the odometer's signals and on
each other only downwards (Ptt -> Pxt, Pyt -> Pxx, Pxy, Pyy: A is nilpotent of order 3),
so three sweeps of quadrature per step make every level consistent: each node is advanced
for the Simpson mean of its current over the step (the odometer's rule for x and y), and
its mid-step value (from the quadratic through the three samples) feeds the level below.
"""

from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

import analog
from analog import CapacitorIntegrator, DiffPair, GilbertMultiplier, ScaledSum, fitting_error
from analog._block import field_array
from analog._checks import check_finite, check_positive_finite, check_shape, concrete
from system._composite import Composite
from system._netlist import Bundle, Connection, Junction, Netlist, Node, tap

ENTRIES = ("xx", "xy", "xt", "yy", "yt", "tt")
DIAGONAL = np.array([True, False, False, True, False, True])

# Signal flow of (7.1) on the six entries (xx, xy, xt, yy, yt, tt), evaluated in order.
NETLIST = Netlist(
    inputs=("i_cos", "i_sin", "i_xdot", "i_ydot"),  # the odometer's currents
    parameters=("v_ref_gm", "i_q33"),
    nodes=(Node("v_p", "nodes", "i_node"),),
    entries=(
        # The entries A multiplies (xt, yt, tt) as currents.
        Connection("i_gm", "transconductor", (tap("v_p", 2, 4, 5), "v_ref_gm")),
        # A's entries v c (i_xdot) and v s (i_ydot), one mirrored copy per product.
        Connection("i_trig", "fanout", ("i_xdot", "i_ydot")),
        # Product k: copy k times its gm channel: vs Pxt, vc Pxt, vs Pyt, vs Ptt, vc Pyt, vc Ptt.
        Connection(
            "i_ap_cells", "mult_ap", ("i_trig", tap("i_gm", 0, 0, 1, 2, 1, 2)), cellwise=True
        ),
        # Each node's A P current: xx vs Pxt; xy vc Pxt - vs Pyt; xt vs Ptt; yy vc Pyt;
        # yt vc Ptt; tt none (A is nilpotent: Ptt' has no A P term).
        Junction(
            "i_ap",
            "i_ap_cells",
            (
                (1, 0, 0, 0, 0, 0),
                (0, 1, -1, 0, 0, 0),
                (0, 0, 0, 1, 0, 0),
                (0, 0, 0, 0, 1, 0),
                (0, 0, 0, 0, 0, 1),
                (0, 0, 0, 0, 0, 0),
            ),
        ),
        # Q = B M B': c^2, s c, s^2 from three multipliers; c and s are the shapers' own.
        Bundle("i_q_in1", ("i_cos", "i_sin", "i_sin")),
        Bundle("i_q_in2", ("i_cos", "i_cos", "i_sin")),
        Connection("i_q_cells", "mult_q", ("i_q_in1", "i_q_in2"), cellwise=True),
        Bundle(
            "i_q",
            (
                tap("i_q_cells", 0),
                tap("i_q_cells", 1),
                "i_cos",
                tap("i_q_cells", 2),
                "i_sin",
                "i_q33",
            ),
        ),
        # Per node, the mirror pair scaling the A P and the Q current into it.
        Connection("i_node", "node_in", ("i_ap", "i_q")),
    ),
)
GM_READ = NETLIST.connection("i_gm").inputs[0].index  # entries a transconductor reads
# Which of A's entries (0: i_xdot = v c, 1: i_ydot = v s) the fanout copies for product k:
# the one-hot rows of its mirror ratios.
AP_TRIG = (1, 0, 1, 1, 0, 0)
AP_COEFFICIENT = np.array([-2.0, 1.0, -1.0, 2.0, 1.0, 0.0])  # of the entry's A P term
DEVICE_M = 20e-6  # W = L of the covariance computer's matched devices (offsets ~ 1 mV)
SIMPSON = np.array([1.0, 4.0, 1.0]) / 6.0
FIRST_HALF = np.array([5.0, 8.0, -1.0]) / 24.0  # integral over [0, dt/2] of the quadratic, / dt


class CovarianceStep(NamedTuple):
    """One step: the six node voltages (V) and flags for this step."""

    v: jax.Array
    railed: jax.Array  # bool: a node hit a rail
    saturated: jax.Array  # bool: a multiplier input left its range


def full_scale(p_pos, p_theta):
    """Design full scale of each entry, (6,) in (m^2, m^2, m rad, m^2, m rad, rad^2)."""
    pp, pt = jnp.asarray(p_pos, float), jnp.asarray(p_theta, float)
    cross = jnp.sqrt(pp * pt)
    return jnp.stack([pp, pp, cross, pp, cross, pt])


class CovarianceComputer(Composite):
    """Six capacitor nodes integrating (7.1); parameters are its blocks' parameters.

    Attributes:
        fanout: mirrors copying (i_xdot, i_ydot) to the six A P multipliers, ratio (6, 2).
        transconductor: three degenerated pairs reading the xt, yt, tt nodes, A.
        v_ref_gm: the pairs' reference voltages, V (3,) (trimmable).
        mult_ap: six Gilbert multipliers, (trig copy) x (transconductor current).
        mult_q: three Gilbert multipliers, (cos, cos), (sin, cos), (sin, sin).
        i_q33: constant current standing for Mww, A.
        node_in: mirrors into each node, ratio (6, 2): (A P current, Q current).
        nodes: six capacitor integrators (fields of shape (6,)).
        v_zero: node voltage at P_ij = 0, V (6,).
        volts_per_unit: a_ij, V per unit of P_ij (6,).
        p_full_scale: the design full scale of each entry (6,); the converters' ranges.
        netlist: static; the wiring (:data:`NETLIST`).

    >>> import numpy as np
    >>> from system import AnalogOdometer
    >>> cov = CovarianceComputer.design(AnalogOdometer.thesis(), np.eye(2) * 1e-5, 5e-3, 0.1)
    >>> [round(float(a), 3) for a in cov.volts_per_unit]  # V per m^2, m rad, rad^2
    [400.0, 400.0, 4.472, 400.0, 4.472, 1.0]
    >>> round(float(cov.entries(cov.voltages(jnp.full(6, 1e-3)))[0]), 9)
    0.001
    """

    fanout: ScaledSum
    transconductor: DiffPair
    v_ref_gm: jax.Array = field_array()
    mult_ap: GilbertMultiplier = None
    mult_q: GilbertMultiplier = None
    i_q33: jax.Array = field_array(default=0.0)
    node_in: ScaledSum = None
    nodes: CapacitorIntegrator = None
    v_zero: jax.Array = field_array(default=2.5)
    volts_per_unit: jax.Array = field_array(default=1.0)
    p_full_scale: jax.Array = field_array(default=1.0)
    netlist: Netlist = eqx.field(static=True, default=NETLIST)

    def __check_init__(self):
        self.netlist.check_blocks(self)
        for name in ("v_zero", "volts_per_unit", "p_full_scale"):
            check_shape(name, getattr(self, name), (6,))
        check_shape("v_ref_gm", self.v_ref_gm, (3,))
        check_finite("v_zero", self.v_zero, "V")
        check_positive_finite("volts_per_unit", self.volts_per_unit, "V per unit of P")
        check_positive_finite("p_full_scale", self.p_full_scale, "units of P")
        q33 = concrete(self.i_q33)
        if q33 is not None and np.any(q33 < 0):
            raise ValueError(f"i_q33 must be >= 0 (A; it stands for Mww); got {q33}")

    # -- design ---------------------------------------------------------------------------

    @classmethod
    def design(
        cls,
        odometer,
        motor_noise,
        p_pos,
        p_theta,
        *,
        span_read=2.0,
        span_gm=0.1,
        i_gm=80e-9,
        c_tt=1e-12,
        device_m=DEVICE_M,
        q_scale=1.0,
    ):
        """Size the computer for an odometer and M = C Sigma_motor C'.

        Args:
            odometer: the :class:`system.AnalogOdometer` whose signals it uses.
            motor_noise: M, 2x2, ((m/s)^2 s, m rad/s^2 s; rad^2/s).
            p_pos, p_theta: full scale of the position (m^2) and heading (rad^2) variance.
            span_read: volts of full scale on the nodes only the ADC reads (xx, xy, yy).
            span_gm: volts of full scale on the nodes a transconductor reads (xt, yt, tt).
            i_gm: tail current of each transconductor pair, A.
            c_tt: the tt node's capacitance, F (it sets i_q33).
            device_m: W = L of the mirrors, pairs and multipliers, m.
            q_scale: Q is built as ``q_scale`` B M B' (> 1 covers model error the motor
                noise does not: a die's residual odometer error).
        """
        if not (np.isfinite(q_scale) and q_scale > 0):
            raise ValueError(f"q_scale must be a finite number > 0; got {q_scale}")
        m = np.asarray(motor_noise, dtype=float)
        if m.shape != (2, 2) or not np.all(np.isfinite(m)) or m[0, 0] < 0 or m[1, 1] < 0:
            raise ValueError(f"motor_noise must be a finite 2x2 PSD matrix; got {m}")
        for name, value in (("p_pos", p_pos), ("p_theta", p_theta)):
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a finite variance > 0; got {value}")
        for name, value in (("span_read", span_read), ("span_gm", span_gm)):
            if not (np.isfinite(value) and 0 < value <= 2.0):
                raise ValueError(f"{name} must be in (0, 2] V (the rails are 0-5 V); got {value}")
        p_fs = np.asarray(full_scale(p_pos, p_theta))
        span = np.where(np.isin(np.arange(6), GM_READ), span_gm, span_read)
        a = span / p_fs
        v_zero = np.where(DIAGONAL, 2.5 - span / 2, 2.5)  # diagonals are >= 0: use the span
        size = dict(w_m=device_m, l_m=device_m)
        pair = DiffPair.thesis(i_bias=jnp.full(3, i_gm), **size)
        mult_ap = _batched(GilbertMultiplier.thesis(**size), 6)
        mult_q = _batched(GilbertMultiplier.thesis(**size), 3)
        g = i_gm * float(pair.slope)  # small-signal A/V at the reference
        # World speed (m/s) per A of i_xdot, as the x node reads it.
        m_per_s_per_a = 1.0 / float(
            odometer.x.c_farad * odometer.x.tau_scale * odometer.volts_per_m
        )
        tau = float(odometer.x.tau_scale)
        i_x = float(mult_ap.i_x[0])
        # The gm channel each entry's A P term reads: xt for xx and xy, tt for xt, yt ...
        source = np.array([2, 2, 5, 4, 5, 5])
        c = g * a[source] / (tau * a * m_per_s_per_a * i_x)
        c[5] = c_tt
        amp_c = float(fitting_error(odometer.cosine).amplitude_a)
        amp_s = float(fitting_error(odometer.sine).amplitude_a)
        i_xq = float(mult_q.i_x[0])
        mvv, mvw, mww = q_scale * m[0, 0], q_scale * m[0, 1], q_scale * m[1, 1]
        # Q currents: node current = C tau a Q; the Q signal per unit of c^2, s c, c, ...
        per_unit = np.array(
            [amp_c**2 / i_xq, amp_s * amp_c / i_xq, amp_c, amp_s**2 / i_xq, amp_s, 1.0]
        )
        q_world = np.array([mvv, mvv, mvw, mvv, mvw, 0.0])
        q_ratio = c * tau * a * q_world / per_unit
        q_ratio[5] = 1.0
        node_ratio = np.stack([AP_COEFFICIENT, q_ratio], axis=-1)
        fan_ratio = np.zeros((6, 2))
        fan_ratio[np.arange(6), list(AP_TRIG)] = 1.0
        return cls(
            fanout=ScaledSum(ratio=fan_ratio, **size),
            transconductor=pair,
            v_ref_gm=v_zero[list(GM_READ)],
            mult_ap=mult_ap,
            mult_q=mult_q,
            i_q33=c_tt * tau * a[5] * mww,
            node_in=ScaledSum(ratio=node_ratio, **size),
            nodes=CapacitorIntegrator.thesis(
                c_farad=c, tau_scale=tau, i_bias_amp=np.full(6, 100e-9)
            ),
            v_zero=v_zero,
            volts_per_unit=a,
            p_full_scale=p_fs,
        )

    # -- reading and writing --------------------------------------------------------------

    def voltages(self, p6):
        """Node voltages (V) for P entries (6,)."""
        return self.v_zero + self.volts_per_unit * p6

    def entries(self, v6):
        """P entries (6,) the node voltages stand for, on the nominal scales."""
        return (v6 - self.v_zero) / self.volts_per_unit

    def channel_ranges(self):
        """(low, high) node voltages of each entry's converter channel, V (6,) each."""
        span = self.volts_per_unit * self.p_full_scale
        low = jnp.where(DIAGONAL, self.v_zero, self.v_zero - span)
        return low, self.v_zero + span

    # -- dynamics -------------------------------------------------------------------------

    def currents(self, v6, i_cos, i_sin, i_xdot, i_ydot):
        """Node currents (6,) in A at node voltages ``v6`` and the odometer's signals (A)."""
        given = {"v_p": v6, "i_cos": i_cos, "i_sin": i_sin, "i_xdot": i_xdot, "i_ydot": i_ydot}
        sig = self.netlist.evaluate(self, given)
        node = self.netlist.nodes[0]
        return sig[node.current], jnp.any(self.netlist.saturated(self, sig))

    def step(self, v6, signals, dt, *, key=None, normal=None):
        """Advance the nodes ``dt`` circuit seconds.

        ``signals``: (i_cos, i_sin, i_xdot, i_ydot), each (3,): the odometer's currents at
        the start, middle and end of the step (A). Noise from ``key``, or from ``normal``
        (six standard normals, one per node), or neither.
        """
        rate = jax.vmap(self.currents, in_axes=(0, 0, 0, 0, 0))
        traj = jnp.broadcast_to(v6, (3, 6))
        for sweep in range(3):
            i, sat = rate(traj, *signals)
            last = sweep == 2
            noisy = {"key": key, "normal": normal} if last else {}
            end = self.nodes.step(v6, SIMPSON @ i, dt, **noisy)
            if not last:
                mid = self.nodes.step(v6, FIRST_HALF @ i * 2.0, dt / 2).v
                traj = jnp.stack([v6, mid, end.v])
        return CovarianceStep(v=end.v, railed=jnp.any(end.railed), saturated=jnp.any(sat))

    # -- blocks ---------------------------------------------------------------------------

    def _cellwise(self):
        return frozenset(e.block for e in self.netlist.entries if getattr(e, "cellwise", False))

    def _own_bias_currents(self):
        return {"i_q33": self.i_q33}  # the Mww source

    def _own_mismatch(self, normals, process):
        """The Mww source as a weak-inversion current source of the pairs' devices."""
        area = jnp.mean(self.transconductor.w_m * self.transconductor.l_m)
        factor = process.current_factor(normals, (), area, 0.7, analog.ROOM_TEMPERATURE)
        return eqx.tree_at(lambda o: o.i_q33, self, self.i_q33 * factor)

    def trim(self):
        """Per-die calibration: each multiplier's output offset at zero input cancelled, each
        transconductor's reference moved to where its output is zero (one measurement
        each, with the nodes held at v_zero)."""
        out = self
        for name in ("mult_ap", "mult_q"):
            m = getattr(out, name)
            zero = jnp.zeros_like(m.i_x)
            offset = _cells(m, zero, zero)[0]
            out = eqx.tree_at(
                lambda o, n=name: getattr(o, n).i_offset_out, out, m.i_offset_out - offset
            )
        gm = out.transconductor
        return eqx.tree_at(lambda o: o.v_ref_gm, out, out.v_zero[jnp.array(GM_READ)] + gm.v_offset)


def _cells(mult, d1, d2):
    """Outputs and saturation flags of a batch of multipliers, cell i on inputs i (A)."""

    def one(m, a, b):
        return m(a, b), m.saturated(a, b)

    return jax.vmap(one)(mult, d1, d2)


def _batched(block, n):
    """``block`` with every array field broadcast to (n, ...) (n blocks in parallel)."""
    arrays, static = eqx.partition(block, eqx.is_array)
    arrays = jax.tree.map(lambda x: jnp.broadcast_to(x, (n, *jnp.shape(x))), arrays)
    return eqx.combine(arrays, static)
