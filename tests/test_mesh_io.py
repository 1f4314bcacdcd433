"""Reading and writing mesh files: real files in tmp_path, compared with trimesh and pymeshlab.

Each message test is a defect a user met (issues 9 and 13): the message
must be true, name the file, and give the line where there is one.
"""

import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pymeshlab
import pytest
import trimesh
from click.testing import CliRunner

import meshgen
import spectralc
from spectralc import mesh_io
from spectralc.cli import common, main
from spectralc.errors import LinesOnlyError, MeshError, PointCloudError

SAMPLES = Path(__file__).resolve().parent.parent / "sample_meshes"
ROOT = Path(__file__).resolve().parent.parent
PLY_CODES = {"char": "i1", "uchar": "u1", "short": "i2", "ushort": "u2", "int": "i4", "uint": "u4",
             "float": "f4", "double": "f8", "int8": "i1", "uint8": "u1", "int32": "i4", "float32": "f4"}


def ply_file(elements, encoding="binary_little_endian", comments=()):
    """A PLY file from ``[(name, [(prop, type) or (prop, ("list", count_type, item_type))], records)]``.

    An independent writer (not spectralc's), so that the reader is tested
    against the spec, with any types, lists, encodings and extra elements.
    """
    head = [f"ply", f"format {encoding} 1.0"] + [f"comment {c}" for c in comments]
    for name, props, records in elements:
        head.append(f"element {name} {len(records)}")
        for prop, kind in props:
            head.append(f"property list {kind[1]} {kind[2]} {prop}" if isinstance(kind, tuple)
                        else f"property {kind} {prop}")
    out = ("\n".join(head) + "\nend_header\n").encode("ascii")
    order = {"binary_little_endian": "<", "binary_big_endian": ">"}.get(encoding)
    body = []
    for _, props, records in elements:
        for record in records:
            if order is None:
                words = []
                for (_, kind), value in zip(props, record):
                    if isinstance(kind, tuple):
                        words += [str(len(value))] + [number(v, kind[2]) for v in value]
                    else:
                        words.append(number(value, kind))
                body.append((" ".join(words) + "\n").encode())
                continue
            for (_, kind), value in zip(props, record):
                if isinstance(kind, tuple):
                    body.append(np.array([len(value)], order + PLY_CODES[kind[1]]).tobytes())
                    body.append(np.array(value, order + PLY_CODES[kind[2]]).tobytes())
                else:
                    body.append(np.array([value], order + PLY_CODES[kind]).tobytes())
    return out + b"".join(body)


def number(value, kind):
    return repr(float(value)) if PLY_CODES[kind][0] == "f" else str(int(value))


def xyz(V, kind="float"):
    return [("x", kind), ("y", kind), ("z", kind)], [tuple(v) for v in V]


def faces_element(F, name="face", count="uchar", item="int"):
    return (name, [("vertex_indices", ("list", count, item))], [(tuple(int(i) for i in f),) for f in F])


def sorted_triangles(V, F):
    """Triangles as sorted rows of corner positions: comparable whatever the vertex numbering."""
    T = np.round(np.asarray(V)[np.asarray(F)], 6)
    T = np.sort(T.view([("", T.dtype)] * 3).reshape(len(F), 3), axis=1).view(T.dtype).reshape(len(F), 9)
    return T[np.lexsort(T.T[::-1])]


def pymeshlab_read(path):
    ms = pymeshlab.MeshSet()
    ms.load_new_mesh(str(path))
    m = ms.current_mesh()
    return m.vertex_matrix(), m.face_matrix()


def message(path, **kwargs):
    with pytest.raises(MeshError) as info:
        mesh_io.read(path, **kwargs)
    text = str(info.value)
    assert text.startswith(f"{path}: ") and "\n" not in text
    return text


# --- every mesh a peer reads -------------------------------------------------


@pytest.mark.parametrize("name", ["spot.obj", "fandisk.obj", "suzanne.obj", "cheburashka.obj"])
def test_sample_meshes_read_the_same_triangles_as_trimesh_and_pymeshlab(name):
    m = mesh_io.read(SAMPLES / name, merge=False, keep_unreferenced=True)
    tm = trimesh.load(SAMPLES / name, process=False, force="mesh")
    assert np.array_equal(sorted_triangles(m.vertices, m.faces), sorted_triangles(tm.vertices, tm.faces))
    assert np.array_equal(sorted_triangles(m.vertices, m.faces), sorted_triangles(*pymeshlab_read(SAMPLES / name)))


def test_tristrip_ply_reads_as_pymeshlab_reads_it(tmp_path):
    """Issue 9.4: Stanford binary PLYs with 'element tristrips' were rejected."""
    V, F = meshgen.grid(6, 5)
    rows = []  # one strip per grid row, joined by -1 restarts, in one record as Stanford scans store them
    for i in range(5):
        for j in range(5):
            rows += [(i + 1) * 5 + j, i * 5 + j]
        rows.append(-1)
    path = tmp_path / "strips.ply"
    path.write_bytes(ply_file([("vertex", *xyz(V)), ("tristrips", [("vertex_indices", ("list", "int", "int"))],
                                                     [(tuple(rows[:-1]),)])], "binary_big_endian"))
    m = mesh_io.read(path)
    assert len(m.faces) == len(F) == 2 * 5 * 4
    assert np.array_equal(sorted_triangles(m.vertices, m.faces), sorted_triangles(V, F))
    Vp, Fp = pymeshlab_read(path)
    assert np.array_equal(m.faces, Fp) and np.allclose(m.vertices, Vp)
    # every triangle of the strips faces the same way
    n = np.cross(m.vertices[m.faces[:, 1]] - m.vertices[m.faces[:, 0]], m.vertices[m.faces[:, 2]] - m.vertices[m.faces[:, 0]])
    assert np.all(np.sign(n[:, 2]) == np.sign(n[0, 2]))


def test_rhino_like_binary_ply_with_a_material_element(tmp_path):
    """Issue 13.3: Rhinoceros 6 PLYs (materials, normals, uchar colours) failed with a utf-8 decode error."""
    V, F = meshgen.torus(12, 6)
    N = V / np.linalg.norm(V, axis=1, keepdims=True)
    quads = [(tuple(f),) for f in F[:20]] + [((0, 1, 2, 3),)]
    props = [("x", "float"), ("y", "float"), ("z", "float"), ("nx", "float"), ("ny", "float"), ("nz", "float"),
             ("red", "uchar"), ("green", "uchar"), ("blue", "uchar")]
    vertex = [tuple(v) + tuple(n) + (255, 128, 0) for v, n in zip(V, N)]
    material = ("material", [("ambient_red", "uchar"), ("ambient_green", "uchar"), ("ambient_blue", "uchar"),
                             ("ambient_coeff", "float")], [(255, 0, 0, 0.5), (0, 255, 0, 1.0)])
    data = ply_file([("vertex", props, vertex), ("face", [("vertex_indices", ("list", "uchar", "uint"))], quads),
                     material], comments=["Rhinoceros 6 \xff"[:-1]])
    data = data.replace(b"comment Rhinoceros 6 ", b"comment Rhinoceros 6 \xff\xfe")  # not utf-8
    path = tmp_path / "rhino.ply"
    path.write_bytes(data)
    m = mesh_io.read(path, merge=False, keep_unreferenced=True)
    assert len(m.faces) == 20 + 2
    assert np.allclose(m.normals[m.normal_indices[:, 0]], N[m.faces[:, 0]], atol=1e-6)
    assert m.colors.dtype == np.uint8 and np.all(m.colors == [255, 128, 0])
    assert m.dropped == ["normals", "colors", "element material (2)"]
    Vp, Fp = pymeshlab_read(path)
    assert np.array_equal(sorted_triangles(m.vertices, m.faces), sorted_triangles(Vp, Fp))


def test_ply_any_property_types_and_extra_elements_in_every_encoding(tmp_path):
    V, F = meshgen.sphere(1)
    props = [("confidence", "uchar"), ("x", "double"), ("y", "float"), ("z", "double"), ("quality", "short")]
    vertex = [(7, *v, -3) for v in V]
    faces = [("flags", "int"), ("vertex_indices", ("list", "uchar", "int")), ("red", "uchar")]
    extra = next(v for v in F[-1] if v not in F[-2])
    face_records = [(1, tuple(f), 9) for f in F[:-2]] + [(1, (*F[-2], extra), 9)]  # ends on a quad
    edges = ("edge", [("vertex1", "int"), ("vertex2", "int")], [(0, 1), (1, 2)])
    custom = ("camera", [("view_px", "float"), ("tags", ("list", "int", "short"))], [(0.5, (1, 2, 3)), (1.5, ())])
    read = {}
    for encoding in ("ascii", "binary_little_endian", "binary_big_endian"):
        path = tmp_path / f"{encoding}.ply"
        path.write_bytes(ply_file([("vertex", props, vertex), ("face", faces, face_records), custom, edges], encoding))
        m = read[encoding] = mesh_io.read(path, merge=False)
        assert np.allclose(m.vertices, V, atol=1e-6) and len(m.faces) == len(F)
        assert m.dropped == ["face.flags", "face.red", "vertex.confidence", "vertex.quality",
                             "element camera (2)", "element edge (2)"]
        assert np.array_equal(m.faces, read["ascii"].faces) and np.array_equal(m.vertices, read["ascii"].vertices)
    # The peers fail on the binary files (trimesh: "PLY is unexpected length!" from the
    # custom list; pymeshlab reads "flags" as its own and gives no faces); trimesh reads the ascii one.
    tm = trimesh.load(tmp_path / "ascii.ply", process=False)
    assert np.array_equal(sorted_triangles(read["ascii"].vertices, read["ascii"].faces),
                          sorted_triangles(tm.vertices, tm.faces))


def test_ply_of_mixed_polygons_reads_like_the_uniform_fast_path(tmp_path):
    V, F = meshgen.torus(10, 6)
    quads = np.concatenate([F[0::2, :], F[1::2, 2:3]], axis=1)  # not real quads, only the record layout matters
    records = [tuple(q) if k % 3 else tuple(t) for k, (q, t) in enumerate(zip(quads, F[0::2]))]
    path = tmp_path / "mixed.ply"
    path.write_bytes(ply_file([("vertex", *xyz(V)), faces_element(records)]))  # lists of 3 and 4
    m = mesh_io.read(path, merge=False)
    expected = np.concatenate([[r[0], r[i], r[i + 1]] for r in records for i in range(1, len(r) - 1)])
    assert np.array_equal(m.faces.reshape(-1), expected)


def test_obj_with_every_element_kind_and_negative_indices(tmp_path):
    text = """# every OBJ element kind
mtllib scene.mtl
o square
g top
v 0 0 0
v 1 0 0
v 1 1 0
v 0 1 0
vt 0 0
vt 1 0
vt 1 1
vt 0 1
vn 0 0 1
usemtl red
s 1
f 1/1/1 2/2/1 3/3/1 4/4/1
v 2 0 0   # a vertex with a comment
f -4//-1 -1//-1 -3//-1
l 1 5
f 2/2 5/1 3/3
"""
    path = tmp_path / "all.obj"
    path.write_text(text)
    m = mesh_io.read(path, merge=False)
    assert m.faces.tolist() == [[0, 1, 2], [0, 2, 3], [1, 4, 2], [1, 4, 2]]
    assert m.uv_indices.tolist() == [[0, 1, 2], [0, 2, 3], [-1, -1, -1], [1, 0, 2]]
    assert m.normal_indices.tolist() == [[0, 0, 0], [0, 0, 0], [0, 0, 0], [-1, -1, -1]]
    assert [line.tolist() for line in m.lines] == [[0, 4]]
    assert m.dropped == ["normals", "uv", "materials", "lines (1)"]
    assert np.array_equal(sorted_triangles(m.vertices, m.faces), sorted_triangles(*pymeshlab_read(path)))


def test_stl_binary_and_ascii_and_off_read_the_same_mesh(tmp_path):
    V, F = meshgen.torus(9, 5)
    V = V.astype(np.float32).astype(np.float64)
    (tmp_path / "b.stl").write_bytes(mesh_io.to_bytes(V, F, "stl"))
    facets = "".join("facet normal 0 0 0\n outer loop\n" + "".join(f"  vertex {float(x)!r} {float(y)!r} {float(z)!r}\n" for x, y, z in V[f])
                     + " endloop\nendfacet\n" for f in F)
    (tmp_path / "a.stl").write_text(f"solid t\n{facets}endsolid t\n")
    (tmp_path / "c.off").write_text("OFF # with a comment\n" + f"{len(V)} {len(F)} 0\n"
                                    + "".join(f"{float(x)!r} {float(y)!r} {float(z)!r} 0.1 0.2 0.3\n" for x, y, z in V)
                                    + "".join(f"3 {a} {b} {c} 255 0 0\n" for a, b, c in F))
    for name in ("b.stl", "a.stl", "c.off"):
        m = mesh_io.read(tmp_path / name)
        assert len(m.vertices) == len(V) and np.array_equal(m.vertices[m.faces], V[F]), name
        tm = trimesh.load(tmp_path / name, force="mesh")
        assert np.array_equal(sorted_triangles(m.vertices, m.faces), sorted_triangles(tm.vertices, tm.faces))


@pytest.mark.skipif(not Path("/work/shared/meshes/horse.ply").exists(), reason="shared meshes absent")
def test_shared_meshes_read_the_same_triangles_as_trimesh():
    for path in sorted(Path("/work/shared/meshes").glob("*.[op][bl][jy]")):
        m = mesh_io.read(path, merge=False)
        tm = trimesh.load(path, process=False, force="mesh")
        assert np.array_equal(sorted_triangles(m.vertices, m.faces), sorted_triangles(tm.vertices, tm.faces)), path


# --- true messages -------------------------------------------------------------


def test_binary_junk_named_obj_says_binary(tmp_path):
    """Issue 9.7: gave "No module named 'charset_normalizer'"."""
    path = tmp_path / "junk.obj"
    path.write_bytes(np.random.default_rng(0).integers(0, 256, 3000, dtype=np.uint8).tobytes())
    assert message(path) == f"{path}: is binary data, not a text OBJ file"
    stl = tmp_path / "really-stl.obj"
    stl.write_bytes(mesh_io.to_bytes(*meshgen.sphere(0), "stl"))
    assert "its content looks like an STL file" in message(stl)


@pytest.mark.parametrize("suffix,text", [
    (".obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\n"),
    (".ply", "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
             "element face 0\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n"),
    (".ply", "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
             "end_header\n0 0 0\n1 0 0\n0 1 0\n"),
])
def test_point_clouds_are_called_point_clouds(tmp_path, suffix, text):
    """Issues 9.7 and 13: gave 'not a OBJ mesh (no vertices or faces found)'."""
    path = tmp_path / f"points{suffix}"
    path.write_text(text)
    with pytest.raises(PointCloudError) as info:
        mesh_io.read(path)
    assert str(info.value) == f"{path}: is a point cloud (3 vertices, no faces)"
    assert info.value.vertices.shape == (3, 3)


def test_lines_only_obj_raises_its_own_error_with_the_polylines(tmp_path):
    path = tmp_path / "curve.obj"
    path.write_text("v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nl 1 2 3 4 1\nl -2 -1\n")
    with pytest.raises(LinesOnlyError) as info:
        mesh_io.read(path)
    assert str(info.value).startswith(f"{path}: has only line elements (2 polylines")
    assert [line.tolist() for line in info.value.lines] == [[0, 1, 2, 3, 0], [2, 3]]
    with pytest.raises(LinesOnlyError) as info:  # the CLI's reader keeps the polylines for the curve commands
        common.read_mesh(str(path), None)
    assert len(info.value.lines) == 2


@pytest.mark.parametrize("encoding", ["binary_little_endian", "ascii"])
def test_truncated_ply_says_truncated(tmp_path, encoding):
    """Issue 9.7: gave 'mesh has no faces (a point cloud?)'."""
    V, F = meshgen.sphere(2)
    data = ply_file([("vertex", *xyz(V)), faces_element(F)], encoding)
    path = tmp_path / "cut.ply"
    path.write_bytes(data[:-40])
    assert "truncated: the header declares 320 'face' records but the data ends at record" in message(path)


def test_out_of_range_face_gives_the_line_and_the_files_index(tmp_path):
    """Issue 9.7: gave numpy's 'index 6 is out of bounds for axis 0 with size 3'."""
    path = tmp_path / "oor.obj"
    path.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\n# a comment\nf 1 2 7\n")
    assert message(path) == f"{path}: line 5: f refers to vertex 7, but 3 are defined (f 1 2 7)"
    path.write_text("v 0 0 0\nv 1 0 0\nf 1 2 -3\nv 0 1 0\n")
    assert message(path) == f"{path}: line 3: f refers to vertex -3, but 2 are defined (f 1 2 -3)"
    path.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nf 1/1 2/9 3/1\n")  # a broken UV index loses the UV only
    assert mesh_io.read(path).uv_indices.tolist() == [[0, -1, 0]]
    ply = tmp_path / "oor.ply"
    ply.write_bytes(ply_file([("vertex", *xyz(np.eye(3))), faces_element([(0, 1, 3)])]))
    assert "face refers to vertex 3, but the file has 3 vertices" in message(ply)


@pytest.mark.parametrize("bad", ["nan", "inf", "-inf"])
def test_nan_coordinates_name_the_line(tmp_path, bad):
    path = tmp_path / "nan.obj"
    path.write_text(f"v 0 0 0\nv 1 0 0\n\nv 0 {bad} 0\nf 1 2 3\n")
    assert message(path) == f"{path}: line 4: vertex 3 has a NaN or infinite coordinate"


def test_junk_number_names_the_line(tmp_path):
    path = tmp_path / "junk.obj"
    path.write_text("v 0 0 0\nv 1 0 0\nv 0 1 zero\nf 1 2 3\n")
    assert message(path) == f"{path}: line 3: 'zero' is not a number"


@pytest.mark.parametrize("text,expected", [
    ("v 1 1 1\nv 1 1 1\nv 1 1 1\nf 1 2 3\n", "all 3 vertices coincide"),
    ("v 0 0 0\nv 1 0 0\nv 2 0 0\nv 3 0 0\nf 1 2 3\nf 2 3 4\n", "all 2 faces are degenerate"),
])
def test_meshes_without_area_are_refused_at_reading_not_as_nan(tmp_path, text, expected):
    """Issue 9.7: three identical vertices gave 'could not reach a rms error ... (best measured nan)'."""
    path = tmp_path / "flat.obj"
    path.write_text(text)
    assert expected in message(path)
    result = CliRunner().invoke(main, ["encode", str(path), "-o", str(tmp_path / "o.spc")])
    assert result.exit_code == 2 and expected in result.stderr and "nan" not in result.stderr


# --- unreferenced vertices ------------------------------------------------------


def test_unreferenced_vertices_are_dropped_counted_and_kept_on_request(tmp_path):
    V, F = meshgen.with_isolated_vertices(*meshgen.sphere(2), count=7)
    path = tmp_path / "iso.obj"
    mesh_io.write(path, V, F)
    m = mesh_io.read(path)
    assert m.unreferenced == 7 and len(m.vertices) == len(V) - 7
    assert np.array_equal(m.vertices[m.faces], V[F])
    kept = mesh_io.read(path, keep_unreferenced=True)
    assert kept.unreferenced == 0 and len(kept.vertices) == len(V)

    runner = CliRunner()
    out = tmp_path / "o.spc"
    result = runner.invoke(main, ["encode", str(path), "-o", str(out), "--step", "1e-3"])
    assert result.exit_code == 0
    assert [l for l in result.stderr.splitlines() if "dropped" in l] == [
        f"spectralc: warning: {path}: dropped 7 unreferenced vertices (no face uses them)"]
    assert len(spectralc.decode(out.read_bytes())[0]) == len(V) - 7
    result = runner.invoke(main, ["encode", str(path), "-o", str(out), "--step", "1e-3", "-f", "--keep-unreferenced"])
    assert result.exit_code == 0 and "dropped" not in result.stderr
    assert len(spectralc.decode(out.read_bytes())[0]) == len(V)


# --- output precision ---------------------------------------------------------


@pytest.fixture(scope="module")
def spot_blob():
    m = mesh_io.read(SAMPLES / "spot.obj")
    return spectralc.encode(m.vertices, m.faces, step=2e-4)


def test_decode_writes_the_digits_the_step_needs(tmp_path, spot_blob):
    """Issue 9.11: OBJ was written with 17 digits, PLY in doubles."""
    src = tmp_path / "s.spc"
    src.write_bytes(spot_blob)
    runner = CliRunner()
    sizes = {}
    for precision in ("auto", "float64"):
        for ext in ("obj", "ply"):
            out = tmp_path / f"{precision}.{ext}"
            assert runner.invoke(main, ["decode", str(src), "-o", str(out), "--precision", precision]).exit_code == 0
            sizes[precision, ext] = out.stat().st_size
    V, _ = spectralc.decode(spot_blob)
    info = spectralc.codec.read_params(spot_blob)
    step = info["step"] * info["diagonal"]
    for ext in ("obj", "ply"):
        exact = mesh_io.read(tmp_path / f"float64.{ext}", merge=False).vertices
        rounded = mesh_io.read(tmp_path / f"auto.{ext}", merge=False).vertices
        assert np.array_equal(exact, V)
        assert 0 < np.abs(rounded - exact).max() <= mesh_io.ROUNDING_FRACTION_OF_STEP * step
        assert sizes["auto", ext] < 0.8 * sizes["float64", ext]  # faces are most of spot's bytes
    again = tmp_path / "again.obj"
    assert runner.invoke(main, ["decode", str(src), "-o", str(again)]).exit_code == 0
    assert again.read_bytes() == (tmp_path / "auto.obj").read_bytes()


def test_precision_choices(tmp_path):
    V, F = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1 / 3, 0]]), np.array([[0, 1, 2]])
    assert b"v 0 0.333 0" in mesh_io.to_bytes(V, F, "obj", precision=3)
    assert b"property float x" in mesh_io.to_bytes(V, F, "ply", precision="float32")
    assert b"property double x" in mesh_io.to_bytes(V, F, "ply", precision=12)
    assert b"0.33333333333333331" in mesh_io.to_bytes(V, F, "off")
    result = CliRunner().invoke(main, ["decode", "x.spc", "-o", str(tmp_path / "o.obj"), "--precision", "many"])
    assert result.exit_code == 2 and "precision must be" in result.stderr


def test_reading_imports_neither_trimesh_nor_plyfile():
    code = ("import sys, spectralc.mesh_io as m; m.read('sample_meshes/spot.obj'); "
            "print(sorted(k for k in ('trimesh', 'plyfile', 'pymeshlab') if k in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
