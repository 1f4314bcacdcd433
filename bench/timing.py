"""The one timing helper of the benchmark scripts (each runs as ``python bench/NAME.py``, so this imports as ``timing``)."""

import statistics
import time


def median_time(function, repeats, clock=time.perf_counter):
    """Median seconds of ``repeats`` calls of ``function()`` on ``clock``, and the last call's result.

    Examples
    --------
    >>> seconds, value = median_time(lambda: 6 * 7, 3)
    >>> value, seconds >= 0
    (42, True)
    """
    times, result = [], None
    for _ in range(repeats):
        start = clock()
        result = function()
        times.append(clock() - start)
    return statistics.median(times), result
