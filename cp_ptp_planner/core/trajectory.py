"""The common joint-trajectory protocol and a sampled (knot-based) implementation.

Everything that moves the robot (a PTP plan, a CP plan mapped to joint space, a stop or
resume ramp) offers the same two members, so the executor treats them alike:

- ``duration``: seconds;
- ``sample(t) -> (q, qd, qdd)``: ``t`` a float or an ``(N,)`` array, clamped to
  ``[0, duration]``; returns ``(N, n_joints)`` arrays (``(n_joints,)`` for a float ``t``).
"""

from dataclasses import dataclass
import math

import numpy as np

from cp_ptp_planner.core.errors import InvalidInputError
from cp_ptp_planner.core.knot_kernels import hermite_at, hermite_each, quintic_at, \
    quintic_each

#: Relative slack with which planning enforces the joint limits (re-timing, position
#: limits as a share of the joint's range): floating point of the profile formulas.
ENFORCE_RTOL = 1e-9
#: Relative slack of the planner's independent re-check of a finished plan (and of what
#: may be streamed): looser than :data:`ENFORCE_RTOL`, since the check re-samples.
CHECK_RTOL = 1e-6


@dataclass(frozen=True)
class SampledJointTrajectory:
    """A joint trajectory given at knots, interpolated between them.

    Positions are cubic Hermite between knots (using positions and velocities), so the
    interpolant passes every knot with its velocity; velocities are the Hermite derivative;
    accelerations are linear between the knot accelerations (the knot values are the ones
    that were checked against the limits).

    :param times: ``(N,)`` strictly increasing, ``times[0] == 0``.
    :param positions: ``(N, n)``.
    :param velocities: ``(N, n)``.
    :param accelerations: ``(N, n)``.
    """

    times: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    accelerations: np.ndarray

    def __post_init__(self):
        # C-contiguous float arrays: what the kernels of knot_kernels take, made once here
        # rather than at every sample.
        times = np.asarray(self.times, dtype=float)
        arrays = [np.ascontiguousarray(np.atleast_2d(np.asarray(a, dtype=float)))
                  for a in (self.positions, self.velocities, self.accelerations)]
        if times.ndim != 1 or times.size < 1:
            raise InvalidInputError('times must be a non-empty 1-D array')
        for name, a in zip(('positions', 'velocities', 'accelerations'), arrays):
            if a.shape[0] != times.size:
                raise InvalidInputError(
                    f'{name} has {a.shape[0]} rows but there are {times.size} times')
            if not np.all(np.isfinite(a)):
                raise InvalidInputError(f'{name} contains NaN or Inf')
        if times.size > 1 and np.any(np.diff(times) <= 0.0):
            raise InvalidInputError('times must be strictly increasing')
        object.__setattr__(self, 'times', np.ascontiguousarray(times))
        object.__setattr__(self, '_t0', float(times[0]))
        object.__setattr__(self, 'positions', arrays[0])
        object.__setattr__(self, 'velocities', arrays[1])
        object.__setattr__(self, 'accelerations', arrays[2])

    @property
    def duration(self):
        """Time of the last knot, seconds."""
        return float(self.times[-1] - self.times[0])

    @property
    def n_joints(self):
        """Number of joints (columns)."""
        return self.positions.shape[1]

    def sample(self, t):
        """Interpolate at ``t`` (float or ``(N,)`` array), clamped to the knot range.

        One compiled kernel per call (:meth:`_kernel_at` for a float, the stream's tick;
        :meth:`_kernel_each` for an array), both the same operations, so a time gives the
        same bits either way.

        :returns: ``(q, qd, qdd)``.
        """
        if np.ndim(t) == 0:
            out = np.empty((3, 1, self.positions.shape[1]))
            self._kernel_at(float(t) + self._t0, out)
            return out[0, 0], out[1, 0], out[2, 0]
        return tuple(self.sample_each(t))

    def sample_each(self, times):
        """Sample at each of ``times``, bit for bit as :meth:`sample` at each float does.

        One kernel call over all of them: the producer's batch of grid points
        (:meth:`~cp_ptp_planner.core.executor.MotionExecutor.tick_run`).

        :param times: a list (or 1-D array) of seconds from the start.
        :returns: ``(3, N, n)``: positions, velocities, accelerations.
        """
        t = np.asarray(times, dtype=float).reshape(-1)
        out = np.empty((3, t.size, self.positions.shape[1]))
        self._kernel_each(t + self._t0, out)
        return out

    def _kernel_at(self, t, out):
        """Write the cubic Hermite interpolation at the absolute time ``t`` into ``out``.

        :func:`~cp_ptp_planner.core.knot_kernels.hermite_at`; ``out`` is ``(3, 1, n)``.
        """
        hermite_at(self.times, self.positions, self.velocities, self.accelerations, t, out)

    def _kernel_each(self, t, out):
        """Write it at each absolute time of ``t`` into ``out`` ``(3, N, n)`` (one call).

        :func:`~cp_ptp_planner.core.knot_kernels.hermite_each`.
        """
        hermite_each(self.times, self.positions, self.velocities, self.accelerations, t, out)


def sample_times(duration, rate):
    """Return the times ``0, 1/rate, 2/rate, ...`` up to ``duration``, ``duration`` last.

    :param duration: seconds, >= 0.
    :param rate: Hz, > 0.
    :returns: ``(N,)`` strictly increasing array; ``[0.0]`` for a zero duration.
    """
    dt = 1.0 / rate
    n = int(math.floor(duration / dt + 1e-9))
    times = np.arange(n + 1) * dt
    if duration - times[-1] > 1e-9:
        times = np.append(times, duration)
    else:
        times[-1] = duration
    return times


def quintic_coefficients(times, positions, velocities, accelerations):
    """Per knot interval, the quintic Hermite polynomial in ``u = (t - t_k) / h``.

    On ``[t_k, t_k+1]`` (``h = t_k+1 - t_k``) the polynomial of degree five that takes the
    knots' ``q``, ``qd`` and ``qdd`` at both ends. With ``d = q_k+1 - q_k``, ``v = h qd``
    and ``a = h^2 qdd`` at either end: ``c0 = q_k``, ``c1 = v_k``, ``c2 = a_k / 2``,
    ``c3 = 10 d - 6 v_k - 4 v_k+1 - (3 a_k - a_k+1) / 2``,
    ``c4 = -15 d + 8 v_k + 7 v_k+1 + (3 a_k - 2 a_k+1) / 2``,
    ``c5 = 6 d - 3 (v_k + v_k+1) + (a_k+1 - a_k) / 2``.

    :param times: ``(N,)`` strictly increasing knot times, ``N >= 2``.
    :param positions: ``(N, n)``.
    :param velocities: ``(N, n)``.
    :param accelerations: ``(N, n)``.
    :returns: ``(N - 1, 6, n)``: ``q(u) = sum_i c_i u^i`` per interval.
    """
    h = np.diff(times)[:, None]
    d = positions[1:] - positions[:-1]
    v0, v1 = velocities[:-1] * h, velocities[1:] * h
    a0, a1 = accelerations[:-1] * (h * h), accelerations[1:] * (h * h)
    return np.stack((positions[:-1], v0, 0.5 * a0,
                     10.0 * d - 6.0 * v0 - 4.0 * v1 - 0.5 * (3.0 * a0 - a1),
                     -15.0 * d + 8.0 * v0 + 7.0 * v1 + 0.5 * (3.0 * a0 - 2.0 * a1),
                     6.0 * d - 3.0 * (v0 + v1) + 0.5 * (a1 - a0)), axis=1)


def sample_quintic(times, coefficients, t):
    """Evaluate :func:`quintic_coefficients` at ``t``: positions and their exact derivatives.

    Position, velocity and acceleration are those of one polynomial per interval, so they
    are consistent everywhere and continuous across knots (where they equal the knots').
    Horner's rule in a compiled kernel (:func:`~cp_ptp_planner.core.knot_kernels.quintic_at`
    for a float, :func:`~cp_ptp_planner.core.knot_kernels.quintic_each` for an array: the
    same operations, the same bits), no exact-end rule (:class:`QuinticSampling` has one).

    :param times: ``(N,)`` knot times.
    :param coefficients: ``(N - 1, 6, n)`` from :func:`quintic_coefficients`.
    :param t: a float or ``(M,)`` times, clamped to ``[times[0], times[-1]]``.
    :returns: ``(q, qd, qdd)``: ``(n,)`` each for a float ``t``, else ``(M, n)``.
    """
    coefficients = np.ascontiguousarray(coefficients, dtype=float)
    times = np.ascontiguousarray(times, dtype=float)
    # The kernel reads the arrays unchecked: a wrong shape is an error here, not garbage.
    if times.ndim != 1 or times.size < 2 or coefficients.ndim != 3 \
            or coefficients.shape[:2] != (times.size - 1, 6):
        raise InvalidInputError(
            f'sample_quintic needs N >= 2 knot times and (N - 1, 6, n) coefficients; got '
            f'{times.shape} times and {coefficients.shape} coefficients')
    ends = np.zeros((3, coefficients.shape[2]))
    if np.ndim(t) == 0:
        out = np.empty((3, 1, coefficients.shape[2]))
        quintic_at(times, coefficients, ends, math.inf, float(t), out)
        return out[0, 0], out[1, 0], out[2, 0]
    tt = np.ascontiguousarray(t, dtype=float).reshape(-1)
    out = np.empty((3, tt.size, coefficients.shape[2]))
    quintic_each(times, coefficients, ends, math.inf, tt, out)
    return out[0], out[1], out[2]


class QuinticSampling:
    """Quintic Hermite between the knots of a frozen knot trajectory (a mixin).

    For a frozen dataclass with ``times``, ``positions``, ``velocities`` and
    ``accelerations`` (knots of ``q``, ``qd``, ``qdd``): the coefficients of every interval
    (:func:`quintic_coefficients`) are computed once after the fields are checked, and
    :class:`SampledJointTrajectory`'s :meth:`~SampledJointTrajectory.sample` and
    :meth:`~SampledJointTrajectory.sample_each` evaluate them through this mixin's kernels
    (the quintic ones of :mod:`~cp_ptp_planner.core.knot_kernels` in place of the cubic
    ones: one helper for a float and for many times, so the bits agree), relative to the
    first knot and clamped to the knot range; at and after the last knot they return that
    knot exactly.
    """

    def __post_init__(self):
        """Check the arrays (the dataclass's own check); compute the coefficients once."""
        super().__post_init__()
        times = self.times
        n = self.positions.shape[1]
        coef = np.zeros((0, 6, n)) if times.size < 2 else np.ascontiguousarray(
            quintic_coefficients(times, self.positions, self.velocities, self.accelerations))
        object.__setattr__(self, '_quintic', coef)
        object.__setattr__(self, '_ends', np.stack(
            (self.positions[-1], self.velocities[-1], self.accelerations[-1])))
        object.__setattr__(self, '_end', float(times[-1]))

    def _kernel_at(self, t, out):
        """Write the quintic interpolation at the absolute time ``t`` into ``out``.

        :func:`~cp_ptp_planner.core.knot_kernels.quintic_at`, the last knot exactly at and
        after it; ``out`` is ``(3, 1, n)``.
        """
        quintic_at(self.times, self._quintic, self._ends, self._end, t, out)

    def _kernel_each(self, t, out):
        """Write it at each absolute time of ``t`` into ``out`` ``(3, N, n)`` (one call).

        :func:`~cp_ptp_planner.core.knot_kernels.quintic_each`.
        """
        quintic_each(self.times, self._quintic, self._ends, self._end, t, out)


@dataclass(frozen=True)
class QuinticJointTrajectory(QuinticSampling, SampledJointTrajectory):
    """Knots with ``q``, ``qd``, ``qdd``, quintic Hermite between them.

    Unlike :class:`SampledJointTrajectory` (cubic positions, linear accelerations: exact at
    the knots only), :meth:`sample` gives position, velocity and acceleration of one
    polynomial per interval (:class:`QuinticSampling`), so sampling between the knots
    (a stream faster than the knots) gives consistent setpoints.
    """
