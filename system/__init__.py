"""KEPLR-M systems composed from the analog blocks: the analog odometry computer, its
calibration, and the hybrid EKF (float reference; analog and fixed-point variants share
its interface).

Importing it turns on float64 in JAX (through :mod:`analog`).
"""

import analog  # noqa: F401  (float64 on)
from system._analog_ekf import AnalogDiagnostics, AnalogEKF
from system._calibration import (
    calibrate_dies,
    compensate_residual,
    scaled_area,
    scaled_currents,
    scaled_energy,
    trim_die,
)
from system._covariance_computer import CovarianceComputer
from system._ekf import DiscreteEKF, HybridEKF
from system._estimate import EKFResult, chi2_interval, nees, nis, position_rmse
from system._kinematics import (
    THESIS_DT,
    THESIS_MOTOR_MAP,
    motor_map,
    odometry_closed_form,
    position_snr,
    travelled_distance,
    unicycle_rhs,
)
from system._montecarlo import (
    command_sequences,
    device_mesh,
    draw_dies,
    monte_carlo,
    monte_carlo_keys,
    sharded_monte_carlo,
)
from system._odometer import (
    DRIVE_SIGNALS,
    INTEGRATION_NODES,
    NETLIST,
    AnalogOdometer,
    OdometerState,
    OdometryResult,
)
from system._scenario import SENSOR_RESOLUTION_M, Scenario, ScenarioRun, beacon_range
from system._scenario import simulate as simulate_scenario

__all__ = [
    "DRIVE_SIGNALS",
    "INTEGRATION_NODES",
    "NETLIST",
    "SENSOR_RESOLUTION_M",
    "THESIS_DT",
    "THESIS_MOTOR_MAP",
    "AnalogDiagnostics",
    "AnalogEKF",
    "AnalogOdometer",
    "CovarianceComputer",
    "DiscreteEKF",
    "EKFResult",
    "HybridEKF",
    "OdometerState",
    "OdometryResult",
    "Scenario",
    "ScenarioRun",
    "beacon_range",
    "calibrate_dies",
    "chi2_interval",
    "command_sequences",
    "compensate_residual",
    "device_mesh",
    "draw_dies",
    "monte_carlo",
    "monte_carlo_keys",
    "motor_map",
    "nees",
    "nis",
    "odometry_closed_form",
    "position_rmse",
    "position_snr",
    "scaled_area",
    "scaled_currents",
    "scaled_energy",
    "sharded_monte_carlo",
    "simulate_scenario",
    "travelled_distance",
    "trim_die",
    "unicycle_rhs",
]
