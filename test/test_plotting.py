"""Plots of cp_ptp_planner.plotting: valid PNGs with content, built from core objects."""

import matplotlib.colors
import matplotlib.image
import numpy as np
import pinocchio as pin
import pytest

from cp_ptp_planner import plotting
from cp_ptp_planner.core.cartesian import CartesianLimits, plan_circ, plan_spline
from cp_ptp_planner.core.executor import Motion, MotionExecutor
from cp_ptp_planner.core.planner import load_robot, Planner, SequenceItem
from cp_ptp_planner.core.ptp import plan_ptp
from cp_ptp_planner.core.settings import PlannerSettings

PNG_SIGNATURE = b'\x89PNG\r\n\x1a\n'
START = np.array([0.0, -1.5707963, 1.5707963, -1.5707963, -1.5707963, 0.0])
GOAL = np.array([0.9, -1.0, 1.1, -1.9, -1.2, 0.6])
VMAX = np.array([3.15, 3.15, 3.15, 3.2, 3.2, 3.2])
AMAX = np.full(6, 5.0)
LIMITS = CartesianLimits(0.25, 1.0, 1.0, 2.0)
DOWN = pin.Quaternion(np.array([-0.7071068, 0.7071068, 0.0, 0.0])).normalized().matrix()


def _pose(x, y, z):
    return pin.SE3(DOWN, np.array([x, y, z]))


def _check_png(path, min_width, min_height, min_colors=8):
    """Signature, decodable size and non-trivial content; returns the RGBA image."""
    with open(path, 'rb') as f:
        assert f.read(8) == PNG_SIGNATURE
    image = matplotlib.image.imread(path)
    height, width = image.shape[:2]
    assert image.ndim == 3 and image.shape[2] in (3, 4)
    assert width >= min_width and height >= min_height
    rgb = image[..., :3]
    drawn = np.any(rgb < 0.9, axis=2).mean()
    assert 0.01 < drawn < 0.6, f'{path}: {drawn:.3f} of the pixels are drawn'
    colors = np.unique((rgb.reshape(-1, 3) * 255).astype(np.uint8), axis=0)
    assert len(colors) >= min_colors
    return rgb


def _has_color(rgb, name, min_pixels=50, tol=0.06):
    """Count pixels close to a named matplotlib colour (lines drawn in it)."""
    target = np.array(matplotlib.colors.to_rgb(name))
    close = np.all(np.abs(rgb - target) < tol, axis=2)
    return int(close.sum()) >= min_pixels


@pytest.fixture(scope='module')
def ptp_modes():
    return {sync: plan_ptp(START, GOAL, VMAX, AMAX, profile='trapezoid', sync=sync)
            for sync in ('async', 'sync', 'full')}


def test_sample_times_cover_the_duration_at_the_rate():
    times = plotting.sample_times(1.003, 100.0)
    assert times[0] == 0.0 and times[-1] == pytest.approx(1.003)
    assert np.all(np.diff(times) > 0) and np.max(np.diff(times)) <= 0.01 + 1e-12
    assert len(times) == 102
    assert plotting.sample_times(0.0, 250.0).tolist() == [0.0]
    with pytest.raises(ValueError, match='rate'):
        plotting.sample_times(1.0, 0.0)


def test_joint_samples_accepts_sample_and_array_forms(ptp_modes):
    traj = ptp_modes['sync']
    js = plotting.joint_samples(traj, rate=50.0)
    q, qd, qdd = traj.sample(js.times)
    np.testing.assert_allclose(js.positions, q)
    np.testing.assert_allclose(js.velocities, qd)
    np.testing.assert_allclose(js.accelerations, qdd)
    assert js.duration == pytest.approx(traj.duration)
    again = plotting.joint_samples(js)
    assert again is js
    with pytest.raises(TypeError, match='cannot plot a int'):
        plotting.joint_samples(3)


def test_sync_modes_figure(tmp_path, ptp_modes):
    path = plotting.plot_sync_modes(ptp_modes, tmp_path / 'sub' / 'sync.png',
                                    joint_names=[f'j{i}' for i in range(6)])
    rgb = _check_png(path, 1000, 600)
    # One colour per joint: the first and the sixth joint's lines are drawn.
    assert _has_color(rgb, 'tab:blue') and _has_color(rgb, 'tab:brown')
    with pytest.raises(ValueError, match='2 joint names given for 6 joints'):
        plotting.plot_sync_modes(ptp_modes, tmp_path / 'bad.png', joint_names=['a', 'b'])


def test_joint_trajectory_figure_with_limits_and_tcp(tmp_path, ptp_modes):
    tcp = plotting.TcpPath('PTP', np.linspace([0.4, 0.1, 0.4], [0.3, 0.3, 0.5], 50))
    path = plotting.plot_joint_trajectory(ptp_modes['full'], tmp_path / 'jt.png',
                                          max_velocity=VMAX, max_acceleration=AMAX, tcp=tcp)
    _check_png(path, 1000, 600)


def test_ptp_against_lin_figure(tmp_path):
    settings = PlannerSettings.from_flat({'robot': 'ur5', 'ptp.sync': 'full'})
    planner = Planner(load_robot(settings), settings)
    q0 = planner.home()
    goal = _pose(0.3, 0.3, 0.35)
    lin = planner.plan_lin(q0, goal)
    ptp = planner.plan_ptp_pose(q0, goal)
    path = plotting.plot_ptp_vs_cp(ptp, lin, tmp_path / 'cmp.png', ptp_tcp=ptp.tcp_positions,
                                   cp_tcp=lin.tcp_positions,
                                   joint_names=planner.joint_names)
    rgb = _check_png(path, 1200, 400)
    assert _has_color(rgb, 'tab:red')   # the CP curves in configuration and TCP space
    # What the figure shows: the LIN's TCP is on the line, the PTP's is not.
    u = goal.translation - lin.tcp_positions[0]
    u /= np.linalg.norm(u)

    def off_line(p):
        return np.max(np.linalg.norm(np.cross(p - lin.tcp_positions[0], u), axis=1))
    assert off_line(lin.tcp_positions) < 1e-4 < 1e-2 < off_line(ptp.tcp_positions)


def test_tcp_paths_and_bezier_tau_figures(tmp_path):
    start = _pose(0.45, 0.1, 0.45)
    circ = plan_circ(start, np.array([0.35, 0.25, 0.45]), _pose(0.25, 0.1, 0.45), LIMITS)
    poses = [start, _pose(0.4, 0.25, 0.4), _pose(0.3, 0.2, 0.45), _pose(0.25, 0.35, 0.4)]
    curves, paths = {}, []
    for tau in (1.0, 1.3):
        spline = plan_spline(poses, LIMITS, kind='bezier', tau=tau)
        curves[tau] = spline.sample_arrays(plotting.sample_times(spline.duration, 100.0))[0]
    for label, ct in (('CIRC', circ), ('Bezier', spline)):
        positions = ct.sample_arrays(plotting.sample_times(ct.duration, 100.0))[0]
        paths.append(plotting.TcpPath(label, positions, ct.waypoints, ct.circle_center))
    _check_png(plotting.plot_tcp_paths(paths, tmp_path / 'tcp.png'), 1000, 500)
    points = np.array([p.translation for p in poses])
    rgb = _check_png(plotting.plot_bezier_tau(curves, points, tmp_path / 'tau.png'), 700, 500)
    assert _has_color(rgb, 'tab:blue') and _has_color(rgb, 'tab:orange')
    # The two tau values give different curves, so the figure can show a difference.
    assert np.max(np.abs(curves[1.0][len(curves[1.0]) // 3]
                         - curves[1.3][len(curves[1.3]) // 3])) > 1e-3


def test_plane_coordinates_keep_distances_of_planar_points():
    rng = np.random.default_rng(3)
    uv = rng.normal(size=(6, 2))
    rotation = pin.exp3(np.array([0.3, -0.5, 0.8]))
    pts = np.column_stack([uv, np.zeros(6)]) @ rotation.T + np.array([0.4, 0.1, 0.3])
    (flat,) = plotting.plane_coordinates(pts)
    d3 = np.linalg.norm(pts[:, None] - pts[None], axis=2)
    d2 = np.linalg.norm(flat[:, None] - flat[None], axis=2)
    np.testing.assert_allclose(d2, d3, atol=1e-12)


def test_speed_override_figure(tmp_path):
    """A PTP played by the executor with override changes: velocities and the override."""
    traj = plan_ptp(START, GOAL, VMAX, AMAX, sync='full')
    ex = MotionExecutor(START, VMAX, AMAX)
    ex.submit(Motion(traj, 'a'), 0.0)
    changes = [(0.3, 0.5), (0.9, 0.0), (1.6, 1.0)]
    t = np.arange(0.0, 4.0, 4e-3)
    qd = []
    for ti in t:
        for when, value in changes:
            if when == round(ti, 6):
                ex.set_override(value, ti)
        qd.append(ex.tick(ti).qd)
    qd = np.array(qd)
    assert np.max(np.abs(qd[(t > 1.2) & (t < 1.6)])) == 0.0     # standing still at 0
    path = plotting.plot_speed_override(t, qd, changes, tmp_path / 'override.png',
                                        planned=traj, max_velocity=VMAX,
                                        joint_names=[f'j{i}' for i in range(6)])
    rgb = _check_png(path, 900, 550)
    assert _has_color(rgb, 'tab:blue') and _has_color(rgb, 'tab:brown')
    with pytest.raises(ValueError, match='3 times for 2 velocity rows'):
        plotting.plot_speed_override(t[:3], qd[:2], changes, tmp_path / 'bad.png')


def test_blended_path_figure_against_the_exact_stop(tmp_path):
    settings = PlannerSettings.from_flat({'blend_radius': 0.04})
    planner = Planner(load_robot(settings), settings)
    p0 = planner.tcp_pose(START)
    corners = [[0.15, 0.0, 0.0], [0.15, 0.15, 0.0], [0.0, 0.15, 0.0]]
    items = [SequenceItem('lin', pin.SE3(p0.rotation, p0.translation + c)) for c in corners]
    blended = planner.plan_sequence(START, items)
    exact = planner.plan_sequence(START, [SequenceItem('lin', i.target, 0.0) for i in items])
    assert [b['radius'] for b in blended.info['blends']] == [0.04, 0.04]
    out = plotting.plot_blended_path(blended, exact, tmp_path / 'blend.png')
    _check_png(out, 1200, 800)
