"""The command line as a user meets it: reports, exit codes, stdin/stdout, bad input."""

import json
import os
import struct
import subprocess
import sys
import zlib
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

import spectralc
from spectralc import container
from spectralc.cli import main

import meshgen

SAMPLES = Path(__file__).resolve().parent.parent / "sample_meshes"


def run(*args, input=None):
    return CliRunner().invoke(main, [str(a) for a in args], input=input, catch_exceptions=False)


def assert_one_line_error(result, code=2):
    assert result.exit_code == code, result.output
    lines = [l for l in result.stderr.splitlines() if l.strip()]
    assert len(lines) == 1 and lines[0].startswith("spectralc: error:"), result.stderr
    assert "Traceback" not in result.output


@pytest.fixture(scope="module")
def encoded(tmp_path_factory):
    d = tmp_path_factory.mktemp("enc")
    out = d / "spot.spc"
    result = run("encode", SAMPLES / "spot.obj", "-o", out)
    assert result.exit_code == 0, result.output
    return out, result


def test_encode_reports_one_line_with_sizes_and_keeps_the_uvs(encoded):
    out, result = encoded
    lines = result.stderr.strip().splitlines()
    assert not any("dropped" in l for l in lines)
    report = [l for l in lines if "bpv" in l]
    assert len(report) == 1
    assert "2930 V 5856 F" in report[0] and f"{out.stat().st_size} bytes" in report[0]
    assert ", uv " in report[0]  # the size split names the attribute
    assert result.stdout == ""


def test_encode_json_goes_to_stdout_and_matches_file(tmp_path):
    out = tmp_path / "s.spc"
    result = run("encode", SAMPLES / "spot.obj", "-o", out, "--json", "--metrics")
    assert result.exit_code == 0, result.output
    report = json.loads(result.stdout)
    assert report["bytes"] == out.stat().st_size
    # spot.obj has 2930 "v" lines, none of them shared: nothing to merge.
    assert report["vertices"] == 2930 and report["merged_vertices"] == 0
    assert 0 < report["error"]["rms_rel"] < 1e-3
    assert report["connectivity_bpv"] + report["geometry_bpv"] + report["attribute_bpv"]["uv"] \
        == pytest.approx(report["bpv"])


def test_decode_writes_mesh_with_input_face_count(encoded, tmp_path):
    out, _ = encoded
    for ext in ("obj", "ply", "off", "stl"):
        target = tmp_path / f"d.{ext}"
        result = run("decode", out, "-o", target)
        assert result.exit_code == 0, result.output
        m = spectralc.read(target)
        assert len(m.faces) == 5856


def test_stdin_and_stdout_pipeline(tmp_path):
    data = (SAMPLES / "spot.obj").read_bytes()
    result = CliRunner().invoke(main, ["encode", "-", "--format", "obj", "-o", "-", "-q"], input=data)
    assert result.exit_code == 0
    blob = result.stdout_bytes
    assert blob.startswith(container.MAGIC)
    dec = CliRunner().invoke(main, ["decode", "-", "-o", "-", "--output-format", "ply", "-q"], input=blob)
    assert dec.exit_code == 0
    assert dec.stdout_bytes.startswith(b"ply\n")


def test_stdin_format_is_sniffed_or_a_clear_error():
    data = (SAMPLES / "spot.obj").read_bytes()
    result = CliRunner().invoke(main, ["encode", "-", "-o", "-", "-q", "--step", "1e-3"], input=data)
    assert result.exit_code == 0 and result.stdout_bytes.startswith(container.MAGIC)
    assert_one_line_error(CliRunner().invoke(main, ["encode", "-", "-o", "-"], input=b"\x00\x01garbage"))


def test_existing_output_needs_force(encoded, tmp_path):
    out, _ = encoded
    target = tmp_path / "x.obj"
    target.write_text("keep me")
    assert_one_line_error(run("decode", out, "-o", target))
    assert target.read_text() == "keep me"
    assert run("decode", out, "-o", target, "--force").exit_code == 0


def test_info_shows_sections(encoded):
    out, _ = encoded
    result = run("info", out, "--json")
    info = json.loads(result.stdout)
    assert info["vertices"] == 2930 and info["bytes"] == out.stat().st_size
    # The rest is the container's own: its header and checkpoint CRCs.
    assert sum(info["sections"].values()) + container.overhead(out.read_bytes()) == info["bytes"]
    assert container.overhead(out.read_bytes()) < 20


def test_version_and_help_with_example():
    assert spectralc.__version__ in run("--version").output
    assert "Example" in run("encode", "--help").output
    assert "Exit codes" in run("--help").output


# --- corrupted containers -------------------------------------------------


def _mutations(blob):
    yield "truncated-header", blob[:10]
    yield "truncated-body", blob[: len(blob) // 2]
    yield "cut-last-byte", blob[:-1]
    yield "wrong-magic", b"X" + blob[1:]
    flipped = bytearray(blob)
    flipped[len(blob) // 3] ^= 0x40
    yield "bit-flip", bytes(flipped)
    future = bytearray(blob)
    struct.pack_into("<H", future, 8, max(container.READABLE_VERSIONS) + 1)
    struct.pack_into("<I", future, 16, zlib.crc32(bytes(future[:16])))
    yield "future-version", bytes(future)
    past_end = bytearray(blob)
    struct.pack_into("<I", past_end, 24, 2**31)  # first section's length
    yield "section-past-end", bytes(past_end)
    yield "empty", b""
    yield "trailing-garbage", blob + b"\0\0"


@pytest.mark.parametrize("name", [n for n, _ in _mutations(b"\0" * 64)])
def test_corrupted_container_is_a_clean_error(encoded, tmp_path, name):
    out, _ = encoded
    bad = dict(_mutations(out.read_bytes()))[name]
    path = tmp_path / "bad.spc"
    path.write_bytes(bad)
    target = tmp_path / "out.obj"
    assert_one_line_error(run("decode", path, "-o", target))
    assert not target.exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".spectralc-")]


def test_corrupted_container_in_a_real_process_has_no_traceback(encoded, tmp_path):
    out, _ = encoded
    path = tmp_path / "bad.spc"
    path.write_bytes(out.read_bytes()[:-7])
    proc = subprocess.run([sys.executable, "-m", "spectralc", "decode", str(path), "-o", str(tmp_path / "o.obj")],
                          capture_output=True, text=True)
    assert proc.returncode == 2
    assert proc.stdout == "" and "Traceback" not in proc.stderr
    assert proc.stderr.count("\n") == 1


# --- bad meshes -------------------------------------------------------------


def _write(tmp_path, name, text):
    p = tmp_path / name
    p.write_bytes(text if isinstance(text, bytes) else text.encode())
    return p


BAD_MESHES = {
    "empty.obj": "",
    "not-a-mesh.obj": "hello world\nthis is not a mesh\n",
    "points.obj": "v 0 0 0\nv 1 0 0\nv 0 1 0\n",
    "nan.obj": "v 0 0 0\nv nan 0 0\nv 0 1 0\nf 1 2 3\n",
    "inf.obj": "v 0 0 0\nv inf 0 0\nv 0 1 0\nf 1 2 3\n",
    "missing-vertex.off": "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n",
    "huge-count.ply": "ply\nformat ascii 1.0\nelement vertex 2000000000\nproperty float x\n"
                      "property float y\nproperty float z\nelement face 1\n"
                      "property list uchar int vertex_indices\nend_header\n0 0 0\n",
    "binary-garbage.ply": b"ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\nend_header\n\x01",
}


@pytest.mark.parametrize("name", sorted(BAD_MESHES))
def test_bad_mesh_is_a_one_line_error(tmp_path, name):
    path = _write(tmp_path, name, BAD_MESHES[name])
    out = tmp_path / "o.spc"
    assert_one_line_error(run("encode", path, "-o", out))
    assert not out.exists()


def _obj(V, F):
    return "".join(f"v {x} {y} {z}\n" for x, y, z in V) + "".join(f"f {' '.join(str(i + 1) for i in f)}\n" for f in F)


ODD_BUT_VALID = {
    # a quad and a pentagon: triangulated on reading
    "polygons": ("v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 2 0 0\nv 2 1 0\nv 2.5 .5 0\n"
                 "f 1 2 3 4\nf 2 5 7 6 3\n", 5),
    # three triangles on one edge
    "non-manifold-edge": ("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 -1 0\nv 0 0 1\nf 1 2 3\nf 2 1 4\nf 1 2 5\n", 3),
    # a zero-area triangle and one with a repeated index
    "degenerate": ("v 0 0 0\nv 1 0 0\nv 2 0 0\nv 0 1 0\nf 1 2 3\nf 1 2 4\nf 1 1 4\n", 3),
    "isolated-vertices": ("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 5 5 5\nv 6 6 6\nf 1 2 3\n", 1),
}


@pytest.mark.parametrize("name", sorted(ODD_BUT_VALID))
def test_odd_but_valid_meshes_round_trip(tmp_path, name):
    text, n_faces = ODD_BUT_VALID[name]
    path = _write(tmp_path, name + ".obj", text)
    out, dec = tmp_path / "o.spc", tmp_path / "d.obj"
    assert run("encode", path, "-o", out, "--keep", "all", "--step", "1e-6").exit_code == 0
    assert run("decode", out, "-o", dec).exit_code == 0
    m_in, m_out = spectralc.read(path), spectralc.read(dec, merge=False)
    assert len(m_out.faces) == n_faces
    assert np.allclose(np.sort(m_out.vertices, axis=0), np.sort(m_in.vertices, axis=0), atol=1e-5)


def test_several_inputs_one_bad_gives_exit_1_and_the_rest_done(tmp_path):
    good = SAMPLES / "spot.obj"
    bad = _write(tmp_path, "bad.obj", "nothing here\n")
    outdir = tmp_path / "out"
    outdir.mkdir()
    result = run("encode", good, bad, "-d", outdir)
    assert result.exit_code == 1
    assert (outdir / "spot.spc").exists() and not (outdir / "bad.spc").exists()
    assert sum("error" in l and "bad.obj" in l for l in result.stderr.splitlines()) == 1


def test_parallel_batch_matches_serial(tmp_path):
    inputs = [SAMPLES / "spot.obj", SAMPLES / "suzanne.obj"]
    serial, parallel = tmp_path / "serial", tmp_path / "parallel"
    serial.mkdir()
    parallel.mkdir()
    assert run("encode", *inputs, "-d", serial, "--step", "1e-3", "-q").exit_code == 0
    result = run("encode", *inputs, "-d", parallel, "--step", "1e-3", "--jobs", "2", "--json")
    assert result.exit_code == 0
    reports = [json.loads(line) for line in result.stdout.splitlines()]
    assert [r["input"] for r in reports] == [str(p) for p in inputs]  # in input order
    for name in ("spot.spc", "suzanne.spc"):
        assert (parallel / name).read_bytes() == (serial / name).read_bytes()
