"""The analog odometry computer: the thesis blocks wired as Fig. 5.3 (5.3.2, 6.5-6.6).

It solves the unicycle equations (4.1) in continuous time, tau_scale faster than the
world. The wiring is declared once, in :data:`NETLIST` (which block computes which signal
from which) and :data:`INTEGRATION_NODES` (which capacitor integrates which current); the
simulator walks those tables, so the computer is visibly its blocks, not a re-derivation.

Time stepping (circuit time, commands piecewise constant): each command interval is cut
into ``n_substeps`` steps of h. Commands are simulated in blocks of up to
:data:`BLOCK_COMMANDS`, each block in three vectorised stages
(:meth:`AnalogOdometer._commands`). Over a command the theta node gets a constant
current, so :meth:`ModulusReset.step_exact` carries its state from command to command
and gives its voltage at every half-step point of a command directly from the command's
start, reset and dead time included. The netlist is then walked once for all 2 n + 1
points of every command of the block (the shapers and multipliers vectorised, each
point's currents shared by the two substeps that meet there), and the x and y nodes are
advanced exactly for the Simpson-rule mean of their currents over each substep:
fourth-order accurate between resets (a reset costs O(h) locally, once per turn).
Nothing on the theta path depends on x or y, which is what lets the expensive part run
as one large vectorised evaluation instead of a chain of small ones; its gradient is
correspondingly cheap.

One reset per command is resolved: a second one needs the theta node to sweep its whole
reset span (about one turn) within a single command, nearly a second of full-rate turning
at the thesis scale (three seconds of a full spin). :meth:`AnalogOdometer.simulate` raises
when it meets one with concrete values and counts it as ``overrun`` inside ``jit``;
repeating each command m times with dt / m is the same drive and resolves it.
"""

from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

import analog
from analog import (
    CapacitorIntegrator,
    CosineShaper,
    GilbertMultiplier,
    ModeConverter,
    ModulusReset,
    ModulusState,
    ScaledSum,
    SineShaper,
    fitting_error,
    size_capacitance,
)
from analog._checks import check_finite, check_positive, concrete
from system._kinematics import THESIS_MOTOR_MAP

# Signal flow of Fig. 5.3: (signal, block, inputs). Evaluated in this order.
NETLIST = (
    ("i_left", "converter_left", ("u_left",)),
    ("i_right", "converter_right", ("u_right",)),
    ("i_v", "motor_map_v", ("i_left", "i_right")),  # 2 scaling elements + summing node
    ("i_omega", "motor_map_omega", ("i_left", "i_right")),  # 2 scaling elements + node
    ("i_sin", "sine", ("v_theta",)),
    ("i_cos", "cosine", ("v_theta",)),
    ("i_xdot", "mult_x", ("i_cos", "i_v")),  # v cos(theta)
    ("i_ydot", "mult_y", ("i_sin", "i_v")),  # v sin(theta)
)
# Capacitor nodes: (node voltage, integrator block, input current, reset block or None).
INTEGRATION_NODES = (
    ("v_theta", "theta", "i_omega", "reset"),
    ("v_x", "x", "i_xdot", None),
    ("v_y", "y", "i_ydot", None),
)
DRIVE_SIGNALS = ("i_left", "i_right", "i_v", "i_omega")  # constant over a command
BLOCK_COMMANDS = 64  # commands simulated together, vectorised (memory grows with it)


class OdometerState(NamedTuple):
    """Circuit state: the theta node with its reset, x and y node voltages (V), net turns."""

    theta: ModulusState
    v_x: jax.Array
    v_y: jax.Array
    wraps: jax.Array


def substep_windows(c):
    """(start, middle, end) of each substep from values at the 2 n + 1 half-step points of
    a command (the last axis of ``c``): shape (..., n, 3)."""
    return jnp.stack([c[..., :-1:2], c[..., 1::2], c[..., 2::2]], axis=-1)


class CommandStep(NamedTuple):
    """One command interval of the computer (see :meth:`AnalogOdometer._command`)."""

    state: OdometerState  # at the end of the interval
    v_theta: jax.Array  # (2n + 1,) V at the half-step points, start included
    signals: dict  # every netlist signal at those points (drive currents as given), A
    xy_path: tuple  # (v_x, v_y) at the end of each substep, (n,) each, V
    saturated: jax.Array  # substeps with a multiplier input out of its range
    railed: jax.Array  # substeps with x or y at a rail
    overrun: jax.Array  # True where the theta node needed a second reset


class OdometryResult(NamedTuple):
    """A simulated run. ``pose`` is (K+1, 3) in world units (x, y m; theta rad)."""

    pose: jax.Array
    v_theta: jax.Array  # (K+1,) V at the command boundaries
    v_x: jax.Array
    v_y: jax.Array
    i_v: jax.Array  # (K,) A, the v-line drive current of each command
    i_omega: jax.Array
    saturated: jax.Array  # substeps with a multiplier input out of its range
    railed: jax.Array  # substeps with x or y at a rail
    overrun: jax.Array  # commands whose theta node needed a second reset
    trace: dict | None  # per-substep node voltages (``record=True``), V


class AnalogOdometer(eqx.Module):
    """The composed computer; its blocks' parameters are its parameters (grad reaches all).

    Attributes:
        converter_left, converter_right: duty cycle -> current (the mode converters).
        motor_map_v, motor_map_omega: the motor map C as mirror ratios into two nodes.
        theta, x, y: the three capacitor integrators.
        reset: the modulus circuit on the theta node.
        sine, cosine: the trigonometric shapers, fed by V_theta.
        mult_x, mult_y: Gilbert multipliers (cosine or sine current) x (v current).
        volts_per_m: position scale of the x and y nodes, V/m.
        v_x0, v_y0: x and y node voltages at position 0, V.
        n_substeps: static; steps per command interval.
    """

    converter_left: ModeConverter
    converter_right: ModeConverter
    motor_map_v: ScaledSum
    motor_map_omega: ScaledSum
    theta: CapacitorIntegrator
    reset: ModulusReset
    sine: SineShaper
    cosine: CosineShaper
    mult_x: GilbertMultiplier
    mult_y: GilbertMultiplier
    x: CapacitorIntegrator
    y: CapacitorIntegrator
    volts_per_m: jax.Array = analog._block.field_array(default=1.0)
    v_x0: jax.Array = analog._block.field_array(default=2.5)
    v_y0: jax.Array = analog._block.field_array(default=2.5)
    n_substeps: int = eqx.field(static=True, default=16)

    def __check_init__(self):
        check_positive("volts_per_m", self.volts_per_m, "V/m")
        check_finite("v_x0", self.v_x0, "V")
        check_finite("v_y0", self.v_y0, "V")
        if self.n_substeps < 1:
            raise ValueError(f"n_substeps must be >= 1; got {self.n_substeps}")
        # Operating point: the currents feeding each multiplier must stay inside its range.
        for mult, shaper in ((self.mult_x, self.cosine), (self.mult_y, self.sine)):
            peak = concrete(jnp.max(jnp.abs(shaper(jnp.linspace(0.9, 3.1, 221)))))
            i_x = concrete(mult.i_x)
            if peak is not None and i_x is not None and np.any(peak >= 0.95 * i_x):
                raise ValueError(
                    f"the shaper's peak output {float(peak) * 1e9:.1f} nA exceeds 95 % of "
                    f"the multiplier's input range i_x = {float(np.max(i_x)) * 1e9:.1f} nA"
                )
        peak_v = concrete(self.i_v_peak())
        i_y = concrete(jnp.minimum(self.mult_x.i_y, self.mult_y.i_y))
        if peak_v is not None and i_y is not None and np.any(peak_v >= 0.95 * i_y):
            raise ValueError(
                f"the v-line current reaches {float(peak_v) * 1e9:.1f} nA at full duty, beyond "
                f"95 % of the multipliers' input range i_y = {float(i_y) * 1e9:.1f} nA"
            )

    # -- construction ---------------------------------------------------------------------

    @classmethod
    def thesis(cls, motor_map=THESIS_MOTOR_MAP, *, v_line_fraction=0.8, n_substeps=16):
        """The thesis's blocks wired for motor map C (m/s and rad/s per unit duty).

        Scales: 100 nA of omega current is 2 pi rad/s (6.1: theta C = 1 pF at tau_scale 1e5);
        the fastest forward speed of C drives the v line with ``v_line_fraction`` of the
        multipliers' input range; 1 V of x or y is 1 m, and the x, y capacitors are sized
        by (6.1) for the resulting current.
        """
        c = np.asarray(motor_map, dtype=float)
        if c.shape != (2, 2) or not np.all(np.isfinite(c)):
            raise ValueError(f"motor_map must be a finite 2x2 matrix; got {c}")
        converter = ModeConverter.thesis()
        i_fs = float(converter.i_full_scale)
        theta = CapacitorIntegrator.thesis()
        sine, cosine = SineShaper.thesis(), CosineShaper.thesis()
        mult = GilbertMultiplier.thesis()
        v_full = float(np.abs(c[0]).sum())  # fastest |v| over the duty square, m/s
        omega_full = float(np.abs(c[1]).sum())
        omega_scale = 2 * np.pi  # rad/s per 100 nA of omega current (thesis 6.1)
        if not omega_full < omega_scale:
            raise ValueError(
                f"motor_map reaches |omega| = {omega_full:.3g} rad/s; the theta integrator "
                f"is sized for 2 pi rad/s"
            )
        if v_full <= 0:
            raise ValueError("motor_map has no forward speed (first row is zero)")
        i_v_full = v_line_fraction * float(mult.i_y)
        map_v = ScaledSum(ratio=c[0] * i_v_full / (v_full * i_fs))
        map_omega = ScaledSum(ratio=c[1] / omega_scale)
        # Rate current at full speed and cos = 1: i_v_full (A_cos / i_x), A_cos the cosine
        # shaper's fitted amplitude.
        amplitude = float(fitting_error(cosine).amplitude_a)
        i_rate = i_v_full * amplitude / float(mult.i_x)
        c_xy = size_capacitance(i_rate, 1.0, v_full, float(theta.tau_scale))
        xy = CapacitorIntegrator.thesis(c_farad=c_xy)
        return cls(
            converter_left=converter,
            converter_right=converter,
            motor_map_v=map_v,
            motor_map_omega=map_omega,
            theta=theta,
            reset=ModulusReset.thesis(),
            sine=sine,
            cosine=cosine,
            mult_x=mult,
            mult_y=mult,
            x=xy,
            y=xy,
            n_substeps=n_substeps,
        )

    def replace_substeps(self, n_substeps):
        """The same circuit simulated with ``n_substeps`` steps per command."""
        return self._replace(n_substeps=n_substeps)

    def replace_block(self, name, block):
        """A copy with one block swapped, validated like a new computer."""
        return self._replace(**{name: block})

    def _replace(self, **changes):
        fields = {f: getattr(self, f) for f in self.__dataclass_fields__}
        return type(self)(**{**fields, **changes})

    # -- what the wiring implies ----------------------------------------------------------

    @property
    def blocks(self):
        """Block name -> block, every block of the netlist once."""
        names = {b for _, b, _ in NETLIST} | {n[1] for n in INTEGRATION_NODES}
        names |= {n[3] for n in INTEGRATION_NODES if n[3] is not None}
        return {name: getattr(self, name) for name in sorted(names)}

    def motor_map(self):
        """The 2x2 C (m/s and rad/s per unit duty) that the nominal scales implement."""
        i_fs = jnp.stack(  # each converter's current per unit duty, offsets aside
            [c(1.0) - c(0.0) for c in (self.converter_left, self.converter_right)]
        )
        v_per_a = self._world_per_amp()
        return jnp.stack(
            [
                self.motor_map_v.ratio * i_fs * v_per_a[0],
                self.motor_map_omega.ratio * i_fs * v_per_a[1],
            ]
        )

    def _world_per_amp(self):
        """(m/s per A of v-line current, rad/s per A of omega current), nominal readout."""
        # d theta/dt_world = 2 pi I / (C_theta tau_scale period); d x/dt_world =
        # i_v (A_cos / i_x) / (C_x tau_scale volts_per_m).
        per_turn = self.sine.angle_map.v_per_turn
        omega = 2 * jnp.pi / (self.theta.c_farad * self.theta.tau_scale * per_turn)
        amplitude = fitting_error(self.cosine).amplitude_a
        v = self.x.tau_scale * self.volts_per_m * self.x.c_farad * self.mult_x.i_x / amplitude
        return jnp.stack([1.0 / v, omega])

    def i_v_peak(self):
        """Largest |v-line current| over the duty square, A."""
        i_fs = jnp.stack([self.converter_left.i_full_scale, self.converter_right.i_full_scale])
        return jnp.sum(jnp.abs(self.motor_map_v.ratio) * i_fs)

    def bias_currents(self):
        """Every bias current of every block, A (thesis Table 5.1 counts 14)."""
        return jnp.concatenate([b.bias_currents() for b in self.blocks.values()])

    def bias_current_table(self):
        """Block name -> number of bias currents it draws."""
        return {n: int(b.bias_currents().size) for n, b in self.blocks.items()}

    def energy_per_computation(self, v_dd, operation_time_s):
        """E = V_DD (sum of bias currents) t_op, J (thesis 5.4.1: 100 nA, 5 V, 14 currents,
        10 us - 1 ms -> 70 pJ - 7 nJ)."""
        return v_dd * jnp.sum(self.bias_currents()) * operation_time_s

    def mismatch(self, process=None, *, key):
        """A die drawn from ``key`` (one random draw, see :meth:`mismatch_from`)."""
        return analog.mismatch(key, self, process)

    def mismatch_from(self, normals, process):
        """A die: every block's mismatch (Pelgrom) in netlist order, the wiring unchanged."""
        names = list(self.blocks)
        return eqx.tree_at(
            lambda o: [getattr(o, n) for n in names],
            self,
            [getattr(self, n).mismatch_from(normals, process) for n in names],
        )

    # -- simulation -----------------------------------------------------------------------

    def evaluate(self, signals):
        """Walk :data:`NETLIST`: every block computes its signal from its inputs."""
        signals = dict(signals)
        for out, block, inputs in NETLIST:
            if out in signals:
                continue
            if all(i in signals for i in inputs):
                signals[out] = getattr(self, block)(*(signals[i] for i in inputs))
        return signals

    def initial_state(self, pose0=(0.0, 0.0, 0.0)):
        pose0 = jnp.asarray(pose0, dtype=float)
        v_theta = self.sine.angle_map.voltage(pose0[2])
        return OdometerState(
            theta=self.reset.init(v_theta),
            v_x=self.v_x0 + self.volts_per_m * pose0[0],
            v_y=self.v_y0 + self.volts_per_m * pose0[1],
            wraps=jnp.zeros(()),
        )

    def pose(self, state):
        """World pose (x m, y m, theta rad) read from the node voltages.

        theta is read through the shapers' angle map (the encoding the computer computes
        with) plus 2 pi per net wrap; moving the comparator thresholds does not change it.
        """
        theta = self.sine.angle_map.angle(state.theta.v) + 2 * jnp.pi * state.wraps
        x = (state.v_x - self.v_x0) / self.volts_per_m
        y = (state.v_y - self.v_y0) / self.volts_per_m
        return jnp.stack([x, y, theta])

    @property
    def noise_per_command(self):
        """Standard normals one noisy command takes: theta's shot and kT/C, then one per
        substep of x and of y."""
        return 2 + (len(INTEGRATION_NODES) - 1) * self.n_substeps

    def _command(self, state, drive, h, noise):
        """One command interval: :meth:`_commands` for a single command (no leading axis)."""
        noise = None if noise is None else noise[None]
        steps = self._commands(state, {s: d[None] for s, d in drive.items()}, h, noise)
        return jax.tree.map(lambda a: a[0], steps)

    def _commands(self, state, drives, h, noise):
        """K consecutive command intervals from ``state``, each ``n_substeps`` steps of h.

        Args:
            state: :class:`OdometerState` at the start of the first command.
            drives: the :data:`DRIVE_SIGNALS` currents of each command, (K,) each, A.
            h: substep, circuit s.
            noise: (K, :attr:`noise_per_command`) standard normals, or ``None`` for the
                noiseless circuit.

        Returns:
            :class:`CommandStep` with a leading command axis: the state at the end of each
            command, V_theta and every netlist current at its 2 n + 1 half-step points, and
            its out-of-range counts.
        """
        nodes = {n[0]: n for n in INTEGRATION_NODES}
        _, th_int, th_in, th_reset = nodes["v_theta"]
        reset, integ = getattr(self, th_reset), getattr(self, th_int)
        n = self.n_substeps
        xy_nodes = INTEGRATION_NODES[1:]
        # Each command's standard normals dealt to the nodes: theta's shot and kT/C, then
        # every substep of x and of y (the caller draws them in one call: one compiled
        # hash, not one per call site).
        z_theta, z_xy = None, [None] * len(xy_nodes)
        if noise is not None:
            z_theta = noise[:, :2]
            z_xy = [noise[:, 2 + j * n : 2 + (j + 1) * n].reshape(-1) for j in range(len(xy_nodes))]

        # The theta node first, command by command (a few scalar operations each): nothing
        # on its path depends on x or y. Its state carries from command to command with the
        # interval's noise; the half-step points inside a command are noiseless (the node's
        # shot noise, tens of uV, is far below what moves the shapers).
        def theta_chain(theta, inputs):
            i, z = inputs
            end = reset.step_exact(integ, theta, i, n * h, normal=z)
            return end.state, (theta, end.state, end.wraps, end.overrun)

        _, (starts, ends, wraps, overrun) = jax.lax.scan(
            theta_chain, state.theta, (drives[th_in], z_theta)
        )
        times = 0.5 * h * jnp.arange(1, 2 * n + 1, dtype=float)
        path = jax.vmap(lambda s, i: reset.path(integ, s, i, times))(starts, drives[th_in])
        v_th = jnp.concatenate([starts.v[:, None], path], axis=1)

        # Then the netlist once for every half-step point of every command, vectorised.
        sig = self.evaluate({**{s: d[:, None] for s, d in drives.items()}, "v_theta": v_th})
        out_of_range = jnp.zeros(v_th.shape, bool)
        for mult_name, shaper_sig in (("mult_x", "i_cos"), ("mult_y", "i_sin")):
            mult = getattr(self, mult_name)
            out_of_range = out_of_range | mult.saturated(sig[shaper_sig], sig["i_v"])
        saturated = jnp.sum(jnp.any(substep_windows(out_of_range), axis=-1), axis=-1)

        # Last, x and y: each substep advanced exactly for the Simpson mean of its current.
        simpson = jnp.array([1.0, 4.0, 1.0]) / 6.0
        means = [
            (substep_windows(sig[current]) @ simpson).reshape(-1) for _, _, current, _ in xy_nodes
        ]
        paths = [
            getattr(self, block).steps(getattr(state, node), i, h, normals=z)
            for (node, block, _, _), i, z in zip(xy_nodes, means, z_xy, strict=True)
        ]
        railed = jnp.any(jnp.stack([p.railed for p in paths]), axis=0)
        xy_path = tuple(p.v.reshape(-1, n) for p in paths)
        new = OdometerState(
            theta=ends,
            **{node: p[:, -1] for (node, *_), p in zip(xy_nodes, xy_path, strict=True)},
            wraps=state.wraps + jnp.cumsum(wraps),
        )
        return CommandStep(
            state=new,
            v_theta=v_th,
            signals=sig,
            xy_path=xy_path,
            saturated=saturated,
            railed=jnp.sum(railed.reshape(-1, n), axis=-1),
            overrun=overrun,
        )

    def simulate(self, u, dt, *, key=None, pose0=(0.0, 0.0, 0.0), record=False):
        """Run piecewise-constant duty cycles ``u`` (K, 2), each held ``dt`` world seconds.

        Args:
            u: duty cycles (u_L, u_R) in [-1, 1], shape (K, 2).
            dt: world seconds each command is held.
            key: turns transient noise on (shot noise on every node, kT/C at resets);
                ``None`` for the noiseless circuit.
            pose0: initial world pose.
            record: also return the node voltages at every substep in ``trace``.

        Returns:
            :class:`OdometryResult` (world pose at every command boundary, node voltages,
            drive currents and the counts of out-of-range substeps).
        """
        _check_commands(u, dt)
        u = jnp.asarray(u, dtype=float)
        n_commands = u.shape[0]
        h = jnp.asarray(dt, dtype=float) / self.theta.tau_scale / self.n_substeps
        drives = self.evaluate({"u_left": u[:, 0], "u_right": u[:, 1]})
        drives = {s: drives[s] for s in DRIVE_SIGNALS}
        state0 = self.initial_state(pose0)
        noise = None
        if key is not None:  # the whole run's noise in one draw
            noise = jax.random.normal(key, (n_commands, self.noise_per_command))

        # Commands run in blocks of at most BLOCK_COMMANDS, each block vectorised, so that
        # memory grows with the block, not the run. The last block is padded with copies of
        # the last command, whose results are dropped.
        block = min(n_commands, BLOCK_COMMANDS)
        n_blocks = -(-n_commands // block)
        pad = n_blocks * block - n_commands

        def blocked(a):
            a = jnp.concatenate([a, jnp.repeat(a[-1:], pad, axis=0)]) if pad else a
            return a.reshape(n_blocks, block, *a.shape[1:])

        def run_block(state, inputs):
            drive, k = inputs
            steps = self._commands(state, drive, h, k)
            last = jax.tree.map(lambda a: a[-1], steps.state)
            counts = jnp.stack([steps.saturated, steps.railed, steps.overrun.astype(int)])
            trace = None
            if record:  # node voltages at the substep ends (the last one the noisy state)
                v_th = steps.v_theta[:, 2::2].at[:, -1].set(steps.state.theta.v)
                trace = jnp.stack([v_th, *steps.xy_path], axis=-1)
            return last, (steps.state, counts.T, trace)

        if n_blocks > 1:  # the gradient recomputes each block rather than store them all
            run_block = jax.checkpoint(run_block)
        inputs = jax.tree.map(blocked, (drives, noise))
        _, per_block = jax.lax.scan(run_block, state0, inputs)
        states, counts, trace = jax.tree.map(
            lambda a: a.reshape(-1, *a.shape[2:])[:n_commands], per_block
        )
        poses = jax.vmap(self.pose)(states)
        pose = jnp.concatenate([self.pose(state0)[None], poses])

        def with_start(a0, a):
            return jnp.concatenate([jnp.atleast_1d(a0), a])

        if record:
            trace = jnp.concatenate(
                [jnp.stack([state0.theta.v, state0.v_x, state0.v_y])[None], trace.reshape(-1, 3)]
            )
            trace = {"v_theta": trace[:, 0], "v_x": trace[:, 1], "v_y": trace[:, 2]}
        overrun = concrete(jnp.sum(counts[:, 2]))
        if overrun is not None and overrun > 0:
            k = int(np.argmax(np.asarray(counts[:, 2])))
            raise ValueError(
                f"command {k} swept the theta node across its whole reset span: it needed a "
                "second reset within one interval, which is not resolved; repeat each "
                "command m times with dt / m (the same drive) instead"
            )
        return OdometryResult(
            pose=pose,
            v_theta=with_start(state0.theta.v, states.theta.v),
            v_x=with_start(state0.v_x, states.v_x),
            v_y=with_start(state0.v_y, states.v_y),
            i_v=drives["i_v"],
            i_omega=drives["i_omega"],
            saturated=jnp.sum(counts[:, 0]),
            railed=jnp.sum(counts[:, 1]),
            overrun=jnp.sum(counts[:, 2]),
            trace=trace if record else None,
        )


def _check_commands(u, dt):
    """Concrete checks before any simulation (skipped for traced inputs)."""
    u_c, dt_c = concrete(u), concrete(dt)
    if u_c is not None:
        if u_c.ndim != 2 or u_c.shape[1] != 2:
            raise ValueError(f"u must have shape (K, 2) (duty cycles u_L, u_R); got {u_c.shape}")
        if u_c.shape[0] < 1:
            raise ValueError("u must hold at least one command")
        if not np.all(np.isfinite(u_c)):
            raise ValueError("u must be finite (got NaN or inf duty cycles)")
        if np.any(np.abs(u_c) > 1.0):
            raise ValueError(
                f"u must be duty cycles in [-1, 1]; got max |u| = {np.abs(u_c).max():g}"
            )
    if dt_c is not None and (dt_c.shape != () or not np.isfinite(dt_c) or dt_c <= 0):
        raise ValueError(f"dt must be a finite scalar > 0 (world s); got {dt_c}")
