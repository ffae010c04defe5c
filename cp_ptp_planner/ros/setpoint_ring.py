"""A shared-memory ring of setpoints between the server and its streaming process.

No rclpy here. The trajectory server's stream thread produces the setpoint of grid point
``k`` a short horizon before its deadline and writes it into slot ``k % slots``
(:meth:`SetpointRing.write`); the streaming process (:mod:`cp_ptp_planner.ros.stream_process`)
reads slot ``k`` at the deadline of ``k`` (:class:`SlotConsumer`), publishes it and writes
back what it did with it.

Per slot: the grid index ``k``, ``q``, ``qd``, ``qdd``, a request code (an integer the
producer maps to its request id), the consumer's verdict (published or missed) and a
sequence word written last: ``-1`` while the producer writes, ``k`` once the slot is
complete. A reader copies the slot and checks the sequence word before and after the copy,
so it never uses a torn slot (a seqlock with one writer).

The control words: the newest grid index produced, the newest handled by the consumer
(published or counted as missed), whether the stream is awake, a consumer-ready flag, the
counts of published and missed setpoints, the subscriptions matched by the consumer's
publisher and when that number last changed, until when the consumer keeps its grid
although nothing is produced (warm: a request is being planned), and the scheduling the
consumer got (its SCHED_FIFO priority, 0, or the error number of a refusal).
"""

import time

import numpy as np

from cp_ptp_planner.ros.setpoint_stream import sleep_until

#: Consumer verdicts of a slot.
PENDING, PUBLISHED, MISSED = 0, 1, 2
#: Control words.
(_PRODUCED, _HANDLED, _AWAKE, _READY, _PUBLISHED_COUNT, _MISSED_COUNT, _MATCHED,
 _MATCHED_NS, _WARM_NS, _SCHEDULING) = range(10)
_CONTROL_WORDS = 10
#: Integer words per slot: k, request code, verdict, sequence.
_K, _CODE, _VERDICT, _SEQ = range(4)
_INT_WORDS = 4
#: Sequence word of a slot being written.
WRITING = -1
#: Nothing produced or handled yet.
NONE = np.iinfo(np.int64).min


def ring_bytes(n_joints, slots):
    """Size in bytes of a ring of ``slots`` slots for ``n_joints`` joints."""
    return 8 * (_CONTROL_WORDS + slots * (_INT_WORDS + 3 * n_joints))


class SetpointRing:
    """Numpy views of a ring in a buffer (a ``multiprocessing.shared_memory`` block's).

    :param buffer: a writable buffer of at least :func:`ring_bytes` bytes.
    :param n_joints: joints per setpoint.
    :param slots: slots in the ring (more than the horizon in periods, plus slack).
    :param init: fill the ring as empty (the creating side).
    """

    def __init__(self, buffer, n_joints, slots, init=False):
        self.n_joints = int(n_joints)
        self.slots = int(slots)
        ints = np.ndarray((_CONTROL_WORDS + self.slots * _INT_WORDS,), np.int64, buffer)
        self.control = ints[:_CONTROL_WORDS]
        # The same integer words as Python ints: the consumer's reads and marks index
        # them at every setpoint, without making a numpy view and scalar for each word.
        self._words = memoryview(buffer)[:ints.nbytes].cast('B').cast('q')
        self.ints = ints[_CONTROL_WORDS:].reshape(self.slots, _INT_WORDS)
        offset = ints.nbytes
        self.values = np.ndarray((self.slots, 3, self.n_joints), np.float64, buffer, offset)
        if init:
            self.ints[:] = 0
            self.ints[:, _SEQ] = WRITING
            self.values[:] = 0.0
            self.control[:] = 0
            self.control[_PRODUCED] = NONE
            self.control[_HANDLED] = NONE

    # ------------------------------------------------------------------ producer side

    def write(self, k, q, qd, qdd, code):
        """Write the setpoint of grid point ``k`` (the sequence word last).

        :returns: ``False`` when the consumer had passed ``k`` already without seeing it
            (too late: it is never published), else ``True``.
        """
        row = self.ints[k % self.slots]
        row[_SEQ] = WRITING
        values = self.values[k % self.slots]
        values[0] = q
        values[1] = qd
        values[2] = qdd
        row[_K] = k
        row[_CODE] = code
        row[_VERDICT] = PENDING
        row[_SEQ] = k
        if self.control[_PRODUCED] == NONE or k > self.control[_PRODUCED]:
            self.control[_PRODUCED] = k
        # The consumer marks a slot before it records it handled: a slot still pending
        # behind the handled mark was read (as absent) before it was complete.
        handled = self.control[_HANDLED]
        return bool(handled == NONE or handled < k or row[_VERDICT] != PENDING)

    def write_rows(self, first, setpoints, code):
        """Write the setpoints of the grid points from ``first`` on, one request's, in order.

        The same slots as :meth:`write` of each in turn; when the slots do not wrap around
        the ring they are written together: every sequence word marked first, the values,
        the sequence words last.

        :param first: the grid index of the first setpoint.
        :param setpoints: ``(N, 3, n)``: ``q``, ``qd``, ``qdd`` of each.
        :param code: the request code of all of them.
        :returns: how many the consumer had passed already without seeing them (too late:
            never published), as :meth:`write` returning ``False``.
        """
        count = len(setpoints)
        slot = first % self.slots
        if slot + count > self.slots:
            return sum(not self.write(first + i, *setpoints[i], code) for i in range(count))
        words = self._words
        at = [_CONTROL_WORDS + (slot + i) * _INT_WORDS for i in range(count)]
        for a in at:
            words[a + _SEQ] = WRITING
        self.values[slot:slot + count] = setpoints
        for i, a in enumerate(at):
            words[a + _K] = first + i
            words[a + _CODE] = code
            words[a + _VERDICT] = PENDING
        for i, a in enumerate(at):
            words[a + _SEQ] = first + i
        newest = first + count - 1
        produced = words[_PRODUCED]
        if produced == NONE or newest > produced:
            words[_PRODUCED] = newest
        # As write(): a slot still pending behind the handled mark was read as absent.
        handled = words[_HANDLED]
        if handled == NONE or handled < first:
            return 0
        return sum(words[a + _VERDICT] == PENDING for a in at[:handled - first + 1])

    def withdraw(self, k):
        """Make slot ``k`` absent again (a start undone after the consumer passed it).

        Its verdict is no longer read (:meth:`verdict` returns ``None``): a slot the
        consumer saw as absent or marked missed for a start that did not happen is not
        counted against the request that starts later instead.
        """
        row = self.ints[k % self.slots]
        if row[_SEQ] == k:
            row[_SEQ] = WRITING

    def verdict(self, k):
        """Return ``(verdict, request code)`` of grid point ``k`` (``None``: not in the ring)."""
        words, at = self._words, _CONTROL_WORDS + (k % self.slots) * _INT_WORDS
        if words[at + _SEQ] != k:
            return None
        return words[at + _VERDICT], words[at + _CODE]

    @property
    def produced(self):
        """The newest grid index produced, or ``None``."""
        value = int(self.control[_PRODUCED])
        return None if value == NONE else value

    @property
    def handled(self):
        """Return the newest grid index the consumer is done with, or ``None``."""
        value = int(self.control[_HANDLED])
        return None if value == NONE else value

    @property
    def published_count(self):
        """Setpoints the consumer published, in total."""
        return int(self.control[_PUBLISHED_COUNT])

    @property
    def missed_count(self):
        """Produced setpoints the consumer was too late for, in total."""
        return int(self.control[_MISSED_COUNT])

    @property
    def awake(self):
        """Tell whether the producer runs (the consumer may sleep when it does not)."""
        return bool(self.control[_AWAKE])

    @awake.setter
    def awake(self, value):
        self.control[_AWAKE] = 1 if value else 0

    @property
    def warm_until_ns(self):
        """Node-clock time (ns) until which the consumer keeps stepping its grid idle."""
        return int(self.control[_WARM_NS])

    @warm_until_ns.setter
    def warm_until_ns(self, value):
        self.control[_WARM_NS] = int(value)

    @property
    def ready(self):
        """Tell whether the consumer is up (its publisher exists)."""
        return bool(self.control[_READY])

    @ready.setter
    def ready(self, value):
        self.control[_READY] = 1 if value else 0

    @property
    def matched(self):
        """Subscriptions the consumer's publisher is matched with."""
        return int(self.control[_MATCHED])

    @matched.setter
    def matched(self, value):
        value = int(value)
        if value != self.control[_MATCHED]:
            self.control[_MATCHED_NS] = time.monotonic_ns()
        self.control[_MATCHED] = value

    @property
    def scheduling(self):
        """The consumer's scheduling: its SCHED_FIFO priority, 0 (normal), ``-errno`` (refused)."""
        return int(self.control[_SCHEDULING])

    @scheduling.setter
    def scheduling(self, value):
        self.control[_SCHEDULING] = int(value)

    @property
    def matched_since_ns(self):
        """``time.monotonic_ns()`` (one clock for every process) of the last match change."""
        return int(self.control[_MATCHED_NS])

    # ------------------------------------------------------------------ consumer side

    def read(self, k, out=None):
        """Copy of slot ``k``: ``(q, qd, qdd, code)``, or ``None`` (not produced, or torn).

        :param out: ``None`` (the arrays are new), or a writable ``(3, n_joints)`` float64
            array (a strided view will do) that the slot is copied into; the arrays
            returned are then its rows. Its contents are undefined when ``None`` is
            returned (the slot was overwritten while it was copied).
        """
        slot = k % self.slots
        words, at = self._words, _CONTROL_WORDS + slot * _INT_WORDS
        if words[at + _SEQ] != k:
            return None
        if out is None:
            values = self.values[slot].copy()
        else:
            values = out
            values[...] = self.values[slot]
        code = words[at + _CODE]
        if words[at + _SEQ] != k or words[at + _K] != k:
            return None     # overwritten while copying
        return values[0], values[1], values[2], code

    def mark(self, k, verdict):
        """Record the consumer's verdict on grid point ``k`` (if the slot still holds it)."""
        words, at = self._words, _CONTROL_WORDS + (k % self.slots) * _INT_WORDS
        if words[at + _SEQ] == k:
            words[at + _VERDICT] = verdict
        if verdict == PUBLISHED:
            words[_PUBLISHED_COUNT] += 1
        elif verdict == MISSED:
            words[_MISSED_COUNT] += 1

    def set_handled(self, k):
        """Record that the consumer is done with every grid point up to ``k``."""
        self._words[_HANDLED] = k


class SlotConsumer:
    """The streaming process's loop: publish slot ``k`` at the deadline of grid point ``k``.

    A wake-up later than 3/4 of a period goes on with the grid point then due; the produced
    slots in between are marked :data:`MISSED` (never published late), but for the newest
    slot produced when nothing is produced for the grid point due: that is the stream's
    last setpoint (a motion's end at rest, the goal), published late with its own stamp
    rather than lost, so the arm is not left on the setpoint before it. While the producer
    sleeps, the ring is not warm (:attr:`SetpointRing.warm_until_ns` passed) and every
    produced slot is handled, :meth:`run` waits in ``idle_wait``; woken, it goes on after
    the last grid point handled, so slots produced before a late wake-up are marked missed
    too (not left unseen). Warm, it steps its grid with nothing to publish: a motion from
    rest, whose first setpoint is due a few periods after its hand-over, then does not wait
    for the process to be scheduled after a wake-up.

    :param ring: the :class:`SetpointRing`.
    :param grid: a :class:`~cp_ptp_planner.ros.setpoint_stream.SetpointGrid`.
    :param publish: ``publish(k, q, qd, qdd)``.
    :param clock_ns: the node clock, ns.
    :param sleep: ``sleep(seconds)``.
    :param idle_wait: ``idle_wait()``: block until woken (or a while); ``False`` ends
        :meth:`run` (the parent is gone).
    :param after_step: ``after_step(k)``, called when grid point ``k`` is handled (the
        slack of the period: housekeeping).
    :param out: ``None``, or the ``(3, n)`` array every slot published is read into
        (:meth:`SetpointRing.read`): ``publish`` then gets its rows, e.g. the arrays of a
        :class:`~cp_ptp_planner.ros.stream_process.SetpointCdrWriter`'s bytes, filled in place.
    :param on_wake: ``None``, or ``on_wake(slept_to_ns, woke_ns)``, called at each step when
        it woke, before it publishes: the stamp of the grid point it slept to and the clock
        then (a :meth:`~cp_ptp_planner.ros.stream_process.PublishTrace.wake`).
    :param on_active: ``None``, or ``on_active()``, called by :meth:`run` before the first
        step after it was idle (or at its start): the stream is about to step its grid
        (the streaming process then holds its CPU latency request, and releases it in
        ``idle_wait``).
    """

    def __init__(self, ring, grid, publish, clock_ns=time.time_ns, sleep=time.sleep,
                 idle_wait=None, after_step=None, out=None, on_wake=None, on_active=None):
        self.ring = ring
        self._on_wake = on_wake
        self._on_active = on_active
        self._out = out
        self.grid = grid
        self._publish = publish
        self._clock_ns = clock_ns
        self._sleep = sleep
        self._idle_wait = idle_wait
        self._after_step = after_step
        self._next = None

    def _idle(self):
        ring = self.ring
        if ring.awake or self._clock_ns() < ring.warm_until_ns:
            return False
        produced = ring.produced
        return produced is None or (self._next is not None and self._next > produced)

    def step(self):
        """Sleep to the next grid point's deadline and handle it; returns its index."""
        grid = self.grid
        if self._next is None:
            self._next = grid.next_index(self._clock_ns())
        k = self._next
        sleep_until(grid.stamp_ns(k), self._clock_ns, self._sleep)
        woke = self._clock_ns()
        due = max(k, grid.due_index(woke))
        if self._on_wake is not None:
            self._on_wake(grid.stamp_ns(k), woke)
        ring = self.ring
        slot, index = ring.read(due, self._out), due
        if slot is None and due > k:
            # Nothing is due and the newest setpoint produced is among the grid points slept
            # through: the end of the stream (a motion's last setpoint, where the arm comes
            # to rest), published late rather than lost with the goal in it.
            newest = ring.produced
            if newest is not None and k <= newest < due:
                slot, index = ring.read(newest, self._out), newest
        for late in range(k, due):
            if late != index and ring.read(late) is not None:
                ring.mark(late, MISSED)
        if slot is not None:
            self._publish(index, *slot[:3])
            ring.mark(index, PUBLISHED)
        self.ring.set_handled(due)
        self._next = due + 1
        if self._after_step is not None:
            self._after_step(due)
        return due

    def run(self, stopping=lambda: False):
        """Handle grid points while awake, wait while idle, until ``stopping()``."""
        active = False
        while not stopping():
            if self._idle():
                active = False
                if self._idle_wait is not None and not self._idle_wait():
                    return
                if self._idle():
                    continue
                # Awake again: from the grid point now due, or the first one after the last
                # handled (within the ring) when slots were produced since.
                now_k = self.grid.next_index(self._clock_ns())
                handled, produced = self.ring.handled, self.ring.produced
                self._next = now_k
                if produced is not None and (handled is None or produced > handled):
                    oldest = now_k - self.ring.slots + 1
                    self._next = min(now_k, max(oldest, handled + 1 if handled is not None
                                                else oldest))
            if not active:
                active = True
                if self._on_active is not None:
                    self._on_active()
            self.step()
