"""The problem the computers solve: the robot, its kinematics and motor map, scenarios
with their ground truth, and the interfaces and measures every implementation shares.

- Kinematics (thesis 4.1-4.4): ``body_velocities`` (the motor map (4.4)), ``arc_step`` and
  ``odometry_closed_form`` (the exact arc (4.2)), ``unicycle_rhs`` (4.1),
  ``travelled_distance`` (4.3), ``position_snr``.
- Odometers: :class:`AbstractOdometer` (``run(u, dt, *, pose0, key) ->``
  :class:`OdometryResult`) and its float64 reference :class:`ClosedFormOdometer`.
- Filters: :class:`Scenario` (data), ``simulate_scenario`` (truth and ranges from a key),
  :class:`AbstractRangeFilter` (``from_scenario``, ``run(run, *, key) ->``
  :class:`EKFResult`), the measures ``position_rmse``, ``nees``, ``nis``,
  ``chi2_interval``, and the covariance packing the computers store P in.
- Validators an implementation runs on what it is handed (``check_commands``, ``check_dt``,
  ``check_pose``, ``check_motor_map``, ``check_covariance``, ``check_run``): shapes always,
  values when concrete (``concrete``), each error naming the argument and its unit.

It imports neither :mod:`analog` nor :mod:`digital`; both :mod:`digital` and :mod:`system`
build on it. Importing it turns on float64 in JAX.
"""

import jax

jax.config.update("jax_enable_x64", True)

from robot._estimate import (  # noqa: E402
    AbstractRangeFilter,
    EKFResult,
    chi2_interval,
    nees,
    nis,
    pack_covariance,
    position_rmse,
    unpack_covariance,
)
from robot._kinematics import (  # noqa: E402
    THESIS_DT,
    THESIS_MOTOR_MAP,
    arc_increment,
    arc_step,
    body_velocities,
    odometry_closed_form,
    position_snr,
    travelled_distance,
    unicycle_rhs,
)
from robot._odometer import AbstractOdometer, ClosedFormOdometer, OdometryResult  # noqa: E402
from robot._scenario import (  # noqa: E402
    SENSOR_RESOLUTION_M,
    Scenario,
    ScenarioRun,
    beacon_range,
    circling_commands,
    random_commands,
    simulate_scenario,
)
from robot._validate import (  # noqa: E402
    check_commands,
    check_covariance,
    check_dt,
    check_motor_map,
    check_pose,
    check_run,
    concrete,
)

__all__ = [
    "SENSOR_RESOLUTION_M",
    "THESIS_DT",
    "THESIS_MOTOR_MAP",
    "AbstractOdometer",
    "AbstractRangeFilter",
    "ClosedFormOdometer",
    "EKFResult",
    "OdometryResult",
    "Scenario",
    "ScenarioRun",
    "arc_increment",
    "arc_step",
    "beacon_range",
    "body_velocities",
    "check_commands",
    "check_covariance",
    "check_dt",
    "check_motor_map",
    "check_pose",
    "check_run",
    "chi2_interval",
    "circling_commands",
    "concrete",
    "nees",
    "nis",
    "odometry_closed_form",
    "pack_covariance",
    "position_rmse",
    "position_snr",
    "random_commands",
    "simulate_scenario",
    "travelled_distance",
    "unicycle_rhs",
    "unpack_covariance",
]
