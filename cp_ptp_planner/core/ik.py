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
"""

from dataclasses import dataclass, replace
import math

import numpy as np
import pinocchio as pin

try:  # LAPACK's Cholesky solve: ~5x less call overhead than numpy.linalg.solve on 6x6.
    from scipy.linalg.lapack import dposv as _dposv
except ImportError:  # pragma: no cover - scipy is optional
    _dposv = None

from cp_ptp_planner.core import path_kernels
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
    """:func:`parse_target`, plus the base-frame rotation and position as sequences.

    The rotation's rows and the position are floats in tuples or lists (what is cheaper to
    get for the input): 3x3 nested and 3.
    """
    if isinstance(pose, pin.SE3):
        target = pose
        # One matrix from Pinocchio (its rotation and translation would be two).
        (a0, a1, a2, x), (b0, b1, b2, y), (c0, c1, c2, z), _ = pose.homogeneous.tolist()
        rows, position = ((a0, a1, a2), (b0, b1, b2), (c0, c1, c2)), (x, y, z)
    else:
        arr = np.asarray(pose, dtype=float)
        if arr.shape != (4, 4):
            raise InvalidInputError(
                f'pose must be a pinocchio.SE3 or a 4x4 homogeneous matrix, got {pose!r}')
        R, p = arr[:3, :3], arr[:3, 3]
        target = None
        rows, position = R.tolist(), p.tolist()
        (a0, a1, a2), (b0, b1, b2), (c0, c1, c2) = rows
        x, y, z = position
    # In plain floats (a 3x3 in numpy costs more in call overhead than in arithmetic):
    # the squared norm of R^T R - I, the determinant's sign; NaN/Inf fail both.
    g00 = a0 * a0 + b0 * b0 + c0 * c0 - 1.0
    g11 = a1 * a1 + b1 * b1 + c1 * c1 - 1.0
    g22 = a2 * a2 + b2 * b2 + c2 * c2 - 1.0
    g01 = a0 * a1 + b0 * b1 + c0 * c1
    g02 = a0 * a2 + b0 * b2 + c0 * c2
    g12 = a1 * a2 + b1 * b2 + c1 * c2
    d2 = g00 * g00 + g11 * g11 + g22 * g22 + 2.0 * (g01 * g01 + g02 * g02 + g12 * g12)
    if not math.isfinite(x * x + y * y + z * z) or not math.isfinite(d2):
        raise InvalidInputError(f'pose contains NaN or Inf: {pose}')
    det = (a0 * (b1 * c2 - b2 * c1) - a1 * (b0 * c2 - b2 * c0)
           + a2 * (b0 * c1 - b1 * c0))
    if d2 > 1e-12 or det < 0.0:
        raise InvalidInputError(
            'pose rotation is not a rotation matrix (not orthonormal with det +1); '
            'normalise the quaternion or re-orthonormalise the matrix')
    if target is None:
        target = pin.SE3(R.copy(), p.copy())
    if robot._base_is_world:
        return target, target, rows, position
    return target, robot._oMb * target, rows, position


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
    """The closed form of :class:`AnalyticIK` for one pose, in plain Python floats.

    Numpy's per-call overhead dominates for a single pose; this evaluates the same
    equations branch by branch and only the branches needed: the one whose joints are
    each nearest the seed first, then the others only when one of them could be nearer
    (a lower bound on their distance is below the first's).
    """

    def __init__(self, ik):
        f = [float(v) for v in np.concatenate([ik._c56_tip, ik._w6_tip])]
        self.c56, self.w6t = f[:3], f[3:]
        w, c = ik.axes.tolist(), ik.points.tolist()
        self.w1, self.w2, self.w5, self.w6 = w[0], w[1], w[4], w[5]
        self.c1 = c[0]
        k = ik._w1_dot_w2
        self.k12 = k
        self.w1xw2 = ik._w1_cross_w2.tolist()
        self.n0p = [self.w2[i] - k * self.w1[i] for i in range(3)]
        self.kw1 = [k * self.w1[i] for i in range(3)]
        self.d4 = ik._d4
        self.phi5 = math.atan2(ik._b5, ik._a5)
        self.r5 = math.hypot(ik._a5, ik._b5)
        self.k5 = ik._k5
        k25 = float(ik.axes[4] @ ik.axes[1])
        self.w5xw2 = np.cross(ik.axes[4], ik.axes[1]).tolist()
        self.k25w5 = [k25 * v for v in self.w5]
        RM, pM = ik.home_pose
        self.RM = RM.tolist()
        self.n2, self.n3, self.phi23 = ik._n2, ik._n3, ik._phi23
        self.n2n3sq = ik._n2 ** 2 + ik._n3 ** 2
        self.inv2n2n3 = 1.0 / (2.0 * ik._n2 * ik._n3)
        self.l2, self.l3 = ik._l2.tolist(), ik._l3.tolist()
        self.s3, self.s4 = float(ik._signs[2]), float(ik._signs[3])
        # Step 5 folded: Rot(w5, -q5) x = x0 + cos q5 x1 - sin q5 x2 for the constant
        # e1 and c4 - c5, and M^-1 Rot(w6, -q6) y = Rot(RM^T w6, -q6) RM^T y: the vector
        # and point in tip coordinates before the q6 turn are F0 + c5 F1 - s5 F2 and
        # B0 + c5 B1 - s5 B2, the point then offset by H.
        w5, c = ik.axes[4], ik.points

        def parts(x):
            x0 = w5 * (w5 @ x)
            return x0, x - x0, np.cross(w5, x)
        E0, E1, E2 = parts(ik._e1)
        A0, A1, A2 = parts(c[3] - c[4])
        self.F = [(RM.T @ v).tolist() for v in (E0, E1, E2)]
        self.B = [(RM.T @ v).tolist() for v in (c[4] - c[5] + A0, A1, A2)]
        self.H = (RM.T @ (c[5] - pM)).tolist()
        # The end of _arm projects Rot(w1, -q1) (R x + P - c1) + c1 - c2 on e1 and e2; that
        # is (R^T e') . x + e' . (P - c1) + e . (c1 - c2) with e' = Rot(w1, q1) e = e0 +
        # cos q1 e1 + sin q1 e2 (its parts along w1, normal to it, and w1 x e).
        w1 = ik.axes[0]
        self.E = [[(w1 * (w1 @ e)).tolist(), (e - w1 * (w1 @ e)).tolist(),
                   np.cross(w1, e).tolist()] for e in (ik._e1, ik._e2)]
        self.k12c = [float(e @ (c[0] - c[1])) for e in (ik._e1, ik._e2)]

    @staticmethod
    def _turn(w, c, q, x, point):
        """Rotate ``x`` by ``q`` about the axis (``w`` through ``c``; vector if not point)."""
        if point:
            x = (x[0] - c[0], x[1] - c[1], x[2] - c[2])
        co, si = math.cos(q), math.sin(q)
        d = (w[0] * x[0] + w[1] * x[1] + w[2] * x[2]) * (1.0 - co)
        y = (x[0] * co + (w[1] * x[2] - w[2] * x[1]) * si + w[0] * d,
             x[1] * co + (w[2] * x[0] - w[0] * x[2]) * si + w[1] * d,
             x[2] * co + (w[0] * x[1] - w[1] * x[0]) * si + w[2] * d)
        if point:
            return (y[0] + c[0], y[1] + c[1], y[2] + c[2])
        return y

    # The hot functions below unpack every vector into local floats: one pose at a time,
    # a Python list comprehension or an indexed ``R[i][j]`` costs more than the
    # arithmetic. The equations are those of AnalyticIK._solve_signs (the tests compare
    # both on thousands of poses).

    def _shoulder(self, P, R):
        """``(atan2 base, acos half-angle)`` of q1, or None when unreachable."""
        (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R
        c0, c1, c2 = self.c56
        o0, o1, o2 = self.c1
        x0 = r00 * c0 + r01 * c1 + r02 * c2 + P[0] - o0
        x1 = r10 * c0 + r11 * c1 + r12 * c2 + P[1] - o1
        x2 = r20 * c0 + r21 * c1 + r22 * c2 + P[2] - o2
        a0, a1, a2 = self.w1
        b0, b1, b2 = self.w2
        k0, k1, k2 = self.w1xw2
        k = self.k12
        ux = a0 * x0 + a1 * x1 + a2 * x2
        A = b0 * x0 + b1 * x1 + b2 * x2 - k * ux
        B = k0 * x0 + k1 * x1 + k2 * x2
        r = math.hypot(A, B)
        if r == 0.0:
            return None
        cos = (self.d4 - k * ux) / r
        if cos > 1.0:
            if cos > 1.0 + 1e-9:
                return None
            cos = 1.0
        elif cos < -1.0:
            if cos < -1.0 - 1e-9:
                return None
            cos = -1.0
        return math.atan2(B, A), math.acos(cos)

    def _wrist(self, R, q1):
        """``(n, base, half)`` of q5 for shoulder angle ``q1``, or None."""
        co, si = math.cos(q1), math.sin(q1)
        p0, p1, p2 = self.n0p
        k0, k1, k2 = self.w1xw2
        w0, w1, w2 = self.kw1
        n0 = co * p0 + si * k0 + w0
        n1 = co * p1 + si * k1 + w1
        n2 = co * p2 + si * k2 + w2
        (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R
        t0, t1, t2 = self.w6t
        cos = (n0 * (r00 * t0 + r01 * t1 + r02 * t2) + n1 * (r10 * t0 + r11 * t1 + r12 * t2)
               + n2 * (r20 * t0 + r21 * t1 + r22 * t2) - self.k5) / self.r5
        if cos > 1.0:
            if cos > 1.0 + 1e-9:
                return None
            cos = 1.0
        elif cos < -1.0:
            if cos < -1.0 - 1e-9:
                return None
            cos = -1.0
        return (n0, n1, n2), self.phi5, math.acos(cos)

    def _arm(self, P, R, q1, n, q5, q6_hint, s6=0.0, budget=math.inf):
        """``(q6, q234, D, elbow base, elbow half)`` for ``q1, q5``, or None.

        None too when ``q6`` is at least ``sqrt(budget)`` from ``s6`` (modulo whole turns):
        the search below skips such a branch before its elbow is computed.
        """
        (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R
        n0, n1, n2 = n
        # v = RM R^T n, m = Rot(w5, -q5) w2.
        t0 = r00 * n0 + r10 * n1 + r20 * n2
        t1 = r01 * n0 + r11 * n1 + r21 * n2
        t2 = r02 * n0 + r12 * n1 + r22 * n2
        (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = self.RM
        v0 = m00 * t0 + m01 * t1 + m02 * t2
        v1 = m10 * t0 + m11 * t1 + m12 * t2
        v2 = m20 * t0 + m21 * t1 + m22 * t2
        c5, s5 = math.cos(q5), math.sin(q5)
        e5 = 1.0 - c5
        b0, b1, b2 = self.w2
        x0, x1, x2 = self.w5xw2
        k0, k1, k2 = self.k25w5
        u0 = c5 * b0 - s5 * x0 + e5 * k0
        u1 = c5 * b1 - s5 * x1 + e5 * k1
        u2 = c5 * b2 - s5 * x2 + e5 * k2
        a0, a1, a2 = self.w6
        vw = v0 * a0 + v1 * a1 + v2 * a2
        mw = u0 * a0 + u1 * a1 + u2 * a2
        vv = v0 * v0 + v1 * v1 + v2 * v2 - vw * vw
        mm = u0 * u0 + u1 * u1 + u2 * u2 - mw * mw
        if vv * mm < 1e-24 or vv < 0.0:    # sqrt(vv mm) < 1e-12 (vv, mm >= 0 but rounding)
            q6 = q6_hint
        else:
            q6 = math.atan2((v1 * u2 - v2 * u1) * a0 + (v2 * u0 - v0 * u2) * a1
                            + (v0 * u1 - v1 * u0) * a2,
                            v0 * u0 + v1 * u1 + v2 * u2 - vw * mw)
        if budget < math.inf and ((q6 - s6 + math.pi) % TWO_PI - math.pi) ** 2 >= budget:
            return None
        # G x = T1^-1 T M^-1 T6^-1 T5^-1 x for the vector e1 and the point c4: in tip
        # coordinates before the q6 turn F0 + c5 F1 - s5 F2 and B0 + c5 B1 - s5 B2.
        (f00, f01, f02), (f10, f11, f12), (f20, f21, f22) = self.F
        (h00, h01, h02), (h10, h11, h12), (h20, h21, h22) = self.B
        g0 = f00 + c5 * f10 - s5 * f20
        g1 = f01 + c5 * f11 - s5 * f21
        g2 = f02 + c5 * f12 - s5 * f22
        p0 = h00 + c5 * h10 - s5 * h20
        p1 = h01 + c5 * h11 - s5 * h21
        p2 = h02 + c5 * h12 - s5 * h22
        # Both turned by -q6 about w6 (tip coordinates).
        w0, w1, w2 = self.w6t
        co, si = math.cos(q6), -math.sin(q6)
        ec = 1.0 - co
        dg = (w0 * g0 + w1 * g1 + w2 * g2) * ec
        dp = (w0 * p0 + w1 * p1 + w2 * p2) * ec
        g0, g1, g2 = (g0 * co + (w1 * g2 - w2 * g1) * si + w0 * dg,
                      g1 * co + (w2 * g0 - w0 * g2) * si + w1 * dg,
                      g2 * co + (w0 * g1 - w1 * g0) * si + w2 * dg)
        p0, p1, p2 = (p0 * co + (w1 * p2 - w2 * p1) * si + w0 * dp,
                      p1 * co + (w2 * p0 - w0 * p2) * si + w1 * dp,
                      p2 * co + (w0 * p1 - w1 * p0) * si + w2 * dp)
        H0, H1, H2 = self.H
        p0 += H0
        p1 += H1
        p2 += H2
        # Projected on e1, e2 turned by +q1 about axis 1, through R^T (see __init__).
        co, si = math.cos(q1), math.sin(q1)
        (x0, x1, x2), (y0, y1, y2), (z0, z1, z2) = self.E[0]
        e10, e11, e12 = x0 + co * y0 + si * z0, x1 + co * y1 + si * z1, x2 + co * y2 + si * z2
        (x0, x1, x2), (y0, y1, y2), (z0, z1, z2) = self.E[1]
        e20, e21, e22 = x0 + co * y0 + si * z0, x1 + co * y1 + si * z1, x2 + co * y2 + si * z2
        a0 = r00 * e10 + r10 * e11 + r20 * e12
        a1 = r01 * e10 + r11 * e11 + r21 * e12
        a2 = r02 * e10 + r12 * e11 + r22 * e12
        b0 = r00 * e20 + r10 * e21 + r20 * e22
        b1 = r01 * e20 + r11 * e21 + r21 * e22
        b2 = r02 * e20 + r12 * e21 + r22 * e22
        q234 = math.atan2(b0 * g0 + b1 * g1 + b2 * g2, a0 * g0 + a1 * g1 + a2 * g2)
        o0, o1, o2 = self.c1
        o0, o1, o2 = P[0] - o0, P[1] - o1, P[2] - o2
        k1, k2 = self.k12c
        D0 = a0 * p0 + a1 * p1 + a2 * p2 + e10 * o0 + e11 * o1 + e12 * o2 + k1
        D1 = b0 * p0 + b1 * p1 + b2 * p2 + e20 * o0 + e21 * o1 + e22 * o2 + k2
        cos = (D0 * D0 + D1 * D1 - self.n2n3sq) * self.inv2n2n3
        if cos > 1.0:
            if cos > 1.0 + 1e-9:
                return None
            cos = 1.0
        elif cos < -1.0:
            if cos < -1.0 - 1e-9:
                return None
            cos = -1.0
        return q6, q234, (D0, D1), -self.phi23, math.acos(cos)

    def _finish(self, q1, q5, arm, th3):
        q6, q234, (D0, D1), _, _ = arm
        l20, l21 = self.l2
        l30, l31 = self.l3
        c3, s3 = math.cos(th3), math.sin(th3)
        u0 = l20 + c3 * l30 - s3 * l31
        u1 = l21 + s3 * l30 + c3 * l31
        th2 = math.atan2(u0 * D1 - u1 * D0, u0 * D0 + u1 * D1)
        return [q1, th2, self.s3 * th3, self.s4 * (q234 - th2 - th3), q5, q6]

    @staticmethod
    def _near(angle, s, lo, hi):
        """Copy of ``angle`` nearest ``s`` inside ``[lo, hi]``, or None."""
        x = angle + TWO_PI * round((s - angle) / TWO_PI)
        best = None
        for y in (x, x - TWO_PI, x + TWO_PI):
            if lo <= y <= hi and (best is None or abs(y - s) < abs(best - s)):
                best = y
        return best

    def _placed(self, q, seed, lower, upper):
        """Each joint of ``q`` at its copy nearest the seed inside the limits (or None)."""
        out = []
        for a, s, lo, hi in zip(q, seed, lower, upper):
            y = _place1(a, s, lo, hi)
            if y is None:
                return None
            out.append(y)
        return out

    @staticmethod
    def _gap(a, s):
        return abs((a - s + math.pi) % TWO_PI - math.pi)

    def branches(self, P, R, q6_hint):
        """All eight branches, unwrapped, in :meth:`AnalyticIK.solve`'s order (NaN: none).

        :param P: position, 3 floats (base frame).
        :param R: rotation, 3x3 nested lists.
        :param q6_hint: ``q6`` at the wrist singularity.
        :returns: ``(8, 6)`` array.
        """
        out = np.full((8, 6), np.nan)
        shoulder = self._shoulder(P, R)
        if shoulder is None:
            return out
        b1, h1 = shoulder
        for i1, q1 in enumerate((b1 + h1, b1 - h1)):
            wrist = self._wrist(R, q1)
            if wrist is None:
                continue
            n, b5, h5 = wrist
            for i5, q5 in enumerate((b5 + h5, b5 - h5)):
                arm = self._arm(P, R, q1, n, q5, q6_hint)
                if arm is None:
                    continue
                for i3, th3 in enumerate((arm[3] + arm[4], arm[3] - arm[4])):
                    out[4 * i1 + 2 * i5 + i3] = self._finish(q1, q5, arm, th3)
        return out

    def nearest(self, P, R, seed, lower, upper):
        """Branch nearest ``seed`` inside the limits, as a list, or None (see class).

        :param P: position, 3 floats (base frame).
        :param R: rotation, 3x3 nested lists.
        :param seed: 6 floats.
        :param lower: 6 floats.
        :param upper: 6 floats.
        """
        shoulder = self._shoulder(P, R)
        if shoulder is None:
            return None
        gap = self._gap
        pi = math.pi
        t0, t1, t2, t3, t4, t5 = seed
        s1, s5, s3 = t0, t4, self.s3 * t2
        b1, h1 = shoulder
        # Greedy: each joint's branch nearest the seed (inline: one pose, every call
        # counts). Its wrist and arm are kept for the search below, which starts from its
        # distance.
        qa, qb = b1 + h1, b1 - h1
        ga, gb = abs((qa - s1 + pi) % TWO_PI - pi), abs((qb - s1 + pi) % TWO_PI - pi)
        q1s = (qa, qb) if ga <= gb else (qb, qa)
        best, best_d = None, math.inf
        wrist0 = self._wrist(R, q1s[0])
        arm0 = q5s0 = None
        if wrist0 is not None:
            n, b5, h5 = wrist0
            qa, qb = b5 + h5, b5 - h5
            g5a, g5b = abs((qa - s5 + pi) % TWO_PI - pi), abs((qb - s5 + pi) % TWO_PI - pi)
            q5s0 = (qa, qb) if g5a <= g5b else (qb, qa)
            q1, q5 = q1s[0], q5s0[0]
            arm0 = self._arm(P, R, q1, n, q5, t5)
            if arm0 is not None:
                q6, q234, (D0, D1), b3, h3 = arm0
                qa, qb = b3 + h3, b3 - h3
                g3a, g3b = abs((qa - s3 + pi) % TWO_PI - pi), abs((qb - s3 + pi) % TWO_PI - pi)
                th3 = qa if g3a <= g3b else qb
                # _finish, inline.
                l20, l21 = self.l2
                l30, l31 = self.l3
                c3, si3 = math.cos(th3), math.sin(th3)
                u0 = l20 + c3 * l30 - si3 * l31
                u1 = l21 + si3 * l30 + c3 * l31
                q2 = math.atan2(u0 * D1 - u1 * D0, u0 * D0 + u1 * D1)
                q3 = self.s3 * th3
                q4 = self.s4 * (q234 - q2 - th3)
                # Each joint at its copy nearest the seed inside the limits: _place1
                # inline (a seed beyond +-pi puts that copy a turn from the raw angle,
                # often on arms with +-2 pi limits), _turn_in when it is outside.
                l0, l1, l2, l3, l4, l5 = lower
                u0, u1, u2, u3, u4, u5 = upper
                d = t0 - q1
                if not -pi < d < pi:
                    q1 += TWO_PI * round(d / TWO_PI)
                if not l0 <= q1 <= u0:
                    q1 = _turn_in(q1, l0, u0)
                d = t1 - q2
                if not -pi < d < pi:
                    q2 += TWO_PI * round(d / TWO_PI)
                if not l1 <= q2 <= u1:
                    q2 = _turn_in(q2, l1, u1)
                d = t2 - q3
                if not -pi < d < pi:
                    q3 += TWO_PI * round(d / TWO_PI)
                if not l2 <= q3 <= u2:
                    q3 = _turn_in(q3, l2, u2)
                d = t3 - q4
                if not -pi < d < pi:
                    q4 += TWO_PI * round(d / TWO_PI)
                if not l3 <= q4 <= u3:
                    q4 = _turn_in(q4, l3, u3)
                d = t4 - q5
                if not -pi < d < pi:
                    q5 += TWO_PI * round(d / TWO_PI)
                if not l4 <= q5 <= u4:
                    q5 = _turn_in(q5, l4, u4)
                d = t5 - q6
                if not -pi < d < pi:
                    q6 += TWO_PI * round(d / TWO_PI)
                if not l5 <= q6 <= u5:
                    q6 = _turn_in(q6, l5, u5)
                if (q1 is not None and q2 is not None and q3 is not None and q4 is not None
                        and q5 is not None and q6 is not None):
                    best = [q1, q2, q3, q4, q5, q6]
                    d0, d1, d2 = q1 - t0, q2 - t1, q3 - t2
                    d3, d4, d5 = q4 - t3, q5 - t4, q6 - t5
                    best_d = d0 * d0 + d1 * d1 + d2 * d2 + d3 * d3 + d4 * d4 + d5 * d5
                    # Every other branch differs in q1, q5 or the elbow angle: at least
                    # the smallest of those gaps away (the farther choice's gap each).
                    g1 = ga if ga > gb else gb
                    g5 = g5a if g5a > g5b else g5b
                    g3 = g3a if g3a > g3b else g3b
                    if best_d <= g1 * g1 and best_d <= g5 * g5 and best_d <= g3 * g3:
                        return best
        # Otherwise every branch, nearest wins; a branch is skipped as soon as the joints
        # known so far (each at its nearest copy: a lower bound) are already farther.
        for i1, q1 in enumerate(q1s):
            d1 = gap(q1, s1) ** 2
            if d1 >= best_d:
                continue
            wrist = wrist0 if i1 == 0 else self._wrist(R, q1)
            if wrist is None:
                continue
            n, b5, h5 = wrist
            q5s = q5s0 if i1 == 0 else _nearer_first(b5 + h5, b5 - h5, s5)
            for i5, q5 in enumerate(q5s):
                d5 = d1 + gap(q5, s5) ** 2
                if d5 >= best_d:
                    continue
                arm = (arm0 if i1 == 0 and i5 == 0 else
                       self._arm(P, R, q1, n, q5, seed[5], seed[5], best_d - d5))
                if arm is None:
                    continue
                d6 = d5 + gap(arm[0], seed[5]) ** 2
                for th3 in (arm[3] + arm[4], arm[3] - arm[4]):
                    raw = self._finish(q1, q5, arm, th3)
                    if (d6 + gap(raw[1], seed[1]) ** 2 + gap(raw[2], seed[2]) ** 2
                            + gap(raw[3], seed[3]) ** 2) >= best_d:
                        continue
                    q = self._placed(raw, seed, lower, upper)
                    if q is None:
                        continue
                    d = sum((a - b) ** 2 for a, b in zip(q, seed))
                    if d < best_d:
                        best, best_d = q, d
        return best


def _nearer_first(a, b, s):
    """Order ``a, b`` with the angle nearer ``s`` (modulo whole turns) first."""
    if abs((a - s + math.pi) % TWO_PI - math.pi) <= abs((b - s + math.pi) % TWO_PI - math.pi):
        return a, b
    return b, a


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


def _rotate(w, co, si, x0, x1, x2):
    """Rodrigues: ``x`` turned about the unit ``w`` by the angle of ``(cos, sin)``."""
    a0, a1, a2 = w
    d = (a0 * x0 + a1 * x1 + a2 * x2) * (1.0 - co)
    return (x0 * co + (a1 * x2 - a2 * x1) * si + a0 * d,
            x1 * co + (a2 * x0 - a0 * x2) * si + a1 * d,
            x2 * co + (a0 * x1 - a1 * x0) * si + a2 * d)


def _angle(w, a0, a1, a2, b0, b1, b2, hint):
    """Angle turning ``a`` into ``b`` about the unit ``w`` (Paden-Kahan subproblem 1).

    ``hint`` where it is undefined (``a`` or ``b`` along ``w``).
    """
    w0, w1, w2 = w
    wa = w0 * a0 + w1 * a1 + w2 * a2
    wb = w0 * b0 + w1 * b1 + w2 * b2
    aa = a0 * a0 + a1 * a1 + a2 * a2 - wa * wa
    bb = b0 * b0 + b1 * b1 + b2 * b2 - wb * wb
    if aa * bb < 1e-24 or aa < 0.0:
        return hint
    return math.atan2(w0 * (a1 * b2 - a2 * b1) + w1 * (a2 * b0 - a0 * b2)
                      + w2 * (a0 * b1 - a1 * b0),
                      a0 * b0 + a1 * b1 + a2 * b2 - wa * wb)


class _TwoAxes:
    """Paden-Kahan subproblem 2: ``Rot(wa, ta) Rot(wb, tb) x = y``, axes through one point.

    The intermediate vector ``z = Rot(wb, tb) x = Rot(wa, -ta) y`` keeps ``x``'s component
    along ``wb`` and ``y``'s along ``wa``: ``z = alpha wa + beta wb +- gamma (wa x wb)``.
    """

    def __init__(self, wa, wb):
        wa, wb = np.asarray(wa, dtype=float), np.asarray(wb, dtype=float)
        k = float(wa @ wb)
        self.wa, self.wb, self.k = wa.tolist(), wb.tolist(), k
        self.inv = 1.0 / (1.0 - k * k)
        cross = np.cross(wa, wb)
        self.cross = cross.tolist()
        self.inv_cc = 1.0 / float(cross @ cross)

    def solve(self, x, y, hint_a, hint_b):
        """``((ta, tb), (ta, tb))`` (``+gamma`` first), or None when there is none."""
        x0, x1, x2 = x
        y0, y1, y2 = y
        a0, a1, a2 = self.wa
        b0, b1, b2 = self.wb
        k = self.k
        ya = y0 * a0 + y1 * a1 + y2 * a2
        xb = x0 * b0 + x1 * b1 + x2 * b2
        alpha = (ya - k * xb) * self.inv
        beta = (xb - k * ya) * self.inv
        g2 = (x0 * x0 + x1 * x1 + x2 * x2 - alpha * alpha - beta * beta
              - 2.0 * alpha * beta * k) * self.inv_cc
        if g2 < 0.0:
            # |x| = |y| by construction: a tiny negative value is rounding (or a
            # singular pose where both solutions meet).
            if g2 < -1e-9 * (x0 * x0 + x1 * x1 + x2 * x2 + 1e-300):
                return None
            g2 = 0.0
        gamma = math.sqrt(g2)
        c0, c1, c2 = self.cross
        m0 = alpha * a0 + beta * b0
        m1 = alpha * a1 + beta * b1
        m2 = alpha * a2 + beta * b2
        # Subproblem 1 twice, inline: z . wb = x . wb and z . wa = y . wa, |z| = |x|, so
        # tb = atan2(wb . (x X z), x . z - xb^2), ta = atan2(wa . (z X y), z . y - ya^2)
        # with the triple products as z . (wb X x) and z . (y X wa).
        xx = x0 * x0 + x1 * x1 + x2 * x2
        nx = xx - xb * xb                   # |x| and |z| normal to wb, squared
        nz = xx - ya * ya                   # |z| normal to wa
        ny = y0 * y0 + y1 * y1 + y2 * y2 - ya * ya
        free_b = nx * nx < 1e-24 or nx < 0.0
        free_a = nz * ny < 1e-24 or nz < 0.0
        p0, p1, p2 = b1 * x2 - b2 * x1, b2 * x0 - b0 * x2, b0 * x1 - b1 * x0
        r0, r1, r2 = y1 * a2 - y2 * a1, y2 * a0 - y0 * a2, y0 * a1 - y1 * a0
        xb2, ya2 = xb * xb, ya * ya
        out = []
        for g in (gamma, -gamma):
            z0, z1, z2 = m0 + g * c0, m1 + g * c1, m2 + g * c2
            tb = hint_b if free_b else math.atan2(z0 * p0 + z1 * p1 + z2 * p2,
                                                  x0 * z0 + x1 * z1 + x2 * z2 - xb2)
            ta = hint_a if free_a else math.atan2(z0 * r0 + z1 * r1 + z2 * r2,
                                                  z0 * y0 + z1 * y1 + z2 * y2 - ya2)
            out.append((ta, tb))
        return out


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
    solver's forward kinematics is compared with Pinocchio's when it is built.

    :ivar axes: ``(7, 3)`` unit joint axes at ``q = 0``, base frame.
    :ivar points: ``(7, 3)`` a point on each axis, base frame, m.
    :ivar home_pose: ``(R (3, 3), p (3,))`` of the tip at ``q = 0``.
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
        self.w = [wi.tolist() for wi in w]
        self.c4 = c[3].tolist()
        self.s, self.t = s.tolist(), t.tolist()
        # Step 0: T M^-1 exp(-[S7] q7) x = R (K x + h) + p with K = RM^T Rot(w7, -q7)
        # = A - sin q7 B + (1 - cos q7) C and h = RM^T (c7 - pM) - K c7.
        K7 = _skew(w[6])
        self.A = RM.T.tolist()
        self.B = (RM.T @ K7).tolist()
        self.C = (RM.T @ K7 @ K7).tolist()
        self.h = (RM.T @ (c[6] - pM)).tolist()
        self.c7 = c[6].tolist()
        # Step 1: |Rot(w4, q4) u' - v'|^2 + (w4 . (u - v))^2 = d^2 with u = t - c4,
        # v = s - c4 and ' their parts normal to w4; q4 = theta0 -+ acos(...).
        w4 = w[3]
        u, v = t - c[3], s - c[3]
        up, vp = u - w4 * (w4 @ u), v - w4 * (w4 @ v)
        self.du2 = float((w4 @ (u - v)) ** 2)
        self.uv2 = float(up @ up + vp @ vp)
        self.inv_2uv = 1.0 / (2.0 * math.sqrt(float(up @ up) * float(vp @ vp)))
        self.theta0 = _angle(w4.tolist(), *up.tolist(), *vp.tolist(), 0.0)
        self.c4t = (c[3] - t).tolist()
        self.wrist_axes = _TwoAxes(w[4], w[5])
        self.shoulder_axes = _TwoAxes(w[0], w[1])
        # A unit vector normal to w3 (its image gives q3).
        e = np.cross(w[2], w[1])
        e = e / np.linalg.norm(e)
        self.e3 = e.tolist()

        # Turns about axis 4 of the constant vectors w3, e3 and s - c4:
        # Rot(w4, a) x = x0 + cos a x1 + sin a x2 (x0 along w4, x1 the rest, x2 = w4 X x).
        def parts(x):
            x0 = w4 * (w4 @ x)
            return tuple(x0.tolist()), tuple((x - x0).tolist()), tuple(np.cross(w4, x).tolist())
        self.turn4 = [parts(v) for v in (w[2], e, s - c[3])]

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

    def _frame(self, P, R, q7):
        """``G = T M^-1 exp(-[S7] q7)`` as ``(RG rows, gG)``: ``G x = RG x + gG``."""
        co, si = math.cos(q7), math.sin(q7)
        e = 1.0 - co
        (A00, A01, A02), (A10, A11, A12), (A20, A21, A22) = self.A
        (B00, B01, B02), (B10, B11, B12), (B20, B21, B22) = self.B
        (C00, C01, C02), (C10, C11, C12), (C20, C21, C22) = self.C
        k00, k01, k02 = (A00 - si * B00 + e * C00, A01 - si * B01 + e * C01,
                         A02 - si * B02 + e * C02)
        k10, k11, k12 = (A10 - si * B10 + e * C10, A11 - si * B11 + e * C11,
                         A12 - si * B12 + e * C12)
        k20, k21, k22 = (A20 - si * B20 + e * C20, A21 - si * B21 + e * C21,
                         A22 - si * B22 + e * C22)
        c0, c1, c2 = self.c7
        h0, h1, h2 = self.h
        h0 -= k00 * c0 + k01 * c1 + k02 * c2
        h1 -= k10 * c0 + k11 * c1 + k12 * c2
        h2 -= k20 * c0 + k21 * c1 + k22 * c2
        (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R
        G = ((r00 * k00 + r01 * k10 + r02 * k20, r00 * k01 + r01 * k11 + r02 * k21,
              r00 * k02 + r01 * k12 + r02 * k22),
             (r10 * k00 + r11 * k10 + r12 * k20, r10 * k01 + r11 * k11 + r12 * k21,
              r10 * k02 + r11 * k12 + r12 * k22),
             (r20 * k00 + r21 * k10 + r22 * k20, r20 * k01 + r21 * k11 + r22 * k21,
              r20 * k02 + r21 * k12 + r22 * k22))
        return G, (r00 * h0 + r01 * h1 + r02 * h2 + P[0], r10 * h0 + r11 * h1 + r12 * h2 + P[1],
                   r20 * h0 + r21 * h1 + r22 * h2 + P[2])

    def _elbow(self, P, R, q7):
        """``(G, gG, G^-1 s - t, (q4, q4'))`` for the last joint at ``q7``, or None."""
        G, gG = self._frame(P, R, q7)
        (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = G
        t0, t1, t2 = self.t
        s0, s1, s2 = self.s
        g0, g1, g2 = gG
        # 1. q4 from the distance of the wrist point from the shoulder.
        x0 = a00 * t0 + a01 * t1 + a02 * t2 + g0 - s0
        x1 = a10 * t0 + a11 * t1 + a12 * t2 + g1 - s1
        x2 = a20 * t0 + a21 * t1 + a22 * t2 + g2 - s2
        cos = (self.uv2 - (x0 * x0 + x1 * x1 + x2 * x2 - self.du2)) * self.inv_2uv
        if cos > 1.0:
            if cos > 1.0 + 1e-9:
                return None
            cos = 1.0
        elif cos < -1.0:
            if cos < -1.0 - 1e-9:
                return None
            cos = -1.0
        half = math.acos(cos)
        # G^-1 s - t: the shoulder point in the wrist's view, relative to t.
        d0, d1, d2 = s0 - g0, s1 - g1, s2 - g2
        x = (a00 * d0 + a10 * d1 + a20 * d2 - t0, a01 * d0 + a11 * d1 + a21 * d2 - t1,
             a02 * d0 + a12 * d1 + a22 * d2 - t2)
        return G, x, (self.theta0 - half, self.theta0 + half)

    def _wrists(self, x, q4, hint5, hint6):
        """2. ``q5, q6``: Rot5 Rot6 (G^-1 s - t) = exp(-[S4] q4) s - t; two or None."""
        c4, s4 = math.cos(q4), -math.sin(q4)
        (a0, a1, a2), (b0, b1, b2), (d0, d1, d2) = self.turn4[2]
        ct0, ct1, ct2 = self.c4t
        y = (a0 + c4 * b0 + s4 * d0 + ct0, a1 + c4 * b1 + s4 * d1 + ct1,
             a2 + c4 * b2 + s4 * d2 + ct2)
        return self.wrist_axes.solve(x, y, hint5, hint6)

    def _shoulders(self, G, q4, q5, q6, hint):
        """Step 3: ``(((q1, q2), (q1, q2)), f)`` or None.

        The shoulder's rotation of ``w3`` gives ``q1, q2``; its image ``f`` of ``e3``
        gives ``q3`` (:meth:`_q3`).
        """
        w = self.w
        w3 = w[2]
        c4, s4 = math.cos(q4), -math.sin(q4)
        c5, s5 = math.cos(q5), -math.sin(q5)
        c6, s6 = math.cos(q6), -math.sin(q6)
        # The two vectors turned about axis 4, then 5, then 6: _rotate inline (the same
        # expressions; one pose, every call counts).
        (p0, p1, p2), (n0, n1, n2) = w[4], w[5]
        e5, e6 = 1.0 - c5, 1.0 - c6
        (a0, a1, a2), (b0, b1, b2), (d0, d1, d2) = self.turn4[0]
        x0, x1, x2 = a0 + c4 * b0 + s4 * d0, a1 + c4 * b1 + s4 * d1, a2 + c4 * b2 + s4 * d2
        d = (p0 * x0 + p1 * x1 + p2 * x2) * e5
        x0, x1, x2 = (x0 * c5 + (p1 * x2 - p2 * x1) * s5 + p0 * d,
                      x1 * c5 + (p2 * x0 - p0 * x2) * s5 + p1 * d,
                      x2 * c5 + (p0 * x1 - p1 * x0) * s5 + p2 * d)
        d = (n0 * x0 + n1 * x1 + n2 * x2) * e6
        va0, va1, va2 = (x0 * c6 + (n1 * x2 - n2 * x1) * s6 + n0 * d,
                         x1 * c6 + (n2 * x0 - n0 * x2) * s6 + n1 * d,
                         x2 * c6 + (n0 * x1 - n1 * x0) * s6 + n2 * d)
        (a0, a1, a2), (b0, b1, b2), (d0, d1, d2) = self.turn4[1]
        x0, x1, x2 = a0 + c4 * b0 + s4 * d0, a1 + c4 * b1 + s4 * d1, a2 + c4 * b2 + s4 * d2
        d = (p0 * x0 + p1 * x1 + p2 * x2) * e5
        x0, x1, x2 = (x0 * c5 + (p1 * x2 - p2 * x1) * s5 + p0 * d,
                      x1 * c5 + (p2 * x0 - p0 * x2) * s5 + p1 * d,
                      x2 * c5 + (p0 * x1 - p1 * x0) * s5 + p2 * d)
        d = (n0 * x0 + n1 * x1 + n2 * x2) * e6
        vb0, vb1, vb2 = (x0 * c6 + (n1 * x2 - n2 * x1) * s6 + n0 * d,
                         x1 * c6 + (n2 * x0 - n0 * x2) * s6 + n1 * d,
                         x2 * c6 + (n0 * x1 - n1 * x0) * s6 + n2 * d)
        (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = G
        v = (a00 * va0 + a01 * va1 + a02 * va2,
             a10 * va0 + a11 * va1 + a12 * va2,
             a20 * va0 + a21 * va1 + a22 * va2)
        f0 = a00 * vb0 + a01 * vb1 + a02 * vb2
        f1 = a10 * vb0 + a11 * vb1 + a12 * vb2
        f2 = a20 * vb0 + a21 * vb1 + a22 * vb2
        shoulders = self.shoulder_axes.solve(w3, v, hint[0], hint[1])
        if shoulders is None:
            return None
        return shoulders, (f0, f1, f2)

    def _q3(self, f, q1, q2, hint3):
        """``q3``: ``Rot3 e3 = Rot2(-q2) Rot1(-q1) f``."""
        w = self.w
        b = _rotate(w[0], math.cos(q1), -math.sin(q1), *f)
        b = _rotate(w[1], math.cos(q2), -math.sin(q2), *b)
        return _angle(w[2], *self.e3, *b, hint3)

    def branches(self, P, R, q7, hint=None):
        """Every branch of the pose ``(P, R)`` with the last joint at ``q7``.

        :param P: position, 3 floats (base frame).
        :param R: rotation, 3x3 nested lists.
        :param q7: the last joint's angle.
        :param hint: 7 floats: the angle of a joint that the pose leaves undefined (a
            singular configuration) is taken from here; default zeros.
        :returns: list of ``(branch index, [q1, ..., q7])``; branch ``b``: bit 2 the elbow
            (``q4``), bit 1 the wrist (``q5, q6``), bit 0 the shoulder (``q1, q2``), bit
            set: the second solution.
        """
        hint = hint or (0.0,) * 7
        out = []
        elbow = self._elbow(P, R, q7)
        if elbow is None:
            return out
        G, x, q4s = elbow
        for i4, q4 in enumerate(q4s):
            wrists = self._wrists(x, q4, hint[4], hint[5])
            for i56, (q5, q6) in enumerate(wrists or ()):
                shoulders = self._shoulders(G, q4, q5, q6, hint)
                if shoulders is None:
                    continue
                for i12, (q1, q2) in enumerate(shoulders[0]):
                    q3 = self._q3(shoulders[1], q1, q2, hint[2])
                    out.append((4 * i4 + 2 * i56 + i12, [q1, q2, q3, q4, q5, q6, q7]))
        return out

    def nearest(self, P, R, seed, lower, upper, q7):
        """Branch with the last joint at ``q7`` nearest ``seed`` inside the limits, or None.

        A branch-and-bound search over the solution tree (elbow, then wrist, then
        shoulder), nearer solutions first: each joint is placed at its copy nearest the
        seed inside its limits as soon as it is known, and a subtree is skipped when a
        joint has no copy inside its limits or the joints placed so far are already
        farther from the seed than the best branch found.

        :param P: position, 3 floats (base frame).
        :param R: rotation, 3x3 nested lists.
        :param seed: 7 floats.
        :param lower: 7 floats.
        :param upper: 7 floats.
        :param q7: the last joint's angle (inside its limits).
        :returns: 7 floats (each joint moved by whole turns to its copy nearest the seed
            inside the limits), or None.
        """
        elbow = self._elbow(P, R, q7)
        if elbow is None:
            return None
        G, x, q4s = elbow
        t0, t1, t2, t3, t4, t5, _ = seed
        l0, l1, l2, l3, l4, l5, _ = lower
        u0, u1, u2, u3, u4, u5, _ = upper
        pi = math.pi
        best, best_d = None, math.inf
        # Each angle placed inline when it is itself the copy (no call), else _place1.
        elbows = []
        for q4 in q4s:
            if not (-pi < t3 - q4 < pi and l3 <= q4 <= u3):
                q4 = _place1(q4, t3, l3, u3)
            if q4 is not None:
                elbows.append(((q4 - t3) ** 2, q4))
        if len(elbows) == 2 and elbows[1][0] < elbows[0][0]:
            elbows.reverse()
        for d4, q4 in elbows:
            if d4 >= best_d:
                break
            wrists = self._wrists(x, q4, t4, t5)
            if wrists is None:
                continue
            found = []
            for q5, q6 in wrists:
                if not (-pi < t4 - q5 < pi and l4 <= q5 <= u4):
                    q5 = _place1(q5, t4, l4, u4)
                if not (-pi < t5 - q6 < pi and l5 <= q6 <= u5):
                    q6 = _place1(q6, t5, l5, u5)
                if q5 is not None and q6 is not None:
                    found.append((d4 + (q5 - t4) ** 2 + (q6 - t5) ** 2, q5, q6))
            if len(found) == 2 and found[1][0] < found[0][0]:
                found.reverse()
            for d6, q5, q6 in found:
                if d6 >= best_d:
                    break
                shoulders = self._shoulders(G, q4, q5, q6, seed)
                if shoulders is None:
                    continue
                pairs, f = shoulders
                found12 = []
                for q1, q2 in pairs:
                    if not (-pi < t0 - q1 < pi and l0 <= q1 <= u0):
                        q1 = _place1(q1, t0, l0, u0)
                    if not (-pi < t1 - q2 < pi and l1 <= q2 <= u1):
                        q2 = _place1(q2, t1, l1, u1)
                    if q1 is not None and q2 is not None:
                        found12.append((d6 + (q1 - t0) ** 2 + (q2 - t1) ** 2, q1, q2))
                if len(found12) == 2 and found12[1][0] < found12[0][0]:
                    found12.reverse()
                for d2, q1, q2 in found12:
                    if d2 >= best_d:
                        break
                    q3 = self._q3(f, q1, q2, t2)
                    if not (-pi < t2 - q3 < pi and l2 <= q3 <= u2):
                        q3 = _place1(q3, t2, l2, u2)
                        if q3 is None:
                            continue
                    d = d2 + (q3 - t2) ** 2
                    if d < best_d:
                        best, best_d = [q1, q2, q3, q4, q5, q6, q7], d
        return best

    def q7_candidates(self, seed7, lower7, upper7):
        """Yield the values of the last joint to try.

        The seed's (clamped into the limits) first, then ``Q7_STEP`` apart alternating up
        and down, inside the limits, at most ``Q7_TRIES``.
        """
        q7 = min(max(seed7, lower7), upper7)
        yield q7
        tried, k, step = 1, 1, self.Q7_STEP
        while tried < self.Q7_TRIES and (q7 + k * step <= upper7 or q7 - k * step >= lower7):
            for x in (q7 + k * step, q7 - k * step):
                if lower7 <= x <= upper7 and tried < self.Q7_TRIES:
                    tried += 1
                    yield x
            k += 1


def _place1(a, s, lo, hi):
    """Copy of angle ``a`` nearest ``s`` inside ``[lo, hi]`` (whole turns), or None."""
    d = s - a
    # The copy nearest s: a itself when within half a turn (no round() call).
    y = a if -math.pi < d < math.pi else a + TWO_PI * round(d / TWO_PI)
    if lo <= y <= hi:
        return y
    y = y - TWO_PI if y > hi else y + TWO_PI      # _turn_in, inline
    return y if lo <= y <= hi else None


def _turn_in(y, lo, hi):
    """Return the copy a turn back in from ``y`` (outside ``[lo, hi]``), or None if outside.

    For ``y`` the copy of an angle nearest a seed: what :meth:`_OnePose._near` finds among
    ``y`` and ``y -+ 2 pi`` (``y + 2 pi`` can only be inside when ``y < lo``).
    """
    y = y - TWO_PI if y > hi else y + TWO_PI
    return y if lo <= y <= hi else None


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
        minimum, maximum, solve = np.minimum, np.maximum, _spd_solve
        A, diagonal = self._A, self._diagonal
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
            J.dot(J.T, out=A)
            diagonal += lam
            dq = J.T.dot(solve(A, err))
            n2 = dq.dot(dq)
            if n2 > max_step2:
                dq *= math.sqrt(max_step2 / n2)
            q_new = q - dq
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

    ``target``: ``(rows, position)``, the target's rotation (3x3 nested lists) and
    position (3 floats) in the model's world frame. The same FK call chain as
    :meth:`RobotModel.fk`, and the quantities of ``log6(oMdes^-1 oMtip)`` without its call
    overhead: the position error is the distance of the tip from the target position (the
    norm of ``log6``'s translation before its ``V^-1`` factor, which a rotation does not
    change), the orientation error the rotation angle ``theta = 2 asin(|R_tip -
    R_des|_F / sqrt(8))`` (``|R_1 - R_2|_F^2 = 8 sin^2(theta / 2)`` for rotations; exact
    to rounding at small angles, where the trace formula keeps half the digits).
    """
    numeric = robot._numeric_ik
    pin.forwardKinematics(numeric.model, numeric.data, q)
    (a0, a1, a2, x), (b0, b1, b2, y), (c0, c1, c2, z), _ = pin.updateFramePlacement(
        numeric.model, numeric.data, numeric.tip_id).homogeneous.tolist()
    (d0, d1, d2), (e0, e1, e2), (f0, f1, f2) = target[0]
    px, py, pz = target[1]
    x -= px
    y -= py
    z -= pz
    a0 -= d0
    a1 -= d1
    a2 -= d2
    b0 -= e0
    b1 -= e1
    b2 -= e2
    c0 -= f0
    c1 -= f1
    c2 -= f2
    h2 = (a0 * a0 + a1 * a1 + a2 * a2 + b0 * b0 + b1 * b1 + b2 * b2 + c0 * c0 + c1 * c1
          + c2 * c2) * 0.125               # sin^2(theta / 2)
    return (math.sqrt(x * x + y * y + z * z),
            2.0 * math.asin(math.sqrt(h2)) if h2 < 1.0 else math.pi)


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


def _world_target(robot, oMdes, rows, position):
    """``(rows, position)`` of the target in the model's world frame, as lists."""
    if robot._base_is_world and rows is not None:
        return rows, position
    return oMdes.rotation.tolist(), oMdes.translation.tolist()


def _analytic_answer(robot, solver, bMdes, oMdes, seed, opts, rows=None, position=None,
                     seed_list=None):
    """Return the verified closed-form solution nearest ``seed``, or ``None``.

    ``rows``, ``position``: ``bMdes``'s rotation and translation as lists, when known;
    ``seed_list``: ``seed.tolist()``, when known.
    """
    if rows is None:
        rows, position = bMdes.rotation.tolist(), bMdes.translation.tolist()
    # Plain floats first (one pose: far less overhead), the arrays when that fails.
    q = solver._one.nearest(position, rows, seed_list or seed.tolist(), robot.lower.tolist(),
                            robot.upper.tolist())
    target = _world_target(robot, oMdes, rows, position)
    if q is not None:
        res = _verified(robot, np.array(q), target, opts, 0)
        if res is not None:
            return res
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
        res = _verified(robot, Q[b].copy(), target, opts, int(steps))
        if res is not None:
            return res
    return None


def _seed_attempt(robot, oMdes, seed, opts, target):
    """Return the numeric solver's attempt from ``seed`` (no restarts) if it succeeds.

    Only tried when the seed's own pose is within ``_NEAR_POSE`` (m + rad) of the target.
    """
    dp, dr = _tip_errors(robot, np.minimum(np.maximum(seed, robot.lower), robot.upper),
                         target)
    if dp + dr >= _NEAR_POSE:
        return None
    once = _DEFAULT_ONCE if opts is _DEFAULT_IK else replace(opts, max_restarts=0)
    alt = robot._numeric_ik.solve(oMdes, seed, once)
    return alt if alt.success else None


def _shoulder_answer(robot, solver, oMdes, seed, opts, rows, position, seed_list=None):
    """Return the verified closed-form solution of a seven-joint arm, or None.

    The last joint is held at the seed's angle (clamped into its limits); when no branch
    there is inside the limits (or verified), at angles stepping away from it. An answer
    more than ``_NEAR_JOINT`` from a seed whose own pose is within ``_NEAR_POSE`` of the
    target is compared with the numeric solver's attempt from the seed, and the nearer
    one is returned: holding the last joint moves the others far near a singularity or a
    limit, where the numeric solver moves the last joint a little instead. When nothing
    at the seed's angle verifies, that attempt comes first: every answer at another
    angle is at least ``Q7_STEP`` from the seed (in the last joint alone), so an attempt
    nearer than that is the answer and no other angle is tried.
    """
    seed_list = seed_list or seed.tolist()
    lower, upper = robot.lower.tolist(), robot.upper.tolist()
    res = None
    target = _world_target(robot, oMdes, rows, position)
    # The seed's q7 first (no generator for the common case), then the others.
    q7 = min(max(seed_list[6], lower[6]), upper[6])
    q = solver.nearest(position, rows, seed_list, lower, upper, q7)
    if q is not None:
        res = _verified(robot, np.array(q), target, opts, 0)
    tried = False
    if res is None:
        alt, tried = _seed_attempt(robot, oMdes, seed, opts, target), True
        if alt is not None:
            gap = alt.q - seed
            if gap.dot(gap) < solver.Q7_STEP ** 2:
                return alt
        candidates = solver.q7_candidates(seed_list[6], lower[6], upper[6])
        next(candidates)                                  # the seed's, done above
        for q7 in candidates:
            q = solver.nearest(position, rows, seed_list, lower, upper, q7)
            if q is not None:
                res = _verified(robot, np.array(q), target, opts, 0)
                if res is not None:
                    break
        if res is None:
            return None
    a0, a1, a2, a3, a4, a5, a6 = q
    s0, s1, s2, s3, s4, s5, s6 = seed_list
    if max(abs(a0 - s0), abs(a1 - s1), abs(a2 - s2), abs(a3 - s3), abs(a4 - s4),
           abs(a5 - s5), abs(a6 - s6)) > _NEAR_JOINT:
        if not tried:
            alt = _seed_attempt(robot, oMdes, seed, opts, target)
        gap = res.q - seed
        if alt is not None and np.sum((alt.q - seed) ** 2) < gap.dot(gap):
            return alt
    return res


def _seed_floats(robot, seed):
    """Check a seed; return it as an array and as a list of floats.

    A float64 array of the right length is checked on its floats (one sum: finite means
    every value is); anything else, and a sum that is not finite, gets
    :meth:`RobotModel._as_q`'s exact check and its messages.

    :raises InvalidInputError: wrong length, NaN or Inf.
    """
    if type(seed) is np.ndarray and seed.dtype is _FLOAT64 and seed.shape == robot._q_shape:
        seed_list = seed.tolist()
        if math.isfinite(sum(seed_list)):
            return seed, seed_list
    seed = robot._as_q(seed, 'seed')
    return seed, seed.tolist()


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
    seed, seed_list = _seed_floats(robot, seed)
    bMdes, oMdes, rows, position = _parse_target(robot, pose)
    # A verified closed-form answer proves the pose reachable (within the position
    # tolerance, which the reach test allows for): it goes first, the reach test after.
    if opts.analytic and robot.analytic_ik is not None:
        res = _analytic_answer(robot, robot.analytic_ik, bMdes, oMdes, seed, opts, rows,
                               position, seed_list)
        if res is not None:
            return res
    if robot._reach_origin is not None:
        x, y, z = oMdes.translation.tolist() if not robot._base_is_world else position
        o0, o1, o2 = robot._reach_origin.tolist()
        distance = math.sqrt((x - o0) ** 2 + (y - o1) ** 2 + (z - o2) ** 2)
        if distance > robot._reach * (1.0 + 1e-9) + opts.position_tolerance:
            q0 = np.clip(seed, robot.lower, robot.upper)
            dp, dr = robot._numeric_ik.errors(oMdes, q0)
            return IKResult(
                False, q0, 0, math.inf,
                f'pose out of reach: the target is {distance:.4f} m from the first '
                f'joint, the arm reaches at most {robot._reach:.4f} m',
                dp, dr, 0)
    # After the reach test: an unreachable pose would try every q7 value first.
    if opts.analytic and robot.spherical_shoulder_ik is not None:
        res = _shoulder_answer(robot, robot.spherical_shoulder_ik, oMdes, seed, opts, rows,
                               position, seed_list)
        if res is not None:
            return res
    return robot._numeric_ik.solve(oMdes, seed, opts)
