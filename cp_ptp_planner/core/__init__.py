"""Pure numerics (numpy + pinocchio). Never imports rclpy or any message package.

The public API, importable from here::

    from cp_ptp_planner.core import plan_ptp, RobotModel, Planner

Profiles (:func:`make_profile`), PTP (:func:`plan_ptp`), the robot model and IK
(:class:`RobotModel`), Cartesian motion (:class:`CartesianLimits`, :func:`plan_lin`,
:func:`plan_circ`, :func:`plan_spline`), their mapping to joint space
(:func:`to_joint_trajectory`), collision obstacles (:class:`Obstacle`), the planner with
its settings and sequences (:class:`Planner`, :class:`PlannerSettings`,
:class:`SequenceItem`), the motion executor (:class:`MotionExecutor`, :class:`Motion`) and
the error types. The modules stay importable on their own.
"""

from cp_ptp_planner.core.cartesian import CartesianLimits, plan_circ, plan_lin, plan_spline
from cp_ptp_planner.core.collision import Obstacle
from cp_ptp_planner.core.errors import (
    CollisionError, InfeasibleTimingError, InvalidInputError, PlanningError)
from cp_ptp_planner.core.executor import Motion, MotionExecutor
from cp_ptp_planner.core.joint_path import to_joint_trajectory
from cp_ptp_planner.core.kinematics import IKOptions, IKResult, RobotModel
from cp_ptp_planner.core.planner import Planner, SequenceItem
from cp_ptp_planner.core.profiles import make_profile
from cp_ptp_planner.core.ptp import plan_ptp
from cp_ptp_planner.core.settings import PlannerSettings

__all__ = [
    'CartesianLimits', 'CollisionError', 'IKOptions', 'IKResult', 'InfeasibleTimingError',
    'InvalidInputError', 'make_profile', 'Motion', 'MotionExecutor', 'Obstacle',
    'plan_circ', 'plan_lin', 'plan_ptp', 'plan_spline', 'Planner', 'PlannerSettings',
    'PlanningError', 'RobotModel', 'SequenceItem', 'to_joint_trajectory',
]
