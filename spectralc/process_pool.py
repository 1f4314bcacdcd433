"""Worker processes that stop when the caller stops: an ordered map over forked processes.

The patch solves and ``encode -j`` batches run here rather than in
``concurrent.futures.ProcessPoolExecutor``, because Python 3.11's executor can
hang the interpreter's exit after Ctrl-C: the terminal sends SIGINT to the
whole process group, a worker waiting for a task dies of it, the executor's
manager thread then fails on the futures ``map`` had already cancelled
(``InvalidStateError`` in ``terminate_broken``) and dies before it stops the
other workers, and the exit joins a worker that waits forever for its next
task (seen about once in four interrupts of a pooled encode under load,
bench/RESULTS.md).

Here the workers ignore SIGINT, each has its own pipe, and there is no
helper thread: on any exception in the caller (Ctrl-C included) every worker
is terminated and joined before the exception goes on, so nothing is left to
wait for. A worker that dies on its own (killed, out of memory) is an error
naming its exit code, not a hang.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import multiprocessing.connection
import multiprocessing.util
import pickle
import signal

# Fork, as ProcessPoolExecutor does on Linux: the workers start with the
# caller's imports and kernels loaded, and need not pickle the function.
_CONTEXT = "fork"
#: How long a terminated worker may take to unwind (remove a partial output)
#: before it is killed: a patch solve in LAPACK cannot be interrupted.
UNWIND_SECONDS = 10.0


# Workers of maps not yet finished. Normally a map's own ``finally`` ends
# them; at interpreter exit, before multiprocessing joins its children (the
# workers are not daemons, so that a file's worker may start patch workers of
# its own), any left over by a map that was never closed are terminated, or
# the join would wait for a worker waiting for its next job.
_LIVE = set()


def _terminate_leftovers():
    for process in list(_LIVE):
        process.terminate()


multiprocessing.util.Finalize(None, _terminate_leftovers, exitpriority=100)


class WorkerDied(RuntimeError):
    """A worker process ended without sending its result."""


def _leave(signum, frame):
    raise SystemExit(128 + signum)


def _serve(conn, func, initializer):
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the caller decides what Ctrl-C stops, and terminates us
    # Terminated, a worker unwinds as an interrupted caller would: the
    # ``finally`` blocks of a file being written remove its partial output.
    signal.signal(signal.SIGTERM, _leave)
    if initializer is not None:
        initializer()
    while True:
        try:
            message = conn.recv()
        except EOFError:  # the caller is gone
            return
        if message is None:
            return
        index, job = message
        try:
            reply = (index, True, func(*job))
        except Exception as exc:  # re-raised by the caller, as an executor would
            reply = (index, False, exc)
        try:
            conn.send(reply)
        except Exception as exc:  # the result would not pickle; nothing was written
            conn.send((index, False, RuntimeError(f"job {index}: its result cannot be sent back ({exc})")))


def ordered_map(func, jobs, workers, initializer=None, on_result=None):
    """``[func(*job) for job in jobs]`` computed in ``workers`` forked processes.

    Parameters
    ----------
    func : callable
        Run in the workers; an exception it raises is raised here.
    jobs : iterable of tuples
        Arguments of each call; pickled to the workers, and so are the results.
    workers : int
        Processes to start (at most one per job).
    initializer : callable, optional
        Called once in each worker before its first job.
    on_result : callable, optional
        Called as ``on_result(done)`` in this process whenever a result
        arrives, with the number of results so far.

    Returns
    -------
    list
        The results, in the order of ``jobs``.

    Examples
    --------
    >>> ordered_map(pow, [(2, 3), (3, 2), (10, 0)], workers=2)
    [8, 9, 1]
    """
    jobs = list(jobs)
    results = [None] * len(jobs)
    with contextlib.closing(_arrivals(func, jobs, workers, initializer)) as arrivals:
        for done, (index, value) in enumerate(arrivals, 1):
            results[index] = value
            if on_result:
                on_result(done)
    return results


def ordered_results(func, jobs, workers, initializer=None):
    """Yield ``func(*job)`` for every job, in job order, as soon as each and those before it are done.

    Use it in a ``with contextlib.closing(...)`` block: leaving the block
    early, by an exception or a ``break``, terminates the workers at once.

    Examples
    --------
    >>> with contextlib.closing(ordered_results(abs, [(-1,), (2,), (-3,)], workers=2)) as results:
    ...     list(results)
    [1, 2, 3]
    """
    jobs = list(jobs)
    waiting, next_index = {}, 0
    with contextlib.closing(_arrivals(func, jobs, workers, initializer)) as arrivals:
        for index, value in arrivals:
            waiting[index] = value
            while next_index in waiting:
                yield waiting.pop(next_index)
                next_index += 1


def _arrivals(func, jobs, workers, initializer):
    """Yield ``(job index, result)`` as results arrive; the workers live as long as this generator."""
    if not jobs:
        return
    context = multiprocessing.get_context(_CONTEXT)
    pending = iter(enumerate(jobs))
    processes, busy = {}, {}  # connection -> process; connection -> job index it is working on
    finished = False
    try:
        for _ in range(min(int(workers), len(jobs))):
            ours, theirs = context.Pipe()
            process = context.Process(target=_serve, args=(theirs, func, initializer), name="spectralc-worker")
            process.start()
            _LIVE.add(process)
            theirs.close()
            processes[ours] = process
        for conn in processes:
            _hand_out(conn, pending, busy)
        while busy:
            by_sentinel = {processes[conn].sentinel: conn for conn in busy}
            for ready in multiprocessing.connection.wait(list(busy) + list(by_sentinel)):
                conn = by_sentinel.get(ready, ready)
                if conn not in busy:
                    continue
                try:
                    index, ok, value = conn.recv()
                except (EOFError, OSError, pickle.UnpicklingError):
                    processes[conn].join(1.0)
                    raise WorkerDied(f"a worker process died (exit code {processes[conn].exitcode}) "
                                     f"while it worked on job {busy[conn]}") from None
                if not ok:
                    raise value
                del busy[conn]
                _hand_out(conn, pending, busy)
                yield index, value
        finished = True
    finally:
        _stop(processes, gently=finished)


def _hand_out(conn, pending, busy):
    job = next(pending, None)
    if job is not None:
        conn.send(job)
        busy[conn] = job[0]


def _stop(processes, gently):
    """End every worker: ask idle ones to leave after a clean run, else terminate them all.

    A terminated worker unwinds first (see :func:`_serve`); one still busy in
    a native call after :data:`UNWIND_SECONDS` is killed.
    """
    for conn, process in processes.items():
        if gently:
            try:
                conn.send(None)
            except OSError:
                process.terminate()
        else:
            process.terminate()
    for conn, process in processes.items():
        process.join(None if gently else UNWIND_SECONDS)
        if process.is_alive():
            process.kill()
            process.join()
        _LIVE.discard(process)
        conn.close()
