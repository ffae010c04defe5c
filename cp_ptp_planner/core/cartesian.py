"""Cartesian (CP) motion: the TCP follows a path with a velocity profile along it.

The path parameter ``s`` (metres along the path, :mod:`cp_ptp_planner.core.paths`) follows a
profile of :mod:`cp_ptp_planner.core.profiles` (trapezoid, sine, or the jerk-limited double-S
``'jerk'``, which also needs the jerk limits of :class:`CartesianLimits`) under the Cartesian
velocity and acceleration limits. The orientation moves from start to goal:

- ``orientation='slerp'`` (default): about one fixed axis, ``R(t) = R_0 exp(phi(t) k)``
  with ``log3(R_0^T R_goal) = theta k``; ``phi`` follows its own profile over the rotation
  angle ``theta`` under the angular limits (the angle is the distance; doc/errata.md);
- ``orientation='euler'``: the lecture's method, kept as a selectable mode: the
  roll-pitch-yaw angles (``R = Rz(yaw) Ry(pitch) Rx(roll)``, Pinocchio's ``rpy``) are
  interpolated linearly and the "distance" is the Euclidean norm of their differences.
  This is not a rotation distance and does not rotate about a fixed axis; the angular
  limits then bound the rate of that Euler-angle vector, not the true angular velocity.

Translation and rotation are synchronised as in the lecture: ``t_e = max(t_ep, t_ew)``, the
faster one is stretched to ``t_e`` with ``make_profile(..., duration=t_e, min_ramp_time=...)``
(same acceleration, lower velocity, while its ramps last at least ``min_ramp_time``; the
planner passes its sampling period). A rotation below ``rotation_tolerance`` (and for LIN a
translation below ``translation_tolerance``) is not planned at all: the planner passes its
IK tolerances, so a goal typed to 7 digits does not add a rotation of 1e-8 rad whose
stretched profile would ramp for microseconds. Splines
interpolate the orientations of their points instead: slerp per segment, driven by the arc
length: on segment ``k``, ``R = R_k exp(r_k(sigma))`` with ``sigma`` the fraction of the
segment's arc length covered and ``r_k`` a cubic Hermite in the tangent space of ``R_k``
from 0 to ``log(R_k^T R_{k+1})`` (so it ends exactly on the next key pose). Its end
tangents are the mean of the neighbouring chords per metre (mapped through the inverse
right Jacobian of SO(3)), so the angular velocity is continuous across the points (a plain
slerp per segment makes it jump there, which no timing can bring within joint
acceleration limits); when all keys turn about one axis at a constant rate per metre it
is exactly the slerp. The profile's velocity and acceleration are lowered so that the
angular velocity and acceleration stay within the angular limits (peaks over a dense grid
of 65 points per segment).
"""

from dataclasses import dataclass
import math

import numpy as np
import pinocchio as pin

from cp_ptp_planner.core import path_kernels
from cp_ptp_planner.core.errors import InvalidInputError
from cp_ptp_planner.core.paths import (BezierSplinePath, CirclePath, HermiteSplinePath,
                                       LinePath, ZERO_LENGTH)
from cp_ptp_planner.core.profiles import check_min_ramp_time, make_profile, shape_factor

#: Orientation interpolation of CP motion (parameter ``cartesian.orientation``).
ORIENTATION_MODES = ('slerp', 'euler')
#: Spline kinds of ``plan_spline`` (parameter ``spline.kind``).
SPLINE_KINDS = ('hermite', 'bezier')
#: A rotation smaller than this (rounding noise) counts as none, rad.
ZERO_ANGLE = 1e-12


@dataclass(frozen=True)
class CartesianLimits:
    """Cartesian velocity, acceleration (and optional jerk) limits of the TCP.

    :param max_velocity: linear, m/s, > 0.
    :param max_acceleration: linear, m/s^2, > 0.
    :param max_angular_velocity: rad/s, > 0.
    :param max_angular_acceleration: rad/s^2, > 0.
    :param max_jerk: linear, m/s^3, > 0; needed by profile ``'jerk'`` only.
    :param max_angular_jerk: rad/s^3, > 0; needed by profile ``'jerk'`` only.
    :raises InvalidInputError: a value that is not a positive finite number.
    """

    max_velocity: float
    max_acceleration: float
    max_angular_velocity: float
    max_angular_acceleration: float
    max_jerk: float = None
    max_angular_jerk: float = None

    def __post_init__(self):
        units = {'max_velocity': 'm/s', 'max_acceleration': 'm/s^2',
                 'max_angular_velocity': 'rad/s', 'max_angular_acceleration': 'rad/s^2',
                 'max_jerk': 'm/s^3', 'max_angular_jerk': 'rad/s^3'}
        for name, unit in units.items():
            value = getattr(self, name)
            if value is None and name in ('max_jerk', 'max_angular_jerk'):
                continue
            try:
                number = float(value)
            except (TypeError, ValueError):
                raise InvalidInputError(
                    f'CartesianLimits.{name} must be a number ({unit}), got {value!r}') \
                    from None
            if not math.isfinite(number) or number <= 0.0:
                raise InvalidInputError(
                    f'CartesianLimits.{name} is {value!r}; it must be a positive finite '
                    f'number ({unit})')
            object.__setattr__(self, name, number)

    def scaled(self, velocity_scale, acceleration_scale):
        """Limits with the velocities times ``velocity_scale``, accelerations likewise.

        The jerks are scaled by ``acceleration_scale ** 1.5``: a uniform slow-down by ``k``
        scales velocities by ``1 / k``, accelerations by ``1 / k^2`` and jerks by ``1 / k^3``.
        """
        jerk_scale = acceleration_scale * math.sqrt(acceleration_scale)
        return CartesianLimits(self.max_velocity * velocity_scale,
                               self.max_acceleration * acceleration_scale,
                               self.max_angular_velocity * velocity_scale,
                               self.max_angular_acceleration * acceleration_scale,
                               None if self.max_jerk is None else self.max_jerk * jerk_scale,
                               None if self.max_angular_jerk is None
                               else self.max_angular_jerk * jerk_scale)


def _check_pose(pose, what):
    if not isinstance(pose, pin.SE3):
        raise InvalidInputError(f'{what} must be a pinocchio.SE3, got {type(pose).__name__}')
    R, p = pose.rotation, pose.translation
    if not (np.all(np.isfinite(R)) and np.all(np.isfinite(p))):
        raise InvalidInputError(f'{what} contains NaN or Inf')
    if np.abs(R.T @ R - np.eye(3)).max() > 1e-6 or np.linalg.det(R) < 0.0:
        raise InvalidInputError(
            f'{what} has a rotation that is not orthonormal with det +1; normalise the '
            'quaternion it came from')
    return pin.SE3(R.copy(), p.copy())


def _tolerance(name, value, unit):
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise InvalidInputError(f'{name} must be a number ({unit}), got {value!r}') from None
    if not math.isfinite(number) or number < 0.0:
        raise InvalidInputError(f'{name} is {value!r}; it must be finite and >= 0 {unit} '
                                '(e.g. the IK tolerance)')
    return number


def _check_choice(value, choices, what):
    if value not in choices:
        raise InvalidInputError(f'unknown {what} {value!r}; use one of {", ".join(choices)}')


def rotation_vector(R):
    """Rotation vector ``theta k`` of ``R`` (``theta`` in ``[0, pi]``), precise near 0.

    Computed from the unit quaternion (``theta = 2 atan2(|v|, w)``), which keeps full
    relative precision for tiny rotations where an ``acos`` of the trace would not.
    """
    quat = pin.Quaternion(np.asarray(R, dtype=float))
    quat.normalize()
    w, vec = quat.w, np.array([quat.x, quat.y, quat.z])
    if w < 0.0:
        w, vec = -w, -vec
    norm = float(np.linalg.norm(vec))
    if norm == 0.0:
        return np.zeros(3)
    return 2.0 * math.atan2(norm, w) * vec / norm


def _exp3_batch(omega):
    """Rodrigues' formula for ``(N, 3)`` rotation vectors, returns ``(N, 3, 3)``.

    ``R = I + s K + c K^2`` with ``K^2 = k k^T - I`` for the unit axis ``k`` (the identity
    below 1e-12 rad): nine entries from the vector, compiled
    (:func:`~cp_ptp_planner.core.path_kernels.exp3_rows`).
    """
    omega = _kernel_rows(omega)
    out = np.empty((omega.shape[0], 9))
    path_kernels.exp3_rows(omega, out)
    return out.reshape(-1, 3, 3)


def _right_jacobian_batch(r):
    """Right Jacobian of SO(3): ``d exp(r) = exp(r) [Jr(r) dr]_x``, for ``(N, 3)`` rows.

    ``Jr = I - c1 K + c2 K^2`` with ``K = [r]_x`` and ``K^2 = r r^T - |r|^2 I`` (``c1``,
    ``c2`` from their series below 1e-6 rad), compiled
    (:func:`~cp_ptp_planner.core.path_kernels.right_jacobian_rows`).
    """
    r = _kernel_rows(r)
    out = np.empty((r.shape[0], 9))
    path_kernels.right_jacobian_rows(r, out)
    return out.reshape(-1, 3, 3)


def _kernel_rows(x):
    """``x`` as a writable C-contiguous ``(N, 3)`` float array (a copy only when needed)."""
    x = np.asarray(x, dtype=float).reshape(-1, 3)
    if x.flags.c_contiguous and x.flags.writeable:
        return x
    return np.array(x, order='C')


def _right_jacobian_inverse(r):
    """Inverse of the right Jacobian of SO(3) at ``r`` (``(3,)``, ``|r| < 2 pi``)."""
    return np.linalg.inv(_right_jacobian_batch(np.asarray(r, dtype=float)[None])[0])


def rpy_to_matrix_batch(rpy):
    """``R = Rz(yaw) Ry(pitch) Rx(roll)`` for ``(N, 3)`` roll-pitch-yaw rows."""
    r, p, y = rpy[:, 0], rpy[:, 1], rpy[:, 2]
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    R = np.empty((rpy.shape[0], 3, 3))
    R[:, 0, 0] = cy * cp
    R[:, 0, 1] = cy * sp * sr - sy * cr
    R[:, 0, 2] = cy * sp * cr + sy * sr
    R[:, 1, 0] = sy * cp
    R[:, 1, 1] = sy * sp * sr + cy * cr
    R[:, 1, 2] = sy * sp * cr - cy * sr
    R[:, 2, 0] = -sp
    R[:, 2, 1] = cp * sr
    R[:, 2, 2] = cp * cr
    return R


def _rpy_rates_to_omega(rpy, rates):
    """World-frame angular velocity of ``Rz(y) Ry(p) Rx(r)`` for roll-pitch-yaw rates."""
    p, y = rpy[:, 1], rpy[:, 2]
    z = np.array([0.0, 0.0, 1.0])
    y_axis = np.stack([-np.sin(y), np.cos(y), np.zeros_like(y)], axis=1)
    x_axis = np.stack([np.cos(y) * np.cos(p), np.sin(y) * np.cos(p), -np.sin(p)], axis=1)
    return rates[:, 2:3] * z + rates[:, 1:2] * y_axis + rates[:, 0:1] * x_axis


class _Timed:
    """A profile under uniform time scaling: ``s_k(t) = s(t / k)``."""

    def __init__(self, profile, factor=1.0):
        self.profile = profile
        self.factor = float(factor)

    @property
    def duration(self):
        return self.profile.duration * self.factor

    def sample(self, t):
        k = self.factor
        t = np.asarray(t, dtype=float)
        tau = t / k
        if k != 1.0:
            # At and after the end the motion is at rest, as the profile is at its own end:
            # (duration k) / k may round to just below the profile's duration.
            tau = np.where(t >= self.duration, np.maximum(tau, self.profile.duration), tau)
        s, v, a = self.profile.sample(tau)
        return np.atleast_1d(s), np.atleast_1d(v) / k, np.atleast_1d(a) / (k * k)


class TabulatedTiming:
    """A progress ``lambda(t)`` from 0 to 1 given by ``lambda_dot^2`` on a grid.

    Between grid points ``lambda_i`` the progress acceleration is constant,
    ``(x_{i+1} - x_i) / (2 (lambda_{i+1} - lambda_i))`` with ``x = lambda_dot^2`` (the
    discretisation of time-optimal path parametrisation, e.g. TOPP-RA), so the interval
    takes ``2 dlambda / (lambda_dot_i + lambda_dot_{i+1})``.

    :param grid: ``(N + 1,)`` increasing, from 0 to 1.
    :param x: ``(N + 1,)`` squared progress rates, >= 0, zero at both ends.
    """

    def __init__(self, grid, x):
        grid = np.asarray(grid, dtype=float)
        x = np.maximum(np.asarray(x, dtype=float), 0.0)
        if grid.ndim != 1 or grid.shape != x.shape or grid.size < 2:
            raise InvalidInputError('grid and x must be 1-D arrays of the same length >= 2')
        if np.any(np.diff(grid) <= 0.0) or not np.all(np.isfinite(x)):
            raise InvalidInputError('grid must increase strictly and x must be finite')
        rate = np.sqrt(x)
        dlam = np.diff(grid)
        denom = rate[:-1] + rate[1:]
        if np.any(denom <= 0.0):
            raise InvalidInputError('the progress rate vanishes on a whole interval')
        self.grid = grid
        self.rate = rate
        self.accel = np.diff(x) / (2.0 * dlam)
        self.knot_times = np.concatenate([[0.0], np.cumsum(2.0 * dlam / denom)])
        self.duration = float(self.knot_times[-1])

    def sample(self, t):
        """Progress, rate and acceleration at ``t`` (clamped; at rest outside)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        tc = np.clip(t, 0.0, self.duration)
        i = np.clip(np.searchsorted(self.knot_times, tc, side='right') - 1, 0,
                    self.grid.size - 2)
        tau = tc - self.knot_times[i]
        u = self.accel[i]
        lam = np.minimum(self.grid[i] + self.rate[i] * tau + 0.5 * u * tau * tau,
                         self.grid[i + 1])
        lamd = np.maximum(self.rate[i] + u * tau, 0.0)
        rest = (t < 0.0) | (t >= self.duration)
        lam = np.where(t >= self.duration, 1.0, np.where(t <= 0.0, 0.0, lam))
        return lam, np.where(rest, 0.0, lamd), np.where(rest, 0.0, u)


class CartesianTrajectory:
    """A timed TCP motion along a path with its orientation; build it with ``plan_*``.

    :ivar kind: ``'lin'``, ``'circ'``, ``'spline-hermite'`` or ``'spline-bezier'``.
    :ivar path: the :class:`~cp_ptp_planner.core.paths.Path` (``s`` in metres).
    :ivar limits: the :class:`CartesianLimits` the profiles were planned with.
    :ivar profile_kind: ``'trapezoid'``, ``'sine'`` or ``'jerk'``.
    :ivar orientation: ``'slerp'``, ``'euler'`` or ``'segments'`` (splines).
    :ivar waypoints: ``(M, 3)`` the given points (start, via or spline points, goal).
    :ivar circle_center: ``(3,)`` for a CIRC, else ``None``.
    :ivar start_pose, goal_pose: the end poses (``pinocchio.SE3``).
    :ivar time_scale: uniform time-scaling factor applied (1.0: as planned).
    :ivar translation_profile, rotation_profile: the profiles before time scaling
        (``rotation_profile`` is ``None`` for splines, whose orientation follows ``s``).
    :ivar min_ramp_time: shortest ramp of a stretched profile, s.
    :ivar rotation_tolerance: a start-to-goal rotation below this is not planned, rad (the
        orientation then stays the start's; ``goal_pose`` is still the requested goal).
    """

    def __init__(self, kind, path, rotations, limits, profile_kind, orientation,
                 time_scale=1.0, timing=None, *, min_ramp_time=0.0,
                 rotation_tolerance=ZERO_ANGLE, _geometry=None):
        self.kind = kind
        # Limit-independent data of the orientation along a spline (segment chords,
        # rotation coefficients, peak rotation rates), shared by re-timed copies.
        self._geometry = _geometry
        self.min_ramp_time = check_min_ramp_time(min_ramp_time)
        self.rotation_tolerance = _tolerance('rotation_tolerance', rotation_tolerance, 'rad')
        self.path = path
        self.limits = limits
        self.profile_kind = profile_kind
        self.orientation = orientation
        self.time_scale = float(time_scale)
        self._rotations = [np.array(R) for R in rotations]
        self._keys = np.array(self._rotations, dtype=float, order='C')
        self._segment_lengths = np.ascontiguousarray(np.diff(path.knots), dtype=float)
        self.waypoints = np.array(path.waypoints)
        self.circle_center = (np.array(path.center) if isinstance(path, CirclePath)
                              else None)
        # The end positions come from the path's cache: a spline's cost an arc-length
        # inversion each, and every re-timed copy shares the path.
        start_position, goal_position = path.end_positions()
        self.start_pose = pin.SE3(self._rotations[0], start_position.copy())
        self.goal_pose = pin.SE3(self._rotations[-1], goal_position.copy())
        if orientation == 'segments':
            self._plan_segments()
        else:
            self._plan_synchronised()
        self._translation = _Timed(self.translation_profile, self.time_scale)
        self._rotation = (_Timed(self.rotation_profile, self.time_scale)
                          if self.rotation_profile is not None else None)
        #: A :class:`TabulatedTiming` of the progress (replaces both profiles), or None.
        self.timing = timing
        self._progress = _Timed(timing, self.time_scale) if timing is not None else None

    # ----------------------------------------------------------------- planning

    def _plan_synchronised(self):
        lim = self.limits
        R0, R1 = self._rotations[0], self._rotations[-1]
        if self.orientation == 'slerp':
            rotvec = rotation_vector(R0.T @ R1)
            self.rotation_distance = float(np.linalg.norm(rotvec))
            if self.rotation_distance < self.rotation_tolerance:
                self.rotation_distance = 0.0
            self._axis_body = (rotvec / self.rotation_distance
                               if self.rotation_distance > 0.0 else np.zeros(3))
            self._axis_world = R0 @ self._axis_body
        else:
            self._rpy0 = np.array(pin.rpy.matrixToRpy(R0))
            self._rpy1 = np.array(pin.rpy.matrixToRpy(R1))
            delta = self._rpy1 - self._rpy0
            self.rotation_distance = float(np.linalg.norm(delta))
            if self.rotation_distance < self.rotation_tolerance:
                self.rotation_distance = 0.0
            self._rpy_dir = (delta / self.rotation_distance if self.rotation_distance > 0.0
                             else np.zeros(3))
        kind = self.profile_kind
        trans = make_profile(kind, self.path.length, lim.max_velocity, lim.max_acceleration,
                             max_jerk=lim.max_jerk)
        rot = make_profile(kind, self.rotation_distance, lim.max_angular_velocity,
                           lim.max_angular_acceleration, max_jerk=lim.max_angular_jerk)
        t_e = max(trans.duration, rot.duration)
        if trans.duration < t_e:
            trans = make_profile(kind, self.path.length, lim.max_velocity,
                                 lim.max_acceleration, duration=t_e,
                                 min_ramp_time=self.min_ramp_time, max_jerk=lim.max_jerk)
        if rot.duration < t_e:
            rot = make_profile(kind, self.rotation_distance, lim.max_angular_velocity,
                               lim.max_angular_acceleration, duration=t_e,
                               min_ramp_time=self.min_ramp_time,
                               max_jerk=lim.max_angular_jerk)
        self.translation_profile = trans
        self.rotation_profile = rot

    def _segment_geometry(self):
        """Chords, rotation coefficients and peak rotation rates of the spline's keys."""
        path = self.path
        lengths = np.diff(path.knots)
        keys = self._rotations
        chords = np.array([rotation_vector(keys[k].T @ keys[k + 1])
                           for k in range(lengths.size)])
        chords[np.linalg.norm(chords, axis=1) < ZERO_ANGLE] = 0.0
        self._seg_angles = np.linalg.norm(chords, axis=1)
        # Tangents (body frame, rad per metre of path) at the key poses: the mean of the
        # neighbouring chords per length; the first and last use their only chord.
        rates = chords / lengths[:, None]
        tangents = np.empty((lengths.size + 1, 3))
        tangents[0], tangents[-1] = rates[0], rates[-1]
        tangents[1:-1] = 0.5 * (rates[:-1] + rates[1:])
        # Cubic Hermite r_k(sigma) in the tangent space of key k: r(0) = 0, r(1) = chord,
        # r'(0) = L_k w_k, r'(1) = L_k Jr(chord)^-1 w_{k+1} (so that the angular velocity
        # is continuous across key k+1).
        coeffs = []
        for k in range(lengths.size):
            m0 = lengths[k] * tangents[k]
            m1 = lengths[k] * (_right_jacobian_inverse(chords[k]) @ tangents[k + 1])
            coeffs.append(np.stack([np.zeros(3), m0, 3.0 * chords[k] - 2.0 * m0 - m1,
                                    -2.0 * chords[k] + m0 + m1]))
        self._rot_coeffs = np.array(coeffs, order='C')                # (K, 4, 3)
        # Path limits so that the angular velocity and acceleration stay within the
        # angular limits: omega = w_s s_dot, alpha = w_s' s_dot^2 + w_s s_ddot, with the
        # peaks of |w_s| and |w_s'| taken over a dense grid (65 per segment); half of the
        # angular acceleration budget for each term.
        grid = np.linspace(0.0, 1.0, 65)
        k_idx = np.repeat(np.arange(lengths.size), grid.size)
        sig = np.tile(grid, lengths.size)
        w_s, dw_s = self._rotation_rates(k_idx, sig)
        peak_w = float(np.linalg.norm(w_s, axis=1).max())
        peak_dw = float(np.linalg.norm(dw_s, axis=1).max())
        return self._seg_angles, self._rot_coeffs, peak_w, peak_dw

    def _plan_segments(self):
        lim = self.limits
        if self._geometry is None:
            self._geometry = self._segment_geometry()
        self._seg_angles, self._rot_coeffs, peak_w, peak_dw = self._geometry
        v_max, a_max = lim.max_velocity, lim.max_acceleration
        if peak_w > 0.0:
            v_max = min(v_max, lim.max_angular_velocity / peak_w)
            a_max = min(a_max, 0.5 * lim.max_angular_acceleration / peak_w)
        if peak_dw > 0.0:
            v_max = min(v_max, math.sqrt(0.5 * lim.max_angular_acceleration / peak_dw))
        # The jerk of s: the path's own limit and, as the leading term of the angular jerk
        # (w_s s'''), the angular jerk limit over the peak rotation rate per metre.
        j_max = lim.max_jerk
        if j_max is not None and lim.max_angular_jerk is not None and peak_w > 0.0:
            j_max = min(j_max, lim.max_angular_jerk / peak_w)
        self.path_velocity_limit = v_max
        self.path_acceleration_limit = a_max
        self.rotation_distance = float(np.sum(self._seg_angles))
        self.translation_profile = make_profile(self.profile_kind, self.path.length, v_max, a_max,
                                                max_jerk=j_max)
        self.rotation_profile = None

    def _rotation_rates(self, k, sigma):
        """Angular velocity per unit arc length (base frame) and its derivative in ``s``."""
        return self._rotation_state(k, sigma)[1:]

    def _rotation_state(self, k, sigma):
        """Rotation ``R``, angular velocity per metre ``w_s`` and ``dw_s / ds`` on segment ``k``.

        With ``R = K_k exp(r(sigma))``, ``dR / dsigma = R [Jr(r) r']_x``, so
        ``w_s = R Jr(r) r' / L_k`` and ``dw_s / ds = R (dJr(r)[r'] r' + Jr(r) r'') / L_k^2``
        (the term ``R [b]_x b`` of the rotating frame is zero); ``dJr[r']``, the directional
        derivative of the right Jacobian, by a central difference (error ~1e-10).
        """
        seg = np.ascontiguousarray(k, dtype=np.int64)
        sigma = np.ascontiguousarray(sigma, dtype=float)
        n = sigma.size
        R, w_s, dw_s = np.empty((n, 9)), np.empty((n, 3)), np.empty((n, 3))
        path_kernels.spline_rotations(seg, sigma, self._rot_coeffs, self._keys,
                                      self._segment_lengths, 1e-5, R, w_s, dw_s)
        return R.reshape(n, 3, 3), w_s, dw_s

    # ----------------------------------------------------------------- timing

    @property
    def duration(self):
        """Motion time in seconds (0 for a zero motion)."""
        if self._progress is not None:
            return self._progress.duration
        return self._translation.duration

    def time_scaled(self, factor):
        """Return the same motion under uniform time scaling (``factor >= 1``: slower).

        Velocities scale by ``1 / factor``, accelerations by ``1 / factor^2`` exactly.

        :param factor: a finite number > 0.
        :returns: a new :class:`CartesianTrajectory`.
        """
        factor = float(factor)
        if not math.isfinite(factor) or factor <= 0.0:
            raise InvalidInputError(f'time scaling factor must be > 0, got {factor}')
        return CartesianTrajectory(self.kind, self.path, self._rotations, self.limits,
                                   self.profile_kind, self.orientation,
                                   self.time_scale * factor, self.timing, **self._options())

    def _options(self):
        """Keyword arguments that a re-planned copy keeps (the same path and keys)."""
        return {'min_ramp_time': self.min_ramp_time,
                'rotation_tolerance': self.rotation_tolerance, '_geometry': self._geometry}

    def progress_limits(self):
        """Largest progress rate and acceleration the Cartesian limits allow.

        The progress ``lambda`` in ``[0, 1]`` moves the translation by ``lambda * length``
        and the rotation by ``lambda * rotation_distance`` (splines: the arc length
        ``lambda * length``, orientation following it).

        :returns: ``(lambda_dot_max, lambda_ddot_max)`` (``inf`` for a zero motion).
        """
        L = self.path.length
        if self.orientation == 'segments':
            return self.path_velocity_limit / L, self.path_acceleration_limit / L
        lim = self.limits
        rates, accs = [math.inf], [math.inf]
        if L > 0.0:
            rates.append(lim.max_velocity / L)
            accs.append(lim.max_acceleration / L)
        if self.rotation_distance > 0.0:
            rates.append(lim.max_angular_velocity / self.rotation_distance)
            accs.append(lim.max_angular_acceleration / self.rotation_distance)
        return min(rates), min(accs)

    def with_timing(self, timing):
        """Return the same path moved by a tabulated progress ``lambda(t)``.

        Translation and rotation then advance proportionally (``s = lambda * length``,
        rotation angle ``lambda * rotation_distance``) instead of by their own profiles.

        :param timing: a :class:`TabulatedTiming`.
        :returns: a new :class:`CartesianTrajectory` (time scale 1).
        """
        return CartesianTrajectory(self.kind, self.path, self._rotations, self.limits,
                                   self.profile_kind, self.orientation, 1.0, timing,
                                   **self._options())

    def retimed(self, max_velocity_scale, max_acceleration_scale):
        """Re-plan the profiles with the limits scaled (velocities and accelerations apart).

        :param max_velocity_scale: factor on both velocity limits, in ``(0, 1]`` to slow.
        :param max_acceleration_scale: factor on both acceleration limits.
        :returns: a new :class:`CartesianTrajectory` (time scale kept).
        """
        for name, value in (('max_velocity_scale', max_velocity_scale),
                            ('max_acceleration_scale', max_acceleration_scale)):
            if not math.isfinite(float(value)) or float(value) <= 0.0:
                raise InvalidInputError(f'{name} must be > 0, got {value}')
        return CartesianTrajectory(self.kind, self.path, self._rotations,
                                   self.limits.scaled(max_velocity_scale,
                                                      max_acceleration_scale),
                                   self.profile_kind, self.orientation, self.time_scale,
                                   **self._options())

    # ----------------------------------------------------------------- sampling

    def path_parameter(self, t):
        """Arc length, path speed and path acceleration ``(s, s_dot, s_ddot)`` at ``t``."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        if self._progress is not None:
            lam, lamd, lamdd = self._progress.sample(t)
            L = self.path.length
            return lam * L, lamd * L, lamdd * L
        return self._translation.sample(t)

    def sample_state(self, t):
        """Full Cartesian state at times ``t`` (vectorised).

        :param t: float or ``(N,)`` seconds, clamped to ``[0, duration]``.
        :returns: ``(P, R, v, w, a, alpha)``: positions ``(N, 3)``, rotations
            ``(N, 3, 3)``, linear velocity, angular velocity (base frame), linear and
            angular acceleration, each ``(N, 3)``.
        """
        t = np.atleast_1d(np.asarray(t, dtype=float))
        if self._progress is not None:
            return self.geometry_state(*self._progress.sample(t))
        s, sd, sdd = self._translation.sample(t)
        if self._rotation is not None:
            phi, phid, phidd = self._rotation.sample(t)
        else:
            phi = phid = phidd = None
        return self._state(s, sd, sdd, phi, phid, phidd)

    def geometry_state(self, lam, lamd=None, lamdd=None):
        """State at progress ``lam`` in ``[0, 1]`` moving at ``lamd``, ``lamdd``.

        With the defaults (``lamd = 1``, ``lamdd = 0``) the velocities are the path
        derivatives ``dX / dlambda`` and the accelerations ``d2X / dlambda2``.

        :returns: ``(P, R, v, w, a, alpha)`` as :meth:`sample_state`.
        """
        lam = np.clip(np.atleast_1d(np.asarray(lam, dtype=float)), 0.0, 1.0)
        lamd = np.ones_like(lam) if lamd is None else np.atleast_1d(lamd)
        lamdd = np.zeros_like(lam) if lamdd is None else np.atleast_1d(lamdd)
        L, th = self.path.length, self.rotation_distance
        return self._state(lam * L, lamd * L, lamdd * L, lam * th, lamd * th, lamdd * th)

    def _state(self, s, sd, sdd, phi, phid, phidd):
        P, T, K = self.path.derivatives(s)
        v = T * sd[:, None]
        a = T * sdd[:, None] + K * (sd * sd)[:, None]
        if self.orientation == 'segments':
            R, w, alpha = self._segment_orientation(s, sd, sdd)
        elif self.orientation == 'slerp':
            R0 = self._rotations[0]
            R = R0 @ _exp3_batch(phi[:, None] * self._axis_body)
            w = phid[:, None] * self._axis_world
            alpha = phidd[:, None] * self._axis_world
        else:
            R, w, alpha = self._euler_orientation(phi, phid, phidd)
        return P, R, v, w, a, alpha

    def _segment_orientation(self, s, sd, sdd):
        k, frac = self.path.segment_at(s)
        R, w_s, dw_s = self._rotation_state(k, frac)
        w = w_s * sd[:, None]
        alpha = dw_s * (sd * sd)[:, None] + w_s * sdd[:, None]
        return R, w, alpha

    def _euler_orientation(self, phi, phid, phidd):
        rpy = self._rpy0 + phi[:, None] * self._rpy_dir
        rates = phid[:, None] * self._rpy_dir
        accs = phidd[:, None] * self._rpy_dir
        R = rpy_to_matrix_batch(rpy)
        w = _rpy_rates_to_omega(rpy, rates)
        # Angular acceleration: d/dt of E(rpy) rates = E(rpy) accs + (dE/dt) rates, the
        # second term by a central difference of E along the motion (smooth in rpy).
        h = 1e-6
        dE_rates = (_rpy_rates_to_omega(rpy + h * rates, rates)
                    - _rpy_rates_to_omega(rpy - h * rates, rates)) / (2.0 * h)
        alpha = _rpy_rates_to_omega(rpy, accs) + dE_rates
        return R, w, alpha

    def sample_arrays(self, t):
        """Positions ``(N, 3)`` and rotations ``(N, 3, 3)`` at times ``t`` (vectorised)."""
        P, R = self.sample_state(t)[:2]
        return P, R

    def sample(self, t):
        """Poses at ``t``: a list of ``pinocchio.SE3`` for an array, one SE3 for a float."""
        P, R = self.sample_arrays(t)
        poses = [pin.SE3(R[i], P[i]) for i in range(P.shape[0])]
        return poses[0] if np.ndim(t) == 0 else poses

    def __repr__(self):
        return (f'CartesianTrajectory({self.kind!r}, length={self.path.length:.4g} m, '
                f'rotation={self.rotation_distance:.4g} rad, duration={self.duration:.4g} s, '
                f'profile={self.profile_kind!r}, orientation={self.orientation!r})')


def _prepare(limits, profile, orientation):
    if not isinstance(limits, CartesianLimits):
        raise InvalidInputError(f'limits must be a CartesianLimits, got {limits!r}')
    if profile == 'jerk':
        if limits.max_jerk is None or limits.max_angular_jerk is None:
            raise InvalidInputError(
                "profile 'jerk' needs jerk limits: CartesianLimits(..., max_jerk=<m/s^3>, "
                'max_angular_jerk=<rad/s^3>)')
    else:
        shape_factor(profile)
    _check_choice(orientation, ORIENTATION_MODES, 'orientation mode')


def plan_lin(start, goal, limits, profile='trapezoid', orientation='slerp', *,
             min_ramp_time=0.0, rotation_tolerance=ZERO_ANGLE,
             translation_tolerance=ZERO_LENGTH):
    """Plan a straight-line TCP motion (LIN) from ``start`` to ``goal``.

    Zero translation (pure rotation) and zero motion (duration 0) are allowed.

    :param start: start pose (``pinocchio.SE3``, tip in the base frame).
    :param goal: goal pose.
    :param limits: :class:`CartesianLimits`.
    :param profile: ``'trapezoid'``, ``'sine'`` or ``'jerk'`` (needs the jerk limits).
    :param orientation: ``'slerp'`` (default) or ``'euler'`` (the lecture's method).
    :param min_ramp_time: shortest ramp of the stretched (translation or rotation) profile,
        s; 0 keeps the full accelerations however short the ramps.
    :param rotation_tolerance: a rotation below this (rad) is not planned: the orientation
        stays the start's.
    :param translation_tolerance: a translation below this (m) is not planned: the
        position stays the start's.
    :returns: a :class:`CartesianTrajectory` of kind ``'lin'``.
    :raises InvalidInputError: malformed poses, limits or options.
    """
    _prepare(limits, profile, orientation)
    start = _check_pose(start, 'LIN start pose')
    goal = _check_pose(goal, 'LIN goal pose')
    path = LinePath(start.translation, goal.translation,
                    zero_length=max(_tolerance('translation_tolerance',
                                               translation_tolerance, 'm'), ZERO_LENGTH))
    return CartesianTrajectory('lin', path, [start.rotation, goal.rotation], limits, profile,
                               orientation, min_ramp_time=min_ramp_time,
                               rotation_tolerance=rotation_tolerance)


def plan_circ(start, via, goal, limits, profile='trapezoid', orientation='slerp', *,
              min_ramp_time=0.0, rotation_tolerance=ZERO_ANGLE):
    """Plan a circular TCP motion (CIRC) from ``start`` through ``via`` to ``goal``.

    :param start: start pose (``pinocchio.SE3``).
    :param via: ``(3,)`` position the arc passes through (its orientation is not used).
    :param goal: goal pose.
    :param limits: :class:`CartesianLimits`.
    :param profile: ``'trapezoid'``, ``'sine'`` or ``'jerk'`` (needs the jerk limits).
    :param orientation: ``'slerp'`` or ``'euler'``, start to goal as for LIN.
    :param min_ramp_time: shortest ramp of the stretched profile, s (as for LIN).
    :param rotation_tolerance: a rotation below this (rad) is not planned (as for LIN).
    :returns: a :class:`CartesianTrajectory` of kind ``'circ'``.
    :raises DegenerateGeometryError: coincident or collinear points.
    :raises InvalidInputError: malformed input.
    """
    _prepare(limits, profile, orientation)
    start = _check_pose(start, 'CIRC start pose')
    goal = _check_pose(goal, 'CIRC goal pose')
    if isinstance(via, pin.SE3):
        via = via.translation
    path = CirclePath(start.translation, np.asarray(via, dtype=float), goal.translation)
    return CartesianTrajectory('circ', path, [start.rotation, goal.rotation], limits,
                               profile, orientation, min_ramp_time=min_ramp_time,
                               rotation_tolerance=rotation_tolerance)


def plan_spline(poses, limits, kind='hermite', tau=1.0, profile='trapezoid', tangents=None):
    """Plan a spline TCP motion through ``poses`` (positions and orientations).

    :param poses: list of ``pinocchio.SE3`` (at least 2; consecutive positions distinct).
    :param limits: :class:`CartesianLimits`.
    :param kind: ``'hermite'`` (piecewise cubic, ``tangents`` or estimated) or ``'bezier'``
        (tangent-continuous Bezier chain with ``tau``).
    :param tau: Bezier tangent scale (> 0); ignored for Hermite.
    :param profile: ``'trapezoid'``, ``'sine'`` or ``'jerk'`` along the total arc length.
    :param tangents: optional ``(n, 3)`` Hermite tangents ``dp/du`` per point.
    :returns: a :class:`CartesianTrajectory` of kind ``'spline-hermite'`` or
        ``'spline-bezier'``; the orientation is slerped per segment, driven by the arc
        length.
    :raises DegenerateGeometryError: duplicate consecutive points, zero tangents, cusps.
    :raises InvalidInputError: malformed input.
    """
    _prepare(limits, profile, 'slerp')
    _check_choice(kind, SPLINE_KINDS, 'spline kind')
    if isinstance(poses, pin.SE3) or len(poses) < 2:
        raise InvalidInputError('a spline needs a list of at least 2 poses')
    checked = [_check_pose(p, f'spline pose {i}') for i, p in enumerate(poses)]
    points = np.array([p.translation for p in checked])
    if kind == 'hermite':
        if tangents is not None and not np.all(np.isfinite(np.asarray(tangents, float))):
            raise InvalidInputError('spline tangents contain NaN or Inf')
        path = HermiteSplinePath(points, tangents)
    else:
        path = BezierSplinePath(points, tau)
    return CartesianTrajectory('spline-' + kind, path, [p.rotation for p in checked], limits,
                               profile, 'segments')
