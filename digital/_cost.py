"""Cost of a fixed-point computation on an MSP430-class MCU: operations, cycles, energy.

:func:`count_ops` traces a function and collects what its fixed-point operations record
(``digital._ledger``), so a count cannot drift from the code. A :class:`CycleModel` prices
each operation in CPU cycles; a :class:`PowerModel` turns cycles into energy with an active
current per MHz and a supply voltage, E = cycles * I/f * V_DD. The clock cancels: at f MHz
the CPU draws I = (I/f) f for cycles/f seconds.

*(thesis 5.4.1)* (4.2) needs 11 multiplications, 1 division and 12 additions; at 5 cycles an
operation, 100 uA/MHz and 3 V that is 120 cycles * 300 pJ = 36 nJ ("about 35 nJ"), and
120 cycles at 32 MHz take 3.75 us (not the 0.1 us printed there).
"""

import dataclasses
import functools
import math

import jax

from digital import _ledger
from digital._ledger import KINDS, OpRecord

THESIS_ODOMETRY_OPS = {"mul": 11, "div": 1, "add": 12}


@dataclasses.dataclass(frozen=True)
class OpCount:
    """The operations a computation performs, one :class:`OpRecord` per recorded op.

    A computation with branches records both sides, each tagged with its label; ``path``
    keeps the operations of one execution path.

    >>> from digital import OpCount
    >>> OpCount.from_counts({"mul": 11, "div": 1, "add": 12}).by_kind()["mul"]
    11
    """

    records: tuple = ()

    @classmethod
    def from_counts(cls, counts, *, word=16):
        """A count given by kind (e.g. a published one), all on ``word``-bit operands."""
        return cls(tuple(OpRecord(k, int(n), word) for k, n in counts.items() if n))

    @property
    def labels(self):
        """Every branch label met."""
        return sorted({label for r in self.records for label in r.branch})

    def path(self, *labels):
        """The operations that run when the branches take the sides named by ``labels``
        (unconditional operations always run)."""
        unknown = set(labels) - set(self.labels)
        if unknown:
            raise ValueError(f"labels must be among {self.labels}; got {sorted(unknown)}")
        keep = set(labels)
        return OpCount(tuple(r for r in self.records if set(r.branch) <= keep))

    def by_kind(self, *, inline=False):
        """Number of operations of each kind; ``inline=True`` leaves out what runs inside
        function calls (each call then counts as one ``call``)."""
        counts = dict.fromkeys(KINDS, 0)
        for r in self.records:
            if not inline or not r.calls:
                counts[r.kind] += r.count
        return counts

    def total(self, *, inline=False):
        return sum(self.by_kind(inline=inline).values())

    def cycles(self, model):
        """CPU cycles under a :class:`CycleModel`."""
        return model.cycles(self)

    def energy_j(self, cycle_model, power_model):
        """Energy in J: cycles times the energy of one cycle."""
        return self.cycles(cycle_model) * power_model.energy_per_cycle_j


def count_ops(fn, *args, **kwargs):
    """Trace ``fn(*args, **kwargs)`` and return the :class:`OpCount` of what it executes.

    Counts are per trace: a ``lax.scan`` body counts once (count one step, not a loop).
    Keyword arguments are passed as static values.

    >>> from digital import QFormat, count_ops, mul, quantize
    >>> q = QFormat(16, 12)
    >>> n = count_ops(lambda a, b: mul(a, b), quantize(1.5, q), quantize(2.0, q))
    >>> {k: v for k, v in n.by_kind().items() if v}
    {'mul': 1, 'add': 1, 'shift': 1, 'compare': 4}
    """
    with _ledger.recording_ops() as sink:
        jax.make_jaxpr(functools.partial(fn, **kwargs))(*args)
    return OpCount(tuple(sink))


def _words(bits):
    return max(1, math.ceil(bits / 16))


@dataclasses.dataclass(frozen=True)
class CycleModel:
    """CPU cycles per operation of a 16-bit MCU (register operands; memory traffic left
    out, as in the thesis).

    An operand wider than 16 bits takes ``ceil(bits / 16)`` words: an addition costs
    ``add`` per word, a compare ``compare`` per word plus ``jump`` for the conditional
    jump, a shift by b bits ``shift_per_bit`` per bit and word (b // 16 of them are word
    moves, ``word_move`` each). Multiplication, division and square root are priced whole
    for operands of up to 16 and up to 32 bits. A function call costs ``call`` plus its
    inner operations, unless ``fixed_calls`` gives its name a fixed price (a library
    routine). A table read (``load``) costs ``load`` per word (MSP430 ``MOV x(Rn), Rm``,
    indexed source mode: 3 cycles). ``uniform`` prices every operation alike (the
    thesis's 5 cycles).

    >>> from digital import CycleModel, OpCount
    >>> CycleModel.thesis().cycles(OpCount.from_counts({"mul": 11, "div": 1, "add": 12}))
    120.0
    """

    name: str
    add: float = 1.0
    compare: float = 1.0
    jump: float = 2.0
    shift_per_bit: float = 1.0
    word_move: float = 1.0
    mul16: float = 14.0
    mul32: float = 30.0
    div16: float = 200.0
    div32: float = 570.0
    sqrt16: float = 190.0
    sqrt32: float = 640.0
    call: float = 8.0
    load: float = 3.0
    uniform: float | None = None
    fixed_calls: tuple = ()

    def __post_init__(self):
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.name in ("name", "fixed_calls") or v is None:
                continue
            if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
                raise ValueError(f"{f.name} must be a finite number of cycles >= 0; got {v!r}")

    @classmethod
    def thesis(cls):
        """*(thesis 5.4.1)*: every operation takes 5 cycles."""
        return cls("thesis: 5 cycles per operation", uniform=5.0)

    @classmethod
    def msp430(cls, *, hardware_multiplier=True):
        """An MSP430 CPU, estimated from its instruction timings.

        Register add/compare 1 cycle per word, conditional jump 2, single-bit shift
        (RRA/RLA, RRC/RLC for the upper word) 1 per word, CALL + RET 8. With the MPY32
        peripheral a product costs its operand writes (4 cycles each) and result reads
        (3 each): 14 cycles for 16 x 16 bits, 30 for 32 x 32. Without it, a shift-and-add
        routine takes about 9 cycles per multiplier bit at 16 bits (154) and 14 per bit at
        32 (458). Division and square root are always software (restoring, one quotient
        bit per iteration): about 200 / 570 and 190 / 640 cycles for 16 / 32 bits. These
        are estimates for a model, not measurements.
        """
        if hardware_multiplier:
            return cls("MSP430 with MPY32 hardware multiplier")
        return cls("MSP430 without hardware multiplier", mul16=154.0, mul32=458.0)

    def op_cycles(self, r):
        """Cycles of one :class:`OpRecord` (for all of its ``count`` operations)."""
        if self.uniform is not None:
            return self.uniform * r.count
        w = _words(r.word)
        small = r.word <= 16
        if r.kind == "add":
            c = self.add * w
        elif r.kind == "compare":
            c = self.compare * w + self.jump
        elif r.kind == "shift":
            moves, rest = divmod(r.bits, 16)
            c = moves * self.word_move * w + rest * self.shift_per_bit * w
        elif r.kind == "mul":
            c = self.mul16 if small else self.mul32
        elif r.kind == "div":
            c = self.div16 if small else self.div32
        elif r.kind == "sqrt":
            c = self.sqrt16 if small else self.sqrt32
        elif r.kind == "load":
            c = self.load * w
        else:
            c = self.call
        return c * r.count

    def cycles(self, count):
        """Total cycles of an :class:`OpCount`."""
        fixed = dict(self.fixed_calls)
        total = 0.0
        for r in count.records:
            if any(name in fixed for name in r.calls):
                continue  # inside a routine priced whole
            if r.kind == "call" and r.callee in fixed:
                total += fixed[r.callee] * r.count
            else:
                total += self.op_cycles(r)
        return total


@dataclasses.dataclass(frozen=True)
class PowerModel:
    """Active-mode supply: current per MHz of clock (A/MHz) and supply voltage (V).

    One cycle costs ``current_per_mhz * supply / 1e6`` J, whatever the clock.

    >>> from digital import PowerModel
    >>> round(PowerModel.thesis().energy_per_cycle_j * 1e12, 6)  # pJ
    300.0
    """

    name: str
    current_per_mhz: float
    supply: float
    source: str = ""

    def __post_init__(self):
        for label, v, unit in (
            ("current_per_mhz", self.current_per_mhz, "A/MHz"),
            ("supply", self.supply, "V"),
        ):
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise ValueError(f"{label} must be finite and > 0 ({unit}); got {v!r}")

    @property
    def energy_per_cycle_j(self):
        return self.current_per_mhz * self.supply / 1e6

    @classmethod
    def thesis(cls):
        """*(thesis 5.4.1)*: 100 uA/MHz at 3 V (300 pJ per cycle)."""
        return cls("thesis", 100e-6, 3.0, "thesis 5.4.1 assumption")

    @classmethod
    def datasheet(cls):
        """An MSP430F5xx data-sheet figure: active mode, all clocks on, program in flash,
        290 uA/MHz typical at 8 MHz and 3.0 V (870 pJ per cycle), as TI prints it for the
        25 MHz MSP430F532x and F552x devices with MPY32, siblings of the F534x the
        thesis chose (from RAM: 150 uA/MHz)."""
        return cls(
            "MSP430F5xx datasheet",
            290e-6,
            3.0,
            "MSP430F532x/F552x data sheets: typical I_AM, flash execution, 8 MHz, 3.0 V",
        )


def cycle_presets():
    """The cycle models the benches report, by name."""
    return {
        "thesis": CycleModel.thesis(),
        "msp430_mpy32": CycleModel.msp430(),
        "msp430_no_mpy": CycleModel.msp430(hardware_multiplier=False),
    }


def energy_presets():
    """(cycle model, power model) pairs by name: ``thesis`` is the thesis's own assumptions
    (5 cycles an operation, 100 uA/MHz, 3 V); ``datasheet`` an MSP430 with its MPY32 at
    the F5xx data-sheet current; ``datasheet_no_mpy`` the same without the multiplier."""
    cycles = cycle_presets()
    return {
        "thesis": (cycles["thesis"], PowerModel.thesis()),
        "datasheet": (cycles["msp430_mpy32"], PowerModel.datasheet()),
        "datasheet_no_mpy": (cycles["msp430_no_mpy"], PowerModel.datasheet()),
    }


def cost_summary(count):
    """Operations by kind, cycles under each preset cycle model, energy (J) under each
    preset (cycle, power) pair: one report for any counted computation (an odometry
    step, later an EKF update).

    >>> from digital import OpCount, cost_summary
    >>> s = cost_summary(OpCount.from_counts({"mul": 11, "div": 1, "add": 12}))
    >>> s["cycles"]["thesis"], round(s["energy_j"]["thesis"] * 1e9, 6)
    (120.0, 36.0)
    """
    return {
        "ops": count.by_kind(),
        "cycles": {name: count.cycles(m) for name, m in cycle_presets().items()},
        "energy_j": {name: count.energy_j(c, p) for name, (c, p) in energy_presets().items()},
    }
