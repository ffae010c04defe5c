"""Map a Cartesian trajectory into joint space, within every joint limit.

The lecture stops at "joint constraints cannot be taken into account" in Cartesian space;
here they are (doc/errata.md, "Joint limits of Cartesian motion").

:func:`to_joint_trajectory` samples the :class:`~cp_ptp_planner.core.cartesian.
CartesianTrajectory` at the rate and solves the inverse kinematics of every sample:

- **IK per sample, one branch.** Each sample is solved by Newton's method on SE(3)
  (position error and ``log3`` orientation error in the base frame, geometric Jacobian)
  started from a second-order prediction ``q + qd dt + qdd dt^2 / 2`` of the previous
  sample, without joint clamping and without random restarts, so the solution follows one
  branch continuously (no jumps, no 2*pi flips). Steps that do not converge are
  subdivided. The first sample starts from ``seed_q`` (when its FK is the path start, the
  first sample is ``seed_q`` up to the IK tolerance).
- **Closed form for UR-shaped arms.** When the robot has a
  :class:`~cp_ptp_planner.core.ik.AnalyticIK` (and ``ik_options.analytic`` is true),
  every branch of every sample is solved at once with numpy; the path takes the branch
  nearest ``seed_q`` at the first sample and follows it, each joint unwrapped to the copy
  nearest its previous sample. It is used only when it is what the Newton tracking would
  find: the followed branch is at every sample the candidate nearest the prediction from
  the samples before, and every sample passes Pinocchio's forward kinematics within the
  IK tolerances; otherwise (a branch that ends or switches inside the path) the Newton
  tracking runs and reports the path as it always did. Rates, limits, singularity and
  continuity checks are the same for both.
- **Exact joint velocities and accelerations**, not finite differences:
  ``qd = J^-1 [v; w]`` and ``qdd = J^-1 ([a; alpha] - Jdot qd)`` with the Cartesian
  velocity and acceleration of the trajectory at the sample; ``Jdot qd`` is the
  directional derivative of ``J`` along ``qd`` (central difference, error ~1e-10).
  ``J^-1`` is the SVD pseudo-inverse (minimum-norm rates for redundant arms).
- **Failures before any motion, with time and cause:** a sample outside a joint's
  position limits (:class:`JointLimitError`), a Jacobian whose smallest singular value is
  below ``min_singular_value`` (:class:`SingularityError`), a pose IK cannot reach
  (:class:`UnreachableError`), a step between samples that the joint velocities do not
  explain (:class:`BranchFlipError`).
- **Slow down, not reject**, when joint velocities or accelerations exceed their limits.
  ``retiming='limits'`` (default) re-plans the path profile with the Cartesian velocity
  limits divided by the velocity excess and the acceleration limits by the acceleration
  excess (velocity-only excess only lowers the cruise speed), repeated until within
  limits; it falls back to uniform time scaling (exact: velocities ``/k``, accelerations
  ``/k^2``) when that does not converge. ``retiming='uniform'`` scales time uniformly
  from the start. Every round re-samples at the rate and solves the IK again at the new
  times, so every sample is an exact pose; the result is verified: every sample within
  ``max * (1 + 1e-9)`` for position, velocity and acceleration.
- ``retiming='optimal'``: time-optimal path parametrisation of our own
  (:func:`time_optimal_progress`, the reachability analysis of TOPP-RA on a grid of up to
  500 points plus the path's inner knots, joint velocity and acceleration limits plus the
  Cartesian ones; at a knot, where a spline's curvature and so the joint accelerations
  jump, the interval before it is constrained with the derivatives from its own side)
  along the geometric path with translation and rotation advancing proportionally; the
  planned trapezoid or sine shape is replaced by the optimal (bang-bang) progress, then
  re-sampled, IK solved and verified like the others, with a final uniform scaling for
  the discretisation (under one per cent on the benchmark motions).
  ``bench/cartesian.py`` compares all with TOPP-RA itself.
"""

from dataclasses import dataclass, field
import math

import numpy as np
import pinocchio as pin

from cp_ptp_planner.core.cartesian import TabulatedTiming
from cp_ptp_planner.core.errors import (BranchFlipError, InfeasibleTimingError,
                                        InvalidInputError, JointLimitError,
                                        SingularityError, UnreachableError)
from cp_ptp_planner.core.ik import (_POLISH_TOL, batched_log3, IKOptions,
                                    nearest_turns, rotation_angles)
from cp_ptp_planner.core.trajectory import ENFORCE_RTOL, SampledJointTrajectory

#: Accepted values of ``to_joint_trajectory(..., retiming=...)``.
RETIMING_MODES = ('limits', 'uniform', 'optimal')
#: Default smallest singular value of the Jacobian (m/rad and rad/rad mixed) accepted.
MIN_SINGULAR_VALUE = 1e-3
#: Newton stops when both errors are below these (m, rad).
_POSITION_TOL = 1e-10
_ORIENTATION_TOL = 1e-10
#: Largest Newton step of any joint, rad (keeps the solution on its branch).
_MAX_NEWTON_STEP = 0.2
#: A step of a joint between samples more than this beyond what its velocities explain
#: (trapezoid rule) is a branch flip, rad.
_FLIP_TOLERANCE = 0.05
_MAX_SUBDIVISION = 5
_RETIME_ROUNDS = 8
#: A joint-rate excess at a sample whose smallest singular value is below this many times
#: ``min_singular_value`` is reported as caused by the singularity.
_NEAR_SINGULAR = 20.0
_UNIFORM_ROUNDS = 6
#: ``retiming='optimal'``: a path knot nearer than this (in progress ``lambda``) to a grid
#: point replaces it; the derivatives before a knot are taken this far before it.
_KNOT_GAP = 1e-6
_KNOT_SIDE = 1e-9


@dataclass(frozen=True)
class JointPathResult(SampledJointTrajectory):
    """A CP motion mapped to joint space: samples at the rate, within every joint limit.

    The arrays of :class:`SampledJointTrajectory` (``times``, ``positions``,
    ``velocities``, ``accelerations``) plus:

    :ivar slowdown_factor: duration of the result over the duration of the Cartesian
        trajectory as planned (1.0 when not slowed).
    :ivar cartesian: the (re-timed) :class:`CartesianTrajectory` actually used.
    :ivar max_path_deviation: largest FK position deviation of the samples from the ideal
        path, m.
    :ivar max_orientation_deviation: the same for the orientation, rad.
    :ivar min_singular_value: smallest Jacobian singular value over the samples.
    :ivar singularity_threshold: the ``min_singular_value`` the samples were checked
        against (a planner that interpolates between them checks its samples against it).
    :ivar velocity_ratio: largest ``|qd| / max_velocity`` over samples and joints (<= 1).
    :ivar acceleration_ratio: largest ``|qdd| / max_acceleration`` (<= 1).
    :ivar rounds: IK passes over the whole path (1 when no re-timing was needed).
    :ivar retiming: what the slow-down used: ``'none'``, ``'limits'``, ``'uniform'``,
        ``'optimal'``, or ``'limits+uniform'`` / ``'optimal+uniform'`` with a final uniform
        scaling.
    :ivar sample_poses: ``(cartesian, times, Q, tcp_positions, tcp_rotations, state)`` when
        the closed form's verification measured the samples: Pinocchio's FK of ``Q`` (the
        ``positions`` it solved) and ``cartesian.sample_state(times)`` (``P, R, v, w, a,
        alpha``), so the planner's check of the same samples needs neither again; ``None``
        otherwise (Newton tracking).
    """

    slowdown_factor: float = 1.0
    cartesian: object = None
    max_path_deviation: float = 0.0
    max_orientation_deviation: float = 0.0
    min_singular_value: float = math.inf
    singularity_threshold: float = MIN_SINGULAR_VALUE
    velocity_ratio: float = 0.0
    acceleration_ratio: float = 0.0
    rounds: int = 1
    retiming: str = 'none'
    joint_names: list = field(default_factory=list)
    sample_poses: object = field(default=None, compare=False, repr=False)


def _sample_times(duration, rate):
    dt = 1.0 / rate
    if duration <= 0.0:
        return np.zeros(1)
    n = int(math.floor(duration / dt + 1e-9))
    times = np.arange(n + 1) * dt
    if duration - times[-1] > 1e-9 * dt:
        times = np.append(times, duration)
    else:
        times[-1] = duration
    return times


class _Tracker:
    """Warm-started Newton IK along sampled poses, with exact rates.

    Calls Pinocchio directly on the robot's reduced model (its own ``Data``): one
    ``computeJointJacobians`` gives the tip pose and its Jacobian per iteration, and
    ``computeJointJacobiansTimeVariation`` gives ``Jdot`` exactly. Poses and Jacobians are
    expressed in the robot's base frame (a constant transform from the model's world).
    """

    def __init__(self, robot, min_singular_value, ik_options):
        self.robot = robot
        self.min_sv = min_singular_value
        self.opts = ik_options
        self.n = robot.n_joints
        self.model = robot.model
        self.data = robot.model.createData()
        # The tip frame's id in the reduced model (a name can match several frame types,
        # e.g. a BODY and a FIXED_JOINT frame: take the one the robot model uses).
        self.fid = int(robot.tip_frame_id)
        q = np.asarray(robot.home, dtype=float)
        oMf, _ = self.pose_jacobian(q, world=True)
        self.bMo = robot.fk(q) * oMf.inverse()
        self.base_is_world = self.bMo.isIdentity(1e-12)
        self.bRo = self.bMo.rotation.copy()
        # Closed-form IK of all samples at once where the arm has the UR shape.
        self.analytic = robot.analytic_ik if ik_options.analytic else None
        #: ``(Q, positions, rotations, position errors, orientation errors)``: Pinocchio
        #: FK of the last closed-form pass and its deviations from the poses solved for.
        self.last_fk = None
        #: ``(trajectory, times, P, R)``: the poses the last pass solved for.
        self.last_poses = None
        #: ``(v, w, a, alpha)`` of the last pass in time (``None`` after a geometric one).
        self.last_rates = None
        #: ``(key, start configuration, branch)``: the closed form's choice at the first
        #: sample of the last pass (re-timing rounds start at the same pose and seed).
        self.start_branch = None

    def pose_jacobian(self, q, world=False):
        """Tip pose (SE3) and ``LOCAL_WORLD_ALIGNED`` Jacobian in the base frame."""
        model, data = self.model, self.data
        pin.computeJointJacobians(model, data, q)
        M = pin.updateFramePlacement(model, data, self.fid)
        J = pin.getFrameJacobian(model, data, self.fid, pin.LOCAL_WORLD_ALIGNED)
        if world or self.base_is_world:
            return M, J
        return self.bMo * M, np.vstack((self.bRo @ J[:3], self.bRo @ J[3:]))

    def _step(self, J, e):
        if J.shape[1] == 6:
            try:
                return np.linalg.solve(J, e)
            except np.linalg.LinAlgError:
                pass
        return np.linalg.lstsq(J, e, rcond=None)[0]

    def solve(self, q, P, R, max_iterations):
        """Newton from ``q``: ``(q, converged, sv_min, position err, rot err, J)``."""
        sv_min = math.inf
        J = None
        dp = dr = math.inf
        for it in range(max_iterations + 1):
            M, J = self.pose_jacobian(q)
            ep = P - M.translation
            er = pin.log3(R @ M.rotation.T)
            dp, dr = math.sqrt(ep.dot(ep)), math.sqrt(er.dot(er))
            if dp <= _POSITION_TOL and dr <= _ORIENTATION_TOL:
                return q, True, sv_min, dp, dr, J
            if it == max_iterations:
                break
            dq = self._step(J, np.concatenate([ep, er]))
            big = np.abs(dq).max()
            if not math.isfinite(big):
                break
            if big > _MAX_NEWTON_STEP:
                dq *= _MAX_NEWTON_STEP / big
            q = q + dq
        ok = dp <= self.opts.position_tolerance and dr <= self.opts.orientation_tolerance
        if not ok:      # for the diagnosis: how singular is it where it got stuck?
            sv_min = float(np.linalg.svd(J, compute_uv=False)[-1])
        return q, ok, sv_min, dp, dr, J

    def rates(self, q, J, twist, accel):
        """Exact ``qd``, ``qdd`` and the smallest singular value at ``q`` (``J`` at ``q``)."""
        sv_min = float(np.linalg.svd(J, compute_uv=False)[-1])
        qd = self._step(J, twist)
        pin.computeJointJacobiansTimeVariation(self.model, self.data, q, qd)
        Jdot = pin.getFrameJacobianTimeVariation(self.model, self.data, self.fid,
                                                 pin.LOCAL_WORLD_ALIGNED)
        if not self.base_is_world:
            Jdot = np.vstack((self.bRo @ Jdot[:3], self.bRo @ Jdot[3:]))
        qdd = self._step(J, accel - Jdot @ qd)
        return qd, qdd, sv_min


def _describe_pose(P):
    return f'TCP position ({P[0]:.4f}, {P[1]:.4f}, {P[2]:.4f}) m'


def _track(ct, tracker, times, q0, geometric=False, accept=None):
    """IK at every sample of ``ct`` at ``times``; returns ``(Q, QD, QDD, SV)``.

    With ``geometric=True``, ``times`` are progress values ``lambda`` in ``[0, 1]`` and the
    rates are the path derivatives ``dq / dlambda`` and ``d2q / dlambda2``.

    ``accept(QD, QDD)``: whether the caller keeps this pass (``None``: it does). A pass it
    discards (a re-timing round) only serves its rates; the closed form then skips the
    independent Pinocchio verification and the exact singular values of samples far from
    a singularity (``SV`` holds a lower bound there, see :func:`_smallest_singular_values`).
    Every pass the caller keeps is checked in full.
    """
    robot = tracker.robot
    if geometric:
        P, R, v, w, a, alpha = ct.geometry_state(times)
    else:
        P, R, v, w, a, alpha = ct.sample_state(times)
    twist = np.hstack([v, w])
    accel = np.hstack([a, alpha])
    tracker.last_fk = None
    tracker.last_poses = (ct, times, P, R)
    tracker.last_rates = None if geometric else (v, w, a, alpha)
    if tracker.analytic is not None:
        closed = _track_closed_form(tracker, times, q0, P, R, twist, accel, accept)
        if closed is not None:
            return closed
    N, n = times.size, tracker.n
    Q = np.empty((N, n))
    QD = np.empty((N, n))
    QDD = np.empty((N, n))
    SV = np.empty(N)
    max_it = max(tracker.opts.max_iterations, 10)
    q, ok, _, dp, dr, J = tracker.solve(np.array(q0, dtype=float), P[0], R[0], max_it)
    if not ok:
        # The seed is far from the start pose: the robot's IK (with restarts) picks the
        # solution nearest the seed, then Newton polishes it.
        res = robot.ik(pin.SE3(R[0], P[0]), q0, tracker.opts)
        if res.success:
            q, ok, _, dp, dr, J = tracker.solve(np.array(res.q, dtype=float), P[0], R[0],
                                                max_it)
        if not ok:
            raise UnreachableError(
                f'the path start ({_describe_pose(P[0])}) cannot be reached: {res.reason}')
    min_sv = tracker.min_sv
    for k in range(N):
        if k > 0:
            dt = times[k] - times[k - 1]
            guess = Q[k - 1] + QD[k - 1] * dt + 0.5 * QDD[k - 1] * dt * dt
            q, ok, sv, dp, dr, J = tracker.solve(guess, P[k], R[k], max_it)
            if not ok:
                q, ok, sv, dp, dr, J = _subdivide(ct, tracker, times[k - 1], times[k],
                                                  Q[k - 1], max_it, geometric)
            if not ok:
                _sample_checks(robot, Q[:k], QD[:k], times[:k], P[:k])
                _raise_tracking_failure(ct, robot, tracker, times[k], P[k], R[k], Q[k - 1],
                                        sv, dp, dr)
        qd, qdd, sv = tracker.rates(q, J, twist[k], accel[k])
        Q[k], QD[k], QDD[k], SV[k] = q, qd, qdd, sv
        if sv < min_sv:
            _sample_checks(robot, Q[:k + 1], QD[:k + 1], times[:k + 1], P[:k + 1])
            raise _singularity(times[k], P[k], sv, min_sv)
    _sample_checks(robot, Q, QD, times, P)
    return Q, QD, QDD, SV


def _track_closed_form(tracker, times, q0, P, R, twist, accel, accept=None):
    """Solve the samples' IK in closed form, all at once; ``None``: let Newton do it.

    Every branch of every sample is solved (:class:`~cp_ptp_planner.core.ik.AnalyticIK`);
    the path follows the branch nearest ``q0`` at the first sample, with each joint
    unwrapped to the copy nearest its previous sample (no 2*pi jumps). The result must be
    what the sample-by-sample Newton tracking would have found: at every sample the
    followed branch is the candidate nearest the linear prediction from the two samples
    before (no other branch is nearer), every sample is verified by Pinocchio's forward
    kinematics (``ik_options`` tolerances), and the Jacobians are regular enough to solve
    for the rates. Otherwise (a branch ends inside the path: unreachable or a branch
    change; a branch switch; a failed check) this returns ``None`` and the Newton tracker
    runs, which reports such paths. Singularities, position limits and jumps are checked
    exactly as after Newton tracking.
    """
    robot, ik, opts = tracker.robot, tracker.analytic, tracker.opts
    p_tol, r_tol = opts.position_tolerance, opts.orientation_tolerance
    key = (P[0].tobytes(), R[0].tobytes(), np.asarray(q0, dtype=float).tobytes())
    if tracker.start_branch is not None and tracker.start_branch[0] == key:
        first, b = tracker.start_branch[1:]
    else:
        start = ik._one.branches(P[0].tolist(), R[0].tolist(), float(q0[5]))   # (8, 6)
        start, dp, dr = _polished_start(robot, ik, start, P[0], R[0])
        first = nearest_turns(start, q0, robot.lower, robot.upper, robot._revolute)
        inside = np.all((first >= robot.lower) & (first <= robot.upper), axis=1)
        usable = inside & (dp <= p_tol) & (dr <= r_tol)
        if not np.any(usable):
            return None
        b = int(np.argmin(np.where(usable, np.sum((first - q0) ** 2, axis=1), np.inf)))
        tracker.start_branch = (key, first, b)
    Qb, alt = ik.solve_branch(P, R, b, q0[5])
    if not np.all(np.isfinite(Qb)):
        return None
    # Unwrap: every joint to the copy nearest its previous sample.
    steps = _wrap_angle(np.diff(Qb, axis=0))
    Q = first[b] + np.concatenate((np.zeros((1, Qb.shape[1])), np.cumsum(steps, axis=0)))
    if Q.shape[0] > 1:
        # Nearest-candidate rule: no other branch closer to the prediction than ours.
        # Every other branch differs in q1, q5 or q3 by at least the alternative's
        # distance (a lower bound); only where that does not settle it, all branches.
        pred = np.vstack((Q[:1], 2.0 * Q[1:-1] - Q[:-2])) if Q.shape[0] > 2 else Q[:1]
        ours = np.sum((Q[1:] - pred) ** 2, axis=1)
        bound = np.abs(_wrap_angle(alt[1:] - pred[:, [0, 4, 2]]))
        bound = np.fmin.reduce(bound, axis=1) ** 2     # NaN (no other branch): not unsure
        unsure = np.flatnonzero(bound < ours)
        if unsure.size:
            C = ik.solve(P[unsure + 1], R[unsure + 1], q0[5])
            others = np.sum(_wrap_angle(C - pred[unsure, None]) ** 2, axis=2)
            others[:, b] = np.inf
            if np.any(np.nan_to_num(others, nan=np.inf) < ours[unsure, None]):
                return None
    Q, _, dp, dr, (p, _, axes, points) = ik.polish(Q, P, R)
    if dp.max() > p_tol or dr.max() > r_tol:
        return None
    # Jacobians, inverses, qd = J^-1 [v; w], qdd = J^-1 ([a; alpha] - Jdot qd) and the
    # singular-value bounds of every sample: one compiled loop.
    rates = ik.path_rates(p, axes, points, twist, accel)
    if rates is None:                   # exactly singular: the Newton tracking reports it
        return None
    J, J_inv, QD, QDD, bounds = rates
    kept = accept is None or accept(QD, QDD)
    # Smallest singular values, exact near a singularity (what the checks and the
    # slow-down diagnosis compare); a kept pass also gets the exact minimum (reported).
    SV = _smallest_singular_values(J, J_inv, max(_NEAR_SINGULAR * tracker.min_sv, 1e-12),
                                   exact_minimum=kept, bounds=bounds)
    if not np.all(SV > 1e-12):
        return None
    if not kept:
        _singularity_and_sample_checks(robot, tracker, Q, QD, times, P, SV)
        return Q, QD, QDD, SV
    # Independent verification with Pinocchio's forward kinematics (kept for reuse).
    positions, rotations = robot.fk_batch(Q)
    e_p = np.linalg.norm(positions - P, axis=1)
    e_r = rotation_angles(R, rotations)
    if e_p.max() > p_tol or e_r.max() > r_tol:
        return None
    tracker.last_fk = (Q, positions, rotations, e_p, e_r)
    _singularity_and_sample_checks(robot, tracker, Q, QD, times, P, SV)
    return Q, QD, QDD, SV


def _polished_start(robot, ik, start, P, R):
    """Polish the eight closed-form branches of the first sample; return their pose errors.

    Pinocchio's forward kinematics of the (at most eight) branches first: when every one
    is already within the polish tolerance, the polish would take no step (it costs more
    than the FK for so few poses, numpy's per-call overhead); otherwise
    :meth:`~cp_ptp_planner.core.ik.AnalyticIK.polish` as always.

    :returns: ``(branches (8, 6), position errors (8,), orientation errors (8,))``; NaN
        for a branch the pose does not have.
    """
    start = np.asarray(start, dtype=float)
    have = np.flatnonzero(np.all(np.isfinite(start), axis=1))
    dp = np.full(start.shape[0], np.nan)
    dr = np.full(start.shape[0], np.nan)
    if have.size:
        positions, rotations = robot.fk_batch(start[have])
        dp[have] = np.linalg.norm(positions - P, axis=1)
        dr[have] = np.linalg.norm(batched_log3(np.einsum('ji,njk->nik', R, rotations)), axis=1)
        if dp[have].max() > _POLISH_TOL or dr[have].max() > _POLISH_TOL:
            start, _, dp, dr, _ = ik.polish(start, P, R)
    return start, dp, dr


def _singularity_and_sample_checks(robot, tracker, Q, QD, times, P, SV):
    """Raise at the first sample nearer a singularity than allowed, else check all samples.

    The samples before a singular one are checked first, so a limit that is hit earlier is
    the error reported.
    """
    bad = np.flatnonzero(SV < tracker.min_sv)
    if bad.size:
        k = int(bad[0])
        _sample_checks(robot, Q[:k + 1], QD[:k + 1], times[:k + 1], P[:k + 1])
        raise _singularity(times[k], P[k], SV[k], tracker.min_sv)
    _sample_checks(robot, Q, QD, times, P)


def _smallest_singular_values(J, J_inv, threshold=None, exact_minimum=False, bounds=None):
    """Smallest singular value of every square Jacobian in ``J``.

    Exact (eigenvalues of ``J^T J``: half the time of an SVD, exact to ~1e-12 absolute)
    for all samples when ``threshold`` is ``None``. Otherwise only where the lower bound
    ``b = 1 / |J^-1|_F <= sigma_min`` (``|J^-1|_2 <= |J^-1|_F``) is below ``threshold``; the
    other samples get that bound, so every comparison ``SV < x`` with ``x <= threshold``
    gives the exact answer.

    With ``exact_minimum`` the bound is the tighter ``b = |M^2|_F^(-1/4)`` with
    ``M = J^-T J^-1`` (its eigenvalues are ``1 / sigma_i^2``, so ``|M^2|_F^2`` sums
    ``sigma_i^-8``: within ``n^(1/8)`` of ``sigma_min``, about 1.001-1.06 on a UR5 path);
    the sample with the smallest ``b`` is solved exactly, giving ``s``, then every sample
    with ``b < s`` (any other has ``sigma_min >= b >= s``), so ``SV.min()`` is exact.

    :param J: ``(N, n, n)`` Jacobians.
    :param J_inv: ``(N, n, n)`` their inverses.
    :param threshold: see above, or ``None``.
    :param exact_minimum: see above.
    :param bounds: ``(N, 2)``: both bounds when already known (``1 / |J^-1|_F``, then
        ``|M^2|_F^(-1/4)``, :meth:`~cp_ptp_planner.core.ik.AnalyticIK.path_rates`).
    :returns: ``(N,)``.
    """
    if threshold is None:
        SV = np.empty(J.shape[0])
        _exact_singular_values(J, slice(None), SV)
        return SV
    with np.errstate(divide='ignore', invalid='ignore', over='ignore'):
        if bounds is not None:
            SV = bounds[:, 1] if exact_minimum else bounds[:, 0]
            SV = SV.copy()
        elif exact_minimum and J.shape[0]:
            M = np.swapaxes(J_inv, 1, 2) @ J_inv
            M = M @ M
            SV = np.einsum('nij,nij->n', M, M) ** -0.125
        else:
            SV = 1.0 / np.sqrt(np.einsum('nij,nij->n', J_inv, J_inv))
    near = ~(SV >= threshold)
    if exact_minimum and SV.size:
        # Boolean masks instead of index set operations (union1d, setdiff1d sort): the
        # same sorted sample indices.
        near[int(np.argmin(SV))] = True
        done = np.flatnonzero(near)
        _exact_singular_values(J, done, SV)
        near = ~(SV >= SV[done].min() * (1.0 + 1e-9))
        near[done] = False
    exact = np.flatnonzero(near)
    if exact.size:
        _exact_singular_values(J, exact, SV)
    return SV


def first_singular_sample(J, min_sv):
    """Index of the first Jacobian whose smallest singular value is below ``min_sv``.

    Batched and cheap: the lower bound ``1 / |J^-1|_F`` settles every Jacobian it puts at
    or above ``min_sv``; the others get the exact value (:func:`_smallest_singular_values`).
    An exactly singular Jacobian (no inverse) counts as below.

    :param J: ``(N, n, n)`` square Jacobians.
    :param min_sv: the threshold.
    :returns: ``(index, smallest singular value there)``, or ``None`` when none is below.
    """
    if J.shape[0] == 0:
        return None
    try:
        J_inv = np.linalg.inv(J)
    except np.linalg.LinAlgError:
        J_inv = None
    if J_inv is None or not np.all(np.isfinite(J_inv)):
        SV = _smallest_singular_values(J, None)
    else:
        SV = _smallest_singular_values(J, J_inv, min_sv)
    bad = np.flatnonzero(~(SV >= min_sv))
    if not bad.size:
        return None
    return int(bad[0]), float(SV[bad[0]])


def _exact_singular_values(J, rows, SV):
    """``SV[rows]``: the smallest singular values of ``J[rows]`` (from ``J^T J``)."""
    Je = J[rows]
    SV[rows] = np.sqrt(np.maximum(np.linalg.eigvalsh(np.swapaxes(Je, 1, 2) @ Je)[:, 0], 0.0))


def _wrap_angle(x):
    return (x + math.pi) % (2.0 * math.pi) - math.pi


def _singularity(t, P, sv, min_sv):
    return SingularityError(
        f'the path passes too close to a singularity at t={t:.3f} s '
        f'({_describe_pose(P)}): the smallest singular value of the Jacobian is '
        f'{sv:.2e} (< {min_sv:.1e}); move the path away from it '
        '(e.g. keep the wrist off the aligned-axes pose) or use PTP')


def _sample_checks(robot, Q, QD, times, P):
    """Position limits and continuity of all samples, first offending sample first."""
    if Q.shape[0] == 0:
        return
    span = robot.upper - robot.lower
    out = (Q < robot.lower - ENFORCE_RTOL * span) | (Q > robot.upper + ENFORCE_RTOL * span)
    bad_limit = np.flatnonzero(out.any(axis=1))
    bad_limit = int(bad_limit[0]) if bad_limit.size else Q.shape[0]
    bad_jump = Q.shape[0]
    if Q.shape[0] > 1:
        dt = np.diff(times)[:, None]
        jump = np.abs(np.diff(Q, axis=0) - 0.5 * (QD[1:] + QD[:-1]) * dt)
        rows = np.flatnonzero((jump > _FLIP_TOLERANCE).any(axis=1))
        bad_jump = int(rows[0]) + 1 if rows.size else Q.shape[0]
    if bad_limit < Q.shape[0] and bad_limit <= bad_jump:
        _check_position_limits(robot, Q[bad_limit], times[bad_limit], P[bad_limit])
    if bad_jump < Q.shape[0]:
        k = bad_jump
        check_continuity(Q[k - 1], Q[k], QD[k - 1], QD[k], times[k] - times[k - 1],
                         times[k], robot.joint_names)


def check_continuity(q_prev, q, qd_prev, qd, dt, t, joint_names,
                     tolerance=_FLIP_TOLERANCE):
    """Raise when a step between two samples is not explained by the joint velocities.

    The step of every joint must match the trapezoid rule ``(qd_prev + qd) dt / 2`` within
    ``tolerance`` (rad); an IK branch change (elbow flip, a 2*pi turn of a joint) does not.

    :raises BranchFlipError: naming the joint, the time and both amounts.
    """
    expected = 0.5 * (np.asarray(qd) + np.asarray(qd_prev)) * dt
    step = np.asarray(q) - np.asarray(q_prev)
    jump = np.abs(step - expected)
    j = int(np.argmax(jump))
    if jump[j] > tolerance:
        raise BranchFlipError(
            f'the IK solution jumps at t={t:.3f} s: joint {joint_names[j]!r} moves '
            f'{step[j]:+.3f} rad in one sample where its velocity explains '
            f'{expected[j]:+.3f} rad (a change of IK branch); plan the motion as PTP or '
            'change the start configuration')


def _subdivide(ct, tracker, t0, t1, q_prev, max_it, geometric=False):
    """Reach the pose at ``t1`` from ``q_prev`` (pose at ``t0``) in smaller steps."""
    result = (q_prev, False, math.inf, math.inf, math.inf, None)
    for depth in range(1, _MAX_SUBDIVISION + 1):
        steps = 2 ** depth
        ts = np.linspace(t0, t1, steps + 1)[1:]
        P, R = (ct.geometry_state(ts) if geometric else ct.sample_state(ts))[:2]
        q = q_prev
        for i in range(steps):
            result = tracker.solve(q, P[i], R[i], max_it)
            if not result[1]:
                break
            q = result[0]
        else:
            return result
    return result


def _check_position_limits(robot, q, t, P):
    lo, hi = robot.lower, robot.upper
    span = hi - lo
    below = q < lo - ENFORCE_RTOL * span
    above = q > hi + ENFORCE_RTOL * span
    if np.any(below | above):
        j = int(np.flatnonzero(below | above)[0])
        side, limit = ('lower', lo[j]) if below[j] else ('upper', hi[j])
        raise JointLimitError(
            f'joint {robot.joint_names[j]!r} (index {j}) would reach {q[j]:.4f} rad at '
            f't={t:.3f} s ({_describe_pose(P)}), beyond its {side} limit {limit:.4f}; '
            'no timing can fix this: change the path or the start configuration')


def _raise_tracking_failure(ct, robot, tracker, t, P, R, q_prev, sv, dp, dr):
    res = robot.ik(pin.SE3(R, P), q_prev, tracker.opts)
    if not res.success:
        raise UnreachableError(
            f'the path leaves the reachable workspace at t={t:.3f} s ({_describe_pose(P)}): '
            f'{res.reason}')
    if sv < tracker.min_sv:
        raise SingularityError(
            f'the path runs into a singularity at t={t:.3f} s ({_describe_pose(P)}): the '
            f'smallest singular value of the Jacobian is {sv:.2e}; move the path away from it '
            'or use PTP')
    raise BranchFlipError(
        f'the IK solution cannot follow the path continuously at t={t:.3f} s '
        f'({_describe_pose(P)}): the pose is reachable only on another IK branch (remaining '
        f'error {dp:.2e} m, {dr:.2e} rad); plan it as PTP or change the start configuration')


_BIG = 1e12
#: A constraint row ``|a u + b x| <= c`` with ``|a|`` below this bounds ``x`` alone.
_ALPHA_EPS = 1e-14


def _controllable(d2, xv, alpha, beta, c, active):
    """Backward pass of :func:`time_optimal_progress`: the largest controllable ``x_i``.

    Interval ``i`` (``x_{i+1} = x_i + d2_i u_i``) admits ``(u, x)`` with
    ``L_k(x) <= u <= U_j(x)`` for every row (``U_j = (c_j - beta_j x) / alpha_j``,
    ``L_k = -(c_k + beta_k x) / alpha_k``), ``0 <= x <= xv_i``, ``x + d2 u >= 0`` and
    ``x + d2 u <= hi_{i+1}``. ``hi_i`` is the largest such ``x``: a two-variable linear
    programme. Its feasible ``x`` are those where every upper bound is above every lower
    bound; each difference ``U_j - L_k`` is linear in ``x`` and not negative at ``x = 0``
    (``c >= 0``; ``u = x = 0`` is always feasible), so it holds up to its root when it
    falls, and ``hi_i`` is the smallest of those roots and the bounds on ``x``. Only the
    bounds paired with ``x + d2 u <= hi_{i+1}`` depend on the interval after; the others
    are worked out for all intervals at once.

    :param d2: ``(N - 1,)`` ``2 dlambda``.
    :param xv: ``(N,)`` the velocity bounds on ``x``.
    :param alpha: ``(N - 1, m)`` ``|a|`` of every row.
    :param beta: ``(N - 1, m)`` ``sign(a) b``.
    :param c: ``(N - 1, m)`` the rows' bounds (>= 0).
    :param active: ``(N - 1, m)`` ``alpha > _ALPHA_EPS`` (the rows bounding ``u``).
    :returns: ``(N,)`` ``hi`` (0 at the last point).
    """
    n_pts = xv.size
    # Rows first (m, N - 1): numpy is several times faster on long inner loops.
    alpha, beta, c, active = alpha.T, beta.T, c.T, active.T
    safe = np.where(active, alpha, 1.0)
    with np.errstate(divide='ignore', invalid='ignore', over='ignore'):
        # Rows without u: |b| x <= c.
        cap = c / np.where(active, 0.0, np.abs(beta))
        x_fix = np.minimum(xv[:-1], np.min(cap, axis=0, where=~active, initial=np.inf))
        uc = np.where(active, c / safe, np.inf)
        us = np.where(active, beta / safe, 0.0)
        # U_j - L_k = (uc_j + uc_k) - x (us_j - us_k) >= 0 up to x = 1 / r with
        # r = (us_j - us_k) / (uc_j + uc_k) where positive (uc_j + uc_k > 0; inf for a
        # row without u: r = 0). Also U_j against x + d2 u >= 0 (L = -x / d2):
        # uc_j - x (us_j - 1 / d2).
        # (fmax ignores the 0 / 0 of two rows with c = 0 and the same slope: no bound.)
        r = np.fmax.reduce((us[:, None, :] - us[None, :, :])
                           / (uc[:, None, :] + uc[None, :, :]), axis=(0, 1))
        r = np.fmax(r, np.fmax.reduce((us - 1.0 / d2) / uc, axis=0))
        x_fix = np.minimum(x_fix, np.where(r > 0.0, 1.0 / r, np.inf))
        # x + d2 u <= h against L_k: x <= (h + d2 uc_k) / (1 - d2 us_k) where that falls.
        den = 1.0 - d2 * us
        num = d2 * uc
        use = active & (den > 0.0)
    num = np.where(use, num, np.inf).T
    den = np.where(use, den, 1.0).T
    hi = [0.0] * n_pts
    h = 0.0
    for i, x_i, num_i, den_i in zip(range(n_pts - 2, -1, -1), x_fix[::-1].tolist(),
                                    num[::-1].tolist(), den[::-1].tolist()):
        h = max(min(x_i, min([(h + nk) / dk for nk, dk in zip(num_i, den_i)])), 0.0)
        hi[i] = h
    return np.array(hi)


def time_optimal_progress(grid, dq, ddq, v_max, a_max, rate_max=math.inf,
                          accel_max=math.inf, x_start=0.0, dq_end=None, ddq_end=None):
    """Time-optimal ``x = lambda_dot^2`` on a grid: reachability analysis (TOPP-RA).

    The joint path ``q(lambda)`` is given by its derivatives at the grid points. With
    ``u = lambda_ddot`` constant per interval, ``x_{i+1} = x_i + 2 dlambda u_i``, and
    ``|dq_j| sqrt(x) <= v_max_j``, ``|dq_j u + ddq_j x| <= a_max_j``, ``sqrt(x) <= rate_max``,
    ``|u| <= accel_max`` at both ends of every interval (TOPP-RA's interpolation scheme).
    A backward pass computes the largest controllable ``x_i`` (a two-variable linear
    programme per interval, solved exactly: :func:`_controllable`), a forward pass takes
    the largest admissible ``u_i`` from rest to rest.

    :param grid: ``(N,)`` increasing progress values from 0 to 1.
    :param dq: ``(N, n)`` ``dq / dlambda``.
    :param ddq: ``(N, n)`` ``d2q / dlambda2``.
    :param v_max: ``(n,)`` joint velocity limits.
    :param a_max: ``(n,)`` joint acceleration limits.
    :param rate_max: largest ``lambda_dot`` (Cartesian velocity limits).
    :param accel_max: largest ``|lambda_ddot|`` (Cartesian acceleration limits).
    :param x_start: ``x`` at the first grid point (a path entered in motion; 0: from rest).
        The forward pass starts there; when it lies above what the constraints allow, the
        first interval brakes down to the largest controllable value.
    :param dq_end: ``(N, n)`` ``dq / dlambda`` as the interval before each grid point sees
        it (row ``i``: the limit from the left at ``grid[i]``; row 0 unused), where the
        path's derivatives jump (a spline's knots); ``None``: ``dq``.
    :param ddq_end: the same for ``d2q / dlambda2`` (``None``: ``ddq``). The end
        constraints of an interval use these, its start constraints ``dq``, ``ddq``.
    :returns: ``(N,)`` array ``x`` (``x_start`` first, 0 last).
    :raises InfeasibleTimingError: when no parametrisation exists (numerically).
    """
    dq = np.asarray(dq, dtype=float)
    ddq = np.asarray(ddq, dtype=float)
    dq_end = dq if dq_end is None else np.asarray(dq_end, dtype=float)
    ddq_end = ddq if ddq_end is None else np.asarray(ddq_end, dtype=float)
    if dq_end.shape != dq.shape or ddq_end.shape != ddq.shape:
        raise InvalidInputError(f'dq_end and ddq_end must have the shape {dq.shape} of dq, '
                                f'got {dq_end.shape} and {ddq_end.shape}')
    n_pts, n = dq.shape
    dlam = np.diff(grid)
    absdq = np.maximum(np.abs(dq), np.abs(dq_end))
    moving = absdq > 1e-12
    ratio = v_max / np.where(moving, absdq, 1.0)
    xv = np.min(np.where(moving, np.minimum(ratio, math.sqrt(_BIG)) ** 2, _BIG), axis=1)
    xv = np.minimum(xv, min(rate_max, math.sqrt(_BIG)) ** 2)
    u_lim = min(accel_max, _BIG)
    # Every constraint is |a u + b x| <= c, at both ends of every interval (TOPP-RA's
    # interpolation scheme: at (u_i, x_i) and at (u_i, x_i + 2 dlambda u_i)): columns
    # 0..n of interval i are its start (the joints, then |u| <= u_lim), n+1.. its end.
    d2_all = 2.0 * dlam
    ones = np.ones((n_pts, 1))
    A = np.hstack([dq, ones])
    B = np.hstack([ddq, 0.0 * ones])
    A_end = np.hstack([dq_end, ones])
    B_end = np.hstack([ddq_end, 0.0 * ones])
    C = np.hstack([np.broadcast_to(a_max, (n_pts, n)), u_lim * ones])
    a = np.hstack([A[:-1], A_end[1:] + d2_all[:, None] * B_end[1:]])
    b = np.hstack([B[:-1], B_end[1:]])
    c = np.hstack([C[:-1], C[1:]])
    # Written as bounds on u: u <= (c - beta x) / alpha and u >= -(c + beta x) / alpha
    # (alpha = |a|, beta = sign(a) b); a row with alpha ~ 0 bounds x alone (x <= c / |b|).
    alpha = np.abs(a)
    beta = np.where(a < 0.0, -b, b)
    active = alpha > _ALPHA_EPS
    hi = _controllable(d2_all, xv, alpha, beta, c, active)
    x = np.zeros(n_pts)
    x[0] = max(float(x_start), 0.0)
    # Forward pass: the largest u_i the constraints of interval i and x_{i+1} <= hi[i+1]
    # admit (in plain floats: a handful of values per interval).
    # (Rows without u: c = inf, b = 0, a = 1 bound nothing.)
    c_l = np.where(active, c, np.inf).tolist()
    b_l = np.where(active, beta, 0.0).tolist()
    a_l = np.where(active, alpha, 1.0).tolist()
    hi_l, d2_l = hi.tolist(), d2_all.tolist()
    xi = float(x[0])
    out = [xi]
    for i in range(n_pts - 1):
        d2, rows = d2_l[i], tuple(zip(c_l[i], b_l[i], a_l[i]))
        u_hi = min(min([(ci - bi * xi) / ai for ci, bi, ai in rows]),
                   (hi_l[i + 1] - xi) / d2, u_lim)
        u_lo = max(max([-((ci + bi * xi) / ai) for ci, bi, ai in rows]), -xi / d2)
        xi = min(max(xi + d2 * max(u_hi, u_lo), 0.0), hi_l[i + 1])
        out.append(xi)
    x = np.array(out)
    x[-1] = 0.0
    if n_pts > 2 and np.any(np.sqrt(x[:-1]) + np.sqrt(x[1:]) <= 0.0):
        raise InfeasibleTimingError('time-optimal re-timing found no motion along the path '
                                    '(a point where no joint can move within its limits)')
    return x


def _within(v_max, a_max, bound):
    """``accept(QD, QDD)`` for :func:`_track`: all rates within ``bound`` times the limits."""
    def accept(QD, QDD):
        rv, ra = _ratios(QD, QDD, v_max, a_max)[:2]
        return rv <= bound and ra <= bound
    return accept


def _ratios(QD, QDD, v_max, a_max):
    rv = np.abs(QD) / v_max
    ra = np.abs(QDD) / a_max
    return float(rv.max()), float(ra.max()), rv, ra


def _positive_vector(value, default, n, what):
    arr = np.asarray(default if value is None else value, dtype=float)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,) or not np.all(np.isfinite(arr)) or np.any(arr <= 0.0):
        raise InvalidInputError(f'{what} must be {n} positive finite values (or one), '
                                f'got {value!r}')
    return arr


def to_joint_trajectory(ct, robot, seed_q, rate, *, ik_options=None, max_slowdown=20.0,
                        max_velocity=None, max_acceleration=None,
                        min_singular_value=MIN_SINGULAR_VALUE, retiming='limits'):
    """Solve the IK of a Cartesian trajectory at every sample, slowed to the joint limits.

    :param ct: a :class:`~cp_ptp_planner.core.cartesian.CartesianTrajectory`.
    :param robot: a :class:`~cp_ptp_planner.core.kinematics.RobotModel`.
    :param seed_q: ``(n,)`` current configuration; the IK of the start pose begins here.
    :param rate: sampling rate in Hz (> 0).
    :param ik_options: :class:`~cp_ptp_planner.core.kinematics.IKOptions`: success
        tolerances, iterations (``max_iterations``), and the options of the reachability
        diagnosis.
    :param max_slowdown: largest accepted slow-down factor (duration ratio).
    :param max_velocity: ``(n,)`` or scalar joint velocity limits; default the robot's.
    :param max_acceleration: ``(n,)`` or scalar; default the robot's.
    :param min_singular_value: smallest accepted singular value of the Jacobian.
    :param retiming: ``'limits'`` (default: re-plan the profile with scaled Cartesian
        limits, uniform scaling as fallback), ``'uniform'`` (uniform time scaling only) or
        ``'optimal'`` (time-optimal progress under joint and Cartesian limits).
    :returns: a :class:`JointPathResult` (single sample for a zero motion).
    :raises JointLimitError: a sample outside a joint's position limits.
    :raises SingularityError: the path passes too close to a singularity.
    :raises UnreachableError: a pose of the path cannot be reached.
    :raises BranchFlipError: the IK solution cannot follow the path on one branch.
    :raises InfeasibleTimingError: more than ``max_slowdown`` would be needed.
    :raises InvalidInputError: malformed arguments.
    """
    n = robot.n_joints
    q0 = np.asarray(seed_q, dtype=float)
    if q0.shape != (n,) or not np.all(np.isfinite(q0)):
        raise InvalidInputError(f'seed_q must be {n} finite values (joints '
                                f'{robot.joint_names}), got {seed_q!r}')
    try:
        rate = float(rate)
    except (TypeError, ValueError):
        raise InvalidInputError(f'rate must be a number in Hz, got {rate!r}') from None
    if not math.isfinite(rate) or rate <= 0.0:
        raise InvalidInputError(f'rate must be a positive number in Hz, got {rate}')
    if not (math.isfinite(float(max_slowdown)) and max_slowdown >= 1.0):
        raise InvalidInputError(f'max_slowdown must be >= 1, got {max_slowdown}')
    if retiming not in RETIMING_MODES:
        raise InvalidInputError(
            f'retiming must be one of {", ".join(RETIMING_MODES)}, got {retiming!r}')
    v_max = _positive_vector(max_velocity, robot.max_velocity, n, 'max_velocity')
    a_max = _positive_vector(max_acceleration, robot.max_acceleration, n, 'max_acceleration')
    opts = ik_options if ik_options is not None else IKOptions()
    if not isinstance(opts, IKOptions):
        raise InvalidInputError(f'ik_options must be an IKOptions, got {opts!r}')
    tracker = _Tracker(robot, float(min_singular_value), opts)
    base_duration = ct.duration
    bound = 1.0 + ENFORCE_RTOL

    current = ct
    v_scale = a_scale = 1.0
    used = 'none'
    rounds = 0
    mode = retiming
    limit_rounds = 0
    while True:
        rounds += 1
        times = _sample_times(current.duration, rate)
        Q, QD, QDD, SV = _track(current, tracker, times, q0, accept=_within(v_max, a_max, bound))
        rv, ra, rv_all, ra_all = _ratios(QD, QDD, v_max, a_max)
        if rv <= bound and ra <= bound:
            break
        needed = max(rv, math.sqrt(ra))
        slowdown = current.duration / base_duration if base_duration > 0 else 1.0
        if needed * slowdown > max_slowdown or rounds > _RETIME_ROUNDS + _UNIFORM_ROUNDS:
            _raise_too_slow(robot, times, base_duration, rv_all, ra_all, SV, v_max, a_max,
                            needed * slowdown, max_slowdown, tracker.min_sv)
        if mode == 'optimal':
            current = _optimal(ct, tracker, q0, times.size, v_max, a_max)
            used = 'optimal'
            mode = 'uniform'
            continue
        if mode == 'limits' and limit_rounds < _RETIME_ROUNDS:
            limit_rounds += 1
            used = 'limits'
            margin = 1.0 + 1e-3     # the peaks move between samples after re-timing
            # Velocity excess: lower the velocity limits only. Acceleration excess: the
            # accelerations hold terms in s_ddot (scale with the acceleration limits) and
            # in s_dot^2 (with the velocity limits squared): lower the acceleration limits
            # by the excess and the velocity limits by its square root.
            v_scale /= max(rv, math.sqrt(ra), 1.0) * margin
            if ra > bound:
                a_scale /= ra * margin
            current = ct.retimed(v_scale, a_scale)
        else:
            mode = 'uniform'
            used = 'uniform' if used in ('none', 'uniform') else used.split('+')[0] + '+uniform'
            current = current.time_scaled(needed * (1.0 + 1e-3))
    last = tracker.last_poses
    same_poses = last is not None and last[0] is current and last[1] is times
    fk = tracker.last_fk if tracker.last_fk is not None and tracker.last_fk[0] is Q else None
    sample_poses = None
    if fk is not None and same_poses:
        # The closed form's verification measured these samples against these poses.
        e_p, e_r = fk[3:]
        if tracker.last_rates is not None:
            sample_poses = (current, times) + fk[:3] + (tuple(last[2:]) + tracker.last_rates,)
    else:
        positions, rotations = fk[1:3] if fk is not None else robot.fk_batch(Q)
        P_ideal, R_ideal = last[2:] if same_poses else current.sample_arrays(times)
        e_p = np.linalg.norm(positions - P_ideal, axis=1)
        e_r = rotation_angles(R_ideal, rotations)
    dev_p, dev_r = float(e_p.max()), float(e_r.max())
    slowdown = current.duration / base_duration if base_duration > 0 else 1.0
    return JointPathResult(times=times, positions=Q, velocities=QD, accelerations=QDD,
                           slowdown_factor=float(max(slowdown, 1.0)), cartesian=current,
                           max_path_deviation=dev_p, max_orientation_deviation=dev_r,
                           min_singular_value=float(SV.min()),
                           singularity_threshold=tracker.min_sv, velocity_ratio=rv,
                           acceleration_ratio=ra, rounds=rounds, retiming=used,
                           joint_names=list(robot.joint_names), sample_poses=sample_poses)


def _optimal(ct, tracker, q0, samples, v_max, a_max):
    """Re-time ``ct`` time-optimally under the joint and the Cartesian limits.

    The geometric path is the one of :meth:`CartesianTrajectory.geometry_state`
    (translation and rotation proportional); its joint derivatives come from the IK on a
    grid of one point per sample (100 to 500). That pass only shapes the timing (the
    re-timed trajectory is solved and checked in full afterwards), so the closed form
    treats it as a discarded pass: no Pinocchio re-verification, exact singular values
    only near a singularity; its limit, continuity and singularity checks still run.
    """
    grid = np.linspace(0.0, 1.0, int(min(max(samples, 100), 500)) + 1)
    # The path's inner knots (a spline's segment ends, where its curvature and so the
    # joint accelerations jump) become grid points, each also evaluated just before it:
    # the interval ending there is constrained with its own side's derivatives.
    L = ct.path.length
    knots = np.asarray(ct.path.knots, dtype=float)[1:-1] / L if L > 0.0 else np.zeros(0)
    knots = knots[(knots > _KNOT_GAP) & (knots < 1.0 - _KNOT_GAP)]
    if knots.size:
        near = np.abs(grid[:, None] - knots[None, :]).min(axis=1) < _KNOT_GAP
        grid = np.union1d(grid[~near], knots)
    left = np.searchsorted(grid, knots)                  # indices of the knots in grid
    lam = np.insert(grid, left, knots - _KNOT_SIDE)      # each knot preceded by knot-
    Q, dQ, ddQ, _ = _track(ct, tracker, lam, q0, geometric=True,
                           accept=lambda QD, QDD: False)
    at = left + np.arange(knots.size)                    # the knot- rows of lam
    keep = np.ones(lam.size, dtype=bool)
    keep[at] = False
    dQ_end, ddQ_end = dQ[keep].copy(), ddQ[keep].copy()
    dQ_end[left], ddQ_end[left] = dQ[at], ddQ[at]
    rate_max, accel_max = ct.progress_limits()
    x = time_optimal_progress(grid, dQ[keep], ddQ[keep], v_max, a_max, rate_max, accel_max,
                              dq_end=dQ_end, ddq_end=ddQ_end)
    return ct.with_timing(TabulatedTiming(grid, x))


def _raise_too_slow(robot, times, base_duration, rv_all, ra_all, SV, v_max, a_max, needed, allowed,
                    min_sv):
    k, j = np.unravel_index(np.argmax(np.maximum(rv_all, np.sqrt(ra_all))), rv_all.shape)
    what = ('velocity', rv_all[k, j] * v_max[j], v_max[j], 'rad/s') \
        if rv_all[k, j] >= math.sqrt(ra_all[k, j]) else \
        ('acceleration', ra_all[k, j] * a_max[j], a_max[j], 'rad/s^2')
    where = (f'joint {robot.joint_names[j]!r} needs {what[1]:.3g} {what[3]} at '
             f't={times[k]:.3f} s (limit {what[2]:.3g} {what[3]})')
    if SV[k] < _NEAR_SINGULAR * min_sv:
        raise SingularityError(
            f'the path passes near a singularity (smallest singular value {SV[k]:.2e} at '
            f't={times[k]:.3f} s): {where}; it would need a slow-down of {needed:.1f}x '
            f'(allowed {allowed:g}x); move the path away from the singularity or use PTP')
    raise InfeasibleTimingError(
        f'{where}; slowing down by {needed:.1f}x would be needed, more than the allowed '
        f'{allowed:g}x; lower the Cartesian limits or raise max_slowdown',
        minimum_duration=base_duration * needed)
