"""Threads: the passes' work spread over the machine's cores, with results independent of their number.

A render's heavy passes (the camera pass's z-buffer and per-sample
reconstruction, shadow rays, shadow-map rendering, shading) work on chunks
of triangles, rays or samples whose results do not depend on the other
chunks.  :func:`parallel_map` runs such chunks on a thread pool kept per
process: NumPy releases the GIL in its large kernels and embreex in its
ray queries, so the chunks of one pass run side by side.  The split is a
function of the data only (never of the thread count) and the results are
joined in chunk order, so every thread count gives the same arrays to the
bit; ``threads=1`` runs the chunks in the caller's thread, one after the
other, as a plain loop.

Progress callbacks (which may raise ``core.Cancelled``, and which Blender
wants in its own thread) are only ever called from the caller's thread,
between chunks; a cancel stops the chunks not yet started and waits for the
running ones (one chunk each), so no worker writes into an array after the
call has returned.

:func:`beating` is for the one kind of step that cannot be cut: a
C call or a sort over a whole mesh.  It runs the step on a worker while the
caller's thread keeps calling ``progress`` every :data:`BEAT` seconds, so a
cancel is noticed at the next beat; the abandoned step stops at its own
next progress call (or runs out in the background, its result dropped).
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import contextvars
import os
import queue
import threading

BEAT = 0.1          # seconds between the progress calls of a step run by :func:`beating`

_POOL = None        # the process's ThreadPoolExecutor, grown when more threads are asked for
_POOL_SIZE = 0
_POOL_LOCK = threading.Lock()
_WORKER = threading.local()      # .active: this thread is one of the pool's (nested maps run inline)


_CURRENT = contextvars.ContextVar("chiaro_threads", default=1)


@contextlib.contextmanager
def using(threads):
    """Within the block, :func:`current` is ``threads`` (in this thread; resolved, >= 1).

    For the passes reached through other modules' classes (the shadow maps'
    rendering), which read the count instead of passing it down every layer.
    """
    token = _CURRENT.set(max(int(threads), 1))
    try:
        yield
    finally:
        _CURRENT.reset(token)


def current():
    """The thread count a :func:`using` block set in this thread (1 outside any)."""
    return 1 if in_worker() else _CURRENT.get()


def available():
    """The cores this process may run on (its CPU affinity where the system tells, else os.cpu_count())."""
    try:
        return max(len(os.sched_getaffinity(0)), 1)
    except (AttributeError, OSError):
        return max(os.cpu_count() or 1, 1)


def resolve(threads):
    """The thread count a ``threads`` setting means: None or 0 = :func:`available`, else the int itself.

    Raises ValueError for anything but None or an int >= 0 (the callers
    validate first and name their own field).
    """
    if threads is None or (isinstance(threads, int) and not isinstance(threads, bool) and threads == 0):
        return available()
    if isinstance(threads, bool) or not isinstance(threads, int) or threads < 0:
        raise ValueError(f"threads: must be None, 0 (all cores) or a positive whole number; got {threads!r}")
    return threads


def ranges(n, size):
    """(a, b) ranges cutting 0..n into consecutive pieces of ``size`` items (the last one at most 2 x size - 1).

    A function of n and size only, never of a thread count.  A last piece
    of a single item is joined to the one before it: NumPy's matrix product
    of a single row takes another code path than a block of rows (measured:
    the last bits of a (1, 3) @ (3, 4) product differ from the same row's in
    a block), and a piece of one row would change such a result.
    """
    size = max(int(size), 1)
    cuts = list(range(0, n, size)) + [n]
    if len(cuts) > 2 and cuts[-1] - cuts[-2] == 1:
        del cuts[-2]
    return list(zip(cuts[:-1], cuts[1:]))


def _pool(threads):
    global _POOL, _POOL_SIZE
    with _POOL_LOCK:
        if _POOL is None or _POOL_SIZE < threads:
            old = _POOL
            _POOL = concurrent.futures.ThreadPoolExecutor(max_workers=threads, thread_name_prefix="chiaro",
                                                          initializer=_mark_worker)
            _POOL_SIZE = threads
            if old is not None:
                old.shutdown(wait=False)
        return _POOL


def _mark_worker():
    _WORKER.active = True


def in_worker():
    """True inside a pool thread (a map started there runs inline: the pool never waits on itself)."""
    return getattr(_WORKER, "active", False)


def parallel_map(fn, items, threads=1, progress=None):
    """[fn(item) for item in items], the items spread over ``threads`` threads, results in item order.

    Parameters
    ----------
    fn : callable(item) -> result; the items' calls must not depend on one
        another (each writes its own slice of an output, say)
    items : sequence
    threads : int >= 1 (already resolved: :func:`resolve`)
    progress : callable(fraction, message) or None, called in the caller's
        thread as ``progress(i / len(items), None)`` before item i's result
        is taken (in order); may raise (core.Cancelled), which cancels the
        items not started, waits for the running ones and is re-raised.
    """
    items = list(items)
    n = len(items)
    if threads <= 1 or n <= 1 or in_worker():
        out = []
        for i, item in enumerate(items):
            if progress is not None:
                progress(i / n, None)
            out.append(fn(item))
        return out
    pool = _pool(threads)
    futures = []
    try:
        # At most `threads` items in flight: a cancel waits for at most that many.
        window = threads
        futures = [pool.submit(fn, item) for item in items[:window]]
        out = []
        for i in range(n):
            if progress is not None:
                progress(i / n, None)
            out.append(futures[i].result())
            if window < n:
                futures.append(pool.submit(fn, items[window]))
                window += 1
        return out
    except BaseException:
        for f in futures:
            f.cancel()
        concurrent.futures.wait(futures)
        raise


def started(fn, threads):
    """``fn()`` started on a pool thread, beside what the caller does next; its
    :class:`concurrent.futures.Future`, or None where it would not run beside anything
    (``threads`` <= 1, or already in a pool thread): the caller then does the work itself.

    For work a later stage needs and an earlier one does not touch (the shading's
    normals while the shadows are traced).  ``fn`` must not call a progress
    callback (those are the caller's thread's); the caller takes ``result()``
    before it uses what ``fn`` makes, and also before it returns or raises, so
    that no worker writes after the call has ended.
    """
    if threads <= 1 or in_worker():
        return None
    return _pool(threads).submit(fn)


_ENDED = object()    # polled_map(each_tick=True): an item's last event (a tick's message may be None)


def polled_map(fn, items, threads=1, progress=None, each_tick=False):
    """[fn(item, tick) for item in items] with all items running at once, results in item order.

    For a few long items (one per thread: the parts of a z-buffer, a cube
    map's faces), whose ``fn`` calls ``tick(fraction, message=None)`` between
    its own bounded steps.  In a pool, each tick records the item's fraction
    and the caller's thread calls ``progress(mean fraction, None)`` every
    :data:`BEAT` seconds, or, with ``each_tick``, ``progress(mean fraction,
    message)`` for every tick, in the order they came; once ``progress`` has
    raised, the next tick in every item raises too, the caller waits for the
    items to end (one step each) and re-raises.  With one thread the items
    run here in turn and ``tick`` calls ``progress`` directly (with its message).
    """
    items = list(items)
    n = len(items)
    if threads <= 1 or n <= 1 or in_worker() or progress is None:
        out = []
        for i, item in enumerate(items):
            def tick(fraction, message=None, i=i):
                if progress is not None:
                    progress((i + min(max(fraction, 0.0), 1.0)) / n, message)
            out.append(fn(item, tick))
        return out
    done = [0.0] * n
    stopped = [False]
    events = queue.SimpleQueue()          # each_tick: the ticks' messages, and _ENDED as an item ends

    def run(i):
        def tick(fraction, message=None):
            if stopped[0]:
                raise _Stopped("the caller stopped")
            done[i] = min(max(fraction, 0.0), 1.0)
            if each_tick:
                events.put(message)
        try:
            return fn(items[i], tick)
        finally:
            if each_tick:
                events.put(_ENDED)

    pool = _pool(max(threads, n))
    futures = [pool.submit(run, i) for i in range(n)]
    try:
        if each_tick:
            ended = 0
            while ended < n:
                message = events.get()
                if message is _ENDED:
                    ended += 1
                else:
                    progress(min(sum(done) / n, 1.0), message)
            return [f.result() for f in futures]
        while True:
            _, pending = concurrent.futures.wait(futures, timeout=BEAT)
            if not pending:
                return [f.result() for f in futures]
            progress(sum(done) / n, None)
    except BaseException:
        stopped[0] = True
        concurrent.futures.wait(futures)
        raise


class _Stopped(Exception):
    """Raised in an abandoned step's thread at its next progress call."""


def beating(fn, progress, message, interval=None, first=True):
    """fn(step_progress): a step run on a worker while the caller's thread reports every ``interval`` s.

    ``progress(0.0, message)`` is called first (unless ``first`` is False:
    the caller has just reported that message), then ``fn`` gets a progress
    callable of its own (fraction, message), which records the fraction the
    caller's beats then report (with ``message``)
    and, once the caller has stopped (its progress raised), raises in the
    worker to end the step at its next call.  ``progress`` None (or a call
    already in a pool thread) runs ``fn`` here, with ``progress`` passed on.
    """
    if progress is None or in_worker():
        return fn(progress)
    interval = BEAT if interval is None else interval
    if first:
        progress(0.0, message)               # a call at the step's start, however short the step
    state = {"fraction": 0.0, "stopped": False}

    def step_progress(fraction, _message=None):
        if state["stopped"]:
            raise _Stopped("the caller stopped this step")
        state["fraction"] = fraction

    future = _pool(1).submit(fn, step_progress)
    try:
        while True:
            try:
                return future.result(timeout=interval)
            except concurrent.futures.TimeoutError:
                progress(state["fraction"], message)
    except BaseException:
        state["stopped"] = True
        raise
