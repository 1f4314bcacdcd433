"""Per-process cost (issue 13): what a small mesh's encode and decode start, and with how many BLAS threads.

``decoder.decode`` and ``spectralc encode`` run with one BLAS thread
(:func:`spectralc.transform.with_one_blas_thread`); the decoder's progress
callback is where a test can see it.

The import side (``--help``, ``info`` and argument errors load no scipy,
numba or pymeshlab) is tested in ``test_cli_output.py``; the fast metric
against ``compare`` in ``test_rate_control.py``.
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

import spectralc
from spectralc import transform

ROOT = Path(spectralc.__file__).resolve().parent.parent

# A fresh process: it counts the processes the codec starts (a pool forks its workers).
_PROBE = """
import json, os, sys
import spectralc
from spectralc import codec
forks = []
os.register_at_fork(before=lambda: forks.append(1))
mesh = spectralc.read(sys.argv[1])
workers = None if sys.argv[2] == "default" else int(sys.argv[2])
blob = codec.encode(mesh.vertices, mesh.faces, codec.Settings(patch_size=100, workers=workers)).blob
V, F = codec.decode(blob, workers=workers)
print(json.dumps({"forks": len(forks), "blob": blob.hex()}))
"""


def _probe(workers):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.run([sys.executable, "-c", _PROBE, str(ROOT / "sample_meshes" / "suzanne.obj"), workers],
                          capture_output=True, text=True, env=env, timeout=300)
    assert proc.returncode == 0, proc.stderr
    record = json.loads(proc.stdout)
    return record["forks"], record["blob"]


def test_a_small_mesh_is_coded_in_this_process_with_the_bytes_of_a_pool():
    assert 507 <= transform.IN_PROCESS_VERTICES
    forks, blob = _probe("default")
    pool_forks, pool_blob = _probe("2")
    assert forks == 0
    assert pool_forks >= 2  # the patches did go to worker processes there
    assert blob == pool_blob


_DECODE = """
import json, sys
from threadpoolctl import threadpool_info
from spectralc import codec
threads = set()

def progress(done, total=None):
    threads.update((i["filepath"], i["num_threads"]) for i in threadpool_info() if i["user_api"] == "blas")

codec.decode(open(sys.argv[1], "rb").read(), workers=int(sys.argv[2]), progress=progress)
print(json.dumps(sorted(n for _, n in threads)))
"""


@pytest.mark.parametrize("workers", [1, 2])
def test_decode_runs_with_one_thread_in_every_blas_even_one_loaded_later(tmp_path, workers):
    # numpy's and scipy's wheels each carry an OpenBLAS; scipy's loads with the first solve (the
    # decoder's own, in process; the pool workers' otherwise), which limits it where it solves.
    mesh = spectralc.read(ROOT / "sample_meshes" / "suzanne.obj")
    path = tmp_path / "suzanne.spc"
    path.write_bytes(spectralc.encode(mesh.vertices, mesh.faces, step=1e-3, patch_size=100))
    proc = subprocess.run([sys.executable, "-c", _DECODE, str(path), str(workers)], capture_output=True, text=True,
                          env=dict(os.environ, PYTHONPATH=str(ROOT)), timeout=300)
    assert proc.returncode == 0, proc.stderr
    seen = json.loads(proc.stdout)
    assert seen and set(seen) == {1}
    if workers == 1:
        assert len(seen) == 2  # both BLAS libraries were loaded here, and each ran one thread


# A fresh CLI process: its OS threads (OpenBLAS starts its pool when numpy or scipy loads it) and the setting.
_THREADS = """
import os, runpy, sys
sys.argv = ["spectralc"] + sys.argv[1:]
try:
    runpy.run_module("spectralc", run_name="__main__")
except SystemExit as exc:
    assert not exc.code, exc.code
import gc
threads = next(int(line.split()[1]) for line in open("/proc/self/status") if line.startswith("Threads:"))
print(threads, os.environ.get("OPENBLAS_NUM_THREADS"), gc.get_freeze_count() > 0)
"""


@pytest.mark.skipif(not os.path.exists("/proc/self/status"), reason="counts threads in /proc")
def test_encode_and_decode_processes_start_no_blas_threads_unless_asked(tmp_path):
    # Every BLAS call of encode and decode runs on one thread (transform.one_blas_thread); OpenBLAS's pool of
    # idle threads cost 0.03-0.06 s of CPU per process at start-up (bench/RESULTS.md, issue 13).
    source, spc = tmp_path / "suzanne.obj", tmp_path / "suzanne.spc"
    source.write_bytes((ROOT / "sample_meshes" / "suzanne.obj").read_bytes())
    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_NUM_THREADS"}
    env["PYTHONPATH"] = str(ROOT)

    def run(*args, **extra):
        proc = subprocess.run([sys.executable, "-c", _THREADS, *args], capture_output=True, text=True,
                              env=dict(env, **extra), timeout=300)
        assert proc.returncode == 0, proc.stderr
        threads, setting, frozen = proc.stdout.split()
        assert frozen == "True"  # the import graph sits in the collector's permanent generation
        return int(threads), setting

    assert run("encode", str(source), "-o", str(spc), "--mode", "spectral", "-q") == (1, "1")
    assert run("decode", str(spc), "-o", str(tmp_path / "out.ply"), "-q") == (1, "1")
    # A count the user set is kept (and OpenBLAS starts its threads then).
    threads, setting = run("decode", str(spc), "-o", str(tmp_path / "out.ply"), "-q", "-f", OPENBLAS_NUM_THREADS="2")
    assert setting == "2" and threads > 1


def test_the_cli_leaves_the_blas_setting_and_the_collector_alone_in_a_python_caller(monkeypatch):
    # In a Python caller (numpy loaded, OpenBLAS started) the environment that worker processes inherit is not
    # changed, and the caller's objects are not frozen.
    import gc

    import numpy  # noqa: F401
    from click.testing import CliRunner

    from spectralc import cli

    monkeypatch.delenv(cli.BLAS_THREADS_ENV, raising=False)
    frozen = gc.get_freeze_count()
    assert CliRunner().invoke(cli.main, ["decode", "--help"]).exit_code == 0
    assert cli.BLAS_THREADS_ENV not in os.environ
    assert gc.get_freeze_count() == frozen
