"""Robot model and forward kinematics with Pinocchio.

A :class:`RobotModel` is a Pinocchio model reduced to the planned joints (the joints that
move the tip frame; grippers and fingers are locked), with the joint limits the planner
needs:

- position and velocity limits from the URDF;
- acceleration limits from ``config/robots.yaml`` (URDFs carry none);
- a default home configuration from the same file.

Poses are always *the tip frame expressed in the base frame*, as ``pinocchio.SE3``, SI
units (m, rad).

Inverse kinematics (:meth:`RobotModel.ik`) lives in :mod:`cp_ptp_planner.core.ik`: closed
form for arms of the UR shape and (the last joint held) for seven-joint arms of the
Panda's shape, a damped Newton solver with joint limits and restarts for every arm and as
the fallback. ``IKOptions`` and ``IKResult`` are importable from here
too.

A ``RobotModel`` owns its Pinocchio ``Data``: it is cheap to query from one thread; use
one instance per thread.
"""

import math
import os
import pathlib
import sys

import numpy as np
import pinocchio as pin
import yaml

from cp_ptp_planner.core.errors import (
    InvalidInputError, JointLimitError, RobotModelError)
from cp_ptp_planner.core.ik import (
    AnalyticIK, IKOptions, IKResult, NumericIK, solve_ik, SphericalShoulderIK)

__all__ = ['IKOptions', 'IKResult', 'RobotModel', 'SUPPORTED_ROBOTS', 'load_robot_config']

#: Joint jerk limit (rad/s^3) of a model with none given: a 0.1 s ramp to 5 rad/s^2.
DEFAULT_MAX_JERK = 50.0

# example-robot-data files of the supported robots: (package directory, subdirectory,
# URDF file). Looked up here rather than through ``example_robot_data.load``, which maps
# 'ur3' to the UR5 loader (and so to ur5_robot.urdf) in example-robot-data 5.0.
_ERD_URDFS = {
    'ur3': ('ur_description', 'urdf', 'ur3_robot.urdf'),
    'ur5': ('ur_description', 'urdf', 'ur5_robot.urdf'),
    'ur10': ('ur_description', 'urdf', 'ur10_robot.urdf'),
    'panda': ('panda_description', 'urdf', 'panda.urdf'),
    'xarm7': ('xarm_description', 'urdf', 'xarm7.urdf'),
    'z1': ('z1_description', 'urdf', 'z1.urdf'),
}

# SRDFs with the disabled collision pairs: (package directory, subdirectory, file). The
# UR3 and UR10 have none of their own; their links carry the UR5's names and the same
# neighbours, so the UR5's pairs fit them.
_ERD_SRDFS = {
    'ur3': ('ur_description', 'srdf', 'ur5.srdf'),
    'ur5': ('ur_description', 'srdf', 'ur5.srdf'),
    'ur10': ('ur_description', 'srdf', 'ur5.srdf'),
    'panda': ('panda_description', 'srdf', 'panda.srdf'),
    'xarm7': ('xarm_description', 'srdf', 'xarm7.srdf'),
    'z1': ('z1_description', 'srdf', 'z1.srdf'),
}

#: Names accepted by :meth:`RobotModel.load`.
SUPPORTED_ROBOTS = tuple(sorted(_ERD_URDFS))


def _config_candidates():
    here = pathlib.Path(__file__).resolve()
    yield here.parents[2] / 'config' / 'robots.yaml'
    yield pathlib.Path(sys.prefix) / 'share' / 'cp_ptp_planner' / 'config' / 'robots.yaml'
    try:
        from ament_index_python.packages import get_package_share_directory
        yield pathlib.Path(get_package_share_directory('cp_ptp_planner')) / 'config' / \
            'robots.yaml'
    except (ImportError, LookupError, OSError, ValueError):
        return  # ament_index missing, AMENT_PREFIX_PATH unset or package not registered


def load_robot_config(path=None):
    """Read ``robots.yaml``: per-robot frames, acceleration limits and home positions.

    :param path: the file; default: ``<repo>/config/robots.yaml`` in a source checkout,
        else ``<sys.prefix>/share/cp_ptp_planner/config/robots.yaml``, else the package
        share directory found through ament_index.
    :returns: the parsed dictionary (keys ``default_max_acceleration`` and ``robots``).
    :raises RobotModelError: when no file is found or it cannot be parsed.
    """
    candidates = [pathlib.Path(path)] if path is not None else list(_config_candidates())
    for candidate in candidates:
        if candidate.is_file():
            try:
                with open(candidate, encoding='utf-8') as stream:
                    data = yaml.safe_load(stream)
            except (OSError, yaml.YAMLError) as exc:
                raise RobotModelError(f'cannot read robot config {candidate}: {exc}') from exc
            if not isinstance(data, dict) or 'robots' not in data:
                raise RobotModelError(
                    f'robot config {candidate} has no top-level "robots" mapping')
            return data
    raise RobotModelError(
        'robot config robots.yaml not found; looked in: '
        + ', '.join(str(c) for c in candidates))


def _erd_urdf_path(name):
    import example_robot_data
    package, subdir, filename = _ERD_URDFS[name]
    relative = os.path.join(package, subdir, filename)
    try:
        root = example_robot_data.getModelPath(relative)
    except OSError as exc:
        raise RobotModelError(
            f'example-robot-data has no file {relative} for robot {name!r}: {exc}') from exc
    return os.path.normpath(os.path.join(root, relative))


def _erd_file_path(entry):
    import example_robot_data
    relative = os.path.join(*entry)
    try:
        root = example_robot_data.getModelPath(relative)
    except OSError:
        return None     # no SRDF: every pair is checked
    return os.path.normpath(os.path.join(root, relative))


def _find_frame(model, name, role):
    """Return the id of frame ``name``, preferring a BODY (link) frame."""
    matches = [i for i, f in enumerate(model.frames) if f.name == name]
    if not matches:
        links = [f.name for f in model.frames if f.type == pin.FrameType.BODY]
        raise RobotModelError(
            f'{role} frame {name!r} is not in the model; links are: ' + ', '.join(links))
    for i in matches:
        if model.frames[i].type == pin.FrameType.BODY:
            return i
    return matches[0]


def _support(model, joint_id):
    """Joint ids from the root to ``joint_id`` (without the universe)."""
    chain = []
    while joint_id > 0:
        chain.append(joint_id)
        joint_id = model.parents[joint_id]
    return chain[::-1]


def _default_tip(model):
    """Deepest link: the BODY frame with the longest joint chain, last one on a tie."""
    best, best_depth = None, -1
    for i, frame in enumerate(model.frames):
        if frame.type != pin.FrameType.BODY:
            continue
        depth = len(_support(model, frame.parentJoint))
        if depth >= best_depth:
            best, best_depth = i, depth
    return model.frames[best].name


def _default_base(model):
    """First link fixed to the universe below the URDF's root (e.g. not ``world``)."""
    bodies = [f for f in model.frames if f.type == pin.FrameType.BODY and f.parentJoint == 0]
    if not bodies:
        return 'universe'
    names = [f.name for f in bodies]
    if len(names) > 1 and names[0] == 'world':
        return names[1]
    return names[0]


class RobotModel:
    """A serial arm: planned joints, limits, forward and inverse kinematics.

    Build it with :meth:`load` (an example-robot-data name) or :meth:`from_urdf`.

    :ivar name: robot name (``'ur5'``, or the URDF file stem).
    :ivar urdf_path: absolute path of the URDF file.
    :ivar base_frame: frame poses are expressed in.
    :ivar tip_frame: frame whose pose :meth:`fk` returns and :meth:`ik` solves for.
    :ivar joint_names: planned joints, in kinematic-chain order.
    :ivar lower: position lower limits, ``(n,)``, rad or m.
    :ivar upper: position upper limits, ``(n,)``.
    :ivar max_velocity: ``(n,)``, rad/s or m/s, from the URDF.
    :ivar max_acceleration: ``(n,)``, rad/s^2 or m/s^2, from ``robots.yaml``.
    :ivar max_jerk: ``(n,)``, rad/s^3 or m/s^3, from ``robots.yaml`` (the jerk-limited
        PTP profile uses it).
    :ivar home: default home configuration, ``(n,)``.
    :ivar locked_joints: joints of the URDF that are not planned, with the position they
        are locked at.
    """

    #: SRDF whose disabled collision pairs are not checked (``None``: check every pair).
    srdf_path = None
    _geometry = None
    _self_scene = None

    def __init__(self, *, name, urdf_path, full_model, tip_frame, base_frame, joint_names,
                 max_acceleration, home, locked_positions=None, max_jerk=DEFAULT_MAX_JERK):
        # Not meant to be called directly: use RobotModel.load or RobotModel.from_urdf.
        self.name = name
        self.urdf_path = urdf_path
        tip_id_full = _find_frame(full_model, tip_frame, 'tip')
        base_id_full = _find_frame(full_model, base_frame, 'base')
        chain = _support(full_model, full_model.frames[tip_id_full].parentJoint)
        chain_names = [full_model.names[j] for j in chain]
        if not chain:
            raise RobotModelError(
                f'tip frame {tip_frame!r} is fixed to the world: no joint moves it')
        if full_model.frames[base_id_full].parentJoint != 0:
            raise RobotModelError(
                f'base frame {base_frame!r} moves with joint '
                f'{full_model.names[full_model.frames[base_id_full].parentJoint]!r}; '
                'choose a link fixed to the world, e.g. ' + _default_base(full_model))
        if joint_names is None:
            planned = chain_names
        else:
            joint_names = [str(j) for j in joint_names]
            unknown = [j for j in joint_names if j not in chain_names]
            if unknown:
                raise RobotModelError(
                    f'joint(s) {unknown} do not move tip frame {tip_frame!r}; the joints '
                    f'from base to tip are: {chain_names}')
            if len(set(joint_names)) != len(joint_names):
                raise RobotModelError(f'joint_names has duplicates: {joint_names}')
            planned = [j for j in chain_names if j in joint_names]
        for j in planned:
            jm = full_model.joints[full_model.getJointId(j)]
            if jm.nq != 1 or jm.nv != 1:
                raise RobotModelError(
                    f'joint {j!r} ({jm.shortname()}) has {jm.nq} position coordinates; '
                    'only 1-DoF revolute and prismatic joints can be planned '
                    '(a continuous joint needs finite limits: make it revolute)')
        # Lock every other joint at its reference position (neutral, clamped into limits).
        reference = pin.neutral(full_model)
        reference = np.clip(reference, full_model.lowerPositionLimit,
                            full_model.upperPositionLimit)
        locked_positions = dict(locked_positions or {})
        lock_ids = []
        self.locked_joints = {}
        for jid in range(1, full_model.njoints):
            jname = full_model.names[jid]
            if jname in planned:
                continue
            jm = full_model.joints[jid]
            if jname in locked_positions and jm.nq == 1:
                reference[jm.idx_q] = float(locked_positions[jname])
            lock_ids.append(jid)
            self.locked_joints[jname] = reference[jm.idx_q:jm.idx_q + jm.nq].copy()
        if lock_ids:
            model = pin.buildReducedModel(full_model, lock_ids, reference)
        else:
            model = full_model
        self.model = model
        self.data = model.createData()
        self.joint_names = [model.names[j] for j in range(1, model.njoints)]
        if self.joint_names != planned:
            raise RobotModelError(
                f'reduced model joints {self.joint_names} differ from planned {planned}')
        self.n_joints = model.nq
        self._q_shape = (self.n_joints,)       # a seed's shape (core.ik checks it)
        self.tip_frame = tip_frame
        self.base_frame = base_frame
        self._tip_id = _find_frame(model, tip_frame, 'tip')
        self._base_id = _find_frame(model, base_frame, 'base')
        #: Pinocchio frame id of the tip in :attr:`model` (a name can match several frames,
        #: e.g. a BODY and a FIXED_JOINT frame; this is the one fk and ik use).
        self.tip_frame_id = int(self._tip_id)
        self.lower = np.array(model.lowerPositionLimit, dtype=float)
        self.upper = np.array(model.upperPositionLimit, dtype=float)
        self.max_velocity = np.array(model.velocityLimit, dtype=float)
        for i, jn in enumerate(self.joint_names):
            if not (np.isfinite(self.lower[i]) and np.isfinite(self.upper[i])
                    and self.lower[i] < self.upper[i]):
                raise RobotModelError(
                    f'joint {jn!r} has no usable position limits in the URDF '
                    f'([{self.lower[i]}, {self.upper[i]}]); give it <limit lower upper>')
            if not (np.isfinite(self.max_velocity[i]) and self.max_velocity[i] > 0):
                raise RobotModelError(
                    f'joint {jn!r} has no positive velocity limit in the URDF '
                    f'({self.max_velocity[i]}); give it <limit velocity=...>')
        self.max_acceleration = self._per_joint(max_acceleration, 'max_acceleration')
        if np.any(~np.isfinite(self.max_acceleration)) or np.any(self.max_acceleration <= 0):
            raise RobotModelError(
                f'max_acceleration must be positive and finite, got {self.max_acceleration}')
        self.max_jerk = self._per_joint(max_jerk, 'max_jerk')
        if np.any(~np.isfinite(self.max_jerk)) or np.any(self.max_jerk <= 0):
            raise RobotModelError(f'max_jerk must be positive and finite, got {self.max_jerk}')
        if home is None:
            home = 0.5 * (self.lower + self.upper)
        self.home = self._per_joint(home, 'home')
        self.check_limits(self.home)
        # Joint kinds: revolute joints can be shifted by 2*pi without moving the tip.
        self._revolute = np.array(
            [model.joints[j].shortname().startswith('JointModelR')
             for j in range(1, model.njoints)])
        # Base frame: fixed to the universe, so a constant transform.
        data = self.data
        pin.framesForwardKinematics(model, data, pin.neutral(model))
        self._oMb = pin.SE3(data.oMf[self._base_id])
        self._bMo = self._oMb.inverse()
        self._base_is_world = self._oMb.isIdentity(1e-12)
        # The base placement as the IK verification's kernel takes it (exactly the
        # identity when the base is the world frame: the target is then used as given).
        self._oMb_matrix = (np.eye(4) if self._base_is_world
                            else np.ascontiguousarray(self._oMb.homogeneous))
        self._bRo = self._bMo.rotation.copy()
        # Reach bound for a fast 'out of reach' answer (revolute chains only): distance
        # from the first joint's origin to the tip is at most the sum of the link offsets.
        if np.all(self._revolute):
            self._reach_origin = data.oMi[1].translation.copy()
            self._reach = float(
                sum(np.linalg.norm(model.jointPlacements[j].translation)
                    for j in range(2, model.njoints))
                + np.linalg.norm(model.frames[self._tip_id].placement.translation))
        else:
            self._reach_origin, self._reach = None, math.inf
        # Inverse kinematics (core.ik): the numeric solver for every arm, the closed-form
        # ones when the arm has the UR or the Panda shape (None otherwise).
        self._numeric_ik = NumericIK(self)
        #: :class:`~cp_ptp_planner.core.ik.AnalyticIK` of this arm, or ``None``.
        self.analytic_ik = AnalyticIK.for_robot(self)
        #: :class:`~cp_ptp_planner.core.ik.SphericalShoulderIK` of this arm (seven joints
        #: of the Panda's shape: the last joint held, the other six in closed form), or
        #: ``None``.
        self.spherical_shoulder_ik = SphericalShoulderIK.for_robot(self)

    def _per_joint(self, value, what):
        arr = np.asarray(value, dtype=float)
        if arr.ndim == 0:
            arr = np.full(self.n_joints, float(arr))
        if arr.shape != (self.n_joints,):
            raise RobotModelError(
                f'{what} needs one value per planned joint {self.joint_names} '
                f'({self.n_joints}), got {arr.shape[0] if arr.ndim == 1 else arr.shape}')
        return arr.copy()

    # ----------------------------------------------------------------- construction

    @classmethod
    def load(cls, name, *, tip_frame=None, base_frame=None, joint_names=None,
             config_path=None):
        """Load a robot of example-robot-data with the limits of ``robots.yaml``.

        :param name: one of :data:`SUPPORTED_ROBOTS` (``ur3``, ``ur5``, ``ur10``,
            ``panda``, ``xarm7``, ``z1``).
        :param tip_frame: default from ``robots.yaml`` (``tool0``, ``panda_hand_tcp``, ...).
        :param base_frame: default from ``robots.yaml`` (``base_link``, ``panda_link0``,
            ...).
        :param joint_names: planned joints; default: every joint from base to tip.
        :param config_path: another ``robots.yaml``.
        :returns: the model.
        :raises RobotModelError: unknown name (the message lists the valid ones), missing
            files, unknown frames or joints.
        """
        key = str(name).strip().lower()
        config = load_robot_config(config_path)
        entry = (config.get('robots') or {}).get(key)
        if key not in _ERD_URDFS or entry is None:
            raise RobotModelError(
                f'unknown robot {name!r}; valid names are: {", ".join(SUPPORTED_ROBOTS)} '
                '(or use RobotModel.from_urdf(path) for another URDF)')
        path = _erd_urdf_path(key)
        full_model = cls._parse_urdf(path)
        tip = tip_frame or entry['tip_frame']
        base = base_frame or entry['base_frame']
        yaml_joints = list(entry['joints'])
        accel = dict(zip(yaml_joints, entry['max_acceleration']))
        home = dict(zip(yaml_joints, entry['home']))
        # Arm joints left out of joint_names are locked at their home position.
        locked = dict(home)
        locked.update(entry.get('locked_positions') or {})
        robot = cls(name=key, urdf_path=path, full_model=full_model, tip_frame=tip,
                    base_frame=base, joint_names=joint_names,
                    max_acceleration=float(config.get('default_max_acceleration', 5.0)),
                    home=None, locked_positions=locked)
        default_accel = float(config.get('default_max_acceleration', 5.0))
        robot.max_acceleration = np.array(
            [float(accel.get(j, default_accel)) for j in robot.joint_names])
        jerk = dict(zip(yaml_joints, entry.get('max_jerk') or []))
        default_jerk = float(config.get('default_max_jerk', DEFAULT_MAX_JERK))
        robot.max_jerk = np.array([float(jerk.get(j, default_jerk)) for j in robot.joint_names])
        mid = 0.5 * (robot.lower + robot.upper)
        robot.home = np.array(
            [float(home.get(j, mid[i])) for i, j in enumerate(robot.joint_names)])
        robot.check_limits(robot.home)
        robot.srdf_path = _erd_file_path(_ERD_SRDFS[key])
        return robot

    @classmethod
    def from_urdf(cls, path, *, tip_frame=None, base_frame=None, joint_names=None,
                  max_acceleration=None, home=None, config_path=None, srdf_path=None,
                  max_jerk=None):
        """Load a robot from a URDF file.

        :param path: the URDF file.
        :param tip_frame: default: the deepest link of the kinematic tree.
        :param base_frame: default: the first link fixed to the world (``world`` skipped).
        :param joint_names: planned joints; default: every joint from base to tip.
        :param max_acceleration: scalar or ``(n,)`` (rad/s^2); default
            ``default_max_acceleration`` of ``robots.yaml`` (5 rad/s^2) for every joint.
        :param home: ``(n,)``; default: the middle of each joint's range.
        :param config_path: another ``robots.yaml`` (for the default acceleration).
        :param srdf_path: optional SRDF whose ``disable_collisions`` pairs are not checked
            for self-collision (without one every pair of links on different joints is).
        :param max_jerk: scalar or ``(n,)`` (rad/s^3); default ``default_max_jerk`` of
            ``robots.yaml`` (50 rad/s^3) for every joint.
        :returns: the model.
        :raises RobotModelError: missing or malformed file, unknown frames or joints.
        """
        path = os.path.abspath(os.fspath(path))
        if srdf_path is not None and not os.path.isfile(srdf_path):
            raise RobotModelError(f'SRDF file {srdf_path!r} does not exist or is not a file')
        full_model = cls._parse_urdf(path)
        if max_acceleration is None or max_jerk is None:
            try:
                config = load_robot_config(config_path)
            except RobotModelError:
                config = {}
            if max_acceleration is None:
                max_acceleration = float(config.get('default_max_acceleration', 5.0))
            if max_jerk is None:
                max_jerk = float(config.get('default_max_jerk', DEFAULT_MAX_JERK))
        robot = cls(name=pathlib.Path(path).stem, urdf_path=path, full_model=full_model,
                    tip_frame=tip_frame or _default_tip(full_model),
                    base_frame=base_frame or _default_base(full_model),
                    joint_names=joint_names, max_acceleration=max_acceleration, home=home,
                    max_jerk=max_jerk)
        robot.srdf_path = None if srdf_path is None else os.path.abspath(srdf_path)
        return robot

    @staticmethod
    def _parse_urdf(path):
        if not os.path.isfile(path):
            raise RobotModelError(f'URDF file {path!r} does not exist or is not a file')
        try:
            return pin.buildModelFromUrdf(path)
        except (RuntimeError, ValueError) as exc:
            raise RobotModelError(f'cannot parse URDF {path!r}: {exc}') from exc

    def __repr__(self):
        return (f'RobotModel({self.name!r}, base={self.base_frame!r}, '
                f'tip={self.tip_frame!r}, joints={self.joint_names})')

    # ----------------------------------------------------------------- checks

    def _as_q(self, q, what='q'):
        arr = np.asarray(q, dtype=float)
        if arr.shape != (self.n_joints,):
            raise InvalidInputError(
                f'{what} must have {self.n_joints} values (joints {self.joint_names}), '
                f'got shape {arr.shape}')
        # One dot product first (cheap; finite means every value is); exact check after.
        if not math.isfinite(arr.dot(arr)) and not np.all(np.isfinite(arr)):
            bad = [self.joint_names[i] for i in np.flatnonzero(~np.isfinite(arr))]
            raise InvalidInputError(f'{what} is not finite for joint(s) {bad}: {arr}')
        return arr

    def distance_beyond_reach(self, position):
        """How far a tip position (base frame) lies outside the arm's reach bound.

        The bound is the sum of the link offsets from the first joint to the tip (revolute
        chains; ``-inf`` for others): a cheap test before any IK.

        :param position: ``(3,)`` position in the base frame, m.
        :returns: metres beyond the bound (``<= 0`` inside it).
        """
        if self._reach_origin is None:
            return -math.inf
        p = self._oMb.act(np.asarray(position, dtype=float).reshape(3))
        return float(np.linalg.norm(p - self._reach_origin) - self._reach)

    def within_limits(self, q, tol=0.0):
        """Tell whether ``q`` is inside the position limits (widened by ``tol``).

        :param q: ``(n,)`` configuration.
        :param tol: allowed excess (rad or m).
        :returns: ``True`` when every joint is within ``[lower - tol, upper + tol]``.
        """
        arr = self._as_q(q)
        return bool(np.all(arr >= self.lower - tol) and np.all(arr <= self.upper + tol))

    def check_limits(self, q, tol=0.0):
        """Raise when ``q`` leaves the joint position limits.

        :param q: ``(n,)`` configuration.
        :param tol: allowed excess (rad or m).
        :raises JointLimitError: naming the first offending joint and its limit.
        :raises InvalidInputError: wrong length or not finite.
        """
        arr = self._as_q(q)
        for i, value in enumerate(arr):
            if value < self.lower[i] - tol or value > self.upper[i] + tol:
                side, limit = (('lower', self.lower[i]) if value < self.lower[i] - tol
                               else ('upper', self.upper[i]))
                raise JointLimitError(
                    f'joint {self.joint_names[i]!r} (index {i}) at {value:.6g} is beyond '
                    f'its {side} limit {limit:.6g}; allowed range is '
                    f'[{self.lower[i]:.6g}, {self.upper[i]:.6g}]')

    # ----------------------------------------------------------------- kinematics

    def fk(self, q):
        """Pose of the tip frame in the base frame.

        :param q: ``(n,)`` configuration.
        :returns: a ``pinocchio.SE3`` (a copy, safe to keep).
        """
        q = self._as_q(q)
        pin.forwardKinematics(self.model, self.data, q)
        oMf = pin.updateFramePlacement(self.model, self.data, self._tip_id)
        if self._base_is_world:
            return pin.SE3(oMf)
        return self._bMo * oMf

    def fk_batch(self, Q):
        """Tip poses of many configurations.

        :param Q: ``(N, n)`` configurations.
        :returns: ``(positions (N, 3), rotations (N, 3, 3))`` in the base frame.
        """
        Q = np.asarray(Q, dtype=float)
        if Q.ndim != 2 or Q.shape[1] != self.n_joints:
            raise InvalidInputError(
                f'Q must be (N, {self.n_joints}) (joints {self.joint_names}), '
                f'got shape {Q.shape}')
        if not np.all(np.isfinite(Q)):
            raise InvalidInputError('Q contains NaN or Inf')
        model, data, fid = self.model, self.data, self._tip_id
        fk, place = pin.forwardKinematics, pin.updateFramePlacement
        # One 4x4 array per configuration (``homogeneous``: a copy) and one stack: half
        # the conversions of copying the translation and the rotation apart.
        poses = []
        keep = poses.append
        for q in Q:
            fk(model, data, q)
            keep(place(model, data, fid).homogeneous)
        H = np.array(poses) if poses else np.zeros((0, 4, 4))
        positions = np.ascontiguousarray(H[:, :3, 3])
        rotations = np.ascontiguousarray(H[:, :3, :3])
        if not self._base_is_world:
            R, p = self._bMo.rotation, self._bMo.translation
            positions = positions @ R.T + p
            rotations = np.einsum('ij,njk->nik', R, rotations)
        return positions, rotations

    def jacobian(self, q):
        """Geometric Jacobian of the tip.

        Frame: ``LOCAL_WORLD_ALIGNED`` at the tip, with axes of the base frame: rows 0-2
        map joint rates to the linear velocity of the tip origin, rows 3-5 to the angular
        velocity, both expressed in the base frame.

        :param q: ``(n,)`` configuration.
        :returns: ``(6, n)`` array.
        """
        q = self._as_q(q)
        pin.computeJointJacobians(self.model, self.data, q)
        pin.updateFramePlacement(self.model, self.data, self._tip_id)
        J = pin.getFrameJacobian(self.model, self.data, self._tip_id,
                                 pin.LOCAL_WORLD_ALIGNED)
        if not self._base_is_world:
            J = np.vstack((self._bRo @ J[:3], self._bRo @ J[3:]))
        return np.array(J)

    def manipulability(self, q):
        """Yoshikawa's manipulability ``sqrt(det(J J^T))`` (0 at a singularity).

        :param q: ``(n,)`` configuration.
        :returns: a float >= 0 (for fewer than 6 joints: ``sqrt(det(J^T J))``).
        """
        J = self.jacobian(q)
        M = J @ J.T if self.n_joints >= 6 else J.T @ J
        return float(math.sqrt(max(np.linalg.det(M), 0.0)))

    # ----------------------------------------------------------------- inverse kinematics

    def ik(self, pose, seed, options=None):
        """Solve for a configuration that puts the tip at ``pose``.

        Arms of the UR shape (six joints, joints 2-4 parallel, axes 5 and 6 crossing) are
        solved in closed form: every branch is computed, and the one nearest ``seed``
        that is inside the limits and verified by forward kinematics is returned
        (:class:`~cp_ptp_planner.core.ik.AnalyticIK`). Seven-joint arms of the Panda's
        shape are solved in closed form with the last joint at the seed's angle
        (:class:`~cp_ptp_planner.core.ik.SphericalShoulderIK`; other angles when no
        branch there is inside the limits), the same way. Other arms, and poses where no
        closed-form branch passes, use the numeric solver
        (:class:`~cp_ptp_planner.core.ik.NumericIK`): its first attempt starts at
        ``seed`` (clamped into the limits), so a close seed converges in a few iterations
        to the nearby solution. When an attempt stalls, the solver restarts from random
        configurations (seeded by ``options.seed_rng``: the same call gives the same
        answer); a solution found that way can lie on another branch (elbow, wrist) than
        the seed: ``options.solutions > 1`` collects several and returns the nearest.
        Revolute joints are finally moved by whole turns to the copy nearest the seed
        that is inside the limits (no 2*pi flips).

        :param pose: target ``pinocchio.SE3`` (or a 4x4 matrix) of the tip in the base
            frame.
        :param seed: ``(n,)`` start configuration (e.g. the current one).
        :param options: an :class:`IKOptions`; default ``IKOptions()``.
        :returns: an :class:`IKResult`; ``success=False`` with a ``reason`` when the pose
            is out of reach or no solution within the limits was found.
        :raises InvalidInputError: malformed pose or seed (NaN, wrong length, not a
            rotation).
        """
        return solve_ik(self, pose, seed, options)

    # ----------------------------------------------------------------- collisions
    # The geometry and the checks live in core.collision; these are thin accessors.
    @property
    def base_placement(self):
        """Placement of the base frame in Pinocchio's world frame (a ``pinocchio.SE3``)."""
        return pin.SE3(self._oMb)

    @property
    def collision_geometry(self):
        """The collision geometry, loaded from the URDF (and SRDF) on first use.

        :returns: a :class:`~cp_ptp_planner.core.collision.RobotGeometry`; its ``model`` is
            ``None`` (and its ``note`` says why) for a robot without collision geometry.
        """
        if self._geometry is None:
            from cp_ptp_planner.core.collision import load_robot_geometry
            self._geometry = load_robot_geometry(self.model, self.urdf_path, self.srdf_path)
        return self._geometry

    @property
    def has_collision_geometry(self):
        """``True`` when self-collisions and obstacles can be checked for this robot."""
        return self.collision_geometry.model is not None

    def collision_scene(self, obstacles=(), padding=0.0):
        """Build a new :class:`~cp_ptp_planner.core.collision.CollisionScene` of this robot.

        :param obstacles: :class:`~cp_ptp_planner.core.collision.Obstacle` list.
        :param padding: m by which the obstacles are grown.
        :returns: the scene (own buffers: one per thread).
        :raises InvalidInputError: the robot has no collision geometry, bad obstacles.
        """
        from cp_ptp_planner.core.collision import CollisionScene
        return CollisionScene(self, obstacles, padding)

    def _scene(self, obstacles, padding):
        if obstacles or padding:
            return self.collision_scene(obstacles, padding)
        if self._self_scene is None:
            self._self_scene = self.collision_scene()
        return self._self_scene

    def collisions(self, q, obstacles=(), padding=0.0):
        """Pairs in contact at ``q``: ``[(name_a, name_b), ...]``, empty when free.

        Self-collisions (link names; pairs the SRDF disables are not checked) and, when
        given, contacts with obstacles (link name, obstacle name).

        :param q: ``(n,)`` configuration.
        :param obstacles: optional obstacles in the base frame.
        :param padding: m by which the obstacles are grown.
        :returns: a list of name tuples, deepest contact first; empty (nothing can be
            checked) for a robot without collision geometry.
        """
        q = self._as_q(q)
        if not self.has_collision_geometry:
            return []
        return self._scene(obstacles, padding).collisions(q)

    def distance(self, q, obstacles=(), padding=0.0):
        """Smallest distance between the checked pairs at ``q``, m (negative: overlap).

        :param q: ``(n,)`` configuration.
        :param obstacles: optional obstacles in the base frame.
        :param padding: m by which the obstacles are grown.
        :returns: a float; ``inf`` for a robot without collision geometry.
        """
        q = self._as_q(q)
        if not self.has_collision_geometry:
            return math.inf
        return self._scene(obstacles, padding).distance(q)


_DEFAULT_IK = IKOptions()
