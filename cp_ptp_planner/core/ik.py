"""Inverse kinematics of a :class:`~cp_ptp_planner.core.kinematics.RobotModel`.

Two solvers, one entry point (:meth:`RobotModel.ik`, which calls :func:`solve_ik`):

- :class:`AnalyticIK`, closed form, for six-joint arms built like the UR family: joints
  2, 3 and 4 turn about parallel axes, and the axes of joints 5 and 6 cross. All
  solutions of a pose (up to eight: shoulder left/right, wrist up/down, elbow up/down)
  come out of a few trigonometric equations, for many poses at once (numpy arrays). The
  geometry is read from the loaded Pinocchio model (joint screw axes and the tip
  placement in the zero configuration, in the robot's base frame: a product of
  exponentials), so any base and tip frame and any arm of that shape works; no
  Denavit-Hartenberg table is typed in. :meth:`AnalyticIK.for_robot` returns ``None``
  for arms of another shape.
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

from dataclasses import dataclass
import math

import numpy as np
import pinocchio as pin

try:  # LAPACK's Cholesky solve: ~5x less call overhead than numpy.linalg.solve on 6x6.
    from scipy.linalg.lapack import dposv as _dposv
except ImportError:  # pragma: no cover - scipy is optional
    _dposv = None

from cp_ptp_planner.core.errors import InvalidInputError

__all__ = ['AnalyticIK', 'IKOptions', 'IKResult', 'NumericIK', 'solve_ik']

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
    :ivar residual: norm of the remaining SE(3) error ``log6`` at ``q``.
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


def _cross3(a0, a1, a2, b0, b1, b2):
    """Return the cross product ``a x b`` of vectors given by their coordinates (arrays)."""
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


def _cross_last(a, b):
    """``np.cross(a, b)`` over the last axis (broadcast), without its per-call overhead."""
    out = np.empty(np.broadcast_shapes(np.shape(a), np.shape(b)))
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    np.subtract(a1 * b2, a2 * b1, out=out[..., 0])
    np.subtract(a2 * b0, a0 * b2, out=out[..., 1])
    np.subtract(a0 * b1, a1 * b0, out=out[..., 2])
    return out


_EYE3 = np.eye(3)


def parse_target(robot, pose):
    """Check a target pose; return it in the base frame and in the model's world frame.

    :param robot: the :class:`~cp_ptp_planner.core.kinematics.RobotModel`.
    :param pose: ``pinocchio.SE3`` or a 4x4 homogeneous matrix, base frame.
    :returns: ``(bMdes, oMdes)``, two ``pinocchio.SE3``.
    :raises InvalidInputError: NaN/Inf, not 4x4, or a matrix that is not a rotation.
    """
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
    # In plain floats (a 3x3 in numpy costs more in call overhead than in arithmetic):
    # the squared norm of R^T R - I, the determinant's sign; NaN/Inf fail both.
    (a0, a1, a2), (b0, b1, b2), (c0, c1, c2) = R.tolist()
    x, y, z = p.tolist()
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
        return target, target
    return target, robot._oMb * target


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


def _unit_cross(a, b):
    """Cross products of ``(..., 3)`` arrays."""
    return _cross_last(a, b)


def _dot(a, b):
    return np.einsum('...i,...i->...', a, b)


def _angle_about(axis, a, b):
    """Signed angle turning ``a`` into ``b`` about the unit ``axis`` (``(..., 3)``)."""
    return np.arctan2(_dot(_cross_last(a, b), axis), _dot(a, b) - _dot(a, axis) * _dot(b, axis))


_SIGNS = np.array([1.0, -1.0])


def _acos_parts(base, value, radius):
    """Return ``(base, acos(value / radius))``; the second NaN where ``|value| > radius``."""
    with np.errstate(invalid='ignore', divide='ignore'):
        c = value / radius
    c = np.where(np.abs(c) <= 1.0 + 1e-9, np.clip(c, -1.0, 1.0), np.nan)
    return np.broadcast_to(base, c.shape), np.arccos(c)


def _rodrigues(K, K2, c, sin, cm, x):
    """Rotate ``x`` about the unit axis ``w`` (``K = [w]x``, ``K2 = K K``) through ``c``.

    ``Rot(w, angle) x = x + sin K x + (1 - cos) K^2 x`` with the angle's ``sin`` and
    ``cm = 1 - cos`` given (any shape, broadcast against ``x``'s leading shape); ``c`` None:
    ``x`` is a vector. A constant ``x`` (``(3,)``) costs two outer products, a stack of
    them two matrix products of its ``(M, 3)`` rows.
    """
    if c is not None:
        x = x - c
    sin, cm = sin[..., None], cm[..., None]
    if x.ndim == 1:
        y = x + sin * (K @ x) + cm * (K2 @ x)
    else:
        rows = x.reshape(-1, 3)
        y = x + sin * (rows @ K.T).reshape(x.shape) + cm * (rows @ K2.T).reshape(x.shape)
    return y + c if c is not None else y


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
        self.axes = np.array(axes, dtype=float)
        self.points = np.array(points, dtype=float)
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
        now); every product is one matrix product of the ``(3 N, 3)`` stacked rows with a
        constant ``3 x 3`` or a vector (numpy's small-matrix stacks are several times
        slower).

        :param Q: ``(..., 6)`` configurations.
        :returns: ``(p (..., 3), R (..., 3, 3), axes (..., 6, 3), points (..., 6, 3))``,
            base frame.
        """
        Q = np.asarray(Q, dtype=float)
        shape = Q.shape[:-1]
        Qf = Q.reshape(-1, 6)
        N = Qf.shape[0]
        S, Cm = np.sin(Qf), 1.0 - np.cos(Qf)
        K, K2, w, c = self._K, self._K2, self.axes, self.points
        axes = np.empty((N, 6, 3))
        points = np.empty((N, 6, 3))
        axes[:, 0] = w[0]
        points[:, 0] = c[0]
        R = _EYE3.ravel() + S[:, :1] * K[0].ravel() + Cm[:, :1] * K2[0].ravel()   # (N, 9)
        t = c[0] - (R.reshape(N * 3, 3) @ c[0]).reshape(N, 3)
        for i in range(1, 6):
            Rf = R.reshape(N * 3, 3)
            axes[:, i] = (Rf @ w[i]).reshape(N, 3)
            points[:, i] = (Rf @ c[i]).reshape(N, 3) + t
            R = R + S[:, i:i + 1] * (Rf @ K[i]).reshape(N, 9) \
                + Cm[:, i:i + 1] * (Rf @ K2[i]).reshape(N, 9)
            t = points[:, i] - (R.reshape(N * 3, 3) @ c[i]).reshape(N, 3)
        RM, pM = self.home_pose
        Rf = R.reshape(N * 3, 3)
        p = (Rf @ pM).reshape(N, 3) + t
        return (p.reshape(shape + (3,)), (Rf @ RM).reshape(shape + (3, 3)),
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

        :returns: ``(..., 6, 6)``: rows 0-2 linear velocity of the tip, 3-5 angular.
        """
        lin = _cross_last(axes, p[..., None, :] - points)
        return np.concatenate((np.swapaxes(lin, -1, -2), np.swapaxes(axes, -1, -2)),
                              axis=-2)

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

        Worked out per coordinate on ``(6, M)`` arrays (joints first, samples along the
        rows: numpy's inner loops then run over the samples, not over 3 coordinates).

        :param p: ``(..., 3)`` tip positions (from :meth:`chain`).
        :param axes: ``(..., 6, 3)`` current joint axes.
        :param points: ``(..., 6, 3)`` points on them.
        :param qd: ``(..., 6)`` joint velocities.
        :returns: ``(..., 6)`` ``[dJ/dt qd]``, linear then angular.
        """
        shape = np.shape(qd)[:-1]
        M = int(np.prod(shape, dtype=int))
        a0, a1, a2 = np.ascontiguousarray(np.reshape(axes, (M, 6, 3)).transpose(2, 1, 0))
        c0, c1, c2 = np.ascontiguousarray(np.reshape(points, (M, 6, 3)).transpose(2, 1, 0))
        p0, p1, p2 = np.reshape(p, (M, 3)).T
        qd = np.ascontiguousarray(np.reshape(qd, (M, 6)).T)
        w0, w1, w2 = a0 * qd, a1 * qd, a2 * qd                  # w_i qd_i
        # Angular velocity of link i-1 (and of the whole chain: the last cumulative sum).
        cw0, cw1, cw2 = np.cumsum(w0, axis=0), np.cumsum(w1, axis=0), np.cumsum(w2, axis=0)
        o0, o1, o2 = cw0 - w0, cw1 - w1, cw2 - w2
        # Velocity of the tip and of the points on the axes (moving with link i-1):
        # sum_j<i w_j qd_j x (c_i - c_j) = omega_i x c_i - sum_j<i (w_j qd_j x c_j).
        m0, m1, m2 = _cross3(w0, w1, w2, c0, c1, c2)
        cm0, cm1, cm2 = np.cumsum(m0, axis=0), np.cumsum(m1, axis=0), np.cumsum(m2, axis=0)
        x0, x1, x2 = _cross3(o0, o1, o2, c0, c1, c2)
        cd0, cd1, cd2 = x0 - (cm0 - m0), x1 - (cm1 - m1), x2 - (cm2 - m2)
        pd0, pd1, pd2 = _cross3(cw0[-1], cw1[-1], cw2[-1], p0, p1, p2)
        pd0, pd1, pd2 = pd0 - cm0[-1], pd1 - cm1[-1], pd2 - cm2[-1]
        d0, d1, d2 = _cross3(o0, o1, o2, a0, a1, a2)             # w_dot_i
        y0, y1, y2 = _cross3(d0, d1, d2, p0 - c0, p1 - c1, p2 - c2)
        z0, z1, z2 = _cross3(a0, a1, a2, pd0 - cd0, pd1 - cd1, pd2 - cd2)
        out = np.empty((6, M))
        for k, part in enumerate((y0 + z0, y1 + z1, y2 + z2, d0, d1, d2)):
            out[k] = (part * qd).sum(axis=0)
        return out.T.reshape(shape + (6,))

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
        Q, _ = self._solve_signs(P, np.asarray(R, dtype=float).reshape(-1, 3, 3),
                                 _SIGNS[:, None, None], _SIGNS[None, :, None],
                                 _SIGNS[None, None, :], q6_singular)
        return Q.reshape(P.shape[0], 8, 6)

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
        signs = [1.0 - 2.0 * ((branch >> bit) & 1) for bit in (2, 1, 0)]
        Q, alt = self._solve_signs(P, np.asarray(R, dtype=float).reshape(-1, 3, 3),
                                   np.array(signs[0]), np.array(signs[1]),
                                   np.array(signs[2]), q6_singular)
        return Q, alt

    def _solve_signs(self, P, R, s1, s5, s3, q6_singular):
        """Solve with the given ``+-acos`` choices (arrays broadcast to a branch shape)."""
        N = P.shape[0]
        w, c = self.axes, self.points
        w2 = w[1]
        lead = (N,) + (1,) * np.ndim(s1)
        # 1. crossing point of axes 5 and 6.
        Rf = R.reshape(-1, 3)             # stacked rows: one matrix-vector product each
        p5 = (Rf @ self._c56_tip).reshape(N, 3) + P
        x = p5 - c[0]
        # 2. q1: n(q1) . x = d4 with n(q1) = Rot(w1, q1) w2.
        ux = x @ w[0]
        A = x @ w2 - self._w1_dot_w2 * ux
        B = x @ self._w1_cross_w2
        base1, half1 = _acos_parts(np.arctan2(B, A), self._d4 - self._w1_dot_w2 * ux,
                                   np.hypot(A, B))
        base1, half1 = base1.reshape(lead), half1.reshape(lead)
        q1 = base1 + s1 * half1
        q1_alt = base1 - s1 * half1
        K, K2 = self._K, self._K2
        sin1, cm1 = np.sin(q1), 1.0 - np.cos(q1)
        n = _rodrigues(K[0], K2[0], None, sin1, cm1, w2)
        # 3. q5: n . z = a5 cos q5 + b5 sin q5 + k5, z the target's axis 6.
        z = (Rf @ self._w6_tip).reshape(lead + (3,))
        base5, half5 = _acos_parts(math.atan2(self._b5, self._a5), _dot(n, z) - self._k5,
                                   math.hypot(self._a5, self._b5))
        q5 = base5 + s5 * half5
        q5_alt = base5 - s5 * half5
        # 4. q6: Rot(w6, q6) v = m, v = RM R^T n, m = Rot(w5, -q5) w2.
        RM, pM = self.home_pose
        Rl = R.reshape(lead + (3, 3))
        v = np.einsum('...kj,...k->...j', Rl, n) @ RM.T
        sin5, cm5 = -np.sin(q5), 1.0 - np.cos(q5)        # of -q5
        m = _rodrigues(K[4], K2[4], None, sin5, cm5, w2)
        v, m = np.broadcast_arrays(v, m)
        w6 = w[5]
        vp = v - (v @ w6)[..., None] * w6
        mp = m - (m @ w6)[..., None] * w6
        q6 = _angle_about(w6, v, m)
        singular = np.sqrt(_dot(vp, vp) * _dot(mp, mp)) < 1e-12
        hint = np.asarray(q6_singular, dtype=float).reshape((-1,) + (1,) * np.ndim(s1))
        q6 = np.where(singular, np.broadcast_to(hint, q6.shape), q6)
        # 5. G = T1^-1 T M^-1 T6^-1 T5^-1 = T2 T3 T4, applied to e1 and to c4 only.
        sin6, cm6 = -np.sin(q6), 1.0 - np.cos(q6)        # of -q6
        g = _rodrigues(K[5], K2[5], None, sin6, cm6,
                       _rodrigues(K[4], K2[4], None, sin5, cm5, self._e1))
        p4 = _rodrigues(K[5], K2[5], c[5], sin6, cm6,
                        _rodrigues(K[4], K2[4], c[4], sin5, cm5, c[3]))
        RT = (Rf @ RM.T).reshape(N, 3, 3)
        tT = (P - (RT.reshape(-1, 3) @ pM).reshape(N, 3)).reshape(lead + (3,))
        RT = RT.reshape(lead + (3, 3))
        g = np.einsum('...ij,...j->...i', RT, g)
        p4 = np.einsum('...ij,...j->...i', RT, p4) + tT
        g = _rodrigues(K[0], K2[0], None, -sin1, cm1, g)
        p4 = _rodrigues(K[0], K2[0], c[0], -sin1, cm1, p4)
        q234 = np.arctan2(g @ self._e2, g @ self._e1)
        D = self._plane(p4)
        base3, half3 = _acos_parts(-self._phi23, _dot(D, D) - self._n2 ** 2 - self._n3 ** 2,
                                   2.0 * self._n2 * self._n3)
        th3 = base3 + s3 * half3
        th3_alt = base3 - s3 * half3
        l3 = self._l3
        cos3, sin3 = np.cos(th3), np.sin(th3)
        u0 = self._l2[0] + cos3 * l3[0] - sin3 * l3[1]
        u1 = self._l2[1] + sin3 * l3[0] + cos3 * l3[1]
        th2 = np.arctan2(u0 * D[..., 1] - u1 * D[..., 0], u0 * D[..., 0] + u1 * D[..., 1])
        th4 = q234 - th2 - th3
        shape = np.broadcast_shapes(q1.shape, q5.shape, th3.shape)
        out = np.empty(shape + (6,))
        out[..., 0] = q1
        out[..., 1] = th2
        out[..., 2] = self._signs[2] * th3
        out[..., 3] = self._signs[3] * th4
        out[..., 4] = q5
        out[..., 5] = q6
        alt = np.stack(np.broadcast_arrays(q1_alt, q5_alt, self._signs[2] * th3_alt),
                       axis=-1)
        return _wrap(out), _wrap(alt)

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
            er = batched_log3(R @ np.swapaxes(Rc, -1, -2))
            dp = np.sqrt(_dot(ep, ep))
            dr = np.sqrt(_dot(er, er))
            todo = (dp > _POLISH_TOL) | (dr > _POLISH_TOL)
            if taken == steps or not np.any(todo):
                break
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
        self.c1, self.c2 = c[0], c[1]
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
        self.e1, self.e2 = ik._e1.tolist(), ik._e2.tolist()
        self.n2, self.n3, self.phi23 = ik._n2, ik._n3, ik._phi23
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

    def _shoulder(self, P, R):
        """``(atan2 base, acos half-angle)`` of q1, or None when unreachable."""
        c = self.c56
        x = [R[i][0] * c[0] + R[i][1] * c[1] + R[i][2] * c[2] + P[i] - self.c1[i]
             for i in range(3)]
        w1, w2, k = self.w1, self.w2, self.k12
        ux = w1[0] * x[0] + w1[1] * x[1] + w1[2] * x[2]
        A = w2[0] * x[0] + w2[1] * x[1] + w2[2] * x[2] - k * ux
        B = self.w1xw2[0] * x[0] + self.w1xw2[1] * x[1] + self.w1xw2[2] * x[2]
        r = math.hypot(A, B)
        if r == 0.0:
            return None
        cos = (self.d4 - k * ux) / r
        if abs(cos) > 1.0 + 1e-9:
            return None
        return math.atan2(B, A), math.acos(max(-1.0, min(1.0, cos)))

    def _wrist(self, R, q1):
        """``(n, base, half)`` of q5 for shoulder angle ``q1``, or None."""
        co, si = math.cos(q1), math.sin(q1)
        n = [co * self.n0p[i] + si * self.w1xw2[i] + self.kw1[i] for i in range(3)]
        w = self.w6t
        z = [R[i][0] * w[0] + R[i][1] * w[1] + R[i][2] * w[2] for i in range(3)]
        cos = (n[0] * z[0] + n[1] * z[1] + n[2] * z[2] - self.k5) / self.r5
        if abs(cos) > 1.0 + 1e-9:
            return None
        return n, self.phi5, math.acos(max(-1.0, min(1.0, cos)))

    def _arm(self, P, R, q1, n, q5, q6_hint, s6=0.0, budget=math.inf):
        """``(q6, q234, D, elbow base, elbow half)`` for ``q1, q5``, or None.

        None too when ``q6`` is at least ``sqrt(budget)`` from ``s6`` (modulo whole turns):
        the search below skips such a branch before its elbow is computed.
        """
        # v = RM R^T n, m = Rot(w5, -q5) w2.
        rt = [R[0][j] * n[0] + R[1][j] * n[1] + R[2][j] * n[2] for j in range(3)]
        RM = self.RM
        v = [RM[i][0] * rt[0] + RM[i][1] * rt[1] + RM[i][2] * rt[2] for i in range(3)]
        c5, s5 = math.cos(q5), math.sin(q5)
        m = [c5 * self.w2[i] - s5 * self.w5xw2[i] + (1.0 - c5) * self.k25w5[i]
             for i in range(3)]
        w6 = self.w6
        vw = v[0] * w6[0] + v[1] * w6[1] + v[2] * w6[2]
        mw = m[0] * w6[0] + m[1] * w6[1] + m[2] * w6[2]
        cx = (v[1] * m[2] - v[2] * m[1], v[2] * m[0] - v[0] * m[2], v[0] * m[1] - v[1] * m[0])
        vv = v[0] * v[0] + v[1] * v[1] + v[2] * v[2] - vw * vw
        mm = m[0] * m[0] + m[1] * m[1] + m[2] * m[2] - mw * mw
        if math.sqrt(max(vv, 0.0) * max(mm, 0.0)) < 1e-12:
            q6 = q6_hint
        else:
            q6 = math.atan2(cx[0] * w6[0] + cx[1] * w6[1] + cx[2] * w6[2],
                            v[0] * m[0] + v[1] * m[1] + v[2] * m[2] - vw * mw)
        if budget < math.inf and ((q6 - s6 + math.pi) % TWO_PI - math.pi) ** 2 >= budget:
            return None
        # G x = T1^-1 T M^-1 T6^-1 T5^-1 x for the vector e1 and the point c4.
        turn = self._turn
        F0, F1, F2 = self.F
        B0, B1, B2 = self.B
        g = (F0[0] + c5 * F1[0] - s5 * F2[0], F0[1] + c5 * F1[1] - s5 * F2[1],
             F0[2] + c5 * F1[2] - s5 * F2[2])
        p = (B0[0] + c5 * B1[0] - s5 * B2[0], B0[1] + c5 * B1[1] - s5 * B2[1],
             B0[2] + c5 * B1[2] - s5 * B2[2])
        # Both turned by -q6 about w6 (tip coordinates).
        w = self.w6t
        co, si = math.cos(q6), -math.sin(q6)
        dg = (w[0] * g[0] + w[1] * g[1] + w[2] * g[2]) * (1.0 - co)
        dp = (w[0] * p[0] + w[1] * p[1] + w[2] * p[2]) * (1.0 - co)
        g = (g[0] * co + (w[1] * g[2] - w[2] * g[1]) * si + w[0] * dg,
             g[1] * co + (w[2] * g[0] - w[0] * g[2]) * si + w[1] * dg,
             g[2] * co + (w[0] * g[1] - w[1] * g[0]) * si + w[2] * dg)
        p = (p[0] * co + (w[1] * p[2] - w[2] * p[1]) * si + w[0] * dp,
             p[1] * co + (w[2] * p[0] - w[0] * p[2]) * si + w[1] * dp,
             p[2] * co + (w[0] * p[1] - w[1] * p[0]) * si + w[2] * dp)
        H = self.H
        g = [R[i][0] * g[0] + R[i][1] * g[1] + R[i][2] * g[2] for i in range(3)]
        p = [R[i][0] * (p[0] + H[0]) + R[i][1] * (p[1] + H[1]) + R[i][2] * (p[2] + H[2])
             + P[i] for i in range(3)]
        g = turn(self.w1, self.c1, -q1, g, False)
        p = turn(self.w1, self.c1, -q1, p, True)
        e1, e2 = self.e1, self.e2
        q234 = math.atan2(e2[0] * g[0] + e2[1] * g[1] + e2[2] * g[2],
                          e1[0] * g[0] + e1[1] * g[1] + e1[2] * g[2])
        c2 = self.c2
        d = (p[0] - c2[0], p[1] - c2[1], p[2] - c2[2])
        D = (e1[0] * d[0] + e1[1] * d[1] + e1[2] * d[2],
             e2[0] * d[0] + e2[1] * d[1] + e2[2] * d[2])
        cos = (D[0] * D[0] + D[1] * D[1] - self.n2 ** 2 - self.n3 ** 2) / (
            2.0 * self.n2 * self.n3)
        if abs(cos) > 1.0 + 1e-9:
            return None
        return q6, q234, D, -self.phi23, math.acos(max(-1.0, min(1.0, cos)))

    def _finish(self, q1, q5, arm, th3):
        q6, q234, D, _, _ = arm
        l2, l3 = self.l2, self.l3
        c3, s3 = math.cos(th3), math.sin(th3)
        u0 = l2[0] + c3 * l3[0] - s3 * l3[1]
        u1 = l2[1] + s3 * l3[0] + c3 * l3[1]
        th2 = math.atan2(u0 * D[1] - u1 * D[0], u0 * D[0] + u1 * D[1])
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
        out = []
        for a, s, lo, hi in zip(q, seed, lower, upper):
            y = a + TWO_PI * round((s - a) / TWO_PI)
            if not lo <= y <= hi:       # the nearest copy is outside: the next one in
                y = self._near(a, s, lo, hi)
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
        s1, s5, s3 = seed[0], seed[4], self.s3 * seed[2]
        b1, h1 = shoulder
        q1s = _nearer_first(b1 + h1, b1 - h1, s1)
        # Greedy: each joint's branch nearest the seed. Its wrist and arm are kept for
        # the search below, which starts from its distance.
        best, best_d = None, math.inf
        wrist0 = self._wrist(R, q1s[0])
        arm0 = q5s0 = None
        if wrist0 is not None:
            n, b5, h5 = wrist0
            q5s0 = _nearer_first(b5 + h5, b5 - h5, s5)
            arm0 = self._arm(P, R, q1s[0], n, q5s0[0], seed[5])
            if arm0 is not None:
                th3s = _nearer_first(arm0[3] + arm0[4], arm0[3] - arm0[4], s3)
                first = self._placed(self._finish(q1s[0], q5s0[0], arm0, th3s[0]), seed,
                                     lower, upper)
                if first is not None:
                    best = first
                    best_d = sum((a - s) ** 2 for a, s in zip(first, seed))
                    bound = min(gap(q1s[1], s1), gap(q5s0[1], s5), gap(th3s[1], s3))
                    if best_d <= bound * bound:
                        return first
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


def _verified(robot, q, oMdes, opts, steps):
    """Return an :class:`IKResult` when Pinocchio's FK of ``q`` meets ``oMdes``, else None."""
    numeric = robot._numeric_ik
    pin.forwardKinematics(numeric.model, numeric.data, q)
    dM = oMdes.actInv(pin.updateFramePlacement(numeric.model, numeric.data, numeric.tip_id))
    x, y, z = dM.translation.tolist()
    e = pin.log6(dM).vector.tolist()   # its angular part is log3 of the rotation error
    e_p = math.sqrt(x * x + y * y + z * z)
    r2 = e[3] * e[3] + e[4] * e[4] + e[5] * e[5]
    e_r = math.sqrt(r2)
    if e_p <= opts.position_tolerance and e_r <= opts.orientation_tolerance:
        residual = math.sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2] + r2)
        return IKResult(True, q, steps, residual, 'converged', e_p, e_r, 0, 'analytic')
    return None


def _analytic_answer(robot, solver, bMdes, oMdes, seed, opts):
    """Return the verified closed-form solution nearest ``seed``, or ``None``."""
    R, P = bMdes.rotation, bMdes.translation
    # Plain floats first (one pose: far less overhead), the arrays when that fails.
    q = solver._one.nearest(P.tolist(), R.tolist(), seed.tolist(), robot.lower.tolist(),
                            robot.upper.tolist())
    if q is not None:
        res = _verified(robot, np.array(q), oMdes, opts, 0)
        if res is not None:
            return res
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
        res = _verified(robot, Q[b].copy(), oMdes, opts, int(steps))
        if res is not None:
            return res
    return None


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
    seed = robot._as_q(seed, 'seed')
    bMdes, oMdes = parse_target(robot, pose)
    if robot._reach_origin is not None:
        offset = oMdes.translation - robot._reach_origin
        distance = math.sqrt(offset.dot(offset))
        if distance > robot._reach * (1.0 + 1e-9) + opts.position_tolerance:
            q0 = np.clip(seed, robot.lower, robot.upper)
            dp, dr = robot._numeric_ik.errors(oMdes, q0)
            return IKResult(
                False, q0, 0, math.inf,
                f'pose out of reach: the target is {distance:.4f} m from the first '
                f'joint, the arm reaches at most {robot._reach:.4f} m',
                dp, dr, 0)
    if opts.analytic and robot.analytic_ik is not None:
        res = _analytic_answer(robot, robot.analytic_ik, bMdes, oMdes, seed, opts)
        if res is not None:
            return res
    return robot._numeric_ik.solve(oMdes, seed, opts)
