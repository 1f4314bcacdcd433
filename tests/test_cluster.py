"""Batches and patches on a real dask.distributed LocalCluster (two worker processes).

The cluster's workers are started with a two-thread BLAS, so the tests also
check that spectralc limits them to one thread (else results could differ in
the last bits from a local run).
"""

import contextlib
import json
import os
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

distributed = pytest.importorskip("distributed")

from spectralc import cluster, codec, mesh_io, transform  # noqa: E402
from spectralc.cli import main  # noqa: E402

import meshgen  # noqa: E402

SAMPLES = Path(__file__).resolve().parent.parent / "sample_meshes"
BLAS_THREADS = {"OMP_NUM_THREADS": "2", "OPENBLAS_NUM_THREADS": "2", "MKL_NUM_THREADS": "2"}


def run(*args):
    return CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=False)


@contextlib.contextmanager
def local_cluster():
    """A LocalCluster of two single-threaded worker processes whose BLAS starts with two threads."""
    import dask

    saved = dict(os.environ)  # the nanny writes its worker environment into ours
    try:
        # Set before the worker starts (``env=`` comes too late: numpy's BLAS is loaded by then).
        with dask.config.set({"distributed.nanny.pre-spawn-environ": BLAS_THREADS}), \
                distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                         dashboard_address=":0") as lc:
            yield lc.scheduler_address
    finally:
        os.environ.clear()
        os.environ.update(saved)


@pytest.fixture(scope="module")
def scheduler():
    with local_cluster() as address:
        yield address


def _worker_blas_threads(client):
    def threads():
        from threadpoolctl import threadpool_info

        return sorted({d["num_threads"] for d in threadpool_info() if d["user_api"] == "blas"})

    return client.run(threads)


@pytest.fixture(scope="module")
def meshes(tmp_path_factory):
    """Four small meshes (two samples, two synthetic) in one directory."""
    d = tmp_path_factory.mktemp("in")
    for name in ("spot.obj", "suzanne.obj"):
        (d / name).write_bytes((SAMPLES / name).read_bytes())
    mesh_io.write(d / "sphere.ply", *meshgen.sphere(3))
    mesh_io.write(d / "torus.off", *meshgen.torus(40, 16))
    return d, ["spot.obj", "suzanne.obj", "sphere.ply", "torus.off"]


def test_batch_encode_and_decode_on_the_cluster_write_the_local_bytes(scheduler, meshes, tmp_path, monkeypatch):
    src, names = meshes
    # Relative paths, resolved on the workers as in the client's directory.
    monkeypatch.chdir(src)
    local, remote = tmp_path / "local", tmp_path / "remote"
    assert run("encode", *names, "-d", local, "--step", "1e-3", "--jobs", "2", "-q").exit_code == 0
    result = run("encode", *names, "-d", remote, "--step", "1e-3", "--scheduler", scheduler, "--json")
    assert result.exit_code == 0, result.output
    reports = [json.loads(line) for line in result.stdout.splitlines()]
    assert [r["input"] for r in reports] == names  # in input order, named as given
    spc = sorted(p.name for p in local.iterdir())
    assert spc == sorted(p.name for p in remote.iterdir()) and len(spc) == 4
    for name in spc:
        assert (remote / name).read_bytes() == (local / name).read_bytes(), name

    spc_paths = [local / name for name in spc]
    assert run("decode", *spc_paths, "-d", tmp_path / "dec_local", "--jobs", "2", "-q").exit_code == 0
    result = run("decode", *spc_paths, "-d", tmp_path / "dec_remote", "-q", "--scheduler", scheduler)
    assert result.exit_code == 0, result.output
    for name in sorted(os.listdir(tmp_path / "dec_local")):
        assert (tmp_path / "dec_remote" / name).read_bytes() == (tmp_path / "dec_local" / name).read_bytes(), name
    assert len(os.listdir(tmp_path / "dec_remote")) == 4

    # One file: its patches go to the cluster.
    result = run("decode", local / "spot.spc", "-o", tmp_path / "spot_remote.ply", "-q", "--scheduler", scheduler)
    assert result.exit_code == 0, result.output
    assert (tmp_path / "spot_remote.ply").read_bytes() == (tmp_path / "dec_local" / "spot.ply").read_bytes()


def test_a_bad_input_fails_as_it_does_locally(scheduler, meshes, tmp_path, monkeypatch):
    src, _ = meshes
    monkeypatch.chdir(src)
    Path("broken.obj").write_text("v 0 0 0\nv 1 0 0\nf 1 2 7\n")
    inputs = ["suzanne.obj", "broken.obj", "missing.obj"]
    local = run("encode", *inputs, "-d", tmp_path / "local", "--step", "1e-3")
    remote = run("encode", *inputs, "-d", tmp_path / "remote", "--step", "1e-3", "--scheduler", scheduler)
    errors = [[l for l in r.stderr.splitlines() if l.startswith("spectralc: error:")] for r in (local, remote)]
    assert local.exit_code == remote.exit_code == 1
    assert errors[0] == errors[1]
    assert len(errors[0]) == 2 and "broken.obj" in errors[0][0] and "missing.obj" in errors[0][1]
    assert sorted(os.listdir(tmp_path / "remote")) == ["suzanne.spc"]


def test_patches_of_one_mesh_on_the_cluster_are_bit_identical():
    V, F = meshgen.noisy(*meshgen.sphere(4), sigma=0.02)  # 2562 vertices, 5 patches of 600
    blob = codec.encode_bytes(V, F, step=1e-3)
    V_local, F_local = codec.decode(blob, workers=1)
    # A fresh cluster, whose workers have not been limited by an earlier test.
    with local_cluster() as address, cluster.connect(address) as client:
        assert all(t == [2] for t in _worker_blas_threads(client).values()), _worker_blas_threads(client)
        with transform.patches_on(cluster.executor(client)):
            assert codec.encode_bytes(V, F, step=1e-3) == blob
            V_remote, F_remote = codec.decode(blob)
        assert all(t == [1] for t in _worker_blas_threads(client).values())
    assert np.array_equal(F_remote, F_local)
    assert np.array_equal(V_remote, V_local)  # bit for bit


@pytest.mark.parametrize("workers, message", [(None, "cannot reach the dask scheduler"), (0, "has no workers")])
def test_a_scheduler_that_cannot_run_jobs_is_one_line_and_exit_2(tmp_path, monkeypatch, workers, message):
    monkeypatch.setattr(cluster, "CONNECT_TIMEOUT", 1)
    with contextlib.ExitStack() as stack:
        address = "tcp://127.0.0.1:9"
        if workers is not None:
            address = stack.enter_context(distributed.LocalCluster(
                n_workers=workers, processes=False, dashboard_address=":0")).scheduler_address
        inputs = [SAMPLES / "suzanne.obj", SAMPLES / "spot.obj"]
        result = run("encode", *inputs, "-d", tmp_path, "--scheduler", address)
    assert result.exit_code == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("spectralc: error:") and message in lines[0], lines
    assert os.listdir(tmp_path) == []
