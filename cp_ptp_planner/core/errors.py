"""Typed planning errors.

Every error carries a message for a person at a terminal: what was wrong (which joint, which
limit, which point, which time) and, where possible, what would work instead.

Hierarchy::

    PlanningError
    +-- InvalidInputError (also a ValueError): NaN/Inf, bad lengths, non-positive limits,
    |   |                                       unnormalised quaternions, unknown names
    |   +-- DegenerateGeometryError: collinear CIRC points, duplicate spline points
    +-- RobotModelError: unknown robot, unreadable URDF, unknown frame
    +-- JointLimitError: a target or a sample outside the joint position limits
    +-- InfeasibleTimingError: a requested duration shorter than the limits allow
    +-- UnreachableError: inverse kinematics found no solution
    +-- SingularityError: the path passes through or too near a singularity
    +-- BranchFlipError: the IK solution jumps between branches along the path
    +-- CollisionError: the robot would touch itself or an obstacle somewhere on the motion
"""


class PlanningError(Exception):
    """Base class of every error raised by the planner core."""


class InvalidInputError(PlanningError, ValueError):
    """An input value is malformed (NaN, wrong length, non-positive limit, ...)."""


class DegenerateGeometryError(InvalidInputError):
    """The points do not define the requested geometry (collinear, coincident)."""


class RobotModelError(PlanningError):
    """The robot model cannot be loaded or does not have what was asked for."""


class JointLimitError(PlanningError):
    """A position lies outside a joint's position limits."""


class InfeasibleTimingError(PlanningError):
    """A requested timing cannot be met within the velocity and acceleration limits.

    :ivar minimum_duration: the shortest feasible duration in seconds, when known.
    """

    def __init__(self, message, minimum_duration=None):
        super().__init__(message)
        self.minimum_duration = minimum_duration


class UnreachableError(PlanningError):
    """Inverse kinematics found no joint configuration for a pose."""


class SingularityError(PlanningError):
    """The motion passes through or too close to a kinematic singularity."""


class BranchFlipError(PlanningError):
    """The joint solution jumps between IK branches along a Cartesian path."""


class CollisionError(PlanningError):
    """The motion would bring the robot into contact with itself or an obstacle.

    :ivar pair: ``(name_a, name_b)``: a link and another link or an obstacle.
    :ivar time: seconds from the start of the motion of the first contact found.
    :ivar penetration: how deep the shapes overlap there, m (padding included).
    :ivar q: the colliding configuration, ``(n,)`` (for a marker of the robot there).
    """

    def __init__(self, message, pair=None, time=None, penetration=None, q=None):
        super().__init__(message)
        self.pair = pair
        self.time = time
        self.penetration = penetration
        self.q = q
