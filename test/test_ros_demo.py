"""The ``make demo`` showcase: its program is feasible, its short run passes through ROS."""

import io
import json
import os
import subprocess
import sys

import matplotlib.image
import numpy as np
import pytest

from cp_ptp_planner import demo
from cp_ptp_planner.core.planner import load_robot, Planner
from cp_ptp_planner.core.sequence import plan_lin_path
from cp_ptp_planner.core.settings import PlannerSettings

PNG_SIGNATURE = b'\x89PNG\r\n\x1a\n'


def _dry_run(robot_name, short):
    """Plan the whole program with the core planner (no ROS), step after step."""
    settings = PlannerSettings.from_flat({'robot': robot_name})
    robot = load_robot(settings)
    planner = Planner(robot, settings)
    q = robot.home.copy()
    plans = []
    for step in demo.build_program(robot, short=short):
        if step.params:
            settings = settings.with_changes(step.params)
            planner.settings = settings
        if step.kind == 'ptp':
            plan = planner.plan_ptp_joints(q, step.target[None, :])
        elif step.kind == 'go_home':
            plan = planner.plan_home(q)
        elif step.kind == 'ptp_pose':
            plan = planner.plan_ptp_pose(q, step.target)
        elif step.kind in ('lin', 'move_lin'):
            plan = planner.plan_lin(q, step.target)
        elif step.kind == 'circ':
            plan = planner.plan_circ(q, *step.target)
        elif step.kind == 'lin_path':
            plan = plan_lin_path(planner, q, step.target)
        else:
            plan = planner.plan_spline(q, step.target)
        plans.append((step, plan))
        q = plan.positions[-1]
    return robot, plans


@pytest.mark.timeout(120)
@pytest.mark.parametrize('robot_name', ['ur5', 'panda'])
def test_program_is_feasible_for_both_robots(robot_name):
    robot, plans = _dry_run(robot_name, short=False)
    kinds = {step.kind for step, _ in plans}
    assert kinds == {'go_home', 'ptp', 'ptp_pose', 'lin', 'move_lin', 'circ', 'spline',
                     'lin_path'}
    tags = {step.tag: plan for step, plan in plans if step.tag}
    for profile in ('trapezoid', 'sine'):
        for sync in ('async', 'sync', 'full'):
            assert f'sync:{profile}:{sync}' in tags
    assert tags['slowed'].slowdown_factor > 1.2
    for step, plan in plans:
        if not step.expect_slowdown and step.kind in ('lin', 'move_lin', 'circ'):
            assert plan.slowdown_factor < 1.0 + 1e-9, step.label
    # The CIRC really is longer than half a circle.
    circ = tags['circ']
    radial = circ.tcp_positions - circ.circle_center
    np.testing.assert_allclose(np.linalg.norm(radial, axis=1), 0.08, atol=1e-4)
    angles = np.unwrap(np.arctan2(radial[:, 1], radial[:, 0]))
    assert abs(angles[-1] - angles[0]) > np.pi * 1.2
    # The blended program flies by its three corners at the demo's radius, faster.
    blended = tags['blended']
    assert [b['radius'] for b in blended.info['blends']] == [demo.BLEND_RADIUS] * 3
    assert blended.duration < blended.info['exact_stop_duration']
    # The program ends at home.
    np.testing.assert_allclose(plans[-1][1].positions[-1], robot.home, atol=1e-9)


def test_polyline_distance():
    line = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0]])
    points = np.array([[0.5, 0.2, 0.0], [1.3, 0.5, 0.0], [-1.0, 0.0, 0.0], [1.0, 1.0, 2.0]])
    np.testing.assert_allclose(demo.polyline_distance(points, line), [0.2, 0.3, 1.0, 2.0])
    np.testing.assert_allclose(demo.polyline_distance(points[:1], line[:1]),
                               [np.hypot(0.5, 0.2)])


def test_summary_table_marks_failures():
    good = demo.MotionResult('PTP sync', 'ptp', ok=True, duration=1.25, peak_velocity=0.5,
                             peak_acceleration=1.0, path_deviation=1e-6, slowdown=1.0)
    bad = demo.MotionResult('LIN', 'lin', ok=False, message='rejected: unreachable')
    lines = demo.summary_table([good, bad])
    assert 'motion' in lines[0] and 'slow-down' in lines[0]
    assert lines[3].split()[:5] == ['1', 'PTP', 'sync', 'ok', '1.250']
    assert '50.0%' in lines[3] and '100.0%' in lines[3] and '0.0010' in lines[3]
    assert 'FAILED' in lines[4] and lines[4].rstrip().endswith('-')
    assert demo.exit_status([good]) == 0
    assert demo.exit_status([good, bad]) == 1
    assert demo.exit_status([]) == 1
    assert 'FAILED: rejected: unreachable' in demo.progress_line(2, 2, bad)


@pytest.mark.ros
@pytest.mark.timeout(240)
def test_short_demo_runs_every_motion_through_ros(tmp_path):
    summary = tmp_path / 'summary.json'
    out_dir = tmp_path / 'plots'
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    proc = subprocess.run(
        [sys.executable, '-m', 'cp_ptp_planner.demo', '--short', '--robot', 'ur5',
         '--out', str(out_dir), '--summary-json', str(summary)],
        capture_output=True, text=True, timeout=220, env=env)
    assert proc.returncode == 0, proc.stdout[-4000:] + proc.stderr[-4000:]
    data = json.loads(summary.read_text(encoding='utf-8'))
    motions = data['motions']
    program = demo.build_program(load_robot(PlannerSettings()), short=True)
    assert [m['label'] for m in motions] == [s.label for s in program]
    for m in motions:
        assert m['ok'], m
        assert m['peak_velocity_fraction'] <= 1.0 + 1e-6, m
        assert m['peak_acceleration_fraction'] <= 1.0 + 1e-6, m
    moving = [m for m in motions if m['duration'] > 0]
    assert len(moving) >= len(motions) - 2
    for m, s in zip(motions, program):
        assert m['goal_error'] <= 1e-4, m   # the arm (joint_states) arrived at the goal
        if m['duration'] <= 0:
            continue
        # Setpoints were streamed, within the limits.
        assert m['setpoints'] >= 2 and m['measured_duration'] > 0.0, m
        assert m['stream_peak_velocity_fraction'] <= m['peak_velocity_fraction'] + 1e-9, m
        assert m['peak_velocity_fraction'] > 0.01, m
        if s.kind in ('lin', 'move_lin', 'circ', 'spline'):
            # The commanded TCP is on the ideal line / circle / spline.
            assert m['path_deviation'] < 1e-4, m
    by_tag = {s.tag: m for m, s in zip(motions, program) if s.tag}
    # Between the same poses, the PTP's TCP leaves the straight line, the LIN's does not.
    assert by_tag['ptp_p1_p2']['path_deviation'] > 0.01
    assert by_tag['lin_p1_p2']['path_deviation'] < 1e-4
    slowed = [m for m, s in zip(motions, program) if s.expect_slowdown]
    assert slowed and all(m['slowdown_factor'] > 1.2 for m in slowed)
    # Progress lines and the table on stdout.
    for i, s in enumerate(program, start=1):
        assert f'[{i:>2}/{len(program)}] {s.label}' in proc.stdout
    assert 'peak vel' in proc.stdout and 'slow-down' in proc.stdout
    assert f'{len(program)}/{len(program)} motions finished within the limits' in proc.stdout
    # The plots: listed, valid PNGs with content.
    expected = {'sync_modes_trapezoid.png', 'ptp_vs_lin.png', 'cp_paths.png',
                'bezier_tau.png', 'speed_override.png', 'blended_path.png'}
    assert {os.path.basename(p) for p in data['plots']} == expected
    for path in data['plots']:
        assert f'plot: {path}' in proc.stdout
        with open(path, 'rb') as f:
            assert f.read(8) == PNG_SIGNATURE
        image = matplotlib.image.imread(path)
        assert image.shape[0] >= 400 and image.shape[1] >= 700
        assert np.any(image[..., :3] < 0.9, axis=2).mean() > 0.01


@pytest.mark.ros
@pytest.mark.timeout(180)
def test_the_demo_freezes_the_start_up_heap_once_both_nodes_exist_before_spinning(
        monkeypatch):
    # The demo builds its nodes itself, not through run_node: it must freeze the heap
    # itself. An empty program: the nodes start, spin, publish, and the demo ends.
    events = []
    start_nodes = demo._start_nodes

    def recording_start_nodes(*args):
        nodes = start_nodes(*args)
        events.append(('nodes', sorted(node.get_name() for node in nodes)))
        return nodes

    class RecordingSpinThread(demo.SpinThread):
        def start(self):
            events.append('spin')
            return super().start()
    monkeypatch.setattr(demo, 'build_program', lambda robot, short=False: [])
    monkeypatch.setattr(demo, '_start_nodes', recording_start_nodes)
    monkeypatch.setattr(demo, 'SpinThread', RecordingSpinThread)
    # The recorder stands in for gc.freeze: the test session's heap stays as it was.
    monkeypatch.setattr(demo, 'freeze_start_up_heap', lambda: events.append('freeze'))
    args = demo.build_parser().parse_args(['--short', '--no-plots', '--robot', 'ur5'])
    out = io.StringIO()
    assert demo.run(args, out=out) == 1, out.getvalue()   # no motion ran
    assert events == [('nodes', ['arm_sim', demo.SERVER]), 'freeze', 'spin']
    assert '0/0 motions finished' in out.getvalue()


def test_unknown_robot_exits_1_with_a_message():
    proc = subprocess.run([sys.executable, '-m', 'cp_ptp_planner.demo', '--robot', 'nosuch',
                           '--short'], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1
    assert "cp-ptp-demo: error: unknown robot 'nosuch'; valid names are:" in proc.stderr
