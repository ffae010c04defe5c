"""The planning facade: one call plans a request completely and checks it.

Used by the trajectory server, the CLI and the demo::

    robot = load_robot(settings)               # RobotModel with the settings' overrides
    planner = Planner(robot, settings)
    plan = planner.plan_lin(q0, goal_se3)      # or plan_ptp_joints / plan_ptp_pose /
    plan.duration, plan.sample(t)              #    plan_circ / plan_spline / plan_home

Every ``plan_*`` either returns a :class:`Plan` that was checked sample by sample at the
sampling rate (positions inside the joint limits, velocities and accelerations within the
joint limits, no NaN, no jump between samples, for CP motions IK solved everywhere with the
TCP on the planned path; free of self-collisions and of the obstacles of
:meth:`Planner.set_obstacles` at every sample and in between, see
:mod:`cp_ptp_planner.core.collision`), or raises a
:class:`~cp_ptp_planner.core.errors.PlanningError` whose message says what is wrong. A
motion of zero length gives a valid plan of duration 0.

Joint vectors are in the order of ``robot.joint_names``.
"""

from dataclasses import dataclass, field, fields, replace
import logging
import math
import threading
import time

import numpy as np
import pinocchio as pin

from cp_ptp_planner.core.blending import SequenceItem  # noqa: F401 (public name)
from cp_ptp_planner.core.cartesian import CartesianLimits, plan_circ, plan_lin, plan_spline
from cp_ptp_planner.core.collision import find_objects_file, load_obstacles, Obstacle
from cp_ptp_planner.core.errors import (
    InfeasibleTimingError, InvalidInputError, JointLimitError,
    PlanningError, UnreachableError)
from cp_ptp_planner.core.ik import rotation_angles
from cp_ptp_planner.core.joint_path import (first_singular_sample, JointPathResult,
                                            to_joint_trajectory)
from cp_ptp_planner.core.kinematics import IKOptions, RobotModel
from cp_ptp_planner.core.ptp import plan_ptp, PTPSequence
from cp_ptp_planner.core.sequence import plan_sequence as _plan_sequence
from cp_ptp_planner.core.settings import PlannerSettings
from cp_ptp_planner.core.trajectory import (CHECK_RTOL, ENFORCE_RTOL, QuinticSampling,
                                            sample_times, SampledJointTrajectory)

#: Absolute slack of the position-limit check, rad.
POSITION_TOL = 1e-9
#: Largest allowed distance between the TCP (FK of the joint samples) and the CP path, m.
PATH_TOLERANCE = 1e-4
#: Largest allowed rotation between the TCP and the CP path orientation, rad.
ORIENTATION_TOLERANCE = 1e-3
#: Poses closer than this (m, rad) count as the same pose (zero-length motion).
SAME_POSE_TOL = 1e-9
#: Largest joint speed at the end of a plan, rad/s (every motion ends at rest).
END_VELOCITY_TOL = 1e-6
#: Joint positions closer than this (rad) count as the same configuration.
SAME_Q_TOL = 1e-12

MOTION_TYPES = ('ptp', 'ptp_pose', 'home', 'lin', 'circ', 'spline', 'sequence')
#: Largest rate (Hz) at which the IK of a CP motion is solved when the sampling rate is
#: at least twice this: the IK runs at ``sampling_rate / m`` (``m = sampling_rate // IK_RATE``,
#: every ``m``-th sample a knot) and the samples between are quintic Hermite in joint space,
#: each verified like an IK solution (see :meth:`Planner.plan_lin`).
IK_RATE = 250

_log = logging.getLogger(__name__)


def load_robot(settings):
    """Load the robot model the settings name, with their per-joint overrides.

    ``urdf_path`` wins over ``robot``; ``base_frame``, ``tip_frame`` and ``joint_names``
    are passed on when set; ``joint_limits.max_acceleration``, ``joint_limits.max_jerk``
    and ``home_position`` (in the order of ``joint_names`` when given) replace the model's
    values.

    :param settings: a :class:`~cp_ptp_planner.core.settings.PlannerSettings`.
    :returns: a :class:`~cp_ptp_planner.core.kinematics.RobotModel`.
    :raises RobotModelError: unknown robot, unreadable URDF, unknown frame or joint.
    :raises InvalidInputError: per-joint values of the wrong length or outside the limits.
    """
    kwargs = {'tip_frame': settings.tip_frame or None,
              'base_frame': settings.base_frame or None,
              'joint_names': list(settings.joint_names) or None}
    if settings.urdf_path:
        robot = RobotModel.from_urdf(settings.urdf_path, **kwargs)
    else:
        robot = RobotModel.load(settings.robot, **kwargs)
    settings.check_against_model(robot.joint_names, robot.lower, robot.upper)
    if settings.joint_max_acceleration:
        robot.max_acceleration = _model_order(robot, settings,
                                              settings.joint_max_acceleration)
    if settings.joint_max_jerk:
        robot.max_jerk = _model_order(robot, settings, settings.joint_max_jerk)
    if settings.home_position:
        robot.home = _model_order(robot, settings, settings.home_position)
    return robot


def _model_order(robot, settings, values):
    """Reorder per-joint ``values`` given in ``settings.joint_names`` order to the model's."""
    values = np.asarray(values, dtype=float)
    if not settings.joint_names:
        return values.copy()
    index = {name: i for i, name in enumerate(settings.joint_names)}
    return np.array([values[index[name]] for name in robot.joint_names])


def ik_options(settings):
    """Build the kinematics ``IKOptions`` from the ``ik.*`` settings.

    :param settings: a :class:`~cp_ptp_planner.core.settings.PlannerSettings`.
    :returns: an :class:`~cp_ptp_planner.core.kinematics.IKOptions`.
    """
    ik = settings.ik
    return IKOptions(max_iterations=ik.max_iterations, tolerance=ik.tolerance,
                     damping=ik.damping, max_restarts=ik.max_restarts,
                     position_tolerance=ik.position_tolerance,
                     orientation_tolerance=ik.orientation_tolerance, max_step=ik.max_step,
                     error_damping=ik.error_damping, stall_iterations=ik.stall_iterations,
                     solutions=ik.solutions)


def cartesian_limits(settings):
    """Build the :class:`~cp_ptp_planner.core.cartesian.CartesianLimits` of the settings.

    :param settings: a :class:`~cp_ptp_planner.core.settings.PlannerSettings`.
    :returns: the limits.
    """
    c = settings.cartesian
    return CartesianLimits(c.max_velocity, c.max_acceleration, c.max_angular_velocity,
                           c.max_angular_acceleration, max_jerk=c.max_jerk,
                           max_angular_jerk=c.max_angular_jerk)


def _cp_options(settings):
    """Ramp and zero-rotation options of the CP planning for the settings.

    A stretched profile ramps for at least one sampling period (a setpoint then never
    carries an acceleration that lasts microseconds), and a rotation the IK would not even
    notice (below its orientation tolerance) is not planned.
    """
    return {'min_ramp_time': settings.sampling_period,
            'rotation_tolerance': settings.ik.orientation_tolerance}


#: The longest motion the planner accepts, seconds. Longer ones (an absurd
#: ``time_from_start``, a path of kilometres) are rejected before anything is sampled.
MAX_DURATION = 600.0


def _check_duration(kind, duration, hint):
    if not duration <= MAX_DURATION:
        raise InfeasibleTimingError(
            f'{kind}: the motion would take {duration:.6g} s, longer than the '
            f'{MAX_DURATION:g} s this planner accepts; {hint}')


def _still(q):
    """Return a zero-duration trajectory resting at ``q``."""
    q = np.asarray(q, dtype=float)
    z = np.zeros((1, q.size))
    return SampledJointTrajectory(np.zeros(1), q[None, :].copy(), z, z.copy())


def ik_stride(sampling_rate):
    """Return the samples per IK knot of a CP motion at ``sampling_rate`` (1: IK everywhere).

    :param sampling_rate: Hz.
    :returns: ``max(1, sampling_rate // IK_RATE)``.
    """
    return max(1, int(sampling_rate // IK_RATE))


@dataclass(frozen=True)
class InterpolatedJointPath(QuinticSampling, JointPathResult):
    """A CP motion whose IK was solved at knots, quintic Hermite in joint space between.

    The fields of :class:`~cp_ptp_planner.core.joint_path.JointPathResult` describe the
    knots (``times``, ``positions``, ... every ``stride``-th sample of the stream);
    :meth:`sample` interpolates them
    (:class:`~cp_ptp_planner.core.trajectory.QuinticSampling`: exact ``q``, ``qd``, ``qdd`` of
    the IK at the knots, consistent derivatives between). The planner verified every
    sample at the sampling rate: TCP within the IK tolerances of the path, every limit,
    the Jacobian's smallest singular value at or above the knots' ``singularity_threshold``.

    :ivar ik_rate: the rate of the knots, Hz.
    :ivar stride: stream samples per knot interval.
    """

    ik_rate: float = 0.0
    stride: int = 1


@dataclass(frozen=True)
class Plan:
    """A planned, checked motion: a joint trajectory plus what the server reports.

    :ivar kind: motion type, one of :data:`MOTION_TYPES`.
    :ivar trajectory: the joint trajectory (``duration`` and ``sample(t)``).
    :ivar joint_names: joint order of every array.
    :ivar times: ``(N,)`` sample times at the sampling rate, ``0 .. duration``.
    :ivar positions: ``(N, n)`` joint positions at ``times``; the last is the goal.
    :ivar velocities: ``(N, n)``.
    :ivar accelerations: ``(N, n)``.
    :ivar tcp_positions: ``(N, 3)`` TCP positions (FK of ``positions``), base frame.
    :ivar tcp_rotations: ``(N, 3, 3)`` TCP orientations.
    :ivar waypoints: ``(K, 3)`` the given points (start, via/spline points, goal).
    :ivar circle_center: ``(3,)`` for a CIRC, else ``None``.
    :ivar slowdown_factor: how much the CP timing was stretched for the joint limits
        (1.0: as planned in Cartesian space; PTP: 1.0).
    :ivar peak_velocity_fraction: largest ``|qd| / max_velocity`` over joints and samples.
    :ivar peak_acceleration_fraction: largest ``|qdd| / max_acceleration``.
    :ivar info: values for ``~/status`` (motion type, duration, ...), strings or numbers.
    :ivar motions: kind ``'sequence'``: the geometry of each item as planned on its own
        (what the advance run of :mod:`cp_ptp_planner.core.advance` needs to blend into
        its first item or continue its last); empty otherwise.
    """

    kind: str
    trajectory: object
    joint_names: tuple
    times: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    accelerations: np.ndarray
    tcp_positions: np.ndarray
    tcp_rotations: np.ndarray
    waypoints: np.ndarray
    circle_center: object = None
    slowdown_factor: float = 1.0
    peak_velocity_fraction: float = 0.0
    peak_acceleration_fraction: float = 0.0
    info: dict = field(default_factory=dict)
    motions: tuple = ()

    @property
    def duration(self):
        """Seconds from the first to the last setpoint (0 for a zero-length motion)."""
        return float(self.trajectory.duration)

    @property
    def start(self):
        """Joint positions at ``t = 0``."""
        return self.positions[0]

    @property
    def goal(self):
        """Joint positions at the end (exact goal)."""
        return self.positions[-1]

    def sample(self, t):
        """Sample the joint trajectory; see the joint-trajectory protocol.

        :param t: seconds (float or ``(N,)``), clamped to ``[0, duration]``.
        :returns: ``(q, qd, qdd)``.
        """
        return self.trajectory.sample(t)


class Planner:
    """Plan and check every motion type for one robot with (live-changeable) settings.

    Thread-safe: each call reads the settings once; the robot's FK/IK buffers are guarded
    by a lock (one plan at a time per planner).

    :param robot: a :class:`~cp_ptp_planner.core.kinematics.RobotModel` (e.g. from
        :func:`load_robot`).
    :param settings: :class:`~cp_ptp_planner.core.settings.PlannerSettings`; default
        settings when ``None``.
    :raises InvalidInputError: settings that do not fit the robot.
    """

    def __init__(self, robot, settings=None):
        self.robot = robot
        self._lock = threading.Lock()
        self._settings = None
        self.settings = settings if settings is not None else PlannerSettings()
        self._obstacles = ()
        self._scene = None
        self._scene_key = None
        #: Said once (logged, and kept here) when the robot has no collision geometry.
        self.collision_note = ''
        objects_file = self._settings.collision.objects_file
        if objects_file:
            self.set_obstacles(load_obstacles(find_objects_file(objects_file)))

    @property
    def settings(self):
        """The current :class:`~cp_ptp_planner.core.settings.PlannerSettings`."""
        return self._settings

    @settings.setter
    def settings(self, settings):
        if not isinstance(settings, PlannerSettings):
            raise InvalidInputError(f'settings must be a PlannerSettings, got {settings!r}')
        settings.check_against_model(self.robot.joint_names, self.robot.lower,
                                     self.robot.upper)
        self._settings = settings

    @property
    def joint_names(self):
        """Planned joints, the order of every joint vector."""
        return tuple(self.robot.joint_names)

    def home(self, settings=None):
        """Home configuration: ``home_position`` if set, else the model's home.

        :returns: ``(n,)`` array.
        """
        s = settings or self._settings
        if s.home_position:
            return _model_order(self.robot, s, s.home_position)
        return np.array(self.robot.home, dtype=float)

    def tcp_pose(self, q):
        """TCP pose of ``q`` (forward kinematics, guarded like the planning calls).

        :param q: ``(n,)`` configuration.
        :returns: ``pinocchio.SE3`` in the base frame.
        """
        q = self._q(q, 'the configuration')
        with self._lock:
            return self.robot.fk(q)

    # ----------------------------------------------------------------- collisions

    @property
    def obstacles(self):
        """The obstacles every plan is checked against (a tuple of ``Obstacle``)."""
        return self._obstacles

    def set_obstacles(self, obstacles):
        """Replace the obstacles (base frame) every following plan is checked against.

        :param obstacles: list of :class:`~cp_ptp_planner.core.collision.Obstacle` (unique
            names); empty for none.
        :raises InvalidInputError: not obstacles, or a name used twice.
        """
        obstacles = tuple(obstacles)
        for o in obstacles:
            if not isinstance(o, Obstacle):
                raise InvalidInputError(f'set_obstacles takes Obstacle objects, got {o!r}')
        names = [o.name for o in obstacles]
        duplicates = sorted({n for n in names if names.count(n) > 1})
        if duplicates:
            raise InvalidInputError(f'obstacle name(s) used more than once: {duplicates}')
        with self._lock:
            self._obstacles = obstacles

    def _collision_scene(self, s):
        """Return the scene of the current obstacles and padding (lock held).

        ``None`` for a robot without collision geometry.
        """
        if not self.robot.has_collision_geometry:
            if not self.collision_note:
                self.collision_note = (
                    f'robot {self.robot.name} has no collision geometry '
                    f'({self.robot.collision_geometry.note}): plans are not checked for '
                    'collisions')
                _log.warning(self.collision_note)
            return None
        key = (self._obstacles, s.collision.padding)
        if self._scene is None or self._scene_key != key:
            self._scene = self.robot.collision_scene(self._obstacles, s.collision.padding)
            self._scene_key = key
        return self._scene

    def prepare_collisions(self):
        """Load the collision geometry now (else the first plan does: up to a second).

        :returns: ``True`` when plans are checked for collisions, ``False`` when the robot
            has no collision geometry (:attr:`collision_note` says why).
        """
        with self._lock:
            return self._collision_scene(self._settings) is not None

    def collisions(self, q):
        """Pairs in contact at ``q`` (self and the planner's obstacles, with padding).

        :param q: ``(n,)`` configuration.
        :returns: ``[(name_a, name_b), ...]``, empty when free or nothing can be checked.
        """
        q = self._q(q, 'the configuration')
        with self._lock:
            scene = self._collision_scene(self._settings)
            return [] if scene is None else scene.collisions(q)

    def distance(self, q):
        """Smallest distance at ``q`` over the checked pairs (padding included), m.

        :param q: ``(n,)`` configuration.
        :returns: a float (negative: overlap; ``inf`` when nothing can be checked).
        """
        q = self._q(q, 'the configuration')
        with self._lock:
            scene = self._collision_scene(self._settings)
            return math.inf if scene is None else scene.distance(q)

    def link_points(self, q):
        """Origins of the joints and the TCP at ``q`` in the base frame (a stick figure).

        :param q: ``(n,)`` configuration.
        :returns: ``(n + 2, 3)``: base, each joint, TCP.
        """
        q = self._q(q, 'the configuration')
        robot = self.robot
        with self._lock:
            data = robot.model.createData()
            pin.forwardKinematics(robot.model, data, q)
            tip = pin.updateFramePlacement(robot.model, data, robot.tip_frame_id)
            bMo = robot.base_placement.inverse()
            points = [bMo.act(data.oMi[j].translation) for j in range(1, robot.model.njoints)]
            return np.vstack([bMo.act(np.zeros(3))] + points + [bMo.act(tip.translation)])

    def _check_collisions(self, kind, trajectory, times, q, qd, s, info):
        if not s.collision.enabled:
            info['collision_check'] = 'disabled'
            return
        started = time.perf_counter()
        with self._lock:
            scene = self._collision_scene(s)
            if scene is None:
                info['collision_check'] = 'no collision geometry'
                return
            checked = scene.check_motion(kind, trajectory, times, q, qd,
                                         self.robot.max_acceleration, s.collision.max_step)
        info['collision_check'] = f'{len(self._obstacles)} obstacle(s)'
        info['collision_checks'] = checked
        info['collision_time'] = time.perf_counter() - started

    # ----------------------------------------------------------------- inputs

    def _q(self, q, what):
        q = np.asarray(q, dtype=float).reshape(-1)
        n = len(self.joint_names)
        if q.size != n:
            raise InvalidInputError(
                f'{what} has {q.size} values but the robot has {n} joints '
                f'({", ".join(self.joint_names)})')
        bad = np.flatnonzero(~np.isfinite(q))
        if bad.size:
            raise InvalidInputError(
                f'{what} is not finite for joint {self.joint_names[bad[0]]}: {q[bad[0]]}')
        return q

    def _start(self, q0):
        q0 = self._q(q0, 'the start configuration')
        lo, up = self.robot.lower, self.robot.upper
        for i, name in enumerate(self.joint_names):
            if not lo[i] - 1e-6 <= q0[i] <= up[i] + 1e-6:
                raise JointLimitError(
                    f'the start configuration has joint {name} at {q0[i]:.6g} rad, outside '
                    f'its limits [{lo[i]:.6g}, {up[i]:.6g}]; move it back inside first')
        return np.clip(q0, lo, up)

    @staticmethod
    def _pose(pose, what):
        if not isinstance(pose, pin.SE3):
            raise InvalidInputError(f'{what} must be a pinocchio.SE3, got {type(pose).__name__}')
        if not (np.all(np.isfinite(pose.translation)) and np.all(np.isfinite(pose.rotation))):
            raise InvalidInputError(f'{what} contains NaN or Inf')
        return pose

    # ----------------------------------------------------------------- PTP

    def plan_ptp_joints(self, q0, points, times=None, kind='ptp'):
        """PTP from ``q0`` through each point in turn, stopping at each.

        :param q0: ``(n,)`` start configuration.
        :param points: ``(M, n)`` joint positions (``M >= 1``), robot joint order.
        :param times: ``None`` or ``M`` arrival times (s from the start of the request);
            ``0`` (or ``None``) for a point means as fast as the limits allow; a positive
            time asks for that arrival: the segment is stretched when feasible.
        :param kind: motion type reported (``'ptp'``, ``'ptp_pose'``, ``'home'``).
        :returns: a checked :class:`Plan`.
        :raises InvalidInputError: wrong shape, NaN, negative times (naming the point).
        :raises JointLimitError: a point outside the position limits (naming point, joint).
        :raises InfeasibleTimingError: an arrival time earlier than feasible; its
            ``minimum_duration`` is the earliest feasible arrival time of that point.
        """
        started = time.perf_counter()
        s = self._settings
        q0 = self._start(q0)
        pts = self._points(points)
        arrivals = self._arrivals(times, len(pts))
        lo, up = self.robot.lower, self.robot.upper
        names = list(self.joint_names)
        for i, p in enumerate(pts):
            for j in range(len(names)):
                if not lo[j] <= p[j] <= up[j]:
                    raise JointLimitError(
                        f'point {i}: joint {names[j]} target {p[j]:.6g} rad is outside its '
                        f'limits [{lo[j]:.6g}, {up[j]:.6g}]')
        vmax, amax = self.robot.max_velocity, self.robot.max_acceleration
        common = {'velocity_scaling': s.ptp.velocity_scaling,
                  'acceleration_scaling': s.ptp.acceleration_scaling, 'joint_names': names,
                  'min_ramp_time': s.sampling_period, 'max_jerk': self.robot.max_jerk}
        segments = []
        previous, clock = q0, 0.0
        for i, p in enumerate(pts):
            if np.max(np.abs(p - previous)) <= SAME_Q_TOL and not arrivals[i]:
                previous = p
                continue
            fastest = plan_ptp(previous, p, vmax, amax, s.ptp.profile, s.ptp.sync, **common)
            seg = fastest
            if arrivals[i]:
                wanted = arrivals[i] - clock
                earliest = clock + fastest.duration
                if wanted < fastest.duration * (1.0 - 1e-9):
                    raise InfeasibleTimingError(
                        f'point {i}: arrival at {arrivals[i]:.6g} s is too early; within the '
                        f'joint limits (velocity scaling {s.ptp.velocity_scaling:g}, '
                        f'acceleration scaling {s.ptp.acceleration_scaling:g}) it can arrive '
                        f'at {earliest:.6g} s at the earliest; ask for time_from_start >= '
                        f'{earliest:.6g} s or 0 for as fast as possible',
                        minimum_duration=earliest)
                if wanted > fastest.duration:
                    seg = plan_ptp(previous, p, vmax, amax, s.ptp.profile, s.ptp.sync,
                                   duration=wanted, **common)
            if seg.duration > 0.0:
                segments.append(seg)
                clock += seg.duration
            previous = p
        if segments:
            trajectory = PTPSequence(np.vstack([q0, pts]), segments, names)
        else:
            trajectory = _still(q0)
        waypoints = self.robot.fk_batch(np.vstack([q0, pts]))[0]
        info = {'profile': s.ptp.profile, 'sync': s.ptp.sync, 'points': len(pts),
                'velocity_scaling': s.ptp.velocity_scaling,
                'acceleration_scaling': s.ptp.acceleration_scaling}
        return self._finish(kind, trajectory, waypoints, None, 1.0, info, started, s,
                            goal=pts[-1])

    def plan_ptp_pose(self, q0, pose):
        """PTP to the IK solution of ``pose`` nearest ``q0``.

        :param q0: ``(n,)`` start configuration.
        :param pose: ``pinocchio.SE3`` of the TCP in the base frame.
        :returns: a checked :class:`Plan` of kind ``'ptp_pose'``.
        :raises UnreachableError: IK found no solution within the limits (with its reason).
        """
        q0 = self._start(q0)
        q_goal = self._ik(self._pose(pose, 'the goal pose'), q0, 'the goal pose')
        plan = self.plan_ptp_joints(q0, q_goal[None, :], kind='ptp_pose')
        return plan

    def plan_home(self, q0):
        """PTP to the home configuration (``home_position``, else the model's home).

        :param q0: ``(n,)`` start configuration.
        :returns: a checked :class:`Plan` of kind ``'home'``.
        """
        return self.plan_ptp_joints(q0, self.home()[None, :], kind='home')

    # ----------------------------------------------------------------- CP

    def plan_lin(self, q0, goal, start_pose=None):
        """Straight-line TCP motion from the TCP pose of ``q0`` (or ``start_pose``) to ``goal``.

        :param q0: ``(n,)`` current configuration (the IK seed).
        :param goal: ``pinocchio.SE3`` goal pose.
        :param start_pose: optional start pose (plan-only requests); the joint start is
            then its IK solution nearest ``q0``.
        :returns: a checked :class:`Plan` of kind ``'lin'``.
        :raises PlanningError: unreachable pose, position limit, singularity, branch flip.
        """
        s = self._settings
        q0, start = self._cp_start(q0, start_pose)
        goal = self._pose(goal, 'the goal pose')
        ct = plan_lin(start, goal, cartesian_limits(s), profile=s.cartesian.profile,
                      orientation=s.cartesian.orientation, **_cp_options(s),
                      translation_tolerance=s.ik.position_tolerance)
        return self._plan_cp('lin', ct, q0, s, {'orientation': s.cartesian.orientation})

    def plan_circ(self, q0, via, goal, start_pose=None):
        """Circular TCP motion from the TCP pose of ``q0`` through ``via`` to ``goal``.

        :param q0: ``(n,)`` current configuration.
        :param via: ``(3,)`` position on the arc (base frame).
        :param goal: ``pinocchio.SE3`` goal pose.
        :param start_pose: optional start pose instead of the TCP pose of ``q0``.
        :returns: a checked :class:`Plan` of kind ``'circ'``.
        :raises DegenerateGeometryError: coincident or collinear points.
        """
        s = self._settings
        q0, start = self._cp_start(q0, start_pose)
        goal = self._pose(goal, 'the goal pose')
        via = np.asarray(via, dtype=float).reshape(-1)
        if via.size != 3 or not np.all(np.isfinite(via)):
            raise InvalidInputError(f'the via point must be 3 finite numbers, got {via}')
        ct = plan_circ(start, via, goal, cartesian_limits(s), profile=s.cartesian.profile,
                       orientation=s.cartesian.orientation, **_cp_options(s))
        return self._plan_cp('circ', ct, q0, s, {'orientation': s.cartesian.orientation})

    def plan_spline(self, q0, poses, start_pose=None):
        """Spline TCP motion from the TCP pose of ``q0`` through ``poses``.

        A first pose equal to the start pose (same position and orientation) is dropped,
        so a path that repeats the current pose is accepted.

        :param q0: ``(n,)`` current configuration.
        :param poses: list of ``pinocchio.SE3`` (at least one after the start).
        :param start_pose: optional start pose instead of the TCP pose of ``q0``.
        :returns: a checked :class:`Plan` of kind ``'spline'``.
        :raises DegenerateGeometryError: duplicate consecutive points.
        """
        s = self._settings
        q0, start = self._cp_start(q0, start_pose)
        poses = [self._pose(p, f'spline pose {i}') for i, p in enumerate(poses)]
        if poses and _same_pose(poses[0], start):
            poses = poses[1:]
        if not poses:
            return self._plan_zero('spline', q0, s, {'kind': s.spline.kind})
        ct = plan_spline([start] + poses, cartesian_limits(s), kind=s.spline.kind,
                         tau=s.spline.tau, profile=s.cartesian.profile)
        return self._plan_cp('spline', ct, q0, s, {'kind': s.spline.kind,
                                                   'tau': s.spline.tau})

    # ----------------------------------------------------------------- sequences

    def plan_sequence(self, q0, items):
        """Plan consecutive motions as one, flying by the junctions within blend spheres.

        Around each junction (the TCP where a motion ends) lies a sphere of the radius of
        that item (``SequenceItem.blend_radius``, ``None``: the ``blend_radius`` setting).
        Outside the spheres the TCP follows each motion's own path (a LIN its line, a CIRC
        its circle, a PTP the straight joint-space line from its start to its goal);
        inside, a smooth transition joins them without stopping, inside the sphere when a
        LIN or CIRC takes part. The whole run is timed jointly within every joint limit
        (and the Cartesian limits on the LIN/CIRC parts). A radius is reduced to half of
        each adjacent TCP path; a reversal, a transition that does not fit, or a blend that
        would not save time gives an exact stop. ``plan.info['blends']`` has one dict per
        junction: ``requested``, ``radius`` (used; 0 = exact stop), ``reason`` (why it was
        reduced or not blended; '' otherwise), ``center`` (the junction point) and
        ``window`` (start and end time of the transition, s); ``plan.info['item_windows']``
        has the start and end time of each item's own path between the spheres. The last
        item ends at rest at its goal.

        :param q0: ``(n,)`` start configuration.
        :param items: list of :class:`SequenceItem`.
        :returns: a checked :class:`Plan` of kind ``'sequence'``.
        :raises InvalidInputError: an empty list or an item that is not a SequenceItem.
        :raises PlanningError: an item that is infeasible on its own (the message names
            the item and why).
        """
        return _plan_sequence(self, q0, items, ik_options(self._settings))

    def _cp_start(self, q0, start_pose):
        q0 = self._start(q0)
        if start_pose is None:
            with self._lock:
                return q0, self.robot.fk(q0)
        start_pose = self._pose(start_pose, 'the start pose')
        return self._ik(start_pose, q0, 'the start pose'), start_pose

    def _plan_zero(self, kind, q0, s, info):
        waypoints = self.robot.fk_batch(q0[None, :])[0]
        return self._finish(kind, _still(q0), waypoints, None, 1.0, info, time.perf_counter(),
                            s, goal=q0)

    def _plan_cp(self, kind, ct, q0, s, info):
        started = time.perf_counter()
        info = dict(info, profile=s.cartesian.profile, path_length=float(ct.path.length),
                    rotation_angle=float(getattr(ct, 'rotation_distance', 0.0)))
        if ct.duration <= 0.0:
            return self._finish(kind, _still(q0), ct.waypoints, ct.circle_center, 1.0, info,
                                started, s, goal=q0)
        # Cheap checks before sampling the path: every given point within the arm's reach,
        # and a duration that can be sampled (a goal kilometres away is not a plan).
        for i, p in enumerate(np.atleast_2d(ct.waypoints)[1:], start=1):
            beyond = self.robot.distance_beyond_reach(p)
            if beyond > 0.0:
                raise UnreachableError(
                    f'{kind}: point {i} at ({p[0]:.4g}, {p[1]:.4g}, {p[2]:.4g}) m is '
                    f'{beyond:.4g} m beyond the reach of the arm; choose a point closer to '
                    'the base')
        _check_duration(kind, float(ct.duration),
                        'the path is too long for the cartesian speed limits; split it or '
                        'raise cartesian.max_velocity')
        stride = ik_stride(s.sampling_rate)
        verified = None
        with self._lock:
            if stride > 1:
                jt = to_joint_trajectory(ct, self.robot, q0, s.sampling_rate / stride,
                                         ik_options=ik_options(s),
                                         retiming=s.cartesian.retiming)
                verified = self._interpolate(jt, stride, s)
            if verified is None:
                # IK at every sample: the rate is at most twice IK_RATE, or the interpolant
                # left the path or a limit somewhere (then this is the plan, as before).
                jt = to_joint_trajectory(ct, self.robot, q0, s.sampling_rate,
                                         ik_options=ik_options(s),
                                         retiming=s.cartesian.retiming)
            else:
                jt = verified[0]
        info['ik_rate'] = float(jt.ik_rate if verified is not None else s.sampling_rate)
        slowdown = float(getattr(jt, 'slowdown_factor', 1.0))
        info['retiming'] = str(getattr(jt, 'retiming', 'none'))
        deviation = getattr(jt, 'max_path_deviation', None)
        if deviation is not None:
            info['max_path_deviation'] = float(deviation)
        plan = self._finish(kind, jt, ct.waypoints, ct.circle_center, slowdown, info, started,
                            s, goal=None, cartesian=getattr(jt, 'cartesian', ct),
                            verified=None if verified is None else verified[1])
        return plan

    def _interpolate(self, jt, stride, s):
        """Interpolate IK knots to the sampling rate and verify every sample (lock held).

        :param jt: the :class:`JointPathResult` of the IK at ``sampling_rate / stride``.
        :returns: ``(InterpolatedJointPath, (times, q, qd, qdd, P, R, state))`` with the
            samples at the sampling rate, their TCP poses and the Cartesian state there; or
            ``None`` when a sample leaves the path by more than the IK tolerances,
            exceeds a joint limit or has a Jacobian nearer singular than the knots'
            ``singularity_threshold`` (the caller then solves the IK at every sample).
        """
        robot = self.robot
        path = InterpolatedJointPath(**{f.name: getattr(jt, f.name) for f in fields(jt)},
                                     ik_rate=s.sampling_rate / stride, stride=stride)
        times = sample_times(path.duration, s.sampling_rate)
        q, qd, qdd = path.sample(times)
        # The same bounds the IK pass enforced at its samples, now at every sample.
        span = robot.upper - robot.lower
        bound = 1.0 + ENFORCE_RTOL
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(qd)) and np.all(np.isfinite(qdd))
                and np.all(q >= robot.lower - ENFORCE_RTOL * span)
                and np.all(q <= robot.upper + ENFORCE_RTOL * span)
                and np.all(np.abs(qd) <= robot.max_velocity * bound)
                and np.all(np.abs(qdd) <= robot.max_acceleration * bound)):
            return None
        analytic = robot.analytic_ik
        chain = analytic.chain(q) if analytic is not None else None
        P, R = chain[:2] if chain is not None else self._fk(q)
        state = jt.cartesian.sample_state(times)
        e_p = np.linalg.norm(P - state[0], axis=1)
        e_r = rotation_angles(state[1], R)
        if e_p.max() > s.ik.position_tolerance or e_r.max() > s.ik.orientation_tolerance:
            return None
        # The singularity check the IK pass ran at the knots, now at the samples between
        # them: a motion whose Jacobian dips below the threshold there takes the IK at
        # every sample, which reports it (as it always did at this rate).
        between = np.flatnonzero(np.arange(times.size) % stride != 0)
        between = between[between < times.size - 1]
        if chain is not None:
            p, _, axes, points = chain
            J = analytic.jacobian_from_chain(p[between], axes[between], points[between])
        else:
            J = np.array([robot.jacobian(q[k]) for k in between]).reshape(
                between.size, 6, robot.n_joints)
        dip = None
        if between.size and J.shape[1] == J.shape[2]:
            dip = first_singular_sample(J, jt.singularity_threshold)
        elif between.size:      # not six joints: exact values (as the Newton tracking's)
            sv = np.linalg.svd(J, compute_uv=False)[:, -1]
            low = np.flatnonzero(~(sv >= jt.singularity_threshold))
            dip = (int(low[0]), float(sv[low[0]])) if low.size else None
        if dip is not None:
            k = int(between[dip[0]])
            _log.debug('the interpolated sample at t=%.4f s has a smallest Jacobian singular '
                       'value of %.3g (< %.3g) between two knots; solving the IK at every '
                       'sample', times[k], dip[1], jt.singularity_threshold)
            return None
        # The deviations reported are those of every sample, not only of the knots.
        path = replace(path, max_path_deviation=max(jt.max_path_deviation, float(e_p.max())),
                       max_orientation_deviation=max(jt.max_orientation_deviation,
                                                     float(e_r.max())))
        return path, (times, q, qd, qdd, P, R, state)

    def _fk(self, Q):
        """TCP poses ``(P (N, 3), R (N, 3, 3))`` of ``Q`` (lock held).

        All at once with the closed-form solver's product of exponentials where the robot
        has one (checked against Pinocchio's forward kinematics when it was loaded),
        otherwise Pinocchio configuration by configuration.
        """
        analytic = self.robot.analytic_ik
        if analytic is not None and Q.shape[0] > 0:
            return analytic.fk(Q)
        return self.robot.fk_batch(Q)

    def _ik(self, pose, seed, what):
        with self._lock:
            result = self.robot.ik(pose, seed, ik_options(self._settings))
        if not result.success:
            p = pose.translation
            raise UnreachableError(
                f'{what} at ({p[0]:.4g}, {p[1]:.4g}, {p[2]:.4g}) m cannot be reached: '
                f'{result.reason}')
        return np.asarray(result.q, dtype=float)

    # ----------------------------------------------------------------- checks

    def check_trajectory(self, kind, trajectory, waypoints=None, info=None):
        """Sample any joint trajectory at the rate, check it, and wrap it in a :class:`Plan`.

        :param kind: motion type to report.
        :param trajectory: an object with ``duration`` and ``sample(t)``.
        :param waypoints: ``(K, 3)`` points to show; default: TCP at start and end.
        :param info: extra status values.
        :returns: a checked :class:`Plan`.
        :raises PlanningError: a sample outside the limits, NaN, a jump, not at rest at the
            end (naming the joint and the time).
        """
        s = self._settings
        if waypoints is None:
            q_ends = np.vstack([trajectory.sample(0.0)[0],
                                trajectory.sample(float(trajectory.duration))[0]])
            with self._lock:
                waypoints = self.robot.fk_batch(q_ends)[0]
        return self._finish(kind, trajectory, waypoints, None, 1.0, dict(info or {}),
                            time.perf_counter(), s, goal=None)

    def _points(self, points):
        try:
            pts = np.array(points, dtype=float)
        except (TypeError, ValueError):
            raise InvalidInputError('points must be an (M, n) array of joint positions') \
                from None
        n = len(self.joint_names)
        if pts.ndim == 1 and pts.size == n:
            pts = pts[None, :]
        if pts.ndim != 2 or pts.shape[0] < 1 or pts.shape[1] != n:
            raise InvalidInputError(
                f'points must be an (M, {n}) array (M >= 1 points of the joints '
                f'{", ".join(self.joint_names)}), got shape {pts.shape}')
        for r, c in zip(*np.nonzero(~np.isfinite(pts))):
            raise InvalidInputError(
                f'point {r}: joint {self.joint_names[c]} is {pts[r, c]}; positions must be '
                'finite')
        return pts

    @staticmethod
    def _arrivals(times, m):
        if times is None:
            return [0.0] * m
        times = [0.0 if t is None else t for t in list(times)]
        if len(times) != m:
            raise InvalidInputError(f'{len(times)} times given for {m} points; give one per '
                                    'point (0 for as fast as possible)')
        out = []
        for i, t in enumerate(times):
            t = float(t)
            if not math.isfinite(t) or t < 0.0 or t > MAX_DURATION:
                raise InvalidInputError(
                    f'point {i}: time_from_start {t:g} s must be finite and between 0 and '
                    f'{MAX_DURATION:g} s (0: as fast as possible)')
            out.append(t)
        return out

    def _finish(self, kind, trajectory, waypoints, center, slowdown, info, started, s, *,
                goal, cartesian=None, verified=None):
        """Sample ``trajectory`` at the rate, check every sample and build the :class:`Plan`.

        ``verified``: ``(times, q, qd, qdd, P, R, state)`` of :meth:`_interpolate`, the
        samples (``trajectory.sample(times)``) with their TCP poses and the Cartesian state,
        computed already; they are checked here like any others.
        """
        rate = s.sampling_rate
        _check_duration(kind, float(trajectory.duration),
                        'split it into shorter motions or raise the speed limits')
        state = None
        if verified is not None:
            times, q, qd, qdd, P, R, state = verified
        else:
            times = sample_times(float(trajectory.duration), rate)
            q, qd, qdd = trajectory.sample(times)
            q, qd, qdd = (np.array(a, dtype=float).reshape(times.size, -1)
                          for a in (q, qd, qdd))
        if goal is not None and np.max(np.abs(q[-1] - goal)) > 1e-9:
            raise PlanningError(f'{kind}: the last sample misses the goal by '
                                f'{np.max(np.abs(q[-1] - goal)):.3g} rad (internal error)')
        self._check_samples(kind, times, q, qd, qdd)
        if np.max(np.abs(qd[-1])) > END_VELOCITY_TOL:
            raise PlanningError(f'{kind}: the motion does not end at rest (joint velocity '
                                f'{np.max(np.abs(qd[-1])):.3g} rad/s; internal error)')
        info = dict(info)
        self._check_collisions(kind, trajectory, times, q, qd, s, info)
        if verified is None:
            measured = _measured_samples(trajectory, times, q, cartesian)
            if measured is None:
                with self._lock:
                    P, R = self._fk(q)
            else:
                P, R, state = measured
        if cartesian is not None:
            if cartesian.duration > 0 and not math.isclose(
                    float(cartesian.duration), float(trajectory.duration), rel_tol=1e-6,
                    abs_tol=1e-9):
                # The joint trajectory was re-timed: compare against a uniform time scaling.
                cartesian = cartesian.time_scaled(float(trajectory.duration)
                                                  / float(cartesian.duration))
            info['peak_tcp_acceleration'] = self._check_on_path(kind, cartesian, times, P, R,
                                                                state)
        vfrac = float(np.max(np.abs(qd) / self.robot.max_velocity))
        afrac = float(np.max(np.abs(qdd) / self.robot.max_acceleration))
        info.update({'motion_type': kind, 'duration': float(trajectory.duration),
                     'slowdown_factor': float(slowdown), 'peak_velocity_fraction': vfrac,
                     'peak_acceleration_fraction': afrac, 'samples': int(times.size),
                     'planning_time': time.perf_counter() - started})
        return Plan(kind=kind, trajectory=trajectory, joint_names=self.joint_names,
                    times=times, positions=q, velocities=qd, accelerations=qdd,
                    tcp_positions=P, tcp_rotations=R,
                    waypoints=np.atleast_2d(np.asarray(waypoints, dtype=float)),
                    circle_center=None if center is None else np.asarray(center, float),
                    slowdown_factor=float(slowdown), peak_velocity_fraction=vfrac,
                    peak_acceleration_fraction=afrac, info=info)

    def _check_samples(self, kind, times, q, qd, qdd):
        names = self.joint_names
        robot = self.robot
        for what, arr in (('position', q), ('velocity', qd), ('acceleration', qdd)):
            bad = np.argwhere(~np.isfinite(arr))
            if bad.size:
                k, j = bad[0]
                raise PlanningError(
                    f'{kind}: the planned {what} of joint {names[j]} is not finite at '
                    f't = {times[k]:.4g} s (internal error; nothing was executed)')
        _first_violation(kind, 'position', times, q, robot.lower - POSITION_TOL,
                         robot.upper + POSITION_TOL, names, 'rad', JointLimitError,
                         (robot.lower, robot.upper))
        vmax = robot.max_velocity * (1.0 + CHECK_RTOL) + 1e-12
        _first_violation(kind, 'velocity', times, qd, -vmax, vmax, names, 'rad/s',
                         PlanningError, (-robot.max_velocity, robot.max_velocity))
        amax = robot.max_acceleration * (1.0 + CHECK_RTOL) + 1e-12
        _first_violation(kind, 'acceleration', times, qdd, -amax, amax, names, 'rad/s^2',
                         PlanningError, (-robot.max_acceleration, robot.max_acceleration))
        if times.size > 1:
            step = np.abs(np.diff(q, axis=0))
            allowed = (np.diff(times)[:, None] * robot.max_velocity * (1.0 + CHECK_RTOL)
                       + 1e-9)
            bad = np.argwhere(step > allowed)
            if bad.size:
                k, j = bad[0]
                raise PlanningError(
                    f'{kind}: joint {names[j]} jumps by {step[k, j]:.4g} rad between '
                    f't = {times[k]:.4g} s and {times[k + 1]:.4g} s, more than its velocity '
                    f'limit allows in that time (nothing was executed)')

    def _check_on_path(self, kind, cartesian, times, P, R, state=None):
        """FK of the joint samples must lie on the planned TCP path (IK solved everywhere).

        :param state: ``cartesian.sample_state(times)`` when computed already.
        :returns: the largest TCP acceleration along the path (m/s^2, tangential and
            centripetal together).
        """
        Pc, Rc, _, _, a, _ = cartesian.sample_state(times) if state is None else state
        dp = np.linalg.norm(P - Pc, axis=1)
        k = int(np.argmax(dp))
        if dp[k] > PATH_TOLERANCE:
            raise UnreachableError(
                f'{kind}: the TCP leaves the planned path by {dp[k] * 1000:.3g} mm at '
                f't = {times[k]:.4g} s (inverse kinematics did not follow the path there)')
        dR = np.einsum('nji,njk->nik', R, Rc)
        cos = np.clip((np.trace(dR, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)
        angle = np.arccos(cos)
        k = int(np.argmax(angle))
        if angle[k] > ORIENTATION_TOLERANCE:
            raise UnreachableError(
                f'{kind}: the TCP orientation leaves the planned one by {angle[k]:.3g} rad at '
                f't = {times[k]:.4g} s (inverse kinematics did not follow the path there)')
        return float(np.max(np.linalg.norm(a, axis=1))) if times.size else 0.0


def _measured_samples(trajectory, times, q, cartesian):
    """TCP poses and Cartesian state the IK pass computed for exactly these samples.

    The closed form's verification took Pinocchio's FK of every sample it kept and the
    path's state at their times (``JointPathResult.sample_poses``); when ``q`` is the
    configurations it measured (bit for bit, at the same times) and ``cartesian`` the
    trajectory they were solved on, not to be time-scaled, its FK and state are those of
    ``q``: the checks of :meth:`Planner._finish` run on them instead of computing them
    again.

    :returns: ``(P, R, state)`` or ``None`` (compute them).
    """
    kept = getattr(trajectory, 'sample_poses', None)
    if kept is None or cartesian is None or kept[0] is not cartesian:
        return None
    if not math.isclose(float(cartesian.duration), float(trajectory.duration), rel_tol=1e-6,
                        abs_tol=1e-9):
        return None
    if not (np.array_equal(kept[1], times) and np.array_equal(kept[2], q)):
        return None
    return kept[3], kept[4], kept[5]


def _first_violation(kind, what, times, values, low, high, names, unit, error, nominal):
    bad = np.argwhere((values < low) | (values > high))
    if not bad.size:
        return
    k, j = bad[0]
    if what == 'position':
        side, limit = ('upper', nominal[1][j]) if values[k, j] > high[j] else \
            ('lower', nominal[0][j])
        text = f'is beyond its {side} limit {limit:.6g} {unit}'
    else:
        text = f'exceeds its limit {nominal[1][j]:.6g} {unit} in magnitude'
    raise error(
        f'{kind}: joint {names[j]} {what} {values[k, j]:.6g} {unit} at t = {times[k]:.4g} s '
        f'{text} (nothing was executed)')


def _same_pose(a, b):
    dp = np.linalg.norm(a.translation - b.translation)
    angle = np.linalg.norm(pin.log3(a.rotation.T @ b.rotation))
    return dp <= SAME_POSE_TOL and angle <= SAME_POSE_TOL
