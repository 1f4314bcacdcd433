"""Per-process cost (issue 13): what a small mesh's encode and decode start, and with how many BLAS threads.

The import side (``--help``, ``info`` and argument errors load no scipy,
numba or pymeshlab) is tested in ``test_cli_output.py``; the fast metric
against ``compare`` in ``test_rate_control.py``.
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import spectralc
from spectralc import transform

ROOT = Path(spectralc.__file__).resolve().parent.parent

# A fresh process that has loaded nothing but spectralc (trimesh would load
# scipy's BLAS early): it counts the processes the codec starts (a pool forks
# its workers) and the BLAS threads every loaded BLAS has during rate control.
_PROBE = """
import json, os, sys
from threadpoolctl import threadpool_info
import spectralc
from spectralc import codec
forks, threads = [], set()
os.register_at_fork(before=lambda: forks.append(1))
mesh = spectralc.read(sys.argv[1])
workers = None if sys.argv[2] == "default" else int(sys.argv[2])

def status(text):  # after rate control's measurement, outside the patch solves
    threads.update((i["filepath"], i["num_threads"]) for i in threadpool_info() if i["user_api"] == "blas")

settings = codec.Settings(patch_size=100, workers=workers)
blob = codec.encode(mesh.vertices, mesh.faces, settings, status=status).blob
V, F = codec.decode(blob, workers=workers)
print(json.dumps({"forks": len(forks), "threads": sorted(n for _, n in threads), "blob": blob.hex()}))
"""


def _probe(workers):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.run([sys.executable, "-c", _PROBE, str(ROOT / "sample_meshes" / "suzanne.obj"), workers],
                          capture_output=True, text=True, env=env, timeout=300)
    assert proc.returncode == 0, proc.stderr
    record = json.loads(proc.stdout)
    return record["forks"], record["threads"], record["blob"]


def test_a_small_mesh_is_coded_in_this_process_with_the_bytes_of_a_pool():
    assert 507 <= transform.IN_PROCESS_VERTICES
    forks, _, blob = _probe("default")
    pool_forks, _, pool_blob = _probe("2")
    assert forks == 0
    assert pool_forks >= 2  # the patches did go to worker processes there
    assert blob == pool_blob


def test_encode_runs_with_one_thread_in_every_blas_even_one_loaded_later():
    # numpy's and scipy's wheels each carry an OpenBLAS; scipy's loads with the first solve.
    _, threads, _ = _probe("default")
    assert threads == [1, 1], threads
