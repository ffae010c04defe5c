"""Take the longest periods of a ``bench/stream.py --save`` run apart: publish() or delivery.

Usage: ``python bench/stream_periods.py DIR/1000hz_1_2readers.npz [...] [--top N]``.

For each saved server run (the streaming process's trace: grid stamp, begin and end of
each ``publish()``; the recorder's setpoints with their DDS receive times; the motions'
windows), this prints:

- the streaming process's own side: how late it began publishing after each grid time
  (wake-up and slot read) and how long ``publish()`` took (p50, p99, p99.9, max, and the
  calls over 0.5 and 1 ms), and the grid points it skipped inside a motion with where they
  were (grid points since the motion's first setpoint) and why: slept through, after a
  ``publish()`` that returned more than 3/4 period after the first of them or a wake-up
  that late, or read before its slot was written. The trace's wake-up times tell which
  (``PublishTrace``); a trace saved without them (3 columns) is judged by the publish
  times alone, where a wake-up 0.75-1.25 periods late looks like an unwritten slot (the
  process publishes the next grid point on time or early);
- the recorder's side, per kind of motion (PTP, LIN, PTP while a LIN is planned): the
  ``top`` longest period errors, each split into the change of the ``publish()`` return
  times (the process's part) and the change of the delivery time (DDS receive minus the
  return of ``publish()``), which add up to the period's deviation (a grid point the process
  skipped shows as a whole period in the ``publish()`` part).
"""

import argparse
import sys

import numpy as np

#: Motion kinds in the saved windows.
KINDS = {0: 'PTP', 1: 'LIN', 2: 'PTP while a LIN is planned'}


def inside_motions(stamps, spans):
    """Which steps between consecutive ``stamps`` lie inside one motion of ``spans``.

    :param stamps: ``(N,)`` setpoint stamps, ns, ascending.
    :param spans: ``(M, 2)`` saved with the run (``motions``: each motion's first and last
        stamp, from the server's status messages).
    :returns: ``(N - 1,)`` bool: both ends of the step in the same span. Two motions one
        after the other (the next request sent when the last one ended) leave a gap of a
        few grid points that is no missed period.
    """
    stamps = np.asarray(stamps, dtype=np.int64)
    if len(spans) == 0:
        return np.zeros(max(len(stamps) - 1, 0), dtype=bool)
    span = np.searchsorted(spans[:, 0], stamps, side='right') - 1
    within = (span >= 0) & (stamps <= spans[np.maximum(span, 0), 1])
    return within[:-1] & within[1:] & (span[:-1] == span[1:])


def trace_steps(rows, period_ns, spans=None):
    """Grid steps between consecutive trace rows and which lie inside a motion.

    :param rows: the trace rows (the stamp in the first column).
    :param spans: the motions (see :func:`inside_motions`); ``None`` (a file saved before
        they were): a gap of up to 4 grid points counts as inside a motion.
    :returns: ``(steps, inside)``, both ``(N - 1,)``: periods from each row to the next (1
        when nothing was skipped), and the mask.
    """
    steps = np.round(np.diff(rows[:, 0]) / period_ns).astype(int)
    return steps, (steps <= 4 if spans is None else inside_motions(rows[:, 0], spans))


def publish_side(rows, period_ns, spans=None):
    """Lines about the streaming process's trace ``rows``.

    Per published setpoint (ns): stamp, begin and end of ``publish()``; in a trace with 5
    columns also the wake-up of the step that published it and the stamp it slept to.

    ``spans``: the motions, as :func:`trace_steps` takes them.
    """
    stamps, begin, end = rows[:, 0], rows[:, 1], rows[:, 2]
    late = (begin - stamps) * 1e-6
    took = (end - begin) * 1e-6
    lines = [f'  publish() began after its grid time [ms]: p50 {np.median(late):.3f}, p99 '
             f'{np.percentile(late, 99):.3f}, max {late.max():.3f}',
             f'  publish() took [ms]: p50 {np.median(took):.3f}, p99 '
             f'{np.percentile(took, 99):.3f}, p99.9 {np.percentile(took, 99.9):.3f}, max '
             f'{took.max():.3f}; over 0.5 ms {int(np.sum(took > 0.5))}, over 1 ms '
             f'{int(np.sum(took > 1.0))} of {len(rows)}']
    steps, inside = trace_steps(rows, period_ns, spans)
    position = np.zeros(len(rows), dtype=int)
    for i in range(1, len(rows)):
        position[i] = position[i - 1] + steps[i - 1] if inside[i - 1] else 0
    for i in np.where(inside & (steps > 1))[0]:
        if rows.shape[1] >= 5:
            before = skip_cause(rows, i, period_ns)[1]
        elif took[i] * 1e6 > 0.75 * period_ns:
            before = f'a publish() of {took[i]:.3f} ms'
        elif late[i + 1] * 1e6 > 0.25 * period_ns:
            before = f'a wake-up {late[i + 1]:.3f} ms late'
        else:
            before = ('neither a long publish() nor a wake-up over 1.25 periods late: the slot '
                      'was not written, or the wake-up was 0.75-1.25 periods late (a trace '
                      'without wake-up times)')
        lines.append(f'  skipped {steps[i] - 1} grid point(s) after grid point {position[i]} '
                     f'of a motion: {before}')
    return lines


#: The kinds of :func:`skip_cause`, in the order :func:`skip_counts` reports them.
SKIP_KINDS = ('late wake-up', 'late step', 'not written')


def skip_counts(rows, period_ns, steps, inside):
    """Grid points the process skipped inside motions, per kind, ``{kind: count}``.

    By :func:`skip_cause`, for the ``steps`` and ``inside`` of :func:`trace_steps`;
    ``None`` for a trace without wake-up times (3 columns).
    """
    if rows.shape[1] < 5 or len(rows) < 2:
        return None
    counts = dict.fromkeys(SKIP_KINDS, 0)
    for i in np.where(inside & (steps > 1))[0]:
        counts[skip_cause(rows, i, period_ns)[0]] += int(steps[i] - 1)
    return counts


def skip_cause(rows, i, period_ns):
    """Why the grid points between trace rows ``i`` and ``i + 1`` were skipped (5 columns).

    :returns: ``(kind, words)``, the kind one of :data:`SKIP_KINDS`.

    The step that published row ``i + 1`` slept to the stamp in its last column and woke at
    the time in its fourth. When it slept to the first grid point skipped, it woke too late
    for it (more than 3/4 period: the process then goes on with the grid point due) and
    slept through them: after a step that ended that late (row ``i``'s ``publish()``
    returned then) or a late wake-up. When it slept to a later grid point, a step before it
    read a skipped grid point and published nothing: that slot was not written yet.
    """
    first_skipped = rows[i, 0] + period_ns
    slept_to, woke = rows[i + 1, 4], rows[i + 1, 3]
    if slept_to > first_skipped:
        return 'not written', 'the slot was not written when the process read it'
    late = (woke - slept_to) * 1e-6
    ended = rows[i, 2] - slept_to
    if ended > 0.75 * period_ns:
        return 'late step', (f'the step before ended {ended * 1e-6:.3f} ms after the first '
                             f'of them (its publish() took '
                             f'{(rows[i, 2] - rows[i, 1]) * 1e-6:.3f} ms)')
    return 'late wake-up', f'a wake-up {late:.3f} ms late'


def recorder_side(data, period_ns, top):
    """Lines about the recorder's longest period errors, split into publish and delivery."""
    rows = data['trace']
    end_of = dict(zip(rows[:, 0].tolist(), rows[:, 2].tolist()))
    setpoints, stamps = data['setpoints'], data['stamps']
    lines = []
    for code, name in KINDS.items():
        items = []
        for kind, t0, t1 in data['windows']:
            if int(kind) != code:
                continue
            inside = (setpoints[:, 0] >= t0) & (setpoints[:, 0] <= t1)
            received, stamp = setpoints[inside, 1], stamps[inside]
            for j in range(len(received) - 1):
                error = (received[j + 1] - received[j]) * 1e9 - period_ns
                a, b = end_of.get(int(stamp[j])), end_of.get(int(stamp[j + 1]))
                if a is None or b is None:
                    continue
                publish = (b - a) - period_ns
                items.append((abs(error) * 1e-6, publish * 1e-6, (error - publish) * 1e-6))
        if not items:
            continue
        errors = np.array([item[0] for item in items])
        lines.append(f'  received, {name}: {len(items)} periods, error p99 '
                     f'{np.percentile(errors, 99):.3f} ms, max {errors.max():.3f} ms')
        for error, publish, delivery in sorted(items, reverse=True)[:top]:
            # Rounded first: a part of -0.0004 ms is +0.000, not -0.000.
            publish, delivery = round(publish, 3) + 0.0, round(delivery, 3) + 0.0
            lines.append(f'    {error:.3f} ms: publish() {publish:+.3f}, delivery '
                         f'{delivery:+.3f}')
    return lines


def main(argv=None):
    """Print the breakdown of each file; return the exit status."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('files', nargs='+', help='.npz files of bench/stream.py --save')
    parser.add_argument('--top', type=int, default=5, help='longest periods per motion kind')
    args = parser.parse_args(argv)
    for path in args.files:
        data = np.load(path)
        period_ns = int(round(1e9 / float(data['rate'])))
        print(f'{path}: {float(data["rate"]):g} Hz')
        if len(data['trace']) < 2:
            print('  no trace')
            continue
        spans = data['motions'] if 'motions' in data else None
        print('\n'.join(publish_side(data['trace'], period_ns, spans)
                        + recorder_side(data, period_ns, args.top)))
    return 0


if __name__ == '__main__':
    sys.exit(main())
