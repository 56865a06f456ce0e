"""Every published figure the benches quote, with its unit and where it is printed.

The benches put these beside what they measure (and write them into their JSON), so each
one is typed once, here, with its source: a section, table, figure or equation of the
thesis, or a data sheet. Figures the library itself models from (the MSP430 cycle and
power presets, the thesis's operation count ``digital.THESIS_ODOMETRY_OPS``) stay in the
library, beside the code that uses them.
"""

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class Figure:
    """A published number: its value, its unit (``""`` for a ratio) and its source."""

    value: object
    unit: str
    source: str


# -- the odometry computer as the thesis anticipates it (5.4) -----------------------------

SUPPLY_V = Figure(5.0, "V", "thesis 6.3.1 (V_DD = 5 V keeps every shaper pair working); 5.4.1")
BIAS_CURRENT_COUNT = Figure(14, "", "thesis 5.4.1, Table 5.1")
OPERATION_TIME_S = Figure((10e-6, 1e-3), "s", "thesis 5.4.1 (circuit operation time)")
ANALOG_ENERGY_J = Figure(
    (70e-12, 7e-9), "J", "thesis 5.4.1 (14 bias currents of 100 nA at 5 V for 10 us to 1 ms)"
)
ANALOG_SNR_ESTIMATE = Figure(
    45.0, "", "thesis 5.4.2 (1 % per stage, 5 stages: 2.2 %, SNR = 1 / sigma)"
)
ANALOG_SNR_SPEC = Figure(100.0, "", "thesis 5.4.2 and 5.6 (the specified SNR)")

# -- the microcontroller it is compared with (5.4) -----------------------------------------

DIGITAL_ENERGY_J_PER_STEP = Figure(35e-9, "J", "thesis 5.4.1 (one (4.2) step, 'about 35 nJ')")
DIGITAL_TIME_S_PER_STEP = Figure(
    0.1e-6, "s", "thesis 5.4.1 (printed; its own 120 cycles at 32 MHz take 3.75 us)"
)
DIGITAL_CLOCK_HZ = Figure(32e6, "Hz", "thesis 5.4.1")
DIGITAL_SNR_8_BIT = Figure(256.0, "", "thesis 5.4.2 (SNR = 2^M at M = 8 bits)")

# -- the blocks (chapter 6) ----------------------------------------------------------------

OMEGA_FULL_SCALE_A = Figure(100e-9, "A", "thesis 6.1.1 (dI_omega,max <-> omega_max)")
OMEGA_FULL_SCALE_RAD_S = Figure(2 * math.pi, "rad/s", "thesis 6.1.1 (omega_max)")
TAU_SCALE = Figure(1e5, "", "thesis 6.1.1 (world s per circuit s)")
V_PER_TURN = Figure(1.0, "V", "thesis 6.3.1-6.3.2, (6.4) (V_ref 1 to 3 V: five pairs over +-2 pi)")
INTEGRATOR_C_F = Figure(1e-12, "F", "thesis 6.1.1, (6.1)")
MOSCAP_SIDE_M = Figure(20e-6, "m", "thesis 6.1.1 (a square 1 pF MOSCAP, W = L)")
RESET_SPIKE_WIDTH_S = Figure(80e-9, "s", "thesis 6.2.2 (spike duration)")
RESET_DEAD_TIME_WORLD_S = Figure(8e-3, "s", "thesis 6.2.2 (the spike in world time)")
RESET_RESIDUAL_V = Figure(50e-3, "V", "thesis 6.2.4 (with current-starved cascodes)")
SHAPER_FIT_ERROR = Figure(
    {"rms_rel": 0.05, "max_rel": 0.08},
    "fraction of amplitude",
    "thesis 6.3.2 (circuit vs a true sine, 'around 8 % and 5 %')",
)
SHAPER_FIT_WANTED = Figure(
    (0.001, 0.01), "fraction of amplitude", "thesis 6.3.2 (wanted: 0.1 % < sigma < 1 % RMS)"
)
SHAPER_MODEL_ERROR = Figure(
    {"rms_rel": 0.03, "max_rel": 0.05},
    "fraction of full scale",
    "thesis 6.3.2 (large-signal model vs PSPICE, sine shaper)",
)
GILBERT_DI1_RANGE_A = Figure((-20e-9, 20e-9), "A", "thesis 6.4 (dI_in1 swept, Fig. 6.9)")
GILBERT_DI2_A = Figure(
    (-20e-9, -10e-9, 0.0, 10e-9, 20e-9), "A", "thesis 6.4 (one curve per dI_in2, Fig. 6.9)"
)
GILBERT_WORST_RMS_REL = Figure(
    0.006, "fraction of full scale", "thesis 6.4 (Fig. 6.10, at dI_in2 = +-20 nA)"
)


def figures():
    """Name -> :class:`Figure`, every one this module defines."""
    return {k: v for k, v in globals().items() if isinstance(v, Figure)}
