"""Robot model, forward kinematics and inverse kinematics with Pinocchio.

A :class:`RobotModel` is a Pinocchio model reduced to the planned joints (the joints that
move the tip frame; grippers and fingers are locked), with the joint limits the planner
needs:

- position and velocity limits from the URDF;
- acceleration limits from ``config/robots.yaml`` (URDFs carry none);
- a default home configuration from the same file.

Poses are always *the tip frame expressed in the base frame*, as ``pinocchio.SE3``, SI
units (m, rad).

Inverse kinematics is closed-loop IK on SE(3) (Pinocchio's CLIK scheme): the error is
``log6(oMdes^-1 * oMtip)``, its Jacobian ``Jlog6 * J_local``, the step a damped
least-squares solve of the 6x6 system ``J J^T + lambda I`` with an error-dependent
``lambda`` (Levenberg-Marquardt after Sugihara), the update ``pinocchio.integrate``. Joint
limits hold at every step: a joint whose step would cross its limit is held at the limit
and the other joints correct the rest (an active-set step). When an attempt stalls (a
joint pinned at a limit, a singular configuration, a local minimum), the solver restarts
from seeded random configurations. Revolute joints whose range spans more than one turn
get the solution's copy nearest the seed (no 2*pi flips).

A ``RobotModel`` owns its Pinocchio ``Data``: it is cheap to query from one thread; use
one instance per thread.
"""

from dataclasses import dataclass
import math
import os
import pathlib
import sys

import numpy as np
import pinocchio as pin
import yaml

try:  # LAPACK's Cholesky solve: ~5x less call overhead than numpy.linalg.solve on 6x6.
    from scipy.linalg.lapack import dposv as _dposv
except ImportError:  # pragma: no cover - scipy is optional
    _dposv = None

from cp_ptp_planner.core.errors import (
    InvalidInputError, JointLimitError, RobotModelError)

__all__ = ['IKOptions', 'IKResult', 'RobotModel', 'SUPPORTED_ROBOTS', 'load_robot_config']

TWO_PI = 2.0 * math.pi
#: Joint jerk limit (rad/s^3) of a model with none given: a 0.1 s ramp to 5 rad/s^2.
DEFAULT_MAX_JERK = 50.0
# An IK attempt with a restart left is abandoned when its SE(3) error is still above
# sqrt(_FAR2) (0.03) after _PATIENCE iterations: converging attempts are almost always
# much closer by then (measured on 600 random poses of each supported robot).
_PATIENCE = 12
_FAR2 = 1e-3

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

#: Names accepted by :meth:`RobotModel.load`.
SUPPORTED_ROBOTS = tuple(sorted(_ERD_URDFS))


@dataclass(frozen=True)
class IKOptions:
    """Settings of :meth:`RobotModel.ik`.

    :param max_iterations: iterations per attempt (the first attempt from the seed, then
        each restart).
    :param tolerance: stop iterating when the norm of the SE(3) error ``log6`` is below
        this (m and rad mixed, as a 6-vector).
    :param damping: constant part of the damping ``lambda`` of the least-squares step.
    :param error_damping: error-dependent part: ``lambda = damping + error_damping *
        |e|^2`` (Sugihara-style Levenberg-Marquardt): cautious far from the target,
        plain Newton near it.
    :param max_restarts: restarts from seeded random configurations when an attempt
        stalls; ``0`` only tries the seed.
    :param seed_rng: seed of the random restarts (the same call gives the same answer).
    :param position_tolerance: success needs the tip position within this (m).
    :param orientation_tolerance: success needs the tip orientation within this angle
        (rad).
    :param max_step: largest norm of the joint step of one iteration (rad or m); larger
        steps are scaled down.
    :param solutions: when the attempt from the seed fails, collect this many solutions
        from random restarts (within ``max_restarts``) and return the one nearest the
        seed; ``1`` returns the first (fastest). Use e.g. 4 for a PTP to a pose, where the
        branch matters more than the time.
    :param stall_iterations: an attempt is abandoned (and the solver restarts) after this
        many successive iterations that each reduce the squared error by less than half.
    """

    max_iterations: int = 40
    tolerance: float = 1e-10
    damping: float = 1e-10
    max_restarts: int = 40
    seed_rng: int = 0
    position_tolerance: float = 1e-6
    orientation_tolerance: float = 1e-6
    max_step: float = 1.0
    stall_iterations: int = 6
    error_damping: float = 0.01
    solutions: int = 1

    def __post_init__(self):
        for name in ('max_iterations', 'max_restarts', 'seed_rng', 'stall_iterations',
                     'solutions'):
            value = getattr(self, name)
            if not isinstance(value, (int, np.integer)) or isinstance(value, bool):
                raise InvalidInputError(
                    f'IKOptions.{name} must be an integer, got {value!r}')
        if self.max_iterations < 1:
            raise InvalidInputError(
                f'IKOptions.max_iterations must be at least 1, got {self.max_iterations}')
        if self.stall_iterations < 1:
            raise InvalidInputError(
                f'IKOptions.stall_iterations must be at least 1, got {self.stall_iterations}')
        if self.solutions < 1:
            raise InvalidInputError(
                f'IKOptions.solutions must be at least 1, got {self.solutions}')
        if self.max_restarts < 0:
            raise InvalidInputError(
                f'IKOptions.max_restarts must be 0 or more, got {self.max_restarts}')
        for name in ('tolerance', 'position_tolerance', 'orientation_tolerance',
                     'max_step'):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise InvalidInputError(
                    f'IKOptions.{name} must be a positive finite number, got {value!r}')
        for name in ('damping', 'error_damping'):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise InvalidInputError(
                    f'IKOptions.{name} must be a finite number >= 0, got {value!r}')


@dataclass(frozen=True)
class IKResult:
    """Outcome of :meth:`RobotModel.ik` (it never raises for an unreachable pose).

    :ivar success: the tip reaches the pose within the position and orientation
        tolerances with ``q`` inside the joint limits.
    :ivar q: the solution (on failure: the best configuration found), ``(n,)``.
    :ivar iterations: iterations used over all attempts.
    :ivar residual: norm of the remaining SE(3) error ``log6`` at ``q``.
    :ivar reason: ``'converged'`` or, on failure, why, in words.
    :ivar position_error: distance of the tip from the target position (m).
    :ivar orientation_error: rotation angle between tip and target orientation (rad).
    :ivar restarts: random restarts used.
    """

    success: bool
    q: np.ndarray
    iterations: int
    residual: float
    reason: str
    position_error: float = math.inf
    orientation_error: float = math.inf
    restarts: int = 0


def _spd_solve(A, b):
    """Solve ``A x = b`` for a small symmetric positive definite ``A``."""
    if _dposv is not None:
        _, x, info = _dposv(A, b)
        if info == 0:
            return x
    return np.linalg.solve(A, b)


def _pose_errors(dM):
    """Position (m) and orientation (rad) error of ``dM = oMdes^-1 * oMtip``."""
    t = dM.translation
    w = pin.log3(dM.rotation)
    return math.sqrt(t.dot(t)), math.sqrt(w.dot(w))


def _cross(a, b):
    return np.array((a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                     a[0] * b[1] - a[1] * b[0]))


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
        # Random restarts: a joint that turns more than once only needs one turn (every
        # angle is there, the nearest-branch shift moves it near the seed afterwards);
        # sampling one turn around the middle of its range converges far more often.
        span = self.upper - self.lower
        one_turn = self._revolute & (span > TWO_PI)
        middle = 0.5 * (self.lower + self.upper)
        self._restart_low = np.where(one_turn, middle - math.pi, self.lower)
        self._restart_span = np.where(one_turn, TWO_PI, span)
        # Base frame: fixed to the universe, so a constant transform.
        data = self.data
        pin.framesForwardKinematics(model, data, pin.neutral(model))
        self._oMb = pin.SE3(data.oMf[self._base_id])
        self._bMo = self._oMb.inverse()
        self._base_is_world = self._oMb.isIdentity(1e-12)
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
        self._eye3 = np.eye(3)
        self._eye6 = np.eye(6)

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
        return robot

    @classmethod
    def from_urdf(cls, path, *, tip_frame=None, base_frame=None, joint_names=None,
                  max_acceleration=None, home=None, config_path=None, max_jerk=None):
        """Load a robot from a URDF file.

        :param path: the URDF file.
        :param tip_frame: default: the deepest link of the kinematic tree.
        :param base_frame: default: the first link fixed to the world (``world`` skipped).
        :param joint_names: planned joints; default: every joint from base to tip.
        :param max_acceleration: scalar or ``(n,)`` (rad/s^2); default
            ``default_max_acceleration`` of ``robots.yaml`` (5 rad/s^2) for every joint.
        :param home: ``(n,)``; default: the middle of each joint's range.
        :param config_path: another ``robots.yaml`` (for the default acceleration).
        :param max_jerk: scalar or ``(n,)`` (rad/s^3); default ``default_max_jerk`` of
            ``robots.yaml`` (50 rad/s^3) for every joint.
        :returns: the model.
        :raises RobotModelError: missing or malformed file, unknown frames or joints.
        """
        path = os.path.abspath(os.fspath(path))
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
        return cls(name=pathlib.Path(path).stem, urdf_path=path, full_model=full_model,
                   tip_frame=tip_frame or _default_tip(full_model),
                   base_frame=base_frame or _default_base(full_model),
                   joint_names=joint_names, max_acceleration=max_acceleration, home=home,
                   max_jerk=max_jerk)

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
        if not np.all(np.isfinite(arr)):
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
        positions = np.empty((len(Q), 3))
        rotations = np.empty((len(Q), 3, 3))
        model, data, fid = self.model, self.data, self._tip_id
        for k, q in enumerate(Q):
            pin.forwardKinematics(model, data, q)
            oMf = pin.updateFramePlacement(model, data, fid)
            positions[k] = oMf.translation
            rotations[k] = oMf.rotation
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

    def _target_in_world(self, pose):
        if isinstance(pose, pin.SE3):
            target = pose
            R, p = pose.rotation, pose.translation
        else:
            arr = np.asarray(pose, dtype=float)
            if arr.shape != (4, 4):
                raise InvalidInputError(
                    f'pose must be a pinocchio.SE3 or a 4x4 homogeneous matrix, got {pose!r}')
            R, p = arr[:3, :3], arr[:3, 3]
            target = None
        # One dot product each: NaN/Inf make them fail too.
        d = (R.T.dot(R) - self._eye3).ravel()
        if not math.isfinite(p.dot(p)) or not math.isfinite(d.dot(d)):
            raise InvalidInputError(f'pose contains NaN or Inf: {pose}')
        if d.dot(d) > 1e-12 or R[:, 0].dot(_cross(R[:, 1], R[:, 2])) < 0.0:
            raise InvalidInputError(
                'pose rotation is not a rotation matrix (not orthonormal with det +1); '
                'normalise the quaternion or re-orthonormalise the matrix')
        if target is None:
            target = pin.SE3(R.copy(), p.copy())
        if not self._base_is_world:
            target = self._oMb * target
        return target

    def _held_step(self, J, err, q, lam, max_step2, clamped, gap):
        """Redo a step that crossed a joint limit, holding the offending joints at it.

        Joints whose step would cross a limit are moved exactly to it and taken out of the
        least-squares problem; the others then correct the remaining error (an active-set
        Newton step). Returns the new configuration, inside the limits.
        """
        lower, upper, eye = self.lower, self.upper, self._eye6
        held = gap != 0.0
        for _ in range(3):
            free = ~held
            dq_held = (q - clamped) * held
            Jf = J * free
            dq = Jf.T.dot(_spd_solve(Jf.dot(Jf.T) + lam * eye, err - J.dot(dq_held)))
            n2 = dq.dot(dq)
            if n2 > max_step2:
                dq *= math.sqrt(max_step2 / n2)
            q_new = pin.integrate(self.model, q, -(dq + dq_held))
            clamped = np.minimum(np.maximum(q_new, lower), upper)
            gap = clamped - q_new
            if gap.dot(gap) == 0.0:
                break
            held |= gap != 0.0
        return clamped

    def _solve(self, oMdes, q, opts, budget, patience=None):
        """One damped Newton attempt from ``q``.

        Returns the best configuration of the attempt, its error norm, the iterations
        used and its ``oMdes^-1 * oMtip``. With ``patience``, an attempt still far from
        the target (``|e| > sqrt(_FAR2)``) after that many iterations is abandoned (when a
        restart remains: successful attempts are almost always close by then).

        The damping grows with the squared error (``damping + error_damping * |e|^2``,
        after Sugihara's Levenberg-Marquardt IK): long, cautious steps far from the
        target, undamped Newton (quadratic convergence) near it.
        """
        model, data, fid = self.model, self.data, self._tip_id
        tol2 = opts.tolerance ** 2
        lam_min, k_err = opts.damping, opts.error_damping
        max_step2 = opts.max_step ** 2
        stall_limit = opts.stall_iterations
        patience = budget if patience is None else patience
        log6, Jlog6, actInv = pin.log6, pin.Jlog6, oMdes.actInv
        jacobians, placement, frame_jacobian = (
            pin.computeJointJacobians, pin.updateFramePlacement, pin.getFrameJacobian)
        local, integrate, held_step = pin.LOCAL, pin.integrate, self._held_step
        lower, upper, eye = self.lower, self.upper, self._eye6
        minimum, maximum, solve = np.minimum, np.maximum, _spd_solve
        jacobians(model, data, q)
        dM = actInv(placement(model, data, fid))
        err = log6(dM).vector
        e2 = err.dot(err)
        best_q, best_e2, best_dM = q, e2, dM
        it = 0
        slow = 0
        while it < budget and e2 > tol2:
            it += 1
            J = Jlog6(dM).dot(frame_jacobian(model, data, fid, local))
            # Damped least squares on the 6x6 system (J J^T + lambda I) x = e.
            lam = lam_min + k_err * e2
            dq = J.T.dot(solve(J.dot(J.T) + lam * eye, err))
            n2 = dq.dot(dq)
            if n2 > max_step2:
                dq *= math.sqrt(max_step2 / n2)
            q_new = integrate(model, q, -dq)
            clamped = minimum(maximum(q_new, lower), upper)
            gap = clamped - q_new
            if gap.dot(gap) != 0.0:
                q_new = held_step(J, err, q, lam, max_step2, clamped, gap)
            jacobians(model, data, q_new)
            dM = actInv(placement(model, data, fid))
            err = log6(dM).vector
            e2_new = err.dot(err)
            # Slow progress or none (a local minimum, a joint limit): give up early and
            # restart. Near the solution slow progress is normal at singular
            # configurations, where Newton converges only linearly: keep going there.
            slow = slow + 1 if e2_new > 0.5 * e2 and e2_new > 1e-6 else 0
            q, e2 = q_new, e2_new
            if e2 < best_e2:
                best_q, best_e2, best_dM = q, e2, dM
            if slow >= stall_limit or (it >= patience and e2 > _FAR2):
                break
        return best_q, math.sqrt(best_e2), it, best_dM

    def _errors(self, oMdes, q):
        pin.forwardKinematics(self.model, self.data, q)
        return _pose_errors(oMdes.actInv(
            pin.updateFramePlacement(self.model, self.data, self._tip_id)))

    def _nearest_branch(self, q, seed):
        """Shift revolute joints by multiples of 2*pi to be nearest the seed, in limits."""
        k = np.round((seed - q) / TWO_PI)
        k[~self._revolute] = 0.0
        if k.dot(k) == 0.0:
            return q
        shifted = q + TWO_PI * k
        # If the nearest copy is outside the limits, step one turn back towards q.
        out = (shifted < self.lower) | (shifted > self.upper)
        shifted[out] -= TWO_PI * np.sign(k[out])
        still_out = (shifted < self.lower) | (shifted > self.upper)
        shifted[still_out] = q[still_out]
        return shifted

    def ik(self, pose, seed, options=None):
        """Solve for a configuration that puts the tip at ``pose``.

        The first attempt starts at ``seed`` (clamped into the limits), so a close seed
        converges in a few iterations to the nearby solution. When an attempt stalls, the
        solver restarts from random configurations (seeded by ``options.seed_rng``: the
        same call gives the same answer); a solution found that way can lie on another
        branch (elbow, wrist) than the seed: ``options.solutions > 1`` collects several and
        returns the nearest. Revolute joints are finally moved by whole turns to the copy
        nearest the seed that is inside the limits (no 2*pi flips).

        :param pose: target ``pinocchio.SE3`` (or a 4x4 matrix) of the tip in the base
            frame.
        :param seed: ``(n,)`` start configuration (e.g. the current one).
        :param options: an :class:`IKOptions`; default ``IKOptions()``.
        :returns: an :class:`IKResult`; ``success=False`` with a ``reason`` when the pose
            is out of reach or no solution within the limits was found.
        :raises InvalidInputError: malformed pose or seed (NaN, wrong length, not a
            rotation).
        """
        opts = options if options is not None else _DEFAULT_IK
        if not isinstance(opts, IKOptions):
            raise InvalidInputError(f'options must be an IKOptions, got {opts!r}')
        seed = self._as_q(seed, 'seed')
        oMdes = self._target_in_world(pose)
        n = self.n_joints
        if self._reach_origin is not None:
            offset = oMdes.translation - self._reach_origin
            distance = math.sqrt(offset.dot(offset))
            if distance > self._reach * (1.0 + 1e-9) + opts.position_tolerance:
                q0 = np.clip(seed, self.lower, self.upper)
                dp, dr = self._errors(oMdes, q0)
                return IKResult(
                    False, q0, 0, math.inf,
                    f'pose out of reach: the target is {distance:.4f} m from the first '
                    f'joint, the arm reaches at most {self._reach:.4f} m',
                    dp, dr, 0)
        q = np.clip(seed, self.lower, self.upper)
        total = 0
        best_q, best_err = q, math.inf
        rng = None
        restarts = 0
        found = []
        small = max(opts.tolerance,
                    0.1 * min(opts.position_tolerance, opts.orientation_tolerance))
        for attempt in range(opts.max_restarts + 1):
            if attempt > 0:
                if rng is None:
                    rng = np.random.default_rng(opts.seed_rng)
                q = self._restart_low + rng.random(n) * self._restart_span
                restarts = attempt
            q, err, it, dM = self._solve(
                oMdes, q, opts, opts.max_iterations,
                _PATIENCE if attempt < opts.max_restarts else None)
            total += it
            if err < best_err:
                best_q, best_err = q, err
            if err <= small:
                dp, dr = _pose_errors(dM)
                if dp <= opts.position_tolerance and dr <= opts.orientation_tolerance:
                    q = self._nearest_branch(q, seed)
                    if attempt == 0 or opts.solutions <= 1:
                        return IKResult(True, q, total, err, 'converged', dp, dr, restarts)
                    # Found from a random restart: maybe on another branch than the
                    # seed's; collect a few and keep the nearest.
                    diff = q - seed
                    found.append((diff.dot(diff), q, err, dp, dr))
                    if len(found) >= opts.solutions:
                        break
        if found:
            _, q, err, dp, dr = min(found, key=lambda item: item[0])
            return IKResult(True, q, total, err, 'converged', dp, dr, restarts)
        # No attempt converged: report the best one.
        dp, dr = self._errors(oMdes, best_q)
        if dp <= opts.position_tolerance and dr <= opts.orientation_tolerance:
            q = self._nearest_branch(best_q, seed)
            return IKResult(True, q, total, best_err, 'converged', dp, dr, restarts)
        reason = (f'no solution within the joint limits after {restarts} restart(s) and '
                  f'{total} iterations; closest: position error {dp:.3g} m, orientation '
                  f'error {dr:.3g} rad (the pose may be unreachable with this orientation)')
        return IKResult(False, best_q, total, best_err, reason, dp, dr, restarts)


_DEFAULT_IK = IKOptions()
