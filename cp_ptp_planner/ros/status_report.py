"""The words of ``~/status``: executor events as status messages, published off the stream.

:func:`event_status` turns one :class:`~cp_ptp_planner.core.executor.ExecutorEvent` into the
level, message and values of its ``~/status`` message; :class:`StatusQueue` publishes them
from a thread of its own, so that the setpoint stream never waits for a publish or a log
line. No rclpy here.
"""

import queue
import threading

#: Executor event details copied into the status values as they are.
EVENT_VALUES = ('duration', 'slowdown_factor', 'progress', 'reason', 'blended',
                'blend_radius_start', 'blend_radius_end', 'blended_from', 'blended_into')


def stamp_text_ns(ns):
    """Write a node-clock time in integer nanoseconds exactly: ``'<sec>.<9 digits>'``.

    The ``stamp`` value of the statuses: equal to the ``header.stamp`` of the setpoint at
    that grid time to the nanosecond (a float of seconds since the epoch resolves only
    about 0.2 us, and six decimals put a grid stamp on the wrong side of a comparison).
    """
    ns = int(ns)
    return f'{ns // 1_000_000_000}.{ns % 1_000_000_000:09d}'


def event_status(event, stamp_ns, why='', exact_vector=repr):
    """Level, message and values of the ``~/status`` message of one executor event.

    :param event: an :class:`~cp_ptp_planner.core.executor.ExecutorEvent`.
    :param stamp_ns: the node-clock time (ns) of the event, on the setpoint grid.
    :param why: what caused a ``stopped`` event (``'by ~/stop'``, ``'replaced by ...'``).
    :param exact_vector: writes a vector with every digit (the end ``position``).
    :returns: ``(level, message, values)``; ``missed_periods`` is the caller's to add.
    """
    info = dict(event.info)
    rid = event.request_id
    kind = info.get('kind', '')
    values = {'request_id': rid if rid is not None else '',
              'request_stamp': info.get('request_stamp', ''),
              'motion_type': kind}
    for key in EVENT_VALUES:
        if key in info:
            values[key] = info[key]
    if 'position' in info:
        # Exactly (not to 6 digits): a script waits for joint_states to get there.
        values['position'] = exact_vector(info['position'])
    values['stamp'] = stamp_text_ns(stamp_ns)
    if event.kind == 'started':
        return 'OK', f'request {rid} ({kind}) started', values
    if event.kind == 'finished' and info.get('blended'):
        return 'OK', (f'request {rid} ({kind}) finished: blended into request '
                      f'{info.get("blended_into", "")} at '
                      f'{float(info.get("blend_radius_end", 0.0)):.4g} m (position: the '
                      'middle of the transition, passed without stopping)'), values
    if event.kind == 'finished':
        return 'OK', f'request {rid} ({kind}) finished at its goal', values
    if event.kind == 'stopped':
        return 'WARN', (f'request {rid} ({kind}) stopped at '
                        f'{100 * float(info.get("progress", 0.0)):.0f} % of its motion'
                        + (f' ({why})' if why else '')), values
    if event.kind == 'dropped':
        return 'WARN', (f'request {rid} ({kind}) dropped from the queue before it started'
                        f' ({info.get("reason", "stop")})'), values
    if event.kind == 'held':
        return 'OK', ('holding' + (f' request {rid} ({kind})' if rid is not None else '')
                      + ': decelerating along the path and waiting for ~/hold false'), values
    if event.kind == 'resumed':
        return 'OK', 'resumed' + (f' request {rid} ({kind})' if rid is not None else ''), values
    return 'OK', f'{event.kind} {rid}', values


class StatusQueue:
    """Run status publications in order, in a thread of their own.

    :param name: the thread's name.
    :param on_error: called without arguments inside ``except`` when a job raised (the
        caller formats the traceback, if it logs one).
    """

    def __init__(self, name='status', on_error=None):
        self._jobs = queue.SimpleQueue()
        self._on_error = on_error
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def put(self, job):
        """Run ``job()`` after the jobs put before it."""
        self._jobs.put(job)

    def flush(self, timeout=5.0):
        """Wait until every job put so far has run; ``True`` on success."""
        done = threading.Event()
        self._jobs.put(done.set)
        return done.wait(timeout)

    def stop(self, timeout=5.0):
        """Run what is queued, then end the thread."""
        self._jobs.put(None)
        if self._thread is not threading.current_thread():
            self._thread.join(timeout)

    def _run(self):
        while True:
            job = self._jobs.get()
            if job is None:
                return
            try:
                job()
            except Exception:  # noqa: B902  a failed publication must not end the queue
                if self._on_error is not None:
                    self._on_error()
