"""Plots of planned motions as PNG files, shared by ``cp-ptp-plan`` and the demo.

Every function takes core objects or plain arrays (never ROS messages), draws one figure
with labelled axes (SI units) and legends, writes it as a PNG and returns the file's path.
Figures are built with :class:`matplotlib.figure.Figure` directly (no ``pyplot`` state), so
plotting is safe from any thread and never opens a window.

Joint trajectories are accepted in two forms:

- anything with ``times``, ``positions``, ``velocities``, ``accelerations`` arrays (a CP
  motion mapped to joint space, a ``SampledJointTrajectory``);
- anything with ``duration`` and ``sample(t) -> (q, qd, qdd)`` (a PTP plan), sampled at
  ``rate``.
"""

from dataclasses import dataclass
import math
import os

from matplotlib.figure import Figure
import numpy as np

#: Default sampling rate for plotting analytic trajectories, Hz.
PLOT_RATE = 200.0

_COLORS = ('tab:blue', 'tab:orange', 'tab:green', 'tab:red', 'tab:purple', 'tab:brown',
           'tab:pink', 'tab:gray', 'tab:olive', 'tab:cyan')
_DPI = 100


@dataclass(frozen=True)
class JointSamples:
    """A joint trajectory as arrays: rows are times, columns are joints.

    :param times: ``(N,)`` seconds from the start of the motion.
    :param positions: ``(N, n)`` rad (or m for prismatic joints).
    :param velocities: ``(N, n)`` rad/s.
    :param accelerations: ``(N, n)`` rad/s^2.
    """

    times: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    accelerations: np.ndarray

    @property
    def duration(self):
        """Time of the last sample, seconds."""
        return float(self.times[-1] - self.times[0]) if self.times.size else 0.0


@dataclass(frozen=True)
class TcpPath:
    """A TCP path for the 3-D plots.

    :param label: legend text, e.g. ``'CIRC'``.
    :param positions: ``(N, 3)`` TCP positions along the motion, m.
    :param points: ``(k, 3)`` programmed points (start, via, goal, spline points), or ``None``.
    :param center: ``(3,)`` circle centre of a CIRC, or ``None``.
    """

    label: str
    positions: np.ndarray
    points: np.ndarray = None
    center: np.ndarray = None


def sample_times(duration, rate):
    """Sample times ``0, 1/rate, ...`` up to and including ``duration``.

    :param duration: seconds, ``>= 0``.
    :param rate: Hz, ``> 0``.
    :returns: ``(N,)`` array, ``N >= 1``, strictly increasing, last element ``duration``.
    """
    duration = float(duration)
    rate = float(rate)
    if not (math.isfinite(duration) and duration >= 0.0):
        raise ValueError(f'duration must be a finite number >= 0 s, got {duration}')
    if not (math.isfinite(rate) and rate > 0.0):
        raise ValueError(f'rate must be a finite number > 0 Hz, got {rate}')
    n = int(math.floor(duration * rate + 1e-9))
    times = np.arange(n + 1) / rate
    if duration - times[-1] > 1e-9:
        times = np.append(times, duration)
    else:
        times[-1] = duration
    return times


def joint_samples(trajectory, rate=PLOT_RATE):
    """Turn a joint trajectory into :class:`JointSamples`.

    :param trajectory: an object with ``times``/``positions``/``velocities``/
        ``accelerations`` (used as they are), or with ``duration`` and ``sample(t)``
        (sampled at ``rate``), or a :class:`JointSamples`.
    :param rate: Hz, for trajectories given by ``sample``.
    :returns: :class:`JointSamples`.
    :raises TypeError: when ``trajectory`` has neither form.
    """
    if isinstance(trajectory, JointSamples):
        return trajectory
    if all(hasattr(trajectory, name)
           for name in ('times', 'positions', 'velocities', 'accelerations')):
        times = np.asarray(trajectory.times, dtype=float)
        return JointSamples(times - times[0],
                            np.atleast_2d(np.asarray(trajectory.positions, dtype=float)),
                            np.atleast_2d(np.asarray(trajectory.velocities, dtype=float)),
                            np.atleast_2d(np.asarray(trajectory.accelerations, dtype=float)))
    if hasattr(trajectory, 'duration') and hasattr(trajectory, 'sample'):
        times = sample_times(trajectory.duration, rate)
        q, qd, qdd = trajectory.sample(times)
        return JointSamples(times, np.atleast_2d(q), np.atleast_2d(qd), np.atleast_2d(qdd))
    raise TypeError(
        f'cannot plot a {type(trajectory).__name__}: expected times/positions/velocities/'
        'accelerations arrays or duration and sample(t)')


def _joint_labels(joint_names, n):
    if joint_names is None:
        return [f'joint {i + 1}' for i in range(n)]
    names = list(joint_names)
    if len(names) != n:
        raise ValueError(f'{len(names)} joint names given for {n} joints')
    return names


def _color(i):
    return _COLORS[i % len(_COLORS)]


def _save(fig, path):
    path = os.fspath(path)
    directory = os.path.dirname(path)
    if directory:
        os.makedirs(directory, exist_ok=True)
    fig.savefig(path, dpi=_DPI, format='png')
    return path


def _set_equal_3d(ax, arrays):
    """Equal scale on the three axes of a 3-D plot, a cube around all given points."""
    points = np.vstack([np.atleast_2d(a) for a in arrays if a is not None and np.size(a)])
    lo, hi = points.min(axis=0), points.max(axis=0)
    center = 0.5 * (lo + hi)
    half = max(0.5 * float(np.max(hi - lo)), 0.02) * 1.08
    ax.set_xlim(center[0] - half, center[0] + half)
    ax.set_ylim(center[1] - half, center[1] + half)
    ax.set_zlim(center[2] - half, center[2] + half)
    ax.set_box_aspect((1.0, 1.0, 1.0), zoom=0.88)


def _view_3d(ax, arrays, default_azim=-60.0):
    """Look at a (nearly) planar path from above its plane, not edge-on.

    The elevation is the angle of the best-fit plane's normal above the x-y plane, kept
    between 25 and 70 degrees so the figure stays three-dimensional.
    """
    points = np.vstack([np.atleast_2d(a) for a in arrays if a is not None and np.size(a)])
    centered = points - points.mean(axis=0)
    if len(points) < 3 or not np.any(centered):
        return
    _, sv, vt = np.linalg.svd(centered, full_matrices=False)
    normal = vt[-1] if vt[-1][2] >= 0 else -vt[-1]
    elev = math.degrees(math.asin(min(1.0, abs(normal[2]))))
    horizontal = math.hypot(normal[0], normal[1])
    azim = default_azim if horizontal < 0.2 else math.degrees(math.atan2(normal[1],
                                                                         normal[0]))
    ax.view_init(elev=float(np.clip(elev, 25.0, 70.0)), azim=azim)


def _label_3d(ax):
    ax.set_xlabel('x [m]')
    ax.set_ylabel('y [m]')
    ax.set_zlabel('z [m]')
    ax.tick_params(labelsize=7)


def _draw_tcp(ax, tcp, color, linestyle='-', number_points=True):
    """Draw one :class:`TcpPath` (path, its points, the circle centre) on a 3-D axis."""
    p = np.atleast_2d(np.asarray(tcp.positions, dtype=float))
    ax.plot(p[:, 0], p[:, 1], p[:, 2], color=color, linestyle=linestyle, linewidth=2.0,
            label=tcp.label)
    ax.scatter(*p[0], color=color, marker='o', s=30)
    ax.scatter(*p[-1], color=color, marker='s', s=30)
    if tcp.points is not None:
        pts = np.atleast_2d(np.asarray(tcp.points, dtype=float))
        ax.scatter(pts[:, 0], pts[:, 1], pts[:, 2], color='black', marker='x', s=45,
                   depthshade=False, label=f'{tcp.label} points')
        if number_points:
            for i, pt in enumerate(pts):
                ax.text(pt[0], pt[1], pt[2], f' P{i}', fontsize=8)
    if tcp.center is not None:
        c = np.asarray(tcp.center, dtype=float)
        ax.scatter(*c, color=color, marker='+', s=80, depthshade=False,
                   label=f'{tcp.label} centre')
        ax.plot([c[0], p[0, 0]], [c[1], p[0, 1]], [c[2], p[0, 2]], color=color,
                linestyle=':', linewidth=1.0)
        ax.plot([c[0], p[-1, 0]], [c[1], p[-1, 1]], [c[2], p[-1, 2]], color=color,
                linestyle=':', linewidth=1.0)


def _draw_limits(ax, limit, unit):
    """Dashed grey lines at +-limit, one pair per distinct value, and one legend text."""
    values = {}
    for j, lim in enumerate(limit):
        values.setdefault(round(float(lim), 6), []).append(j + 1)
    parts = []
    for lim, joints in values.items():
        for sign in (1.0, -1.0):
            ax.axhline(sign * lim, color='0.45', linestyle='--', linewidth=0.8)
        which = '' if len(values) == 1 else ' (joint' + ('s ' if len(joints) > 1 else ' ') \
            + ','.join(str(j) for j in joints) + ')'
        parts.append(f'±{lim:g}{which}')
    ax.margins(y=0.14)
    ax.text(0.005, 0.985, f'dashed: limit {", ".join(parts)} {unit}', transform=ax.transAxes,
            fontsize=7, color='0.25', va='top',
            bbox={'facecolor': 'white', 'edgecolor': 'none', 'alpha': 0.85, 'pad': 1.0})


def plot_joint_trajectory(trajectory, path, *, joint_names=None, max_velocity=None,
                          max_acceleration=None, tcp=None, title=None, rate=PLOT_RATE):
    """Per-joint position, velocity and acceleration over time (one column; a TCP panel).

    :param trajectory: a joint trajectory (see :func:`joint_samples`).
    :param path: PNG file to write (directories are created).
    :param joint_names: legend names, default ``joint 1..n``.
    :param max_velocity: ``(n,)`` rad/s; drawn as dashed +-limit lines.
    :param max_acceleration: ``(n,)`` rad/s^2; drawn like the velocity limits.
    :param tcp: a :class:`TcpPath` to draw in a 3-D panel on the right, or ``None``.
    :param title: figure title.
    :param rate: Hz, for trajectories given by ``sample``.
    :returns: ``path``.
    """
    js = joint_samples(trajectory, rate)
    n = js.positions.shape[1]
    labels = _joint_labels(joint_names, n)
    fig = Figure(figsize=(13.0 if tcp is not None else 9.0, 8.0), layout='constrained')
    if tcp is not None:
        grid = fig.add_gridspec(3, 2, width_ratios=(1.4, 1.0))
        axes = [fig.add_subplot(grid[0, 0])]
        axes += [fig.add_subplot(grid[i, 0], sharex=axes[0]) for i in (1, 2)]
    else:
        grid = fig.add_gridspec(3, 1)
        axes = [fig.add_subplot(grid[0, 0])]
        axes += [fig.add_subplot(grid[i, 0], sharex=axes[0]) for i in (1, 2)]
    rows = ((js.positions, 'position [rad]', None),
            (js.velocities, 'velocity [rad/s]', max_velocity),
            (js.accelerations, 'acceleration [rad/s²]', max_acceleration))
    for ax, (values, ylabel, limit) in zip(axes, rows):
        for j in range(n):
            ax.plot(js.times, values[:, j], color=_color(j), label=labels[j])
        if limit is not None:
            _draw_limits(ax, np.asarray(limit, dtype=float), ylabel.split()[-1].strip('[]'))
        ax.set_ylabel(ylabel)
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel('time [s]')
    axes[0].legend(loc='upper left', bbox_to_anchor=(1.0, 1.0), fontsize=8, frameon=False)
    if tcp is not None:
        ax3 = fig.add_subplot(grid[:, 1], projection='3d')
        _draw_tcp(ax3, tcp, 'tab:blue')
        _set_equal_3d(ax3, [tcp.positions, tcp.points, tcp.center])
        _label_3d(ax3)
        ax3.set_title('TCP path (o start, ■ end)')
        ax3.legend(loc='upper left', fontsize=8)
    fig.suptitle(title or f'Joint trajectory ({js.duration:.3f} s)')
    return _save(fig, path)


def plot_sync_modes(trajectories, path, *, joint_names=None, title=None, rate=PLOT_RATE):
    """Draw the lecture's "types of synchronization" figure: one column per sync mode.

    Rows are position, velocity and acceleration over time; all columns share the time
    axis, so the different end times of asynchronous axes and the common acceleration and
    deceleration phases of the fully synchronous mode are visible side by side.

    :param trajectories: ordered mapping ``{column title: joint trajectory}``, e.g.
        ``{'async': t1, 'sync': t2, 'full': t3}``.
    :param path: PNG file to write.
    :param joint_names: legend names.
    :param title: figure title.
    :param rate: Hz, for trajectories given by ``sample``.
    :returns: ``path``.
    """
    items = [(name, joint_samples(traj, rate)) for name, traj in trajectories.items()]
    if not items:
        raise ValueError('plot_sync_modes needs at least one trajectory')
    n = items[0][1].positions.shape[1]
    labels = _joint_labels(joint_names, n)
    cols = len(items)
    fig = Figure(figsize=(4.2 * cols + 1.6, 8.0), layout='constrained')
    axes = fig.subplots(3, cols, sharex=True, sharey='row', squeeze=False)
    ylabels = ('position [rad]', 'velocity [rad/s]', 'acceleration [rad/s²]')
    for c, (name, js) in enumerate(items):
        values = (js.positions, js.velocities, js.accelerations)
        for r in range(3):
            ax = axes[r, c]
            for j in range(n):
                ax.plot(js.times, values[r][:, j], color=_color(j), label=labels[j])
            ax.grid(True, alpha=0.3)
            if c == 0:
                ax.set_ylabel(ylabels[r])
        axes[0, c].set_title(f'{name} ({js.duration:.2f} s)')
        axes[2, c].set_xlabel('time [s]')
    handles, legend_labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, legend_labels, loc='outside right center', fontsize=9, frameon=False)
    fig.suptitle(title or 'PTP: types of synchronisation')
    return _save(fig, path)


def _largest_two(q):
    travel = np.abs(q[-1] - q[0])
    order = np.argsort(-travel, kind='stable')
    return int(order[0]), int(order[1]) if order.size > 1 else int(order[0])


def plot_ptp_vs_cp(ptp, cp, path, *, ptp_tcp, cp_tcp, joint_names=None,
                   labels=('PTP', 'LIN'), title=None, rate=PLOT_RATE):
    """Draw the lecture's "Comparison CP & PTP": same two poses, joint and Cartesian space.

    Left: joint positions over time (PTP solid, CP dashed, one colour per joint). Middle:
    the path in the plane of the two joints that move most (a synchronised PTP is a
    straight line there, the CP motion is not). Right: the two TCP paths in 3-D (the CP
    motion is the straight line, the PTP one is not).

    :param ptp: joint trajectory of the PTP motion (see :func:`joint_samples`).
    :param cp: joint trajectory of the CP motion.
    :param path: PNG file to write.
    :param ptp_tcp: ``(N, 3)`` TCP positions along the PTP motion, m.
    :param cp_tcp: ``(M, 3)`` TCP positions along the CP motion, m.
    :param joint_names: legend names.
    :param labels: legend names of the two motions.
    :param title: figure title.
    :param rate: Hz, for trajectories given by ``sample``.
    :returns: ``path``.
    """
    a, b = joint_samples(ptp, rate), joint_samples(cp, rate)
    n = a.positions.shape[1]
    names = _joint_labels(joint_names, n)
    fig = Figure(figsize=(16.0, 5.6), layout='constrained')
    grid = fig.add_gridspec(1, 3, width_ratios=(1.25, 1.0, 1.15))
    ax_t = fig.add_subplot(grid[0, 0])
    for j in range(n):
        ax_t.plot(a.times, a.positions[:, j], color=_color(j), label=names[j])
        ax_t.plot(b.times, b.positions[:, j], color=_color(j), linestyle='--')
    ax_t.plot([], [], color='black', label=labels[0])
    ax_t.plot([], [], color='black', linestyle='--', label=labels[1])
    ax_t.set_xlabel('time [s]')
    ax_t.set_ylabel('joint position [rad]')
    ax_t.set_title(f'joint space over time: {labels[0]} {a.duration:.2f} s, '
                   f'{labels[1]} {b.duration:.2f} s')
    ax_t.grid(True, alpha=0.3)
    ax_t.legend(fontsize=8, ncol=4, loc='upper center', bbox_to_anchor=(0.5, -0.12),
                frameon=False)

    i, k = _largest_two(a.positions)
    ax_j = fig.add_subplot(grid[0, 1])
    ax_j.plot(a.positions[:, i], a.positions[:, k], color='tab:blue', linewidth=2.0,
              label=labels[0])
    ax_j.plot(b.positions[:, i], b.positions[:, k], color='tab:red', linewidth=2.0,
              linestyle='--', label=labels[1])
    ax_j.scatter([a.positions[0, i]], [a.positions[0, k]], color='black', marker='o',
                 zorder=3, label='start')
    ax_j.scatter([a.positions[-1, i]], [a.positions[-1, k]], color='black', marker='s',
                 zorder=3, label='goal')
    ax_j.set_xlabel(f'{names[i]} [rad]')
    ax_j.set_ylabel(f'{names[k]} [rad]')
    ax_j.set_title('configuration space (two joints that move most)')
    ax_j.grid(True, alpha=0.3)
    ax_j.legend(fontsize=8, loc='best')

    ax_c = fig.add_subplot(grid[0, 2], projection='3d')
    _draw_tcp(ax_c, TcpPath(labels[0], ptp_tcp), 'tab:blue')
    _draw_tcp(ax_c, TcpPath(labels[1], cp_tcp), 'tab:red', linestyle='--')
    _set_equal_3d(ax_c, [ptp_tcp, cp_tcp])
    _view_3d(ax_c, [ptp_tcp, cp_tcp], default_azim=-70.0)
    _label_3d(ax_c)
    ax_c.set_title('Cartesian space: TCP paths')
    ax_c.legend(fontsize=8, loc='upper left')
    fig.suptitle(title or f'Comparison {labels[0]} and {labels[1]} between the same poses')
    return _save(fig, path)


def plot_tcp_paths(paths, path, *, title=None):
    """TCP paths of CP motions with their programmed points, one 3-D panel each.

    :param paths: sequence of :class:`TcpPath` (e.g. CIRC, Hermite spline, Bezier spline).
    :param path: PNG file to write.
    :param title: prefix of every panel's title (default: the motion's label).
    :returns: ``path``.
    """
    paths = list(paths)
    if not paths:
        raise ValueError('plot_tcp_paths needs at least one path')
    fig = Figure(figsize=(5.8 * len(paths), 5.8), layout='constrained')
    for c, tcp in enumerate(paths):
        ax = fig.add_subplot(1, len(paths), c + 1, projection='3d')
        _draw_tcp(ax, tcp, _color(c))
        _set_equal_3d(ax, [tcp.positions, tcp.points, tcp.center])
        _view_3d(ax, [tcp.positions])
        _label_3d(ax)
        ax.set_title(f'{tcp.label}: TCP path (o start, ■ end)' if title is None
                     else f'{title}: {tcp.label}')
        ax.legend(fontsize=8, loc='upper left')
    return _save(fig, path)


def plane_coordinates(points, *others):
    """Project 3-D points onto their best-fit plane (principal axes of ``points``).

    :param points: ``(k, 3)`` points that define the plane (at least 3, not collinear).
    :param others: further ``(N, 3)`` arrays projected onto the same plane.
    :returns: list of ``(N, 2)`` arrays, the first for ``points``, m.
    """
    pts = np.atleast_2d(np.asarray(points, dtype=float))
    origin = pts.mean(axis=0)
    _, _, vt = np.linalg.svd(pts - origin)
    basis = vt[:2].T
    return [(np.atleast_2d(np.asarray(a, dtype=float)) - origin) @ basis
            for a in (pts,) + others]


def plot_bezier_tau(curves, points, path, *, title=None):
    """Bezier splines through the same points for several ``tau`` (the lecture's figure).

    Drawn in the best-fit plane of the points (2-D, equal scale), so the effect of
    ``tau`` on the tangent length is visible at a glance.

    :param curves: ordered mapping ``{tau: (N, 3) TCP positions}``.
    :param points: ``(k, 3)`` spline points, m.
    :param path: PNG file to write.
    :param title: figure title.
    :returns: ``path``.
    """
    taus = list(curves)
    projected = plane_coordinates(points, *[curves[t] for t in taus])
    pts2, curves2 = projected[0], projected[1:]
    fig = Figure(figsize=(8.0, 6.4), layout='constrained')
    ax = fig.add_subplot(1, 1, 1)
    styles = ('-', '--', '-.', ':')
    for c, (tau, xy) in enumerate(zip(taus, curves2)):
        ax.plot(xy[:, 0], xy[:, 1], color=_color(c), linestyle=styles[c % len(styles)],
                linewidth=2.0, label=f'Bezier, tau = {tau:g}')
    ax.plot(pts2[:, 0], pts2[:, 1], color='0.6', linewidth=0.8, linestyle=':',
            label='polygon through the points')
    ax.scatter(pts2[:, 0], pts2[:, 1], color='black', marker='x', s=60, zorder=3,
               label='spline points')
    for i, (x, y) in enumerate(pts2):
        ax.annotate(f'P{i}', (x, y), textcoords='offset points', xytext=(6, 6), fontsize=9)
    ax.set_aspect('equal', adjustable='datalim')
    ax.set_xlabel('u [m] (first principal axis of the points)')
    ax.set_ylabel('v [m] (second principal axis)')
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=9, loc='best')
    ax.set_title(title or 'Bezier spline through the same points: tau = '
                 + ' and '.join(f'{t:g}' for t in taus))
    return _save(fig, path)


def plot_speed_override(times, velocities, changes, path, *, initial=1.0, planned=None,
                        joint_names=None, max_velocity=None, title=None):
    """Joint velocities over time under a changing speed override, and the override.

    :param times: ``(N,)`` seconds (e.g. setpoint stamps from the start of the motion).
    :param velocities: ``(N, n)`` rad/s, as commanded (the override applied).
    :param changes: ``[(time, override), ...]``: when each override took effect, s.
    :param path: PNG file to write.
    :param initial: the override before the first change.
    :param planned: the same motion at the planned speed (a joint trajectory, see
        :func:`joint_samples`), drawn dashed for comparison, or ``None``.
    :param joint_names: legend names.
    :param max_velocity: ``(n,)`` rad/s; drawn as dashed +-limit lines.
    :param title: figure title.
    :returns: ``path``.
    :raises ValueError: ``times`` and ``velocities`` do not match, or no samples.
    """
    t = np.asarray(times, dtype=float).reshape(-1)
    qd = np.atleast_2d(np.asarray(velocities, dtype=float))
    if t.size == 0 or qd.shape[0] != t.size:
        raise ValueError(f'{t.size} times for {qd.shape[0]} velocity rows; give one row per '
                         'time (and at least one)')
    n = qd.shape[1]
    labels = _joint_labels(joint_names, n)
    if t.size > 2:
        # No setpoints while standing still: hold the rest (zero velocity) until just
        # before the next setpoint, instead of a line slanting across the gap. (Other
        # gaps, skipped periods of a late stream, stay straight lines.)
        step = float(np.median(np.diff(t)))
        gaps = np.flatnonzero((np.diff(t) > 3.0 * step) & ~np.any(qd[:-1] != 0.0, axis=1))
        t = np.insert(t, gaps + 1, t[gaps + 1] - step)
        qd = np.insert(qd, gaps + 1, qd[gaps], axis=0)
    fig = Figure(figsize=(10.0, 6.4), layout='constrained')
    top, bottom = fig.subplots(2, 1, sharex=True, height_ratios=(3.0, 1.0))
    if planned is not None:
        js = joint_samples(planned)
        for j in range(n):
            top.plot(js.times + t[0], js.velocities[:, j], color=_color(j), linewidth=0.9,
                     linestyle=':', alpha=0.8)
    for j in range(n):
        top.plot(t, qd[:, j], color=_color(j), label=labels[j])
    if max_velocity is not None:
        _draw_limits(top, np.asarray(max_velocity, dtype=float), 'rad/s')
    steps_t, steps_v = [t[0]], [float(initial)]
    for i, (when, value) in enumerate(changes):
        for ax in (top, bottom):
            ax.axvline(when, color='0.35', linewidth=0.8, linestyle='-.')
        top.annotate(f'override {value:g}', (when, 0.0), xycoords=('data', 'axes fraction'),
                     xytext=(3, 4 + 12 * (i % 2)), textcoords='offset points', fontsize=8,
                     color='0.2')
        steps_t.append(when)
        steps_v.append(value)
    steps_t.append(max(t[-1], steps_t[-1]))
    steps_v.append(steps_v[-1])
    bottom.step(steps_t, steps_v, where='post', color='black')
    bottom.set_ylim(-0.05, 1.1)
    bottom.set_ylabel('override sent')
    bottom.set_xlabel('time [s]')
    top.set_ylabel('velocity [rad/s]')
    for ax in (top, bottom):
        ax.grid(True, alpha=0.3)
    if planned is not None:
        top.plot([], [], color='0.4', linestyle=':', label='planned speed')
    top.legend(loc='upper left', bbox_to_anchor=(1.0, 1.0), fontsize=8, frameon=False)
    top.set_title(title or 'Joint velocity under a live speed override')
    return _save(fig, path)


def plot_blended_path(blended, exact, path, *, title=None):
    """TCP path of a blended sequence against the exact-stop one, with the blend spheres.

    Two panels: the paths in 3-D, and in the best-fit plane of the corners with each
    sphere's cross-section through its junction point (a circle of the radius used); below,
    the TCP speed over time of both, so the corners where the exact-stop run halts show.

    :param blended: a plan of kind ``'sequence'`` (``tcp_positions``, ``times``,
        ``info['blends']``).
    :param exact: the same sequence planned with radius 0.
    :param path: PNG file to write.
    :param title: figure title (default: the cycle times of both).
    :returns: ``path``.
    """
    blends = [b for b in blended.info.get('blends', []) if b['radius'] > 0.0]
    fig = Figure(figsize=(13.0, 9.0), layout='constrained')
    grid = fig.add_gridspec(2, 2, height_ratios=(3.0, 2.0))
    ax3 = fig.add_subplot(grid[0, 0], projection='3d')
    P, E = blended.tcp_positions, exact.tcp_positions
    ax3.plot(*E.T, color=_color(1), linestyle='--', linewidth=1.5, label='exact stop')
    ax3.plot(*P.T, color=_color(0), linewidth=2.0, label='blended')
    corners = np.array([b['center'] for b in blends]) if blends else np.zeros((0, 3))
    if corners.size:
        ax3.scatter(*corners.T, color='black', marker='x', s=40, label='blended junctions')
    _set_equal_3d(ax3, [P, E])
    _view_3d(ax3, [E])
    _label_3d(ax3)
    ax3.legend(fontsize=8, loc='upper left')
    ax3.set_title('TCP path')
    ax2 = fig.add_subplot(grid[0, 1])
    _, flat_e, flat_p, flat_c = plane_coordinates(np.vstack([E, P]), E, P,
                                                  corners if corners.size else E[:1])
    ax2.plot(flat_e[:, 0], flat_e[:, 1], color=_color(1), linestyle='--', linewidth=1.5,
             label='exact stop')
    ax2.plot(flat_p[:, 0], flat_p[:, 1], color=_color(0), linewidth=2.0, label='blended')
    angles = np.linspace(0.0, 2.0 * math.pi, 121)
    for k, b in enumerate(blends):
        c = flat_c[k]
        ax2.plot(c[0] + b['radius'] * np.cos(angles), c[1] + b['radius'] * np.sin(angles),
                 color='0.4', linewidth=0.8, label='blend spheres' if k == 0 else None)
    ax2.set_aspect('equal', adjustable='datalim')
    ax2.set_xlabel('in-plane u [m]')
    ax2.set_ylabel('in-plane v [m]')
    ax2.legend(fontsize=8, loc='best')
    ax2.set_title('in the plane of the path, spheres cut through their centres')
    ax = fig.add_subplot(grid[1, :])
    for plan, label, style, color in ((exact, 'exact stop', '--', _color(1)),
                                      (blended, 'blended', '-', _color(0))):
        tcp = plan.tcp_positions
        speed = np.linalg.norm(np.diff(tcp, axis=0), axis=1) / np.diff(plan.times)
        ax.plot(plan.times[1:], speed, linestyle=style, color=color,
                label=f'{label} ({plan.duration:.2f} s)')
    for k, b in enumerate(blends):
        ax.axvspan(*b['window'], color='0.85', label='transitions' if k == 0 else None)
    ax.set_xlabel('t [s]')
    ax.set_ylabel('TCP speed [m/s]')
    ax.legend(fontsize=8, loc='upper right')
    fig.suptitle(title or f'fly-by blending: {blended.duration:.2f} s against '
                 f'{exact.duration:.2f} s with exact stops')
    return _save(fig, path)
