"""Per-process cost (issue 13): what a small mesh's encode and decode start, and with how many BLAS threads.

The import side (``--help``, ``info`` and argument errors load no scipy,
numba or pymeshlab) is tested in ``test_cli_output.py``; the fast metric
against ``compare`` in ``test_rate_control.py``.
"""

import os
import subprocess
import sys
from pathlib import Path

import trimesh
from threadpoolctl import threadpool_info

import spectralc
from spectralc import codec, transform

# Counts the processes the codec starts (a process pool forks its workers).
_FORKS = """
import os, sys
import trimesh
from spectralc import codec
forks = []
os.register_at_fork(before=lambda: forks.append(1))
s = trimesh.creation.icosphere(3)
workers = None if sys.argv[1] == "default" else int(sys.argv[1])
settings = codec.Settings(step=1e-3, patch_size=200, workers=workers)
blob = codec.encode(s.vertices, s.faces, settings).blob
V, F = codec.decode(blob, workers=workers)
sys.stdout.write(f"{len(forks)} {blob.hex()}")
"""


def _encode_counting_forks(workers):
    env = dict(os.environ, PYTHONPATH=str(Path(spectralc.__file__).resolve().parent.parent))
    proc = subprocess.run([sys.executable, "-c", _FORKS, workers], capture_output=True, text=True, env=env,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr
    forks, blob = proc.stdout.split()
    return int(forks), blob


def test_a_small_mesh_is_coded_in_this_process_with_the_bytes_of_a_pool():
    assert 642 <= transform.IN_PROCESS_VERTICES
    forks, blob = _encode_counting_forks("default")
    pool_forks, pool_blob = _encode_counting_forks("2")
    assert forks == 0
    assert pool_forks >= 2  # the 4 patches did go to worker processes there
    assert blob == pool_blob


def test_encode_runs_with_one_blas_thread():
    s = trimesh.creation.icosphere(3)
    threads = []

    def status(text):  # called by rate control after its measurement, outside the patch solves
        threads.extend(i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas")

    codec.encode(s.vertices, s.faces, status=status)
    assert threads and set(threads) == {1}
