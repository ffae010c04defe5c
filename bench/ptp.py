"""PTP against Ruckig: durations and plan + 1 kHz sampling time on the same random moves.

Usage: ``python bench/ptp.py [--quick] [--moves N] [--seed S] [--jerk J] [--profiles P ...]
[--split] [--tick]``.

Ruckig (PyPI ``ruckig``) is run with a very high jerk limit (default 1e6, ``--jerk inf`` for
its acceleration-limited mode), so its profiles are effectively trapezoids; its
Synchronization ``No`` / ``Time`` / ``Phase`` is compared with our ``async`` / ``sync`` /
``full``. The same seeded 6-axis rest-to-rest moves (per-axis limits) go to both in the same
run. Printed per mode: the duration ratio ours / Ruckig (the trapezoid is time-optimal, so
``async`` and ``sync`` must match within 1e-3; checked, exit code 1 otherwise) and the time
ratio for planning plus sampling at 1 kHz: ours (``plan_ptp`` + one vectorised ``sample``)
against Ruckig (``calculate`` + an ``at_time`` loop). The sine profile has no Ruckig
counterpart: its rows compare its durations and times with Ruckig's trapezoid.

The jerk rows run our double-S (``profile='jerk'``) and Ruckig with the same per-axis jerk
limits (5..200 rad/s^3, drawn from their own seeded generator, so the moves of the other rows
stay the same): both are time-optimal, so ``async`` and ``sync`` must match within 1e-6
relative, and ``full`` must match Ruckig's Phase synchronisation wherever that is a straight
line (checked, exit code 1 otherwise).

``--split`` times only ours, planning (``plan_ptp``) and the 1 kHz ``sample`` apart, per
profile and sync mode: where our time goes.

``--tick`` times only ours, one sample at a time as a stream's producer takes it (one float
per 1 kHz tick): ``PTPSequence.sample(t)`` of three-point sequences (two segments) over all
their tick times, against the same times as one-element arrays (the array machinery the
float used to go through), per profile and sync mode; the two paths' values are compared
(equal to 1e-12, exit code 1 otherwise).
"""

import argparse
import math
import os
import pathlib
import sys
import time

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))
os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')

from cp_ptp_planner.core.ptp import plan_ptp, plan_ptp_sequence  # noqa: E402

RATE = 1000.0
N_AXES = 6
#: Relative duration tolerance of the jerk rows against Ruckig.
JERK_RTOL = 1e-6


def random_moves(n, seed):
    """Seeded random 6-axis moves: start, goal in [-pi, pi], per-axis limits."""
    rng = np.random.default_rng(seed)
    start = rng.uniform(-math.pi, math.pi, (n, N_AXES))
    goal = rng.uniform(-math.pi, math.pi, (n, N_AXES))
    vmax = rng.uniform(0.5, 3.0, (n, N_AXES))
    amax = rng.uniform(1.0, 10.0, (n, N_AXES))
    return start, goal, vmax, amax


def random_jerks(n, seed):
    """Seeded per-axis jerk limits (rad/s^3) for the jerk rows, from their own generator."""
    return np.random.default_rng([seed, 3]).uniform(5.0, 200.0, (n, N_AXES))


def timed_pair(moves, profile, sync, jerk, rounds, jerks=None):
    """Per move, time ours and Ruckig back to back, ``rounds`` times; keep each best.

    Interleaving move by move puts both under the same load on a noisy shared machine.

    :param jerk: Ruckig's jerk limit for the trapezoid and sine rows.
    :param jerks: ``(n, 6)`` jerk limits of the jerk rows (ours and Ruckig's), else None.
    :returns: ``(our durations, Ruckig durations, our seconds, Ruckig seconds)`` (sums of
        the per-move best times).
    """
    from ruckig import InputParameter, Result, Ruckig, Synchronization, Trajectory
    mode = {'async': Synchronization.No, 'sync': Synchronization.Time,
            'full': Synchronization.Phase}[sync]
    start, goal, vmax, amax = moves
    otg = Ruckig(N_AXES)
    inp = InputParameter(N_AXES)
    traj = Trajectory(N_AXES)
    jerk_list = [jerk] * N_AXES
    dt = 1.0 / RATE
    n = len(start)
    o_dur, r_dur = np.empty(n), np.empty(n)
    o_best, r_best = np.full(n, math.inf), np.full(n, math.inf)
    clock = time.perf_counter
    extra = {}
    for i in range(n):
        s_i, g_i, v_i, a_i = start[i], goal[i], vmax[i], amax[i]
        s_l, g_l, v_l, a_l = s_i.tolist(), g_i.tolist(), v_i.tolist(), a_i.tolist()
        if jerks is not None:
            extra = {'max_jerk': jerks[i]}
            jerk_list = jerks[i].tolist()
        for _ in range(rounds):
            t0 = clock()
            ours = plan_ptp(s_i, g_i, v_i, a_i, profile, sync, **extra)
            ours.sample(np.arange(0.0, ours.duration, dt))
            t1 = clock()
            inp.current_position = s_l
            inp.target_position = g_l
            inp.max_velocity = v_l
            inp.max_acceleration = a_l
            inp.max_jerk = jerk_list
            inp.synchronization = mode
            result = otg.calculate(inp, traj)
            at = traj.at_time
            for k in range(int(math.ceil(traj.duration * RATE))):
                at(k * dt)
            t2 = clock()
            o_best[i] = min(o_best[i], t1 - t0)
            r_best[i] = min(r_best[i], t2 - t1)
        if result != Result.Working:
            raise RuntimeError(f'Ruckig failed on move {i}: {result}')
        o_dur[i], r_dur[i] = ours.duration, traj.duration
    return o_dur, r_dur, float(np.sum(o_best)), float(np.sum(r_best))


def split_times(moves, profile, sync, rounds, jerks=None):
    """Ours only: planning and the 1 kHz sampling timed apart, per move best of ``rounds``.

    :returns: ``(plan seconds, sample seconds)``, the means over the moves.
    """
    start, goal, vmax, amax = moves
    n = len(start)
    plan_best, sample_best = np.full(n, math.inf), np.full(n, math.inf)
    clock = time.perf_counter
    extra = {}
    for _ in range(rounds):
        for i in range(n):
            if jerks is not None:
                extra = {'max_jerk': jerks[i]}
            t0 = clock()
            ours = plan_ptp(start[i], goal[i], vmax[i], amax[i], profile, sync, **extra)
            t1 = clock()
            ours.sample(np.arange(0.0, ours.duration, 1.0 / RATE))
            t2 = clock()
            plan_best[i] = min(plan_best[i], t1 - t0)
            sample_best[i] = min(sample_best[i], t2 - t1)
    return float(np.mean(plan_best)), float(np.mean(sample_best))


def print_split(moves, profiles, rounds, jerks):
    """Print where our time goes: planning against sampling, per profile and sync mode."""
    print('| profile | sync | plan us/move | sample us/move | plan share |')
    print('|---|---|---|---|---|')
    for profile in profiles:
        for sync in ('async', 'sync', 'full'):
            p, s = split_times(moves, profile, sync, rounds,
                               jerks if profile == 'jerk' else None)
            print(f'| {profile} | {sync} | {p * 1e6:.1f} | {s * 1e6:.1f} | '
                  f'{p / (p + s):.0%} |')


def ruckig_straight(moves, jerk, samples=11, tol=1e-6, jerks=None):
    """Which moves Ruckig's Phase synchronisation makes a straight line in joint space.

    Ruckig scales the leading axis's profile to the others (the slide's fully synchronous
    method) and falls back to Time synchronisation (not a straight line) when that would
    break another axis's limit.

    :param jerks: per-move jerk limits ``(n, 6)`` instead of the scalar ``jerk``.
    """
    from ruckig import InputParameter, Ruckig, Synchronization, Trajectory
    start, goal, vmax, amax = moves
    otg = Ruckig(N_AXES)
    inp = InputParameter(N_AXES)
    traj = Trajectory(N_AXES)
    out = np.zeros(len(start), dtype=bool)
    for i in range(len(start)):
        inp.current_position = start[i].tolist()
        inp.target_position = goal[i].tolist()
        inp.max_velocity = vmax[i].tolist()
        inp.max_acceleration = amax[i].tolist()
        inp.max_jerk = [jerk] * N_AXES if jerks is None else jerks[i].tolist()
        inp.synchronization = Synchronization.Phase
        otg.calculate(inp, traj)
        d = goal[i] - start[i]
        dev = 0.0
        for t in np.linspace(0.0, traj.duration, samples):
            p = np.array(traj.at_time(t)[0]) - start[i]
            dev = max(dev, float(np.max(np.abs(p - (p @ d) / (d @ d) * d))))
        out[i] = dev <= tol * max(1.0, float(np.max(np.abs(d))))
    return out


def tick_times(moves, profile, sync, rounds, jerks=None):
    """Ours only: one float sample per 1 kHz tick of three-point sequences.

    Sequence ``i`` runs through the start and goal of moves ``i`` and ``i + 1``; every tick
    time is sampled as a float and as a one-element array, alternating per round.

    :returns: ``(float seconds per call, array seconds per call, largest difference)``.
    """
    start, goal, vmax, amax = moves
    clock = time.perf_counter
    best_f, best_a, calls, worst = math.inf, math.inf, 0, 0.0
    seqs = []
    for i in range(len(start) - 1):
        extra = {} if jerks is None else {'max_jerk': jerks[i]}
        seq = plan_ptp_sequence([start[i], goal[i], start[i + 1]], vmax[i], amax[i], profile,
                                sync, **extra)
        seqs.append((seq, np.arange(0.0, seq.duration, 1.0 / RATE).tolist()))
    for _ in range(rounds):
        t_f = t_a = 0.0
        calls = 0
        for seq, ticks in seqs:
            sample = seq.sample
            t0 = clock()
            for t in ticks:
                sample(t)
            t1 = clock()
            for t in ticks:
                sample(np.array([t]))
            t_f, t_a = t_f + t1 - t0, t_a + clock() - t1
            calls += len(ticks)
        best_f, best_a = min(best_f, t_f), min(best_a, t_a)
    for seq, ticks in seqs:
        for t in ticks[::37]:
            for x, y in zip(seq.sample(t), seq.sample(np.array([t]))):
                worst = max(worst, float(np.max(np.abs(x - y[0]))))
    return best_f / calls, best_a / calls, worst


def print_tick(moves, profiles, rounds, jerks):
    """Print the per-call time of one float sample against one-element arrays."""
    print('| profile | sync | float us/call | 1-element array us/call | ratio | max diff |')
    print('|---|---|---|---|---|---|')
    ok = True
    for profile in profiles:
        for sync in ('async', 'sync', 'full'):
            f, a, worst = tick_times(moves, profile, sync, rounds,
                                     jerks if profile == 'jerk' else None)
            ok &= worst <= 1e-12
            print(f'| {profile} | {sync} | {f * 1e6:.1f} | {a * 1e6:.1f} | {f / a:.3f}x | '
                  f'{worst:.1e} |')
    return ok


def main(argv=None):
    """Run the benchmark, print the table; return 1 if a time-optimality check fails."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--quick', action='store_true', help='100 moves instead of 1000')
    parser.add_argument('--moves', type=int, default=None, help='number of random moves')
    parser.add_argument('--seed', type=int, default=7, help='random seed of the moves')
    parser.add_argument('--rounds', type=int, default=3,
                        help='timing rounds per move (ours and Ruckig back to back; best kept)')
    parser.add_argument('--jerk', type=float, default=1e6,
                        help='Ruckig jerk limit (rad/s^3), very high: effectively a trapezoid')
    parser.add_argument('--profiles', nargs='+', default=['trapezoid', 'sine', 'jerk'],
                        choices=['trapezoid', 'sine', 'jerk'], help='rows to run')
    parser.add_argument('--split', action='store_true',
                        help='only ours: planning and sampling timed apart (no Ruckig)')
    parser.add_argument('--tick', action='store_true',
                        help='only ours: one float sample per 1 kHz tick against 1-element '
                             'arrays (no Ruckig)')
    args = parser.parse_args(argv)
    n = args.moves or (100 if args.quick else 1000)
    moves = random_moves(n, args.seed)
    if args.split:
        print(f'{n} seeded random {N_AXES}-axis moves (seed {args.seed}); load average '
              f'{os.getloadavg()[0]:.2f}; per move best of {args.rounds}')
        print_split(moves, args.profiles, args.rounds, random_jerks(n, args.seed))
        return 0
    if args.tick:
        n = args.moves or (20 if args.quick else 100)
        moves = random_moves(n, args.seed)
        print(f'{n - 1} three-point sequences of seeded random {N_AXES}-axis moves (seed '
              f'{args.seed}); load average {os.getloadavg()[0]:.2f}; best of {args.rounds} '
              f'rounds')
        return 0 if print_tick(moves, args.profiles, args.rounds,
                               random_jerks(n, args.seed)) else 1
    print(f'{n} seeded random {N_AXES}-axis moves (seed {args.seed}), per-axis limits; '
          f'sampling at {RATE:g} Hz; Ruckig {ruckig_version()} with jerk limit {args.jerk:g}; '
          f'per move best of {args.rounds} back-to-back runs')
    rows = []
    ok = True
    straight = ruckig_straight(moves, args.jerk)
    jerks = random_jerks(n, args.seed)
    straight_jerk = ruckig_straight(moves, None, jerks=jerks)
    for profile in args.profiles:
        for sync in ('async', 'sync', 'full'):
            o_dur, r_dur, best_o, best_r = timed_pair(
                moves, profile, sync, args.jerk, args.rounds,
                jerks if profile == 'jerk' else None)
            ratio = o_dur / r_dur
            rel = float(np.max(np.abs(ratio - 1.0)))
            if profile == 'jerk' and sync in ('async', 'sync'):
                check = f'{"ok" if rel <= JERK_RTOL else "FAIL"} (1e-6: {rel:.1e})'
                ok &= rel <= JERK_RTOL
            elif profile == 'jerk' and np.any(straight_jerk):
                rel_line = float(np.max(np.abs(ratio[straight_jerk] - 1.0)))
                check = (f'{"ok" if rel_line <= JERK_RTOL else "FAIL"} (1e-6: {rel_line:.1e}) '
                         f'on the {int(straight_jerk.sum())} Ruckig straight lines')
                ok &= rel_line <= JERK_RTOL
            elif profile == 'trapezoid' and sync in ('async', 'sync'):
                check = 'ok' if rel <= 1e-3 else 'FAIL'
                ok &= rel <= 1e-3
            elif profile == 'trapezoid' and sync == 'full' and np.any(straight):
                # Where Ruckig's Phase result is a straight line, ours must match it.
                rel_line = float(np.max(np.abs(ratio[straight] - 1.0)))
                check = (f'{"ok" if rel_line <= 1e-3 else "FAIL"} on the {int(straight.sum())} '
                         f'Ruckig straight lines')
                ok &= rel_line <= 1e-3
            else:
                check = '-'
            rows.append((profile, sync, float(np.min(ratio)), float(np.median(ratio)),
                         float(np.max(ratio)), check, best_o / n * 1e3, best_r / n * 1e3,
                         best_o / best_r))
    head = ('profile', 'sync', 'duration ratio min', 'median', 'max', 'check',
            'ours ms/move', 'Ruckig ms/move', 'time ours/Ruckig')
    print('| ' + ' | '.join(head) + ' |')
    print('|' + '|'.join('---' for _ in head) + '|')
    for p, s, lo, med, hi, check, om, rm, tr in rows:
        print(f'| {p} | {s} | {lo:.6f} | {med:.6f} | {hi:.6f} | {check} | {om:.3f} | '
              f'{rm:.3f} | {tr:.3f}x |')
    print(f'duration ratio = ours / Ruckig (trapezoid-like Ruckig, No/Time/Phase sync); Ruckig '
          f'Phase gave a straight line on {int(straight.sum())} of {n} moves and fell back to '
          f'Time sync (not straight) on the rest, where our straight line is longer. '
          f'time = plan + sample at 1 kHz per move (ours: plan_ptp + sample; Ruckig: '
          f'calculate + at_time loop). Check: trapezoid within 1e-3 (Ruckig with jerk '
          f'{args.jerk:g} is nearly a trapezoid); jerk within 1e-6 with the same jerk limits '
          f'(5..200 rad/s^3 per axis), where Ruckig Phase gave a straight line on '
          f'{int(straight_jerk.sum())} of {n} moves.')
    return 0 if ok else 1


def ruckig_version():
    """Installed Ruckig version (for the table header)."""
    try:
        from importlib.metadata import version
        return version('ruckig')
    except Exception:  # pragma: no cover - informational only
        return '?'


if __name__ == '__main__':
    sys.exit(main())
