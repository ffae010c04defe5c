"""Inverse kinematics of a :class:`~cp_ptp_planner.core.kinematics.RobotModel`.

Three solvers, one entry point (:meth:`RobotModel.ik`, which calls :func:`solve_ik`):

- :class:`AnalyticIK`, closed form, for six-joint arms built like the UR family: joints
  2, 3 and 4 turn about parallel axes, and the axes of joints 5 and 6 cross. All
  solutions of a pose (up to eight: shoulder left/right, wrist up/down, elbow up/down)
  come out of a few trigonometric equations, for many poses at once (numpy arrays). The
  geometry is read from the loaded Pinocchio model (joint screw axes and the tip
  placement in the zero configuration, in the robot's base frame: a product of
  exponentials), so any base and tip frame and any arm of that shape works; no
  Denavit-Hartenberg table is typed in. :meth:`AnalyticIK.for_robot` returns ``None``
  for arms of another shape.
- :class:`SphericalShoulderIK`, closed form for one pose of a seven-joint arm built like
  the Franka Emika Panda (axes 1-3 meet at a point, axes 5 and 6 cross), with the last
  joint held at the seed's angle (stepping away from it when no branch there is inside
  the limits): up to eight branches from Paden-Kahan subproblems.
- :class:`NumericIK`, for every arm: closed-loop IK on SE(3) (Pinocchio's CLIK scheme):
  the error is ``log6(oMdes^-1 * oMtip)``, its Jacobian ``Jlog6 * J_local``, the step a
  damped least-squares solve of the 6x6 system ``J J^T + lambda I`` with an
  error-dependent ``lambda`` (Levenberg-Marquardt after Sugihara), the update ``q - dq``
  (every planned joint is a one-coordinate revolute or prismatic joint, where
  ``pinocchio.integrate`` is that sum). Joint limits hold at every step: a joint whose step would
  cross its limit is held at the limit and the other joints correct the rest (an
  active-set step). When an attempt stalls (a joint pinned at a limit, a singular
  configuration, a local minimum), it restarts from seeded random configurations.

Every closed-form answer is checked before it is returned: Pinocchio's forward kinematics
of the solution must be within the position and orientation tolerances of the target
(1e-6 m and 1e-6 rad by default) and the solution inside the joint limits; when no branch
passes, the numeric solver answers instead. Revolute joints whose range spans more than
one turn get the solution's copy nearest the seed that is inside the limits (no 2*pi
flips).

The one-pose closed forms (with the checks of the target and the seed), the
verification's errors and the numeric solver's step run as compiled kernels
(:mod:`cp_ptp_planner.core.ik_kernels`); the arrays of many poses stay numpy.
"""

from dataclasses import dataclass, replace
import math

import numpy as np
import pinocchio as pin

try:  # LAPACK's Cholesky solve: ~5x less call overhead than numpy.linalg.solve on 6x6.
    from scipy.linalg.lapack import dposv as _dposv
except ImportError:  # pragma: no cover - scipy is optional
    _dposv = None

from cp_ptp_planner.core import ik_kernels, path_kernels
from cp_ptp_planner.core.errors import InvalidInputError

__all__ = ['AnalyticIK', 'IKOptions', 'IKResult', 'NumericIK', 'solve_ik',
           'SphericalShoulderIK']

TWO_PI = 2.0 * math.pi
# An IK attempt with a restart left is abandoned when its SE(3) error is still above
# sqrt(_FAR2) (0.03) after _PATIENCE iterations: converging attempts are almost always
# much closer by then (measured on 600 random poses of each supported robot).
_PATIENCE = 12
_FAR2 = 1e-3
# Closed form: geometry tolerance of the shape test (parallel axes, crossing axes), m/rad.
# URDFs round pi/2 to 11 digits; the Newton polish removes what that leaves.
_SHAPE_TOL = 1e-6
# Closed form: Newton polish of the branches until both errors are below this (m, rad).
_POLISH_TOL = 1e-12
_POLISH_STEPS = 3
# Seven-joint closed form: an answer with a joint farther than _NEAR_JOINT (rad) from a
# seed whose pose is within _NEAR_POSE (m + rad) of the target is compared with the
# numeric solver's attempt from the seed.
_NEAR_JOINT = 0.1
_NEAR_POSE = 0.05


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
    :param analytic: use the closed-form solver where the arm has the UR shape (it
        returns the verified solution nearest the seed among all branches, and the
        numeric solver answers when none passes); ``False``: numeric only.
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
    analytic: bool = True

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
        if not isinstance(self.analytic, (bool, np.bool_)):
            raise InvalidInputError(
                f'IKOptions.analytic must be True or False, got {self.analytic!r}')


@dataclass(frozen=True)
class IKResult:
    """Outcome of :meth:`RobotModel.ik` (it never raises for an unreachable pose).

    :ivar success: the tip reaches the pose within the position and orientation
        tolerances with ``q`` inside the joint limits.
    :ivar q: the solution (on failure: the best configuration found), ``(n,)``.
    :ivar iterations: iterations used over all attempts (for a closed-form answer: the
        Newton polish steps, 0 to 3).
    :ivar residual: norm of the remaining SE(3) error ``log6`` at ``q`` (of a closed-form
        answer ``sqrt(position_error^2 + orientation_error^2)``, the same to a relative
        ``orientation_error^2 / 12``).
    :ivar reason: ``'converged'`` or, on failure, why, in words.
    :ivar position_error: distance of the tip from the target position (m).
    :ivar orientation_error: rotation angle between tip and target orientation (rad).
    :ivar restarts: random restarts used.
    :ivar solver: ``'analytic'`` or ``'numeric'``: which solver answered.
    """

    success: bool
    q: np.ndarray
    iterations: int
    residual: float
    reason: str
    position_error: float = math.inf
    orientation_error: float = math.inf
    restarts: int = 0
    solver: str = 'numeric'

    @classmethod
    def _fast(cls, success, q, iterations, residual, reason, position_error,
              orientation_error, restarts, solver):
        # The frozen dataclass's __init__ sets each field through object.__setattr__
        # (about 1.5 us of a 20 us solve); this fills the same fields, all of them.
        # (A dict display: keyword arguments would build one dict more.)
        result = object.__new__(cls)
        result.__dict__.update({
            'success': success, 'q': q, 'iterations': iterations, 'residual': residual,
            'reason': reason, 'position_error': position_error,
            'orientation_error': orientation_error, 'restarts': restarts,
            'solver': solver})
        return result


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


_EYE3 = np.eye(3)
_FLOAT64 = np.dtype(np.float64)


def parse_target(robot, pose):
    """Check a target pose; return it in the base frame and in the model's world frame.

    :param robot: the :class:`~cp_ptp_planner.core.kinematics.RobotModel`.
    :param pose: ``pinocchio.SE3`` or a 4x4 homogeneous matrix, base frame.
    :returns: ``(bMdes, oMdes)``, two ``pinocchio.SE3``.
    :raises InvalidInputError: NaN/Inf, not 4x4, or a matrix that is not a rotation.
    """
    return _parse_target(robot, pose)[:2]


def _parse_target(robot, pose):
    """:func:`parse_target`, plus the target's 4x4 matrix (base frame, float64, C order)."""
    H = _pose_matrix(pose)
    status = ik_kernels.pose_status(H)
    if status != ik_kernels.FOUND:
        _raise_bad_input(robot, pose, None, status)
    return _targets(robot, pose, H) + (H,)


def _pose_matrix(pose):
    """Return the 4x4 matrix of a target (``SE3`` or 4x4), float64, C order, unchecked.

    A read-only or non-contiguous matrix is copied (the kernels take writeable C arrays).

    :raises InvalidInputError: neither an ``SE3`` nor 4x4.
    """
    if isinstance(pose, pin.SE3):
        H = pose.homogeneous               # a new array
    else:
        H = np.asarray(pose, dtype=float)
        if H.shape != (4, 4):
            raise InvalidInputError(
                f'pose must be a pinocchio.SE3 or a 4x4 homogeneous matrix, got {pose!r}')
    flags = H.flags
    if not (flags.c_contiguous and flags.writeable):    # the kernels' argument type
        H = np.array(H, order='C')
    return H


def _targets(robot, pose, H):
    """Return ``(bMdes, oMdes)`` of a checked target, base and model world frame.

    ``bMdes`` is the ``SE3`` given, or one made of ``H``.
    """
    target = pose if isinstance(pose, pin.SE3) else pin.SE3(H[:3, :3].copy(), H[:3, 3].copy())
    if robot._base_is_world:
        return target, target
    return target, robot._oMb * target


def _raise_bad_input(robot, pose, seed, status):
    """Raise the :class:`InvalidInputError` of a kernel's input status code.

    ``SEED_NOT_FINITE`` gets :meth:`RobotModel._as_q`'s message (it names the joints).
    """
    if status == ik_kernels.SEED_NOT_FINITE:
        robot._as_q(seed, 'seed')
        raise InvalidInputError(f'seed is not finite: {seed}')   # _as_q raised already
    if status == ik_kernels.POSE_NOT_FINITE:
        raise InvalidInputError(f'pose contains NaN or Inf: {pose}')
    if status == ik_kernels.POSE_NOT_ROTATION:
        raise InvalidInputError(
            'pose rotation is not a rotation matrix (not orthonormal with det +1); '
            'normalise the quaternion or re-orthonormalise the matrix')
    raise AssertionError(f'unknown IK input status {status}')


def nearest_turns(q, seed, lower, upper, revolute):
    """Move revolute joints by whole turns to the copy nearest ``seed`` within the limits.

    Works on any leading shape (``q`` ``(..., n)``, ``seed`` broadcastable to it). A
    joint with no copy inside its limits keeps its value (and so stays outside).

    :param q: configurations, rad or m.
    :param seed: the configuration to be near.
    :param lower: ``(n,)`` lower limits.
    :param upper: ``(n,)`` upper limits.
    :param revolute: ``(n,)`` bools: which joints turn.
    :returns: the shifted configurations (a new array).
    """
    k = np.round((seed - q) / TWO_PI) * revolute
    turns = np.array([0.0, -1.0, 1.0]) * np.asarray(revolute, dtype=float)[:, None]
    options = q[..., None] + TWO_PI * (k[..., None] + turns)
    inside = (options >= lower[:, None]) & (options <= upper[:, None])
    cost = np.where(inside, np.abs(options - np.asarray(seed)[..., None]), np.inf)
    pick = np.argmin(cost, axis=-1)
    shifted = np.take_along_axis(options, pick[..., None], axis=-1)[..., 0]
    return np.where(np.isfinite(np.min(cost, axis=-1)), shifted, q)


# ------------------------------------------------------------------ closed form (UR)

def _skew(w):
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def _dot(a, b):
    return np.einsum('...i,...i->...', a, b)


#: Row ``b``: the ``+-acos`` signs of branch ``b`` (bit 2 shoulder, bit 1 wrist, bit 0 elbow).
_BRANCH_SIGNS = np.array([[1.0 - 2.0 * ((b >> bit) & 1) for bit in (2, 1, 0)]
                          for b in range(8)])


def _rows(x, rows, width):
    """``x`` as a writable C-contiguous float ``(rows, width)`` array for a kernel.

    A view when it already is one; a copy otherwise (also of a read-only array: the
    kernels' signatures take writable arrays).
    """
    x = np.reshape(np.asarray(x, dtype=float), (rows, width))
    if x.flags.c_contiguous and x.flags.writeable:
        return x
    return np.array(x, order='C')


def _wrap(angle):
    """Angles into ``[-pi, pi)``."""
    return (angle + math.pi) % TWO_PI - math.pi


def batched_log3(R):
    """Rotation vectors of ``(..., 3, 3)`` rotation matrices (accurate near identity).

    Meant for small rotations (errors); exact to rounding for angles up to about 3 rad.

    :param R: rotation matrices.
    :returns: ``(..., 3)`` rotation vectors.
    """
    s = 0.5 * np.stack((R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0],
                        R[..., 1, 0] - R[..., 0, 1]), axis=-1)
    sin = np.sqrt(_dot(s, s))
    cos = 0.5 * (R[..., 0, 0] + R[..., 1, 1] + R[..., 2, 2] - 1.0)
    angle = np.arctan2(sin, cos)
    with np.errstate(invalid='ignore', divide='ignore'):
        factor = np.where(sin > 1e-300, angle / sin, 1.0)
    return s * factor[..., None]


def rotation_angles(A, B):
    """Rotation angles of ``A^T B`` for stacks of rotation matrices.

    The norms of :func:`batched_log3` of ``A^T B``, without forming the products:
    ``trace(A^T B)`` is the sum of the elementwise products, and the skew part of
    ``A^T B`` is sums of products of columns; all on ``(9, N)`` rows (numpy's inner loops
    over the samples, not over 3x3 matrices).

    :param A: ``(N, 3, 3)`` rotations (e.g. the targets).
    :param B: ``(N, 3, 3)`` rotations (e.g. the forward kinematics).
    :returns: ``(N,)`` angles in ``[0, pi]``, rad.
    """
    n = A.shape[0]
    a = np.ascontiguousarray(np.reshape(A, (n, 9)).T)
    b = np.ascontiguousarray(np.reshape(B, (n, 9)).T)
    trace = np.einsum('kn,kn->n', a, b)
    # (A^T B)_ij = sum_k A_ki B_kj; row k of a matrix is entries 3k .. 3k + 2.
    x = a[2] * b[1] + a[5] * b[4] + a[8] * b[7] - (a[1] * b[2] + a[4] * b[5] + a[7] * b[8])
    y = a[0] * b[2] + a[3] * b[5] + a[6] * b[8] - (a[2] * b[0] + a[5] * b[3] + a[8] * b[6])
    z = a[1] * b[0] + a[4] * b[3] + a[7] * b[6] - (a[0] * b[1] + a[3] * b[4] + a[6] * b[7])
    return np.arctan2(0.5 * np.sqrt(x * x + y * y + z * z), 0.5 * (trace - 1.0))


class AnalyticIK:
    """Closed-form IK of a six-joint arm of the UR shape, vectorised over poses.

    The forward kinematics as a product of exponentials in the base frame,
    ``T(q) = exp([S1] q1) ... exp([S6] q6) M``, with unit joint axes ``w_i`` through
    points ``c_i`` and the tip pose ``M`` at ``q = 0``, all read from the Pinocchio model.
    With joints 2, 3, 4 parallel and axes 5, 6 crossing at a point ``c56``, a pose
    ``(R, p)`` gives, in turn:

    1. the crossing point ``p5 = R c56_tip + p`` (``c56`` in tip coordinates is fixed);
    2. ``q1``: the offset of ``p5`` along the parallel axes, measured from axis 1, is
       the constant ``w2 . (c56 - c1)`` (two solutions, shoulder left/right);
    3. ``q5``: the angle between the parallel axes and axis 6 depends on ``q5`` only
       (two solutions, wrist up/down);
    4. ``q6``: turns ``R5^T w2`` into the tip's view of the parallel axes about axis 6
       (undefined at the wrist singularity, where axis 6 is parallel to them: the seed's
       ``q6`` is kept there);
    5. ``q2, q3, q4``: a planar three-joint arm about the parallel axes, two solutions
       for the elbow by the law of cosines.

    :ivar axes: ``(6, 3)`` unit joint axes at ``q = 0``, base frame.
    :ivar points: ``(6, 3)`` a point on each axis, base frame, m.
    :ivar home_pose: ``(R (3, 3), p (3,))`` of the tip at ``q = 0``.
    """

    BRANCHES = 8

    def __init__(self, axes, points, home_rotation, home_translation):
        # Use AnalyticIK.for_robot; this takes the product-of-exponentials geometry.
        self.axes = np.array(axes, dtype=float, order='C')
        self.points = np.array(points, dtype=float, order='C')
        self.home_pose = (np.array(home_rotation, dtype=float),
                          np.array(home_translation, dtype=float))
        w, c = self.axes, self.points
        self._K = np.array([_skew(wi) for wi in w])
        self._K2 = np.einsum('nij,njk->nik', self._K, self._K)
        RM, pM = self.home_pose
        w2 = w[1]
        # Crossing point of axes 5 and 6, in the base and in tip coordinates.
        c56 = _closest_point(c[5], w[5], c[4], w[4])
        self._c56_tip = RM.T @ (c56 - pM)
        self._w6_tip = RM.T @ w[5]
        self._d4 = float(w2 @ (c56 - c[0]))
        self._w1_dot_w2 = float(w[0] @ w2)
        self._w1_cross_w2 = np.cross(w[0], w2)
        # Step 3: w2 . R5 w6 = a5 cos q5 + b5 sin q5 + k5.
        w5, w6 = w[4], w[5]
        self._a5 = float(w2 @ w6 - (w5 @ w6) * (w2 @ w5))
        self._b5 = float(w2 @ np.cross(w5, w6))
        self._k5 = float((w5 @ w6) * (w2 @ w5))
        # Parallel joints turn about +w2 by sign * q.
        self._signs = np.array([1.0, 1.0, float(np.sign(w[2] @ w2)),
                                float(np.sign(w[3] @ w2))])
        # Step 5: the plane normal to w2 through c2, basis (e1, e2).
        e1 = np.cross(w2, w[0])
        e1 /= np.linalg.norm(e1)
        self._e1, self._e2 = e1, np.cross(w2, e1)
        l2 = self._plane(c[2]) - self._plane(c[1])
        l3 = self._plane(c[3]) - self._plane(c[2])
        self._l2, self._l3 = l2, l3
        self._n2, self._n3 = float(np.hypot(*l2)), float(np.hypot(*l3))
        self._phi23 = float(math.atan2(l2[0] * l3[1] - l2[1] * l3[0], l2 @ l3))
        # The same geometry as the compiled kernels take it (path_kernels.CONSTS).
        self._home12 = np.concatenate((RM.ravel(), pM))
        consts = np.empty(path_kernels.CONSTS_SIZE)
        for name, value in (('c56_tip', self._c56_tip), ('w6_tip', self._w6_tip),
                            ('e1', self._e1), ('e2', self._e2), ('l2', l2), ('l3', l3),
                            ('w1_cross_w2', self._w1_cross_w2), ('d4', self._d4),
                            ('w1_dot_w2', self._w1_dot_w2), ('a5', self._a5),
                            ('b5', self._b5), ('k5', self._k5), ('n2', self._n2),
                            ('n3', self._n3), ('phi23', self._phi23),
                            ('sign3', self._signs[2]), ('sign4', self._signs[3])):
            start, size = path_kernels.CONSTS[name]
            consts[start:start + size] = value
        self._consts = consts
        self._K = np.ascontiguousarray(self._K)
        self._K2 = np.ascontiguousarray(self._K2)
        self._one = _OnePose(self)

    def _plane(self, x):
        d = np.asarray(x) - self.points[1]
        return np.stack((_dot(d, self._e1), _dot(d, self._e2)), axis=-1)

    # ---------------------------------------------------------------- construction

    @classmethod
    def for_robot(cls, robot):
        """Closed-form solver for ``robot``, or ``None`` when it does not have the shape.

        The shape: six revolute joints, axes 2, 3, 4 parallel, axes 5 and 6 crossing (not
        parallel), axis 1 not parallel to axis 2, axis 5 not parallel to axis 2. The
        solver's forward kinematics is compared with Pinocchio's on random
        configurations before it is used.

        :param robot: a :class:`~cp_ptp_planner.core.kinematics.RobotModel`.
        :returns: an :class:`AnalyticIK` or ``None``.
        """
        if robot.n_joints != 6 or not np.all(robot._revolute):
            return None
        model = robot.model
        data = model.createData()
        q0 = np.zeros(6)
        # WORLD Jacobian columns at q = 0 are the joint screws (v, w), v = c x w.
        J = np.array(pin.computeFrameJacobian(model, data, q0, robot.tip_frame_id,
                                              pin.WORLD))
        oMf = pin.updateFramePlacement(model, data, robot.tip_frame_id)
        bMo = robot.fk(q0) * oMf.inverse()
        R, p = bMo.rotation, bMo.translation
        w = (R @ J[3:]).T
        v = (R @ J[:3]).T + np.cross(p, w)
        if np.abs(np.linalg.norm(w, axis=1) - 1.0).max() > 1e-9:
            return None
        c = np.cross(w, v)
        w2 = w[1]
        tol = _SHAPE_TOL
        if (np.linalg.norm(np.cross(w2, w[2])) > tol
                or np.linalg.norm(np.cross(w2, w[3])) > tol
                or np.linalg.norm(np.cross(w[4], w[5])) < 0.1
                or np.linalg.norm(np.cross(w[0], w2)) < 0.1
                or np.linalg.norm(np.cross(w[4], w2)) < 0.1):
            return None
        if _line_distance(c[4], w[4], c[5], w[5]) > tol:
            return None
        home = robot.fk(q0)
        solver = cls(w, c, home.rotation, home.translation)
        if min(solver._n2, solver._n3) < 1e-6 or math.hypot(solver._a5, solver._b5) < 0.1:
            return None
        # The solver's own forward kinematics must be the model's.
        rng = np.random.default_rng(0)
        Q = rng.uniform(-math.pi, math.pi, (8, 6))
        P, Rt = solver.fk(Q)
        P_ref, R_ref = robot.fk_batch(Q)
        if np.abs(P - P_ref).max() > 1e-9 or np.abs(Rt - R_ref).max() > 1e-9:
            return None
        return solver

    # ---------------------------------------------------------------- kinematics

    def chain(self, Q):
        """Tip pose and the current joint axes for configurations ``Q``.

        The rotations are accumulated as ``R_<i+1 = R_<i + sin q_i R_<i K_i +
        (1 - cos q_i) R_<i K_i^2`` (Rodrigues, ``K_i = [w_i]x``) and the translations as
        ``t_<i+1 = c_i' - R_<i+1 c_i`` (``c_i' = R_<i c_i + t_<i``: the point of axis ``i``
        now), for all configurations in one compiled loop
        (:func:`~cp_ptp_planner.core.path_kernels.poe_chain`).

        :param Q: ``(..., 6)`` configurations.
        :returns: ``(p (..., 3), R (..., 3, 3), axes (..., 6, 3), points (..., 6, 3))``,
            base frame.
        """
        Q = np.asarray(Q, dtype=float)
        shape = Q.shape[:-1]
        Qf = np.ascontiguousarray(Q.reshape(-1, 6))
        N = Qf.shape[0]
        p = np.empty((N, 3))
        R = np.empty((N, 9))
        axes = np.empty((N, 18))
        points = np.empty((N, 18))
        path_kernels.poe_chain(Qf, self.axes, self.points, self._K, self._K2, self._home12,
                               p, R, axes, points)
        return (p.reshape(shape + (3,)), R.reshape(shape + (3, 3)),
                axes.reshape(shape + (6, 3)), points.reshape(shape + (6, 3)))

    def fk(self, Q):
        """Tip poses of configurations ``Q`` (``(..., 6)``): ``(p (..., 3), R (..., 3, 3))``.

        :param Q: configurations, rad.
        :returns: positions and rotations in the base frame.
        """
        p, R, _, _ = self.chain(Q)
        return p, R

    @staticmethod
    def jacobian_from_chain(p, axes, points):
        """``LOCAL_WORLD_ALIGNED`` Jacobians (base axes) from :meth:`chain`'s output.

        Compiled (:func:`~cp_ptp_planner.core.path_kernels.jacobians`): column ``i`` is
        ``[w_i x (p - c_i); w_i]``.

        :returns: ``(..., 6, 6)``: rows 0-2 linear velocity of the tip, 3-5 angular.
        """
        shape = np.shape(axes)[:-2]
        M = int(np.prod(shape, dtype=int))
        J = np.empty((M, 36))
        path_kernels.jacobians(_rows(p, M, 3), _rows(axes, M, 18), _rows(points, M, 18), J)
        return J.reshape(shape + (6, 6))

    def jacobian(self, Q):
        """Tip Jacobians (``LOCAL_WORLD_ALIGNED``, base axes) of ``Q`` (``(..., 6)``).

        :param Q: configurations, rad.
        :returns: ``(..., 6, 6)``.
        """
        p, _, axes, points = self.chain(Q)
        return self.jacobian_from_chain(p, axes, points)

    @staticmethod
    def jacobian_rate_times(p, axes, points, qd):
        """``Jdot qd``: the velocity-product part of the tip's (classical) acceleration.

        Compiled (:func:`~cp_ptp_planner.core.path_kernels.jacobian_rate_times`): per
        joint ``i``, with ``omega_<i`` the angular velocity of link ``i - 1``, ``w_dot_i =
        omega_<i x w_i`` and ``Jdot_i = [w_dot_i x (p - c_i) + w_i x (p_dot - c_dot_i);
        w_dot_i]`` (``c_dot_i`` the velocity of the axis point moving with link ``i - 1``).

        :param p: ``(..., 3)`` tip positions (from :meth:`chain`).
        :param axes: ``(..., 6, 3)`` current joint axes.
        :param points: ``(..., 6, 3)`` points on them.
        :param qd: ``(..., 6)`` joint velocities.
        :returns: ``(..., 6)`` ``[dJ/dt qd]``, linear then angular.
        """
        shape = np.shape(qd)[:-1]
        M = int(np.prod(shape, dtype=int))
        out = np.empty((M, 6))
        path_kernels.jacobian_rate_times(_rows(p, M, 3), _rows(axes, M, 18),
                                         _rows(points, M, 18), _rows(qd, M, 6), out)
        return out.reshape(shape + (6,))

    def path_rates(self, p, axes, points, twist, accel):
        """Jacobians, inverses, exact rates and singular-value bounds of a path's samples.

        One compiled loop (:func:`~cp_ptp_planner.core.path_kernels.path_rates`):
        ``qd = J^-1 [v; w]``, ``qdd = J^-1 ([a; alpha] - Jdot qd)``.

        :param p: ``(N, 3)``, ``axes``, ``points`` ``(N, 6, 3)``: :meth:`chain`'s output.
        :param twist: ``(N, 6)`` tip velocity ``[v; w]``, base frame.
        :param accel: ``(N, 6)`` tip acceleration ``[a; alpha]``.
        :returns: ``(J (N, 6, 6), J_inv (N, 6, 6), qd (N, 6), qdd (N, 6), bounds (N, 2))``
            with ``bounds[:, 0] = 1 / |J^-1|_F`` and ``bounds[:, 1] = |M^2|_F^(-1/4)``
            (``M = J^-T J^-1``), lower bounds of the smallest singular value; ``None``
            when a Jacobian is exactly singular (no inverse).
        """
        N = np.shape(p)[0]
        J = np.empty((N, 36))
        J_inv = np.empty((N, 36))
        QD = np.empty((N, 6))
        QDD = np.empty((N, 6))
        bounds = np.empty((N, 2))
        status = path_kernels.path_rates(_rows(p, N, 3), _rows(axes, N, 18),
                                         _rows(points, N, 18), _rows(twist, N, 6),
                                         _rows(accel, N, 6), J, J_inv, QD, QDD, bounds)
        if status >= 0:
            return None
        return J.reshape(N, 6, 6), J_inv.reshape(N, 6, 6), QD, QDD, bounds

    # ---------------------------------------------------------------- inverse

    def solve(self, P, R, q6_singular=0.0):
        """Every closed-form solution of the poses ``(P, R)``, unpolished.

        :param P: ``(N, 3)`` tip positions, base frame.
        :param R: ``(N, 3, 3)`` tip rotations.
        :param q6_singular: ``q6`` where it is undefined (wrist singularity), scalar or
            ``(N,)``.
        :returns: ``(N, 8, 6)`` angles in ``[-pi, pi)``; a branch the pose does not have
            is NaN. Branch ``b``: bit 2 the shoulder, bit 1 the wrist, bit 0 the elbow
            (bit set: the ``-acos`` solution).
        """
        P = np.asarray(P, dtype=float).reshape(-1, 3)
        Q, _ = self._solve_signs(P, R, _BRANCH_SIGNS, q6_singular)
        return Q

    def solve_branch(self, P, R, branch, q6_singular=0.0):
        """One branch of the poses ``(P, R)`` and the other branches' first differences.

        Each other branch differs from ``branch`` first in ``q1`` (shoulder), or with the
        same ``q1`` in ``q5`` (wrist), or with both the same in joint 3 (elbow); the
        returned alternatives are those joint values, so ``|q_j - alt_j|`` bounds the
        distance of every other branch from a configuration ``q`` from below.

        :param branch: ``0..7`` as in :meth:`solve`.
        :returns: ``(Q (N, 6), alternatives (N, 3))``: the branch's angles (NaN where the
            pose lacks it) and the alternative ``q1``, ``q5``, ``q3`` (NaN: none).
        """
        P = np.asarray(P, dtype=float).reshape(-1, 3)
        Q, alt = self._solve_signs(P, R, _BRANCH_SIGNS[branch:branch + 1], q6_singular)
        return Q[:, 0], alt[:, 0]

    def _solve_signs(self, P, R, signs, q6_singular):
        """Solve the branches ``signs`` (``(B, 3)``: +-1 for the shoulder, wrist, elbow).

        One compiled loop over poses and branches
        (:func:`~cp_ptp_planner.core.path_kernels.ur_branches`).

        :returns: ``(Q (N, B, 6), alternatives (N, B, 3))``.
        """
        N = P.shape[0]
        hint = _rows(np.broadcast_to(np.asarray(q6_singular, dtype=float), (N,)), N, 1)[:, 0]
        B = signs.shape[0]
        out = np.empty((N, B, 6))
        alt = np.empty((N, B, 3))
        path_kernels.ur_branches(_rows(P, N, 3), _rows(R, N, 9), signs, hint, self.axes,
                                 self.points, self._K, self._K2, self._home12, self._consts,
                                 out, alt)
        return out, alt

    def polish(self, Q, P, R, steps=_POLISH_STEPS, chain=None):
        """Newton steps on ``Q`` (``(..., 6)``) towards the poses ``(P, R)`` (broadcast).

        Removes what rounding and slightly imperfect URDF geometry leave (~1e-9).

        :param chain: ``(p, R, axes, points)`` of ``Q`` from :meth:`chain` when known.
        :returns: ``(Q, steps taken, position errors, orientation errors, chain of Q)``;
            NaN rows stay NaN.
        """
        Q = np.array(Q, dtype=float)
        taken = 0
        for taken in range(steps + 1):
            if chain is None:
                chain = self.chain(Q)
            p, Rc, axes, points = chain
            ep = P - p
            dp = np.sqrt(_dot(ep, ep))
            er = None
            if np.shape(R) == Rc.shape:
                # The angles alone first: the error vectors only when a step is taken.
                dr = rotation_angles(Rc.reshape(-1, 3, 3), R.reshape(-1, 3, 3)).reshape(
                    dp.shape)
            else:
                er = batched_log3(R @ np.swapaxes(Rc, -1, -2))
                dr = np.sqrt(_dot(er, er))
            todo = (dp > _POLISH_TOL) | (dr > _POLISH_TOL)
            if taken == steps or not np.any(todo):
                break
            if er is None:
                er = batched_log3(R @ np.swapaxes(Rc, -1, -2))
            J = self.jacobian_from_chain(p, axes, points)
            e = np.concatenate((ep, er), axis=-1)
            finite = np.isfinite(dp)
            safe = np.where(finite[..., None, None], J, np.eye(6))
            ok = finite & (np.abs(np.linalg.det(safe)) > 1e-12)
            safe = np.where(ok[..., None, None], safe, np.eye(6))
            dq = np.linalg.solve(safe, np.where(ok[..., None], e, 0.0)[..., None])[..., 0]
            Q = Q + np.where((todo & ok)[..., None], dq, 0.0)
            chain = None
        return Q, taken, dp, dr, chain


class _OnePose:
    """The closed form of :class:`AnalyticIK` for one pose, compiled.

    Numpy's per-call overhead dominates for a single pose, and so does the interpreter's
    per-operation cost in plain Python floats: the equations of one pose run in the
    compiled kernels of :mod:`cp_ptp_planner.core.ik_kernels` (``ur_nearest``,
    ``ur_branches``), on the constants of the arm packed here into one float array
    (:attr:`geometry`). The kernels evaluate :meth:`AnalyticIK._solve_signs`'s
    equations branch by branch (the tests compare both on thousands of poses).
    """

    def __init__(self, ik):
        w, c = ik.axes, ik.points
        w1, w2, w5, w6 = w[0], w[1], w[4], w[5]
        k = ik._w1_dot_w2
        RM, pM = ik.home_pose
        # Step 5 folded: Rot(w5, -q5) x = x0 + cos q5 x1 - sin q5 x2 for the constant
        # e1 and c4 - c5, and M^-1 Rot(w6, -q6) y = Rot(RM^T w6, -q6) RM^T y: the vector
        # and point in tip coordinates before the q6 turn are F0 + c5 F1 - s5 F2 and
        # B0 + c5 B1 - s5 B2, the point then offset by H.

        def parts(x):
            x0 = w5 * (w5 @ x)
            return x0, x - x0, np.cross(w5, x)
        E0, E1, E2 = parts(ik._e1)
        A0, A1, A2 = parts(c[3] - c[4])
        F = [RM.T @ v for v in (E0, E1, E2)]
        B = [RM.T @ v for v in (c[4] - c[5] + A0, A1, A2)]
        # The end of the arm's equations projects Rot(w1, -q1) (R x + P - c1) + c1 - c2 on
        # e1 and e2; that is (R^T e') . x + e' . (P - c1) + e . (c1 - c2) with e' =
        # Rot(w1, q1) e = e0 + cos q1 e1 + sin q1 e2 (its parts along w1, normal to it,
        # and w1 x e).
        E = [[w1 * (w1 @ e), e - w1 * (w1 @ e), np.cross(w1, e)] for e in (ik._e1, ik._e2)]
        k25 = float(w5 @ w2)
        fields = [
            (ik_kernels.UR_C56, ik._c56_tip), (ik_kernels.UR_W6T, ik._w6_tip),
            (ik_kernels.UR_W1, w1), (ik_kernels.UR_W2, w2), (ik_kernels.UR_W6, w6),
            (ik_kernels.UR_C1, c[0]), (ik_kernels.UR_K12, [k]),
            (ik_kernels.UR_W1XW2, ik._w1_cross_w2), (ik_kernels.UR_N0P, w2 - k * w1),
            (ik_kernels.UR_KW1, k * w1), (ik_kernels.UR_D4, [ik._d4]),
            (ik_kernels.UR_PHI5, [math.atan2(ik._b5, ik._a5)]),
            (ik_kernels.UR_R5, [math.hypot(ik._a5, ik._b5)]), (ik_kernels.UR_K5, [ik._k5]),
            (ik_kernels.UR_W5XW2, np.cross(w5, w2)), (ik_kernels.UR_K25W5, k25 * w5),
            (ik_kernels.UR_RM, RM.ravel()),
            (ik_kernels.UR_N2N3SQ, [ik._n2 ** 2 + ik._n3 ** 2]),
            (ik_kernels.UR_INV2N2N3, [1.0 / (2.0 * ik._n2 * ik._n3)]),
            (ik_kernels.UR_L2, ik._l2), (ik_kernels.UR_L3, ik._l3),
            (ik_kernels.UR_S3, [ik._signs[2]]), (ik_kernels.UR_S4, [ik._signs[3]]),
            (ik_kernels.UR_F, np.concatenate(F)), (ik_kernels.UR_B, np.concatenate(B)),
            (ik_kernels.UR_H, RM.T @ (c[5] - pM)), (ik_kernels.UR_E1, np.concatenate(E[0])),
            (ik_kernels.UR_E2, np.concatenate(E[1])),
            (ik_kernels.UR_K12C, [float(e @ (c[0] - c[1])) for e in (ik._e1, ik._e2)]),
            (ik_kernels.UR_PHI23, [ik._phi23])]
        #: The constants of the kernels, ``(UR_GEOMETRY_SIZE,)`` (offsets in ik_kernels).
        self.geometry = _pack(fields, ik_kernels.UR_GEOMETRY_SIZE)

    def branches(self, P, R, q6_hint):
        """All eight branches, unwrapped, in :meth:`AnalyticIK.solve`'s order (NaN: none).

        :param P: position, 3 floats (base frame).
        :param R: rotation, 3x3 (nested sequences or an array).
        :param q6_hint: ``q6`` at the wrist singularity.
        :returns: ``(8, 6)`` array.
        """
        out = np.empty((8, 6))
        ik_kernels.ur_branches(_matrix(P, R), float(q6_hint), self.geometry, out)
        return out

    def nearest(self, P, R, seed, lower, upper):
        """Branch nearest ``seed`` inside the limits, as a list, or None.

        Each joint at its copy nearest the seed inside its limits, the nearest branch
        (sum of squared joint differences) of all; :func:`ik_kernels.ur_nearest`.

        :param P: position, 3 floats (base frame).
        :param R: rotation, 3x3.
        :param seed: 6 floats.
        :param lower: 6 floats.
        :param upper: 6 floats.
        """
        out = np.empty(6)
        status = ik_kernels.ur_nearest(_matrix(P, R), _floats(seed), _floats(lower),
                                       _floats(upper), self.geometry, out)
        return out.tolist() if status == ik_kernels.FOUND else None


def _pack(fields, size):
    """One float array of ``size`` from ``(offset, values)`` pairs that tile it exactly."""
    out = np.full(size, np.nan)
    for offset, values in fields:
        values = np.asarray(values, dtype=float).ravel()
        if not np.all(np.isnan(out[offset:offset + values.size])) or \
                offset + values.size > size:
            raise AssertionError(f'geometry field at {offset} overlaps another')
        out[offset:offset + values.size] = values
    if np.any(np.isnan(out)):
        raise AssertionError(f'geometry entries {np.flatnonzero(np.isnan(out))} unset')
    return out


def _matrix(P, R):
    """Return the 4x4 homogeneous matrix of a position and a rotation (C order)."""
    H = np.eye(4)
    H[:3, :3] = R
    H[:3, 3] = P
    return H


def _floats(values):
    """``values`` as a new C-contiguous, writeable float64 array (the kernels' type)."""
    return np.array(values, dtype=float, order='C')


def _closest_point(c_a, w_a, c_b, w_b):
    """Point of line a (through ``c_a`` along unit ``w_a``) closest to line b."""
    d = c_b - c_a
    k = w_a @ w_b
    den = 1.0 - k * k
    s = (d @ w_a - k * (d @ w_b)) / den
    return c_a + s * w_a


def _line_distance(c_a, w_a, c_b, w_b):
    n = np.cross(w_a, w_b)
    norm = np.linalg.norm(n)
    if norm < 1e-12:
        return float(np.linalg.norm(np.cross(c_b - c_a, w_a)))
    return float(abs((c_b - c_a) @ n) / norm)


# ------------------------------------------------------------------ closed form (7 axes)

def _joint_screws(robot):
    """Read the joint screws of ``robot`` at ``q = 0`` from the Pinocchio model.

    :returns: ``(w, c, home)``: unit joint axes ``(n, 3)``, a point on each ``(n, 3)`` and
        the tip pose at ``q = 0``, base frame; ``None`` when an axis is not a unit rotation
        axis (a prismatic joint).
    """
    model = robot.model
    data = model.createData()
    q0 = np.zeros(robot.n_joints)
    # WORLD Jacobian columns at q = 0 are the joint screws (v, w), v = c x w.
    J = np.array(pin.computeFrameJacobian(model, data, q0, robot.tip_frame_id, pin.WORLD))
    oMf = pin.updateFramePlacement(model, data, robot.tip_frame_id)
    home = robot.fk(q0)
    bMo = home * oMf.inverse()
    R, p = bMo.rotation, bMo.translation
    w = (R @ J[3:]).T
    v = (R @ J[:3]).T + np.cross(p, w)
    if np.abs(np.linalg.norm(w, axis=1) - 1.0).max() > 1e-9:
        return None
    return w, np.cross(w, v), home


def _poe_fk(axes, points, RM, pM, Q):
    """Product-of-exponentials FK ``exp([S1] q1) ... exp([Sn] qn) M`` of ``Q`` ``(N, n)``.

    :returns: ``(P (N, 3), R (N, 3, 3))``.
    """
    Q = np.atleast_2d(np.asarray(Q, dtype=float))
    R = np.broadcast_to(_EYE3, Q.shape[:1] + (3, 3)).copy()
    t = np.zeros(Q.shape[:1] + (3,))
    for i, (w, c) in enumerate(zip(axes, points)):
        K = _skew(w)
        s, co = np.sin(Q[:, i])[:, None, None], np.cos(Q[:, i])[:, None, None]
        Ri = _EYE3 + s * K + (1.0 - co) * (K @ K)
        t = t + np.einsum('nij,nj->ni', R, c - Ri @ c)     # t += R (c - Ri c)
        R = R @ Ri
    return np.einsum('nij,j->ni', R, pM) + t, R @ RM


def _two_axes_constants(wa, wb):
    """Constants of Paden-Kahan subproblem 2 on the unit axes ``wa``, ``wb`` (12 floats).

    ``wa, wb, k = wa . wb, 1 / (1 - k^2), wa x wb, 1 / |wa x wb|^2``: what
    ``ik_kernels._two_axes`` reads.
    """
    wa, wb = np.asarray(wa, dtype=float), np.asarray(wb, dtype=float)
    k = float(wa @ wb)
    cross = np.cross(wa, wb)
    return np.concatenate((wa, wb, [k, 1.0 / (1.0 - k * k)], cross,
                           [1.0 / float(cross @ cross)]))


class SphericalShoulderIK:
    """Closed-form IK of a seven-joint arm with the Panda's shape, the last joint held.

    The shape: seven revolute joints; axes 1, 2 and 3 meet at one point ``s`` (a spherical
    shoulder); axes 5 and 6 cross at a point ``t``; axis 4 passes through neither. With
    ``q7`` given, the product of exponentials ``exp([S1] q1) ... exp([S7] q7) M = T``
    leaves ``G = exp([S1] q1) ... exp([S6] q6) = T M^-1 exp(-[S7] q7)``, known. In turn:

    1. ``q4``: joints 1-3 turn about ``s`` and joints 5, 6 do not move ``t``, so
       ``|G t - s| = |exp([S4] q4) t - s|``: a distance that depends on ``q4`` alone
       (Paden-Kahan subproblem 3, two solutions, elbow);
    2. ``q5, q6``: joints 1-3 do not move ``s``, so the shoulder point seen from the
       wrist obeys ``exp([S5] q5) exp([S6] q6) G^-1 s = exp(-[S4] q4) s``: two turns
       about axes crossing at ``t`` (subproblem 2, two solutions);
    3. ``q1, q2, q3``: the rotation ``G exp(-[S6] q6) exp(-[S5] q5) exp(-[S4] q4)`` of
       the shoulder, first its image of ``w3`` (subproblem 2 on axes 1, 2, two
       solutions), then ``q3`` about ``w3`` (subproblem 1).

    Up to eight branches for each ``q7``. The geometry is read from the loaded model; the
    solver's forward kinematics is compared with Pinocchio's when it is built. The
    equations of one pose run compiled (:mod:`cp_ptp_planner.core.ik_kernels`:
    ``panda_nearest``, ``panda_branches``) on the constants packed in :attr:`geometry`.

    :ivar axes: ``(7, 3)`` unit joint axes at ``q = 0``, base frame.
    :ivar points: ``(7, 3)`` a point on each axis, base frame, m.
    :ivar home_pose: ``(R (3, 3), p (3,))`` of the tip at ``q = 0``.
    :ivar geometry: the kernels' constants, ``(PANDA_GEOMETRY_SIZE,)``.
    """

    BRANCHES = 8
    #: ``q7`` steps (rad) tried when no branch at the seed's ``q7`` is inside the limits.
    Q7_STEP = 0.25
    #: Most ``q7`` values tried per solve (the seed's first, then alternating away).
    Q7_TRIES = 25

    def __init__(self, axes, points, home_rotation, home_translation):
        # Use SphericalShoulderIK.for_robot; this takes the product-of-exponentials
        # geometry.
        self.axes = np.array(axes, dtype=float)
        self.points = np.array(points, dtype=float)
        self.home_pose = (np.array(home_rotation, dtype=float),
                          np.array(home_translation, dtype=float))
        w, c = self.axes, self.points
        RM, pM = self.home_pose
        s = _closest_point(c[0], w[0], c[1], w[1])
        t = _closest_point(c[4], w[4], c[5], w[5])
        self.shoulder, self.wrist = s, t
        # Step 0: T M^-1 exp(-[S7] q7) x = R (K x + h) + p with K = RM^T Rot(w7, -q7)
        # = A - sin q7 B + (1 - cos q7) C and h = RM^T (c7 - pM) - K c7.
        K7 = _skew(w[6])
        # Step 1: |Rot(w4, q4) u' - v'|^2 + (w4 . (u - v))^2 = d^2 with u = t - c4,
        # v = s - c4 and ' their parts normal to w4; q4 = theta0 -+ acos(...).
        w4 = w[3]
        u, v = t - c[3], s - c[3]
        up, vp = u - w4 * (w4 @ u), v - w4 * (w4 @ v)
        theta0 = ik_kernels.angle(*w4.tolist(), *up.tolist(), *vp.tolist(), 0.0)
        # A unit vector normal to w3 (its image gives q3).
        e = np.cross(w[2], w[1])
        e = e / np.linalg.norm(e)

        # Turns about axis 4 of the constant vectors w3, e3 and s - c4:
        # Rot(w4, a) x = x0 + cos a x1 + sin a x2 (x0 along w4, x1 the rest, x2 = w4 X x).
        def parts(x):
            x0 = w4 * (w4 @ x)
            return np.concatenate((x0, x - x0, np.cross(w4, x)))
        K = ik_kernels
        self.geometry = _pack([
            (K.PA_W0, w[0]), (K.PA_W1, w[1]), (K.PA_W2, w[2]), (K.PA_W4, w[4]),
            (K.PA_W5, w[5]), (K.PA_S, s), (K.PA_T, t), (K.PA_A, RM.T),
            (K.PA_B, RM.T @ K7), (K.PA_C, RM.T @ K7 @ K7), (K.PA_H, RM.T @ (c[6] - pM)),
            (K.PA_C7, c[6]), (K.PA_DU2, [float((w4 @ (u - v)) ** 2)]),
            (K.PA_UV2, [float(up @ up + vp @ vp)]),
            (K.PA_INV2UV, [1.0 / (2.0 * math.sqrt(float(up @ up) * float(vp @ vp)))]),
            (K.PA_THETA0, [theta0]), (K.PA_C4T, c[3] - t),
            (K.PA_WRIST, _two_axes_constants(w[4], w[5])),
            (K.PA_SHOULDER, _two_axes_constants(w[0], w[1])), (K.PA_E3, e),
            (K.PA_TURN_W3, parts(w[2])), (K.PA_TURN_E3, parts(e)),
            (K.PA_TURN_S, parts(s - c[3]))], K.PANDA_GEOMETRY_SIZE)

    @classmethod
    def for_robot(cls, robot):
        """Closed-form solver for ``robot``, or ``None`` when it does not have the shape.

        :param robot: a :class:`~cp_ptp_planner.core.kinematics.RobotModel`.
        :returns: a :class:`SphericalShoulderIK` or ``None``.
        """
        if robot.n_joints != 7 or not np.all(robot._revolute):
            return None
        screws = _joint_screws(robot)
        if screws is None:
            return None
        w, c, home = screws
        tol = _SHAPE_TOL

        def crossing(i, j):
            return (np.linalg.norm(np.cross(w[i], w[j])) > 0.1
                    and _line_distance(c[i], w[i], c[j], w[j]) <= tol)
        if not (crossing(0, 1) and crossing(1, 2) and crossing(4, 5)):
            return None
        s = _closest_point(c[0], w[0], c[1], w[1])
        t = _closest_point(c[4], w[4], c[5], w[5])
        if np.linalg.norm(np.cross(s - c[2], w[2])) > tol:
            return None                   # axis 3 misses the point where 1 and 2 meet
        # Axis 4 must miss both points by a margin (else q4 does not move t relative to s).
        if min(np.linalg.norm(np.cross(x - c[3], w[3])) for x in (s, t)) < 1e-3:
            return None
        solver = cls(w, c, home.rotation, home.translation)
        rng = np.random.default_rng(0)
        Q = rng.uniform(-math.pi, math.pi, (8, 7))
        P, Rt = solver.fk(Q)
        P_ref, R_ref = robot.fk_batch(Q)
        if np.abs(P - P_ref).max() > 1e-9 or np.abs(Rt - R_ref).max() > 1e-9:
            return None
        return solver

    def fk(self, Q):
        """Tip poses of ``Q`` ``(N, 7)`` by the product of exponentials.

        :returns: ``(P (N, 3), R (N, 3, 3))``, base frame.
        """
        return _poe_fk(self.axes, self.points, *self.home_pose, Q)

    # ---------------------------------------------------------------- inverse

    def branches(self, P, R, q7, hint=None):
        """Every branch of the pose ``(P, R)`` with the last joint at ``q7``.

        :param P: position, 3 floats (base frame).
        :param R: rotation, 3x3.
        :param q7: the last joint's angle.
        :param hint: 7 floats: the angle of a joint that the pose leaves undefined (a
            singular configuration) is taken from here; default zeros.
        :returns: list of ``(branch index, [q1, ..., q7])``; branch ``b``: bit 2 the elbow
            (``q4``), bit 1 the wrist (``q5, q6``), bit 0 the shoulder (``q1, q2``), bit
            set: the second solution.
        """
        hint = _floats(hint if hint is not None else np.zeros(7))
        out, index = np.empty((8, 7)), np.empty(8, dtype=np.int64)
        count = ik_kernels.panda_branches(_matrix(P, R), self.geometry, float(q7), hint, out,
                                          index)
        return [(int(b), q) for b, q in zip(index[:count].tolist(), out[:count].tolist())]

    def nearest(self, P, R, seed, lower, upper, q7):
        """Branch with the last joint at ``q7`` nearest ``seed`` inside the limits, or None.

        A branch-and-bound search over the solution tree (elbow, then wrist, then
        shoulder), nearer solutions first: each joint is placed at its copy nearest the
        seed inside its limits as soon as it is known, and a subtree is skipped when a
        joint has no copy inside its limits or the joints placed so far are already
        farther from the seed than the best branch found (``ik_kernels.panda_nearest``).

        :param P: position, 3 floats (base frame).
        :param R: rotation, 3x3.
        :param seed: 7 floats.
        :param lower: 7 floats.
        :param upper: 7 floats.
        :param q7: the last joint's angle (inside its limits).
        :returns: 7 floats (each joint moved by whole turns to its copy nearest the seed
            inside the limits), or None.
        """
        out = np.empty(8)
        found = ik_kernels.panda_nearest(_matrix(P, R), _floats(seed), _floats(lower),
                                         _floats(upper), self.geometry, float(q7),
                                         self.Q7_STEP, 1, 0, 1, out)
        return out[:7].tolist() if found == 0 else None

    def q7_candidates(self, seed7, lower7, upper7):
        """Return the values of the last joint to try, in order (a list).

        The seed's (clamped into the limits) first, then ``Q7_STEP`` apart alternating up
        and down, inside the limits, at most ``Q7_TRIES``.
        """
        out = np.empty(self.Q7_TRIES)
        count = ik_kernels.panda_q7_values(float(seed7), float(lower7), float(upper7),
                                           float(self.Q7_STEP), out)
        return out[:count].tolist()


# ------------------------------------------------------------------ numeric

class NumericIK:
    """Damped Newton IK with joint limits and random restarts, for any arm.

    :param robot: the :class:`~cp_ptp_planner.core.kinematics.RobotModel` (limits are
        read from it at every call).
    """

    def __init__(self, robot):
        self.robot = robot
        self.model = robot.model
        self.data = robot.model.createData()
        self.tip_id = int(robot.tip_frame_id)
        # Random restarts: a joint that turns more than once only needs one turn (every
        # angle is there, the nearest-branch shift moves it near the seed afterwards);
        # sampling one turn around the middle of its range converges far more often.
        lower, upper = robot.lower, robot.upper
        span = upper - lower
        one_turn = robot._revolute & (span > TWO_PI)
        middle = 0.5 * (lower + upper)
        self.restart_low = np.where(one_turn, middle - math.pi, lower)
        self.restart_span = np.where(one_turn, TWO_PI, span)
        self._A = np.empty((6, 6))                 # J J^T + lambda I, filled in place
        self._diagonal = self._A.reshape(-1)[::7]  # a view of its diagonal
        self._revolute = np.asarray(robot._revolute, dtype=float)

    def _held_step(self, J, err, q, lam, max_step2, clamped, gap):
        """Redo a step that crossed a joint limit, holding the offending joints at it.

        Joints whose step would cross a limit are moved exactly to it and taken out of the
        least-squares problem; the others then correct the remaining error (an active-set
        Newton step). Returns the new configuration, inside the limits.
        """
        lower, upper, A, diagonal = self.robot.lower, self.robot.upper, self._A, self._diagonal
        held = gap != 0.0
        for _ in range(3):
            dq_held = (q - clamped) * held
            Jf = J * ~held
            Jf.dot(Jf.T, out=A)
            diagonal += lam
            dq = Jf.T.dot(_spd_solve(A, err - J.dot(dq_held)))
            n2 = dq.dot(dq)
            if n2 > max_step2:
                dq *= math.sqrt(max_step2 / n2)
            q_new = q - (dq + dq_held)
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
        model, data, fid = self.model, self.data, self.tip_id
        tol2 = opts.tolerance ** 2
        lam_min, k_err = opts.damping, opts.error_damping
        max_step2 = opts.max_step ** 2
        stall_limit = opts.stall_iterations
        patience = budget if patience is None else patience
        # Per iteration: one forward kinematics with the joint Jacobians, the tip frame's
        # placement and Jacobian read from it, log6 and Jlog6, one 6x6 Cholesky solve.
        log6, Jlog6, actInv = pin.log6, pin.Jlog6, oMdes.actInv
        jacobians, placement, frame_jacobian = (
            pin.computeJointJacobians, pin.updateFramePlacement, pin.getFrameJacobian)
        local, held_step = pin.LOCAL, self._held_step
        lower, upper = self.robot.lower, self.robot.upper
        step, empty = ik_kernels.dls_step, np.empty
        jacobians(model, data, q)
        dM = actInv(placement(model, data, fid))
        err = log6(dM).vector
        e2 = err.dot(err)
        best_q, best_e2, best_dM = q, e2, dM
        it = 0
        slow = 0
        n = q.shape[0]
        while it < budget and e2 > tol2:
            it += 1
            # Damped least squares on the 6x6 system (J J^T + lambda I) x = e, the step
            # and the limits in one compiled call (ik_kernels.dls_step).
            lam = lam_min + k_err * e2
            J, q_new, clamped = empty((6, n)), empty(n), empty(n)
            g2 = step(Jlog6(dM), frame_jacobian(model, data, fid, local), err, q, lower,
                      upper, lam, max_step2, J, q_new, clamped)
            if g2 != 0.0:
                if not g2 > 0.0:
                    break                   # a singular system: no step (NaN)
                q_new = held_step(J, err, q, lam, max_step2, clamped, clamped - q_new)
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

    def errors(self, oMdes, q):
        """Position and orientation error of the tip at ``q`` from ``oMdes`` (world)."""
        pin.forwardKinematics(self.model, self.data, q)
        return _pose_errors(oMdes.actInv(
            pin.updateFramePlacement(self.model, self.data, self.tip_id)))

    def nearest_branch(self, q, seed):
        """Shift revolute joints by multiples of 2*pi to be nearest the seed, in limits."""
        robot = self.robot
        k = np.round((seed - q) * (1.0 / TWO_PI))
        k *= self._revolute
        if not k.any():
            return q
        shifted = q + TWO_PI * k
        # If the nearest copy is outside the limits, step one turn back towards q.
        out = (shifted < robot.lower) | (shifted > robot.upper)
        shifted[out] -= TWO_PI * np.sign(k[out])
        still_out = (shifted < robot.lower) | (shifted > robot.upper)
        shifted[still_out] = q[still_out]
        return shifted

    def solve(self, oMdes, seed, opts):
        """Solve for ``oMdes`` (model world frame) from ``seed``; see :func:`solve_ik`."""
        robot = self.robot
        n = robot.n_joints
        q = np.minimum(np.maximum(seed, robot.lower), robot.upper)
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
                q = self.restart_low + rng.random(n) * self.restart_span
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
                    q = self.nearest_branch(q, seed)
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
        dp, dr = self.errors(oMdes, best_q)
        if dp <= opts.position_tolerance and dr <= opts.orientation_tolerance:
            q = self.nearest_branch(best_q, seed)
            return IKResult(True, q, total, best_err, 'converged', dp, dr, restarts)
        reason = (f'no solution within the joint limits after {restarts} restart(s) and '
                  f'{total} iterations; closest: position error {dp:.3g} m, orientation '
                  f'error {dr:.3g} rad (the pose may be unreachable with this orientation)')
        return IKResult(False, best_q, total, best_err, reason, dp, dr, restarts)


# ------------------------------------------------------------------ entry point

_DEFAULT_IK = IKOptions()
_DEFAULT_ONCE = IKOptions(max_restarts=0)      # the seven-joint second opinion


def _tip_errors(robot, q, target):
    """Position (m) and orientation (rad) error of Pinocchio's FK of ``q`` from a target.

    ``target``: the target's 4x4 matrix in the base frame (float64, C order). The same FK
    call chain as :meth:`RobotModel.fk`; the errors are those of ``log6(oMdes^-1
    oMtip)`` without its call overhead (:func:`ik_kernels.pose_errors`): the position
    error is the distance of the tip from the target position (the norm of ``log6``'s
    translation before its ``V^-1`` factor, which a rotation does not change), the
    orientation error the rotation angle from ``|R_tip - R_des|_F`` (exact to rounding
    at small angles, where the trace formula keeps half the digits).
    """
    numeric = robot._numeric_ik
    pin.forwardKinematics(numeric.model, numeric.data, q)
    tip = pin.updateFramePlacement(numeric.model, numeric.data, numeric.tip_id).homogeneous
    return ik_kernels.pose_errors(tip, target, robot._oMb_matrix)


def _verified(robot, q, target, opts, steps):
    """Return an :class:`IKResult` when Pinocchio's FK of ``q`` meets the target, else None.

    ``target`` as for :func:`_tip_errors`. ``residual`` is ``sqrt(e_p^2 + e_r^2)``: the
    norm of ``log6`` to a relative ``theta^2 / 12`` (1e-13 within the default tolerances).
    """
    e_p, e_r = _tip_errors(robot, q, target)
    if e_p <= opts.position_tolerance and e_r <= opts.orientation_tolerance:
        return IKResult._fast(True, q, steps, math.sqrt(e_p * e_p + e_r * e_r), 'converged',
                              e_p, e_r, 0, 'analytic')
    return None


def _analytic_arrays(robot, solver, bMdes, H, seed, opts):
    """Return the verified solution nearest ``seed`` of the polished array branches, or None.

    The second try of the UR closed form, when the compiled one-pose answer is missing or
    fails the check: every branch from :meth:`AnalyticIK.solve`, Newton-polished.
    """
    R, P = bMdes.rotation, bMdes.translation
    Q = solver.solve(P[None], R[None], seed[5])[0]                 # (8, 6)
    Q, steps, dp, dr, _ = solver.polish(Q, P, R)
    Q = nearest_turns(Q, seed, robot.lower, robot.upper, robot._revolute)
    inside = np.all((Q >= robot.lower) & (Q <= robot.upper), axis=1)
    ok = inside & (dp <= opts.position_tolerance) & (dr <= opts.orientation_tolerance)
    if not np.any(ok):
        return None
    d = np.where(ok, np.sum((Q - seed) ** 2, axis=1), np.inf)
    for b in np.argsort(d)[:int(np.count_nonzero(ok))]:
        # Independent check with Pinocchio's forward kinematics.
        res = _verified(robot, Q[b].copy(), H, opts, int(steps))
        if res is not None:
            return res
    return None


def _seed_attempt(robot, oMdes, seed, opts, H):
    """Return the numeric solver's attempt from ``seed`` (no restarts) if it succeeds.

    Only tried when the seed's own pose is within ``_NEAR_POSE`` (m + rad) of the target.
    """
    dp, dr = _tip_errors(robot, np.minimum(np.maximum(seed, robot.lower), robot.upper), H)
    if dp + dr >= _NEAR_POSE:
        return None
    once = _DEFAULT_ONCE if opts is _DEFAULT_IK else replace(opts, max_restarts=0)
    alt = robot._numeric_ik.solve(oMdes, seed, once)
    return alt if alt.success else None


def _out_of_reach(robot, oMdes, seed, opts):
    """Return the failed :class:`IKResult` of a target beyond the reach bound, or None."""
    if robot._reach_origin is None:
        return None
    x, y, z = oMdes.translation.tolist()
    o0, o1, o2 = robot._reach_origin.tolist()
    distance = math.sqrt((x - o0) ** 2 + (y - o1) ** 2 + (z - o2) ** 2)
    if distance <= robot._reach * (1.0 + 1e-9) + opts.position_tolerance:
        return None
    q0 = np.clip(seed, robot.lower, robot.upper)
    dp, dr = robot._numeric_ik.errors(oMdes, q0)
    return IKResult(
        False, q0, 0, math.inf,
        f'pose out of reach: the target is {distance:.4f} m from the first '
        f'joint, the arm reaches at most {robot._reach:.4f} m', dp, dr, 0)


def _numeric_answer(robot, oMdes, seed, opts):
    """Run the reach test, then the numeric solver."""
    far = _out_of_reach(robot, oMdes, seed, opts)
    if far is not None:
        return far
    return robot._numeric_ik.solve(oMdes, seed, opts)


def _ur_answer(robot, solver, pose, H, seed, opts):
    """Solve on an arm of the UR shape: the compiled closed form first.

    Its answer (the branch nearest the seed inside the limits) is verified with
    Pinocchio's FK; when there is none or it fails, the polished array branches; when
    none of those verifies, the numeric solver (after the reach test: a verified
    closed-form answer proves the pose reachable, so the test only runs when none is).
    """
    q = np.empty(6)
    status = ik_kernels.ur_nearest(H, seed, robot.lower, robot.upper, solver._one.geometry,
                                   q)
    if status == ik_kernels.FOUND:
        res = _verified(robot, q, H, opts, 0)
        if res is not None:
            return res
    elif status != ik_kernels.NONE:
        _raise_bad_input(robot, pose, seed, status)
    bMdes, oMdes = _targets(robot, pose, H)
    res = _analytic_arrays(robot, solver, bMdes, H, seed, opts)
    if res is not None:
        return res
    return _numeric_answer(robot, oMdes, seed, opts)


def _shoulder_answer(robot, solver, pose, H, seed, opts):
    """Solve on a seven-joint arm of the Panda's shape: the compiled closed form first.

    The last joint is held at the seed's angle (clamped into its limits); when no branch
    there is inside the limits (or verified), at angles stepping away from it. An answer
    more than ``_NEAR_JOINT`` from a seed whose own pose is within ``_NEAR_POSE`` of the
    target is compared with the numeric solver's attempt from the seed, and the nearer
    one is returned: holding the last joint moves the others far near a singularity or a
    limit, where the numeric solver moves the last joint a little instead. When nothing
    at the seed's angle verifies, that attempt comes first: every answer at another
    angle is at least ``Q7_STEP`` from the seed (in the last joint alone), so an attempt
    nearer than that is the answer and no other angle is tried. The reach test runs
    before the stepping (an unreachable pose would try every angle); when no closed-form
    answer verifies, the numeric solver answers.
    """
    lower, upper = robot.lower, robot.upper
    step, tries, geometry = solver.Q7_STEP, solver.Q7_TRIES, solver.geometry
    out = np.empty(8)             # the branch and its largest joint difference from the seed
    found = ik_kernels.panda_nearest(H, seed, lower, upper, geometry, seed[6], step, tries,
                                     0, 1, out)
    res = None
    if found == 0:
        res = _verified(robot, out[:7], H, opts, 0)
        if res is not None and out[7] <= _NEAR_JOINT:
            return res
    elif found != ik_kernels.NONE:
        _raise_bad_input(robot, pose, seed, found)
    bMdes, oMdes = _targets(robot, pose, H)
    alt = None
    if res is None:
        far = _out_of_reach(robot, oMdes, seed, opts)
        if far is not None:
            return far
        alt = _seed_attempt(robot, oMdes, seed, opts, H)
        if alt is not None:
            gap = alt.q - seed
            if gap.dot(gap) < step ** 2:
                return alt
        start = 1
        while res is None:
            out = np.empty(8)
            found = ik_kernels.panda_nearest(H, seed, lower, upper, geometry, seed[6], step,
                                             tries, start, tries, out)
            if found < 0:
                break
            res = _verified(robot, out[:7], H, opts, 0)
            start = found + 1
        if res is None:
            return robot._numeric_ik.solve(oMdes, seed, opts)
        if out[7] <= _NEAR_JOINT:
            return res
    else:
        alt = _seed_attempt(robot, oMdes, seed, opts, H)
    gap = res.q - seed
    if alt is not None and np.sum((alt.q - seed) ** 2) < gap.dot(gap):
        return alt
    return res


def _seed_array(robot, seed):
    """Return the seed as a C-contiguous float64 array of the robot's length.

    Such an array (writeable) is passed on as it is (the kernels check that its values are
    finite: :func:`ik_kernels.input_status`); anything else gets :meth:`RobotModel._as_q`'s
    exact check and its messages, and is copied.

    :raises InvalidInputError: wrong length, NaN or Inf.
    """
    if type(seed) is np.ndarray and seed.dtype is _FLOAT64 and seed.shape == robot._q_shape:
        flags = seed.flags
        if flags.c_contiguous and flags.writeable:
            return seed
    return np.array(robot._as_q(seed, 'seed'), order='C')


def solve_ik(robot, pose, seed, options=None):
    """Solve for a configuration that puts the tip at ``pose`` (see :meth:`RobotModel.ik`).

    :param robot: the :class:`~cp_ptp_planner.core.kinematics.RobotModel`.
    :param pose: target ``pinocchio.SE3`` (or a 4x4 matrix) of the tip in the base frame.
    :param seed: ``(n,)`` start configuration (e.g. the current one).
    :param options: an :class:`IKOptions`; default ``IKOptions()``.
    :returns: an :class:`IKResult`.
    :raises InvalidInputError: malformed pose, seed or options.
    """
    opts = options if options is not None else _DEFAULT_IK
    if not isinstance(opts, IKOptions):
        raise InvalidInputError(f'options must be an IKOptions, got {opts!r}')
    seed = _seed_array(robot, seed)
    H = _pose_matrix(pose)
    if opts.analytic:
        if robot.analytic_ik is not None:
            return _ur_answer(robot, robot.analytic_ik, pose, H, seed, opts)
        if robot.spherical_shoulder_ik is not None:
            return _shoulder_answer(robot, robot.spherical_shoulder_ik, pose, H, seed, opts)
    status = ik_kernels.input_status(H, seed)
    if status != ik_kernels.FOUND:
        _raise_bad_input(robot, pose, seed, status)
    return _numeric_answer(robot, _targets(robot, pose, H)[1], seed, opts)
