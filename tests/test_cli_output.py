"""What the command line writes and says: file modes, durability, output names, batch decode, JSON, debug."""

import json
import os
import stat
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

import spectralc
from spectralc import codec, connectivity, eigenbasis, mesh_io
from spectralc.cli import common, main, schema
from spectralc.errors import InternalError, SpectralcError

import meshgen

SAMPLES = Path(__file__).resolve().parent.parent / "sample_meshes"
FAST = ("--step", "2e-3", "-q")  # a fixed step: no rate control, so each encode is cheap


def run(*args, input=None, env=None):
    return CliRunner(env=env).invoke(main, [str(a) for a in args], input=input, catch_exceptions=False)


@pytest.fixture(scope="module")
def small_obj(tmp_path_factory):
    path = tmp_path_factory.mktemp("mesh") / "ball.obj"
    mesh_io.write(path, *meshgen.sphere(2))
    return path


@pytest.fixture(scope="module")
def small_spc(small_obj, tmp_path_factory):
    out = tmp_path_factory.mktemp("spc") / "ball.spc"
    assert run("encode", small_obj, "-o", out, *FAST).exit_code == 0
    return out


@pytest.fixture
def umask():
    def set_umask(value):
        os.umask(value)

    old = os.umask(0o022)
    os.umask(old)
    yield set_umask
    os.umask(old)


def mode(path):
    return stat.S_IMODE(os.stat(path).st_mode)


# --- file modes and durability ---------------------------------------------------


@pytest.mark.parametrize("mask", [0o022, 0o027, 0o002])
def test_new_outputs_get_the_mode_open_would_give(small_obj, tmp_path, umask, mask):
    umask(mask)
    spc, ply = tmp_path / "a.spc", tmp_path / "a.ply"
    assert run("encode", small_obj, "-o", spc, *FAST).exit_code == 0
    assert run("decode", spc, "-o", ply, "-q").exit_code == 0
    with open(tmp_path / "plain", "w"):
        pass
    assert mode(spc) == mode(ply) == mode(tmp_path / "plain") == 0o666 & ~mask


def test_an_overwritten_output_keeps_its_mode(small_spc, tmp_path, umask):
    umask(0o022)
    target = tmp_path / "kept.ply"
    target.write_text("old")
    os.chmod(target, 0o604)
    assert run("decode", small_spc, "-o", target, "--force", "-q").exit_code == 0
    assert mode(target) == 0o604 and target.read_bytes().startswith(b"ply")


def test_output_is_synced_before_the_rename_and_the_folder_after(tmp_path, monkeypatch):
    events = []
    real_fsync, real_replace = os.fsync, os.replace

    def fsync(fd):
        events.append(("fsync", os.path.realpath(os.readlink(f"/proc/self/fd/{fd}"))))
        return real_fsync(fd)

    def replace(src, dst):
        events.append(("replace", os.path.realpath(dst)))
        return real_replace(src, dst)

    if not os.path.isdir("/proc/self/fd"):
        pytest.skip("needs /proc to name file descriptors")
    monkeypatch.setattr(os, "fsync", fsync)
    monkeypatch.setattr(os, "replace", replace)
    target = tmp_path / "out.bin"
    common.write_atomic(str(target), b"payload")
    folder, final = os.path.realpath(tmp_path), os.path.realpath(target)
    kinds = [kind for kind, _ in events]
    assert kinds == ["fsync", "replace", "fsync"], events
    assert os.path.dirname(events[0][1]) == folder and events[0][1] != final  # the temporary file
    assert events[1][1] == final and events[2][1] == folder
    assert target.read_bytes() == b"payload"


# --- output names and batch ------------------------------------------------------


def test_default_output_names_go_next_to_the_input_and_never_overwrite(small_obj, tmp_path):
    src = tmp_path / "bunny.obj"
    src.write_bytes(small_obj.read_bytes())
    assert run("encode", src, *FAST).exit_code == 0
    assert (tmp_path / "bunny.spc").exists()
    assert run("decode", tmp_path / "bunny.spc", "-q").exit_code == 0
    assert spectralc.read(tmp_path / "bunny.ply").faces.shape == spectralc.read(src).faces.shape
    before = (tmp_path / "bunny.ply").read_bytes()
    again = run("decode", tmp_path / "bunny.spc")
    assert again.exit_code == 2 and "--force" in again.stderr
    assert (tmp_path / "bunny.ply").read_bytes() == before
    # bunny.obj, the derived name of an OBJ decode, is the original mesh: kept without --force.
    clash = run("decode", tmp_path / "bunny.spc", "--output-format", "obj")
    assert clash.exit_code == 2 and src.read_bytes() == small_obj.read_bytes()


def test_a_derived_name_never_replaces_the_input_even_with_force(small_spc, tmp_path):
    disguised = tmp_path / "mesh.ply"  # a .spc file with a mesh's extension
    disguised.write_bytes(small_spc.read_bytes())
    result = run("decode", disguised, "--force")
    assert result.exit_code == 2 and "is the input" in result.stderr
    assert disguised.read_bytes() == small_spc.read_bytes()


def test_stdin_needs_an_output_name():
    result = run("encode", "-", "--format", "obj", input=b"v 0 0 0\n")
    assert result.exit_code == 2 and "-o" in result.stderr


def test_colliding_batch_outputs_are_refused_before_any_work(small_obj, tmp_path):
    for sub in ("a", "b"):
        (tmp_path / sub).mkdir()
        (tmp_path / sub / "mesh.obj").write_bytes(small_obj.read_bytes())
    out = tmp_path / "out"
    result = run("encode", tmp_path / "a" / "mesh.obj", tmp_path / "b" / "mesh.obj", "-d", out, "-f")
    assert result.exit_code == 2
    assert str(tmp_path / "a" / "mesh.obj") in result.stderr and str(tmp_path / "b" / "mesh.obj") in result.stderr
    assert not out.exists()  # refused before anything, the folder included


def test_o_with_d_is_refused_and_leaves_no_folder(small_obj, tmp_path):
    result = run("encode", small_obj, "-o", tmp_path / "x.spc", "-d", tmp_path / "dir")
    assert result.exit_code == 2 and "not both" in result.stderr
    assert not (tmp_path / "dir").exists() and not (tmp_path / "x.spc").exists()


@pytest.mark.parametrize("option", ["--workers", "--jobs"])
@pytest.mark.parametrize("command", ["encode", "decode"])
def test_zero_workers_or_jobs_is_a_usage_error(small_spc, small_obj, tmp_path, command, option):
    source = small_obj if command == "encode" else small_spc
    result = run(command, source, "-o", tmp_path / ("x.spc" if command == "encode" else "x.ply"), option, 0)
    assert result.exit_code == 2 and option in result.stderr


def test_batch_decode_matches_single_decodes(small_obj, tmp_path):
    names = []
    for k, mesh in enumerate([meshgen.sphere(2), meshgen.torus(20, 8)]):
        src = tmp_path / f"m{k}.obj"
        mesh_io.write(src, *mesh)
        assert run("encode", src, *FAST).exit_code == 0
        names.append(tmp_path / f"m{k}.spc")
    single = tmp_path / "single"
    single.mkdir()
    for spc in names:
        assert run("decode", spc, "-o", single / (spc.stem + ".ply"), "-q").exit_code == 0
    result = run("decode", *names, "-d", tmp_path / "out", "--jobs", 2, "--json")
    assert result.exit_code == 0, result.output
    records = [json.loads(line) for line in result.stdout.splitlines()]
    assert [r["input"] for r in records] == [str(p) for p in names]
    for spc in names:
        assert (tmp_path / "out" / (spc.stem + ".ply")).read_bytes() == (single / (spc.stem + ".ply")).read_bytes()


def test_a_failed_input_in_a_json_batch_gets_an_error_record(small_spc, tmp_path):
    bad = tmp_path / "bad.spc"
    bad.write_bytes(b"")
    result = run("decode", small_spc, bad, "-d", tmp_path / "out", "--json")
    assert result.exit_code == 1
    ok, failed = [json.loads(line) for line in result.stdout.splitlines()]
    assert ok["status"] == "ok" and ok["input"] == str(small_spc)
    assert set(failed) == set(schema.HEADER + schema.ERROR_RECORD_FIELDS)
    assert failed["status"] == "error" and failed["input"] == str(bad) and failed["exit_code"] == 1
    assert failed["message"].startswith(f"{bad}: empty file")
    assert not (tmp_path / "out" / "bad.ply").exists()


# --- messages --------------------------------------------------------------------


@pytest.mark.parametrize("content, says", [(b"", "empty file"), (b"solid cube\nfacet normal 0 0 1\n",
                                                                   "not a spectralc file")])
def test_decode_and_info_name_the_file_and_say_what_it_is(tmp_path, content, says):
    path = tmp_path / "x.spc"
    path.write_bytes(content)
    for args in (("decode", path, "-o", tmp_path / "o.ply"), ("info", path)):
        result = run(*args)
        assert result.exit_code == 2
        assert result.stderr.strip() == f"spectralc: error: {path}: {says}" or \
            result.stderr.startswith(f"spectralc: error: {path}: {says}")
        assert "magic" not in result.stderr


def test_a_corrupted_section_is_reported_with_the_file_name(small_spc, tmp_path):
    blob = bytearray(small_spc.read_bytes())
    blob[-5] ^= 0xFF
    path = tmp_path / "flipped.spc"
    path.write_bytes(bytes(blob))
    result = run("decode", path, "-o", tmp_path / "o.ply")
    assert result.exit_code == 2
    assert result.stderr.startswith(f"spectralc: error: {path}: section ") and "CRC mismatch" in result.stderr


def test_merging_shared_positions_is_said_in_the_text_output(tmp_path):
    # suzanne.obj has 507 "v" lines at 505 distinct positions
    result = CliRunner().invoke(main, ["encode", str(SAMPLES / "suzanne.obj"), "-o", str(tmp_path / "s.spc"),
                                       "--step", "2e-3"])
    assert result.exit_code == 0
    assert "merged 2 vertices" in result.stderr


def test_quiet_and_verbose_are_accepted_by_compare_and_info(small_obj, small_spc):
    quiet = run("compare", small_obj, small_obj, "--samples", 500, "-q", "-v")
    assert quiet.exit_code == 0 and quiet.stderr == "" and "rms" in quiet.stdout
    loud = run("compare", small_obj, small_obj, "--samples", 500, "-v")
    assert "stages" in loud.stderr
    assert run("info", small_spc, "-q").exit_code == 0


def test_the_progress_callback_gets_the_real_patch_count():
    V, F = meshgen.torus(40, 16)
    calls = []
    analysis = codec.analyse(V, F, patch_size=100, workers=1, progress=lambda done, total: calls.append((done, total)))
    n = len(analysis.patches)
    assert calls == [(k, n) for k in range(1, n + 1)]


# --- JSON schema -----------------------------------------------------------------


def _keys_have_no_spaces(obj):
    if isinstance(obj, dict):
        return all(" " not in k and _keys_have_no_spaces(v) for k, v in obj.items())
    if isinstance(obj, list):
        return all(_keys_have_no_spaces(v) for v in obj)
    return True


def test_every_command_emits_the_documented_schema(small_obj, tmp_path):
    spc = tmp_path / "b.spc"
    records = {
        "encode-step": run("encode", small_obj, "-o", spc, "--step", "2e-3", "--json"),
        "encode-metrics": run("encode", small_obj, "-o", spc, "-f", "--step", "2e-3", "--metrics", "--json"),
        "encode-rate": run("encode", small_obj, "-o", spc, "-f", "--max-error", "1e-3", "--json"),
        "decode": run("decode", spc, "-o", tmp_path / "b.ply", "--json"),
        "info": run("info", spc, "--json"),
        "compare": run("compare", small_obj, tmp_path / "b.ply", "--samples", 2000, "--json"),
    }
    docs = (Path(__file__).resolve().parent.parent / "docs" / "json.md").read_text()
    parsed = {}
    for name, result in records.items():
        assert result.exit_code == 0, (name, result.output)
        r = json.loads(result.stdout)
        command = name.split("-")[0]
        assert r["schema"] == schema.SCHEMA_VERSION and r["command"] == command and r["status"] == "ok"
        assert set(r) == set(schema.HEADER + schema.FIELDS[command]), name
        assert _keys_have_no_spaces(r), name
        for key in schema.FIELDS[command]:
            assert f"`{key}`" in docs, f"{key} is not in docs/json.md"
        parsed[name] = r
    # The same keys in every mode; what a mode does not measure is null, not absent.
    assert parsed["encode-step"]["error"] is None and parsed["encode-step"]["rate_control"] is None
    for name in ("encode-metrics", "encode-rate", "compare"):
        assert set(parsed[name]["error"]) == set(schema.ERROR_KEYS)
    assert parsed["encode-rate"]["rate_control"]["trials"]
    # One name for one thing across commands.
    assert parsed["info"]["vertices"] == parsed["decode"]["vertices"] == parsed["encode-step"]["vertices"]
    assert parsed["info"]["patches"] == parsed["decode"]["patches"] == parsed["encode-step"]["patches"]
    err = parsed["compare"]["error"]
    assert err["max_abs"] == pytest.approx(err["max_rel"] * err["diagonal"])
    assert err["a_to_b"]["max_abs"] <= err["max_abs"] * (1 + 1e-12)


def test_the_mesh_formats_of_the_options_are_the_readers():
    assert common.MESH_FORMATS == mesh_io.FORMATS


# --- debug switch and internal errors ---------------------------------------------


def _bug():
    return {}["missing"]  # a real KeyError: what a bug looks like


def test_a_bug_exits_3_and_says_it_is_a_bug(capsys, monkeypatch):
    monkeypatch.delenv(common.DEBUG_ENV, raising=False)
    with pytest.raises(SystemExit) as exit_info:
        common.guarded(_bug)()
    assert exit_info.value.code == common.EXIT_INTERNAL == 3
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "KeyError" in err and "bug" in err and "Traceback" not in err


def test_debug_shows_the_traceback(capsys, monkeypatch):
    monkeypatch.setenv(common.DEBUG_ENV, "1")
    with pytest.raises(SystemExit):
        common.guarded(_bug)()
    err = capsys.readouterr().err
    assert "Traceback" in err and "_bug" in err


def test_debug_option_shows_the_traceback_of_a_user_error(tmp_path, monkeypatch):
    monkeypatch.setenv(common.DEBUG_ENV, "")  # --debug sets it in this process: undone after the test
    path = tmp_path / "empty.spc"
    path.write_bytes(b"")
    plain = run("decode", path, "-o", tmp_path / "o.ply")
    assert plain.exit_code == 2 and "Traceback" not in plain.stderr
    debug = run("--debug", "decode", path, "-o", tmp_path / "o.ply")
    assert debug.exit_code == 2 and "Traceback" in debug.stderr and "ContainerError" in debug.stderr


def test_a_failed_invariant_is_an_internal_error_not_a_user_error():
    lam = np.array([0.0, 1.0, 1.0, 2.0])  # a cluster of two at 1
    with pytest.raises(InternalError) as info:
        eigenbasis.canonical_basis(lam, np.eye(4), 2, scale=4.0)  # k = 2 cuts the cluster
    assert not isinstance(info.value, SpectralcError)


# --- start-up and the kernel cache ------------------------------------------------

HEAVY = ("numba", "pymeshlab", "matplotlib", "trimesh", "scipy")

_PROBE = """
import runpy, sys
sys.argv = ["spectralc"] + sys.argv[1:]
try:
    runpy.run_module("spectralc", run_name="__main__")
except SystemExit:
    pass
heavy = [m for m in {heavy!r} if m in sys.modules]
print("LOADED", heavy, file=sys.stderr)
"""


@pytest.mark.parametrize("args", [["--help"], ["encode", "--help"], ["encode"], ["decode", "--workers", "0", "x"],
                                  ["info", "SPC"]])
def test_help_info_and_argument_errors_load_no_heavy_module(small_spc, args):
    args = [str(small_spc) if a == "SPC" else a for a in args]
    env = dict(os.environ, PYTHONPATH=str(Path(spectralc.__file__).resolve().parent.parent))
    proc = subprocess.run([sys.executable, "-c", _PROBE.format(heavy=HEAVY), *args],
                          capture_output=True, text=True, env=env, timeout=120)
    loaded = [line for line in proc.stderr.splitlines() if line.startswith("LOADED")]
    assert loaded == ["LOADED []"], proc.stderr


def test_a_changed_kernel_source_invalidates_the_whole_kernel_cache(tmp_path):
    import shutil

    connectivity.compile_kernels()  # the real package's cache, stamped
    package = Path(connectivity.__file__).resolve().parent
    copy = tmp_path / "spectralc"
    shutil.copytree(package, copy)
    check = ("import sys, os; from spectralc import connectivity as c; ok = c.kernels_ready(); "
             "folder = c._kernel_cache_folder(); "
             "print(ok, sum(n.startswith('_connectivity_symbols.') and n.endswith(('.nbi', '.nbc')) "
             "for n in os.listdir(folder)))")
    env = dict(os.environ, PYTHONPATH=str(tmp_path))

    def probe():
        out = subprocess.run([sys.executable, "-c", check], capture_output=True, text=True, env=env, timeout=120,
                             cwd=tmp_path)
        assert out.returncode == 0, out.stderr
        ready, cached = out.stdout.split()
        return ready == "True", int(cached)

    assert probe()[0]  # same sources: the copied cache is current
    # An edit of the range coder, which the symbol coder's kernels inline:
    # numba alone would keep running the symbol coder's stale cached code.
    with open(copy / "_connectivity_rangecoder.py", "a") as fh:
        fh.write("\n# edited\n")
    ready, cached = probe()
    assert not ready and cached == 0


# --- the README's Makefile ---------------------------------------------------------


def _readme_makefile():
    text = (Path(__file__).resolve().parent.parent / "README.md").read_text()
    block = text.split("```make\n", 1)[1].split("```", 1)[0]
    return block


def test_the_readme_makefile_encodes_in_one_process_only_what_changed(tmp_path):
    import shutil
    import time

    if shutil.which("make") is None:
        pytest.skip("make is not installed")
    (tmp_path / "Makefile").write_text(_readme_makefile())
    meshes = tmp_path / "meshes"
    meshes.mkdir()
    # Big enough for the default rate control to reach its bound (a 42-vertex ball does not).
    mesh_io.write(meshes / "ball.obj", *meshgen.sphere(3))
    mesh_io.write(meshes / "ring.obj", *meshgen.torus(30, 12))
    env = dict(os.environ, PYTHONPATH=str(Path(spectralc.__file__).resolve().parent.parent))
    spectralc_cmd = f"{sys.executable} -m spectralc"

    def make():
        proc = subprocess.run(["make", f"SPECTRALC={spectralc_cmd}"], cwd=tmp_path, env=env,
                              capture_output=True, text=True, timeout=300)
        assert proc.returncode == 0, proc.stdout + proc.stderr
        return [line for line in proc.stdout.splitlines() if "-m spectralc encode" in line]

    first = make()
    assert len(first) == 1 and "ball.obj" in first[0] and "ring.obj" in first[0]  # one process for both
    for name in ("ball", "ring"):
        V, F = spectralc.decode((tmp_path / "out" / f"{name}.spc").read_bytes())
        assert len(F) == len(spectralc.read(meshes / f"{name}.obj").faces)
    ring_before = (tmp_path / "out" / "ring.spc").stat().st_mtime_ns
    time.sleep(1.1)  # make compares whole-second mtimes on some file systems
    mesh_io.write(meshes / "ball.obj", *meshgen.noisy(*meshgen.sphere(3), sigma=0.01))
    second = make()
    assert len(second) == 1 and "ball.obj" in second[0] and "ring.obj" not in second[0]
    assert (tmp_path / "out" / "ring.spc").stat().st_mtime_ns == ring_before
    assert make() == []  # nothing changed: nothing runs


def _oriented(F):
    """Each triangle rotated to start at its smallest index (orientation kept), as sortable rows."""
    shift = np.argmin(F, axis=1)
    R = np.take_along_axis(F, (np.arange(3)[None, :] + shift[:, None]) % 3, axis=1)
    return R[np.lexsort(R.T[::-1])]


def test_preserve_order_keeps_what_the_help_says_it_keeps(tmp_path):
    mesh = spectralc.read(SAMPLES / "suzanne.obj")
    blob = spectralc.encode(mesh.vertices, mesh.faces, step=1e-5, keep=1.0, preserve_order=True)
    V, F = spectralc.decode(blob)
    diagonal = np.linalg.norm(np.ptp(mesh.vertices, axis=0))
    # The input's vertex array, in its order ...
    assert V.shape == mesh.vertices.shape and np.abs(V - mesh.vertices).max() < 1e-3 * diagonal
    # ... and the input's triangles with their orientation, but not in their order.
    assert np.array_equal(_oriented(F), _oriented(mesh.faces))
    assert not np.array_equal(F, mesh.faces)
    help_text = run("encode", "--help").output
    assert "traversal order" in help_text and "orientation" in help_text
