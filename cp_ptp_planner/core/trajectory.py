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
        times = np.asarray(self.times, dtype=float)
        arrays = [np.atleast_2d(np.asarray(a, dtype=float))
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
        object.__setattr__(self, 'times', times)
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

        :returns: ``(q, qd, qdd)``.
        """
        scalar = np.ndim(t) == 0
        if scalar and self.times.size > 1:
            return self._sample_one(float(t))
        tt = np.clip(np.atleast_1d(np.asarray(t, dtype=float)) + self.times[0],
                     self.times[0], self.times[-1])
        if self.times.size == 1:
            n = tt.size
            q = np.repeat(self.positions, n, axis=0)
            qd = np.repeat(self.velocities, n, axis=0)
            qdd = np.repeat(self.accelerations, n, axis=0)
        else:
            k = np.clip(np.searchsorted(self.times, tt, side='right') - 1,
                        0, self.times.size - 2)
            t0 = self.times[k]
            h = (self.times[k + 1] - t0)[:, None]
            u = ((tt - t0)[:, None]) / h
            p0, p1 = self.positions[k], self.positions[k + 1]
            m0, m1 = self.velocities[k] * h, self.velocities[k + 1] * h
            u2, u3 = u * u, u * u * u
            q = ((2 * u3 - 3 * u2 + 1) * p0 + (u3 - 2 * u2 + u) * m0
                 + (-2 * u3 + 3 * u2) * p1 + (u3 - u2) * m1)
            qd = ((6 * u2 - 6 * u) * p0 + (3 * u2 - 4 * u + 1) * m0
                  + (-6 * u2 + 6 * u) * p1 + (3 * u2 - 2 * u) * m1) / h
            a0, a1 = self.accelerations[k], self.accelerations[k + 1]
            qdd = a0 + (a1 - a0) * u
        if scalar:
            return q[0], qd[0], qdd[0]
        return q, qd, qdd

    def _sample_one(self, t):
        """:meth:`sample` at one time (the stream's tick): the same formulas on floats."""
        times = self.times
        tt = min(max(t + float(times[0]), float(times[0])), float(times[-1]))
        k = min(max(int(np.searchsorted(times, tt, side='right')) - 1, 0), times.size - 2)
        t0 = float(times[k])
        h = float(times[k + 1]) - t0
        u = (tt - t0) / h
        u2, u3 = u * u, u * u * u
        P = self.positions[k:k + 2]
        M = self.velocities[k:k + 2] * h
        q = (np.array((2 * u3 - 3 * u2 + 1, -2 * u3 + 3 * u2)) @ P
             + np.array((u3 - 2 * u2 + u, u3 - u2)) @ M)
        qd = (np.array((6 * u2 - 6 * u, -6 * u2 + 6 * u)) @ P
              + np.array((3 * u2 - 4 * u + 1, 3 * u2 - 2 * u)) @ M) / h
        qdd = np.array((1.0 - u, u)) @ self.accelerations[k:k + 2]
        return q, qd, qdd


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

    :param times: ``(N,)`` knot times.
    :param coefficients: ``(N - 1, 6, n)`` from :func:`quintic_coefficients`.
    :param t: a float or ``(M,)`` times, clamped to ``[times[0], times[-1]]``.
    :returns: ``(q, qd, qdd)``: ``(n,)`` each for a float ``t``, else ``(M, n)``.
    """
    if np.ndim(t) == 0:
        # One setpoint (the stream's tick): plain floats and three small dot products.
        tt = min(max(float(t), float(times[0])), float(times[-1]))
        k = min(max(int(np.searchsorted(times, tt, side='right')) - 1, 0), times.size - 2)
        h = float(times[k + 1] - times[k])
        u = (tt - float(times[k])) / h
        c = coefficients[k]
        u2 = u * u
        u3 = u2 * u
        q = np.array((1.0, u, u2, u3, u3 * u, u3 * u2)) @ c
        qd = np.array((0.0, 1.0, 2.0 * u, 3.0 * u2, 4.0 * u3, 5.0 * u3 * u)) @ c / h
        qdd = np.array((0.0, 0.0, 2.0, 6.0 * u, 12.0 * u2, 20.0 * u3)) @ c / (h * h)
        return q, qd, qdd
    tt = np.clip(np.atleast_1d(np.asarray(t, dtype=float)), times[0], times[-1])
    k = np.clip(np.searchsorted(times, tt, side='right') - 1, 0, times.size - 2)
    h = (times[k + 1] - times[k])[:, None]
    u = (tt - times[k])[:, None] / h
    c = coefficients[k]                                   # (M, 6, n)
    q = c[:, 5]
    qd = 5.0 * c[:, 5]
    qdd = 20.0 * c[:, 5]
    for i in (4, 3, 2):                                   # Horner
        q = q * u + c[:, i]
        qd = qd * u + i * c[:, i]
        qdd = qdd * u + (i * (i - 1)) * c[:, i]
    q = (q * u + c[:, 1]) * u + c[:, 0]
    qd = qd * u + c[:, 1]
    return q, qd / h, qdd / (h * h)


class QuinticSampling:
    """Quintic Hermite between the knots of a frozen knot trajectory (a mixin).

    For a frozen dataclass with ``times``, ``positions``, ``velocities`` and
    ``accelerations`` (knots of ``q``, ``qd``, ``qdd``): the coefficients of every interval
    (:func:`quintic_coefficients`) are computed once after the fields are checked, and
    :meth:`sample` evaluates them (:func:`sample_quintic`), relative to the first knot and
    clamped to the knot range; at and after the last knot it returns that knot exactly.
    """

    def __post_init__(self):
        """Check the arrays (the dataclass's own check); compute the coefficients once."""
        super().__post_init__()
        times = self.times
        coef = None if times.size < 2 else quintic_coefficients(
            times, self.positions, self.velocities, self.accelerations)
        object.__setattr__(self, '_quintic', coef)

    def sample(self, t):
        """Interpolate at ``t`` (float or ``(N,)`` array), clamped to the knot range.

        :returns: ``(q, qd, qdd)``.
        """
        times = self.times
        if times.size < 2:
            n = 1 if np.ndim(t) == 0 else np.size(t)
            out = tuple(np.repeat(a[:1], n, axis=0) for a in (
                self.positions, self.velocities, self.accelerations))
            return tuple(a[0] for a in out) if np.ndim(t) == 0 else out
        knots = (self.positions, self.velocities, self.accelerations)
        if np.ndim(t) == 0:
            if float(t) >= float(times[-1] - times[0]):
                return tuple(a[-1].copy() for a in knots)    # the end knot exactly: the rest
            return sample_quintic(times, self._quintic, float(t) + float(times[0]))
        tt = np.asarray(t, dtype=float) + times[0]
        out = sample_quintic(times, self._quintic, tt)
        end = np.atleast_1d(tt) >= times[-1]
        if end.any():
            for a, knot in zip(out, knots):
                a[end] = knot[-1]
        return out


@dataclass(frozen=True)
class QuinticJointTrajectory(QuinticSampling, SampledJointTrajectory):
    """Knots with ``q``, ``qd``, ``qdd``, quintic Hermite between them.

    Unlike :class:`SampledJointTrajectory` (cubic positions, linear accelerations: exact at
    the knots only), :meth:`sample` gives position, velocity and acceleration of one
    polynomial per interval (:class:`QuinticSampling`), so sampling between the knots
    (a stream faster than the knots) gives consistent setpoints.
    """
