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
