"""Worker processes that stop when the caller stops (spectralc.process_pool), in real processes."""

import multiprocessing
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from spectralc import process_pool

ROOT = Path(__file__).resolve().parent.parent


def _scaled(a, k):
    return a * k


def _fail_on(k):
    if k == 3:
        raise ValueError(f"job {k} refused")
    return k


def _die(k):
    if k == 1:
        os._exit(7)
    time.sleep(0.2)
    return k


def _alive(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


def test_results_come_back_in_job_order_with_a_count_of_arrivals():
    arrays = [np.arange(5.0) + i for i in range(9)]
    seen = []
    got = process_pool.ordered_map(_scaled, [(a, i) for i, a in enumerate(arrays)], workers=2, on_result=seen.append)
    for i, (a, b) in enumerate(zip(arrays, got)):
        np.testing.assert_array_equal(b, a * i)
    assert seen == list(range(1, 10))
    assert multiprocessing.active_children() == []


def test_a_job_s_exception_is_raised_here_and_the_workers_are_gone():
    with pytest.raises(ValueError, match="job 3 refused"):
        process_pool.ordered_map(_fail_on, [(k,) for k in range(8)], workers=2)
    assert multiprocessing.active_children() == []


def test_a_worker_that_dies_is_an_error_naming_its_exit_code_not_a_hang():
    with pytest.raises(process_pool.WorkerDied, match="exit code 7"):
        process_pool.ordered_map(_die, [(k,) for k in range(4)], workers=2)
    assert multiprocessing.active_children() == []


def test_leaving_ordered_results_early_terminates_the_busy_workers_at_once():
    import contextlib

    start = time.perf_counter()
    with contextlib.closing(process_pool.ordered_results(time.sleep, [(0.0,), (60.0,), (60.0,)], workers=2)) as results:
        assert next(results) is None
    assert time.perf_counter() - start < 30
    assert multiprocessing.active_children() == []


SLEEPY_PATCHES = textwrap.dedent("""
    import os, sys, time
    from spectralc import transform

    def patch(k, folder):
        with open(os.path.join(folder, f"{os.getpid()}.pid"), "w"):
            pass
        time.sleep(120)  # a patch solve far longer than the test waits

    print("start", flush=True)
    transform.run_patches(patch, [(k, sys.argv[1]) for k in range(6)], workers=2)
""")


def test_ctrl_c_to_the_caller_alone_stops_the_patch_workers_without_waiting_for_their_jobs(tmp_path):
    """`kill -INT`, `timeout -s INT` and a Makefile's interrupt reach the main process only.

    Python's ProcessPoolExecutor, which ran the patches before, waited for
    every running job on its way out (two minutes here).
    """
    script = tmp_path / "sleepy.py"
    script.write_text(SLEEPY_PATCHES)
    proc = subprocess.Popen([sys.executable, str(script), str(tmp_path)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, env=dict(os.environ, PYTHONPATH=str(ROOT)))
    deadline = time.monotonic() + 60
    while len(list(tmp_path.glob("*.pid"))) < 2 and time.monotonic() < deadline:
        time.sleep(0.05)
    pids = [int(p.stem) for p in tmp_path.glob("*.pid")]
    assert len(pids) == 2, proc.stderr.read1().decode() if proc.poll() is not None else "workers did not start"
    proc.send_signal(signal.SIGINT)
    try:
        _, stderr = proc.communicate(timeout=30)
    except subprocess.TimeoutExpired:
        proc.kill()
        for pid in pids:
            os.kill(pid, signal.SIGKILL)
        pytest.fail("the interrupted caller waited for its workers' jobs")
    assert b"KeyboardInterrupt" in stderr
    assert not any(_alive(pid) for pid in pids)
