"""The command line under abuse: Ctrl-C, stdout hygiene, bad paths, tiny meshes, atomic output.

Bad meshes and corrupted containers already covered by ``test_cli.py`` are
not repeated here.
"""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

import spectralc
from spectralc import container
from spectralc.cli import main

import meshgen

SAMPLES = Path(__file__).resolve().parent.parent / "sample_meshes"
FAST = ["--step", "1e-4", "--keep", "0.5"]  # fixed settings: no rate-control search


def run(*args, input=None):
    return CliRunner().invoke(main, [str(a) for a in args], input=input, catch_exceptions=False)


def run_process(*args, timeout=120):
    """``python -m spectralc ARGS`` as a user runs it; fd 1 and fd 2 captured separately."""
    return subprocess.run([sys.executable, "-m", "spectralc", *map(str, args)],
                          capture_output=True, timeout=timeout)


def assert_one_line_error(stderr, exit_code, expected=2):
    text = stderr.decode() if isinstance(stderr, bytes) else stderr
    lines = [line for line in text.splitlines() if line.strip()]
    assert exit_code == expected, text
    assert len(lines) == 1 and lines[0].startswith("spectralc:"), text
    assert "Traceback" not in text
    assert "internal error" not in text, "a bug, not a SpectralcError: " + text


def leftovers(directory):
    return sorted(p.name for p in Path(directory).iterdir() if p.name.startswith(".spectralc-"))


@pytest.fixture(scope="module")
def sphere_files(tmp_path_factory):
    """A small sphere as OBJ and its .spc."""
    d = tmp_path_factory.mktemp("sphere")
    V, F = meshgen.sphere(2)
    mesh = d / "sphere.obj"
    spectralc.write(mesh, V, F)
    spc = d / "sphere.spc"
    spc.write_bytes(spectralc.encode(V, F, step=1e-4, workers=1))
    return mesh, spc


# --- (a) Ctrl-C -------------------------------------------------------------


def test_ctrl_c_during_a_long_encode_leaves_nothing(tmp_path):
    V, F = meshgen.grid(450, 450, noise=0.01)  # 202,500 vertices
    source = tmp_path / "grid.ply"
    spectralc.write(source, V, F)
    target = tmp_path / "grid.spc"
    # Ctrl-C signals the whole foreground process group, worker processes included.
    proc = subprocess.Popen([sys.executable, "-m", "spectralc", "encode", str(source), "-o", str(target),
                             "--patch-size", "1000", *FAST], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            start_new_session=True)
    time.sleep(4.0)  # past start-up and reading, inside partitioning or the eigendecompositions
    assert proc.poll() is None, "encode finished before it could be interrupted"
    os.killpg(proc.pid, signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode != 0
    assert stdout == b""
    assert_one_line_error(stderr, proc.returncode, expected=proc.returncode)
    assert not target.exists() and leftovers(tmp_path) == []


def test_a_ctrl_c_held_during_a_compile_is_raised_when_it_ends():
    from spectralc.cli import common

    done = []
    with pytest.raises(KeyboardInterrupt):
        with common.interrupts_deferred():
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.05)
            done.append("the block ran to its end")
    assert done and signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_ctrl_c_during_the_first_kernel_compile_is_an_interrupt_not_a_bug(tmp_path):
    """Before: "this is a bug in spectralc" (exit 3), or the Ctrl-C was lost and the file written.

    A mesh big enough for numba (a small one runs its kernels in Python and compiles nothing): the compile
    starts when its first kernel call loads numba (spectralc/_kernels.py), inside the same held Ctrl-C.
    """
    source = tmp_path / "sheet.obj"
    spectralc.write(source, *meshgen.grid(80, 80))  # 12,482 triangles: 37,446 corners, over PYTHON_ROWS
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "numba-cache"))  # an empty cache: a fresh install
    proc = subprocess.Popen([sys.executable, "-m", "spectralc", "encode", str(source), "-o", str(tmp_path / "t.spc")],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env, start_new_session=True)
    note = proc.stderr.readline()
    assert b"compiling the connectivity kernels" in note
    time.sleep(2.0)  # inside the compile, which takes 10-20 s
    os.killpg(proc.pid, signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=120)
    assert_one_line_error(stderr, proc.returncode, expected=130)
    assert stdout == b"" and not (tmp_path / "t.spc").exists()


def test_ctrl_c_during_a_batch_of_jobs_leaves_nothing_and_no_worker(tmp_path):
    """``--jobs 2``: the files' workers are stopped and unwind (their partial outputs go), no hang."""
    V, F = meshgen.grid(330, 330, noise=0.01)  # 108,900 vertices each
    sources = [tmp_path / f"grid{i}.ply" for i in range(2)]
    for source in sources:
        spectralc.write(source, V, F)
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "spectralc", "encode", *map(str, sources), "-d", str(out),
                             "--jobs", "2", "--patch-size", "1000", *FAST], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, start_new_session=True)
    time.sleep(4.0)
    assert proc.poll() is None, "the batch finished before it could be interrupted"
    os.killpg(proc.pid, signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=60)
    assert_one_line_error(stderr, proc.returncode, expected=proc.returncode)
    assert proc.returncode != 0 and stdout == b""
    assert not out.exists() or list(out.iterdir()) == []
    try:
        os.killpg(proc.pid, 0)  # any process left in the group (a worker) would answer
        pytest.fail("a worker process outlived the interrupted batch")
    except ProcessLookupError:
        pass


# --- (b) stdout carries only data --------------------------------------------


def _json_commands(mesh, spc, out):
    return {
        "encode": ["encode", mesh, "-o", out / "e.spc", *FAST, "--json"],
        "decode": ["decode", spc, "-o", out / "d.obj", "--json"],
        "info": ["info", spc, "--json"],
        "compare": ["compare", mesh, mesh, "--json", "--samples", "2000"],
        "smooth": ["smooth", mesh, "-o", out / "s.obj", "--json"],
        "filter": ["filter", mesh, "-o", out / "f.obj", "--lowpass", "20", "--json"],
    }


@pytest.mark.parametrize("name", ["encode", "decode", "info", "compare", "smooth", "filter"])
def test_json_is_the_only_thing_on_fd1(sphere_files, tmp_path, name):
    """In a real process, so native chatter (pymeshlab, METIS) on fd 1 would show."""
    mesh, spc = sphere_files
    proc = run_process(*_json_commands(mesh, spc, tmp_path)[name])
    assert proc.returncode == 0, proc.stderr.decode()
    lines = proc.stdout.decode().splitlines()
    assert len(lines) == 1
    assert isinstance(json.loads(lines[0]), dict)


def test_json_once_per_input_for_several_inputs(sphere_files, tmp_path):
    mesh, _ = sphere_files
    second = tmp_path / "second.obj"
    second.write_bytes(mesh.read_bytes())
    result = run("encode", mesh, second, "-d", tmp_path, *FAST, "--json")
    assert result.exit_code == 0, result.output
    reports = [json.loads(line) for line in result.stdout.splitlines()]
    assert sorted(Path(r["input"]).name for r in reports) == ["second.obj", "sphere.obj"]


@pytest.mark.parametrize("name", ["encode", "decode", "smooth", "filter"])
def test_dash_o_puts_exactly_the_file_on_fd1(sphere_files, tmp_path, name):
    mesh, spc = sphere_files
    to_file = {"encode": ["encode", mesh, *FAST], "decode": ["decode", spc],
               "smooth": ["smooth", mesh], "filter": ["filter", mesh, "--lowpass", "20"]}[name]
    fmt = [] if name == "encode" else ["--output-format", "ply"]
    suffix = ".spc" if name == "encode" else ".ply"
    proc = run_process(*to_file, "-o", "-", *fmt)
    assert proc.returncode == 0, proc.stderr.decode()
    reference = tmp_path / ("ref" + suffix)
    assert run(*to_file, "-o", reference).exit_code == 0
    assert proc.stdout == reference.read_bytes()


# --- (c) bad input and bad paths: one line, exit 2 ----------------------------


def _bad_case(tmp_path, name):
    V, F = meshgen.sphere(1)
    out = tmp_path / "o.spc"
    if name == "nan":
        V = V.copy()
        V[3, 1] = np.nan
        source = tmp_path / "nan.ply"
        source.write_bytes(spectralc.mesh_io.to_bytes(V, F, "ply"))
    elif name == "index-1e9":
        source = tmp_path / "far.off"
        source.write_text(f"OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 {10**9}\n")
    elif name == "zero-bytes":
        source = tmp_path / "empty.ply"
        source.write_bytes(b"")
    elif name == "directory":
        source = tmp_path / "a-directory.obj"
        source.mkdir()
    else:
        source = tmp_path / "ok.obj"
        spectralc.write(source, V, F)
        if name == "unwritable-dir" and os.geteuid() == 0:
            out = Path("/proc/o.spc")  # root writes into read-only directories; not into /proc
        elif name == "unwritable-dir":
            locked = tmp_path / "locked"
            locked.mkdir()
            locked.chmod(0o500)
            out = locked / "o.spc"
        elif name == "missing-parent":
            out = tmp_path / "no" / "such" / "dir" / "o.spc"
    return source, out


BAD_CASES = ["nan", "index-1e9", "zero-bytes", "directory", "unwritable-dir", "missing-parent"]


@pytest.mark.parametrize("name", BAD_CASES)
def test_bad_input_or_path_is_one_line_and_exit_2(tmp_path, name):
    source, out = _bad_case(tmp_path, name)
    result = run("encode", source, "-o", out, *FAST)
    assert_one_line_error(result.stderr, result.exit_code)
    assert result.stdout == ""
    assert not out.exists()
    assert leftovers(out.parent if out.parent.exists() else tmp_path) == []


# --- (d) the smallest meshes ------------------------------------------------


TINY = {
    "one-triangle": (np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]]), np.array([[0, 1, 2]])),
    "three-triangles": (np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0.5], [-1, 0.5, 0.2]]),
                        np.array([[0, 1, 2], [1, 3, 2], [0, 2, 4]])),
}


@pytest.mark.parametrize("name", sorted(TINY))
def test_tiny_meshes_round_trip(tmp_path, name):
    V, F = TINY[name]
    source, spc, decoded = tmp_path / "t.obj", tmp_path / "t.spc", tmp_path / "d.obj"
    spectralc.write(source, V, F)
    encoded = run("encode", source, "-o", spc, "--keep", "all", "--step", "1e-6")
    assert encoded.exit_code == 0, encoded.output
    assert run("decode", spc, "-o", decoded).exit_code == 0
    m = spectralc.read(decoded, merge=False)
    assert len(m.faces) == len(F)
    diagonal = np.linalg.norm(np.ptp(V, axis=0))
    assert np.allclose(np.sort(m.vertices, axis=0), np.sort(V, axis=0), atol=1e-5 * diagonal)


# --- (e) atomic output --------------------------------------------------------


@pytest.mark.parametrize("command", ["encode", "decode"])
def test_failed_run_with_force_keeps_the_old_output(tmp_path, command):
    bad = tmp_path / ("bad.obj" if command == "encode" else "bad.spc")
    bad.write_bytes(b"v 0 0 0\nthis is not a mesh\n" if command == "encode" else container.MAGIC + b"\0" * 7)
    target = tmp_path / ("out.spc" if command == "encode" else "out.obj")
    target.write_bytes(b"the previous result")
    result = run(command, bad, "-o", target, "--force", *(FAST if command == "encode" else []))
    assert_one_line_error(result.stderr, result.exit_code)
    assert target.read_bytes() == b"the previous result"
    assert leftovers(tmp_path) == []
