"""The kernels run in Python or compiled (:mod:`spectralc._kernels`) with the same results.

A small mesh's encode and decode run the kernels in Python without importing
numba (issue 13: numba's import and cache load were 0.6 s of each process);
files must not depend on which, and the numpy versions of hot kernels must
give what the loops give.
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import spectralc
from spectralc import _connectivity_edgebreaker as eb
from spectralc import metrics
from spectralc._distance import Grid, point_triangle_sqdist

from meshgen import grid

ROOT = Path(spectralc.__file__).resolve().parent.parent
SAMPLES = ROOT / "sample_meshes"


def _faces_cases():
    rng = np.random.default_rng(0)
    suzanne = spectralc.read(SAMPLES / "suzanne.obj").faces
    cases = [suzanne, np.concatenate([suzanne, suzanne[:40]]),  # duplicated triangles
             np.concatenate([suzanne, suzanne[:40, ::-1]]),  # flipped copies: edges shared by 3-4 triangles
             grid(6, 5)[1], np.zeros((0, 3), dtype=np.int64)]
    for _ in range(150):  # random soups: degenerate corners, non-manifold edges, several components
        n = int(rng.integers(3, 10))
        cases.append(rng.integers(0, n, (int(rng.integers(1, 20)), 3)))
    return cases


def test_the_numpy_corner_twins_are_the_loops():
    for F in _faces_cases():
        corners = np.ascontiguousarray(F.ravel(), dtype=np.int64)
        n = int(corners.max(initial=-1)) + 1
        loops = eb.corner_twins.py_func(corners, n)
        vectorised = eb._corner_twins_numpy(corners, n)
        for a, b in zip(loops, vectorised):
            assert a.dtype == b.dtype and np.array_equal(a, b), F.tolist()


def test_the_numpy_corner_table_checks_and_vertex_orbits_are_the_loops():
    from spectralc import connectivity

    import meshgen

    rng = np.random.default_rng(2)
    tables = []
    closed = [meshgen.sphere(2)[1], meshgen.torus(12, 8)[1], meshgen.components()[1]]
    for F in _faces_cases() + closed:
        F = np.asarray(F, dtype=np.int64).reshape(-1, 3)
        n = int(F.max(initial=-1)) + 1
        O, bad, _ = eb.corner_twins(F.ravel(), n)
        tables.append(O)  # open: -1 on boundaries
        if len(F) and not bad.any():
            tables.append(connectivity._fill_holes(F, O, n)[1])  # closed with dummy fans: complete
    for O in list(tables):
        if len(O) > 3:  # corrupted copies: a swapped pair, a partner in its own triangle, an index past the end
            broken = O.copy()
            broken[rng.integers(0, len(O))] = rng.integers(-1, len(O) + 1)
            tables.append(broken)
    complete = 0
    for O in tables:
        O = np.ascontiguousarray(O, dtype=np.int64)
        expected = eb.is_complete_involution.py_func(O)
        assert eb._is_complete_involution_numpy(O) == expected
        if expected:
            complete += 1
            vid, n = eb.vertex_orbits.py_func(O)
            got, got_n = eb._vertex_orbits_numpy(O)
            assert got.dtype == vid.dtype and np.array_equal(got, vid) and got_n == n
            _check_the_replay_kernels(O, vid, n, rng)
    assert complete >= 8  # suzanne, its copies with flipped triangles, the grid, sphere, torus, three parts...


def _check_the_replay_kernels(O, fan_vertex, n_fans, rng):
    """The numpy corner map and reconstruction check against the loops, on the encoder's own replay."""
    symbols, tips, n_comp, skipped = eb.traverse(fan_vertex, O, n_fans)
    orig, dec_of_orig = eb.decoded_corner_map.py_func(tips)
    got = eb._decoded_corner_map_numpy(tips)
    assert all(a.dtype == b.dtype and np.array_equal(a, b) for a, b in zip(got, (orig, dec_of_orig)))
    skipped[:, 1] = dec_of_orig[skipped[:, 1]]
    status, O_dec, _ = eb.replay(symbols, n_comp, len(tips), skipped)
    if status != eb.STATUS_OK or not len(O_dec):
        return
    cases = [O_dec]
    for _ in range(3):  # open pairs (handles) and wrongly glued corners
        broken = O_dec.copy()
        at = rng.integers(0, len(broken), 3)
        broken[at] = np.where(rng.random(3) < 0.5, -1, rng.integers(0, len(broken), 3))
        cases.append(broken)
    opened = O_dec.copy()
    d = rng.integers(0, len(opened), 2)
    opened[np.concatenate([d, O_dec[d]])] = -1  # both corners of two glued pairs left open: a handle's pairs
    cases.append(opened)
    for table in cases:
        expected = eb.check_reconstruction.py_func(orig, dec_of_orig, O, table)
        got = eb._check_reconstruction_numpy(orig, dec_of_orig, O, table)
        assert all(a.dtype == b.dtype and np.array_equal(a, b) for a, b in zip(got, expected))


def test_the_python_symbol_coder_is_the_loops():
    # code_symbols on Python ints: the same bytes, symbols, byte counts and models, also on corrupted streams.
    from spectralc import _connectivity_symbols as cs
    from spectralc import connectivity
    from spectralc._connectivity_rangecoder import new_probs

    rng = np.random.default_rng(6)
    strings = []  # the traversals of a closed and an open mesh, and random strings (no valid traversal)
    for F in (spectralc.read(SAMPLES / "suzanne.obj").faces, grid(6, 5)[1]):
        O, _, _ = eb.corner_twins(np.ascontiguousarray(F.ravel(), dtype=np.int64), int(F.max()) + 1)
        closed = connectivity._fill_holes(np.asarray(F, dtype=np.int64), O, int(F.max()) + 1)[1]
        fan_vertex, n_fans = eb.vertex_orbits(closed)
        strings.append(eb.traverse(fan_vertex, closed, n_fans)[0])
    strings += [rng.integers(0, 5, int(rng.integers(1, 300))).astype(np.int8) for _ in range(30)]
    for symbols in strings:
        runs = []
        for coder in (cs.code_symbols.py_func, cs._code_symbols_lists):
            buf, probs = np.zeros(6 * len(symbols) + 64, dtype=np.uint8), new_probs(cs.N_CONTEXTS)
            out, n_bytes, ok = coder(False, symbols, len(symbols), buf, probs)
            runs.append((out.tolist(), int(n_bytes), ok, buf.tobytes(), probs.tolist()))
        assert runs[0] == runs[1]
        coded = np.frombuffer(runs[0][3][: runs[0][1]], dtype=np.uint8)
        for data in (coded, coded[: len(coded) // 2], rng.integers(0, 256, len(coded)).astype(np.uint8)):
            decoded = []
            for coder in (cs.code_symbols.py_func, cs._code_symbols_lists):
                probs = new_probs(cs.N_CONTEXTS)
                out, n_bytes, ok = coder(True, symbols[:0], len(symbols), data.copy(), probs)
                decoded.append((out.tolist() if ok else None, int(n_bytes), ok, probs.tolist()))
            assert decoded[0] == decoded[1]
        assert decoded[0][0] is None or len(decoded[0][0]) == len(symbols)


def _prediction_cases():
    """(vertices, faces) of real, synthetic and random meshes: creases, boundaries, several components, soups."""
    rng = np.random.default_rng(3)
    suzanne = spectralc.read(SAMPLES / "suzanne.obj")
    cases = [(suzanne.vertices, suzanne.faces), grid(6, 5), grid(9, 7, noise=0.2)]
    for _ in range(60):
        n = int(rng.integers(3, 12))
        cases.append((rng.normal(size=(n, 3)), rng.integers(0, n, (int(rng.integers(1, 25)), 3))))
    return cases


def test_the_python_prediction_kernels_are_the_loops():
    # degree_order and the decoder's reconstruct on lists, the encoder's residuals in numpy: the same orders,
    # residuals, classes, buckets and levels.
    from spectralc import _predictive_kernels as pk
    from spectralc import predictive

    rng = np.random.default_rng(4)
    for V, F in _prediction_cases():
        n = len(V)
        faces = np.ascontiguousarray(predictive.canonical_faces(F))
        loops = pk.degree_order.py_func(faces, n, predictive.DEGREE_CAP)
        lists = pk._degree_order_lists(faces, n, predictive.DEGREE_CAP)
        assert lists.dtype == loops.dtype and np.array_equal(lists, loops), F.tolist()
        for traversal in ("degree", "index"):
            plan = predictive.prediction_plan(F, n, traversal)
            q = np.round(V / 1e-3).astype(np.int64)
            q = np.ascontiguousarray(q if plan.order is None else q[plan.order])
            counts = np.diff(plan.term_ptr)
            for choice in (np.zeros(n, dtype=np.int64), np.minimum(rng.integers(0, 4, n), counts) * (counts > 1)):
                args = (q, plan.term_ptr, plan.term_abc, plan.nb_ptr, plan.nb_idx, choice)
                r = pk._residuals_numpy(*args)
                assert r.dtype == np.int64 and np.array_equal(r, pk.residuals.py_func(*args))
                # the decoder's side: the levels back, also from random and huge (wrapping) residuals
                for res in (r, rng.integers(-50, 50, r.shape), np.full(r.shape, 1 << 61, dtype=np.int64)):
                    plan_args = (plan.term_ptr, plan.term_abc, plan.nb_ptr, plan.nb_idx, choice)
                    levels = pk._reconstruct_lists(np.ascontiguousarray(res, dtype=np.int64), *plan_args)
                    with np.errstate(over="ignore"):  # the loops' int64 scalars wrap on the huge ones
                        expected = pk.reconstruct.py_func(np.ascontiguousarray(res, dtype=np.int64), *plan_args)
                    assert levels.dtype == np.int64 and np.array_equal(levels, expected)
                assert np.array_equal(pk._reconstruct_lists(r, *plan_args), q)
                for with_choices in (False, True):
                    expected = pk.classed_residuals.py_func(*args, with_choices, predictive.SPREAD_BUCKETS)
                    got = pk._classed_residuals_numpy(*args, with_choices, predictive.SPREAD_BUCKETS)
                    for a, b in zip(got, expected):
                        assert a.dtype == b.dtype and np.array_equal(a, b), (traversal, with_choices)


def test_the_numpy_distance_search_is_the_kernels_bit_for_bit():
    m = spectralc.read(SAMPLES / "suzanne.obj")
    V, F = m.vertices, m.faces
    rng = np.random.default_rng(1)
    X = V + rng.normal(scale=2e-4 * metrics.bbox_diagonal(V), size=V.shape)
    # On the surface, at its vertices and edges, and off it (some far, which the search ends by brute force).
    P = np.concatenate([metrics.face_samples(V, F, 3000), V, metrics.edge_samples(V, F, 2000),
                        V[:200] + rng.normal(scale=0.3, size=(200, 3))])
    in_numpy = Grid(X, F, in_numpy=True).distances(P)
    compiled = Grid(X, F, in_numpy=False).distances(P)
    assert np.array_equal(in_numpy, compiled)
    # and a brute force over every triangle agrees
    brute = np.sqrt(point_triangle_sqdist(np.repeat(P[:300], len(F), axis=0), X, np.tile(F, (300, 1)))
                    .reshape(300, len(F)).min(axis=1))
    assert np.array_equal(in_numpy[:300], brute)


_CODE = """
import hashlib, json, sys
import numpy as np
from spectralc import _kernels, codec, mesh_io
_kernels.PYTHON_SECONDS = float(sys.argv[1])
out = []
for path in sys.argv[2:]:
    m = mesh_io.read(path)
    for options in ({"step": 3e-4, "mode": "predictive"}, {"step": 1e-3, "mode": "spectral"},
                    {"step": 1e-3, "preserve_order": True}):
        blob = codec.encode(m.vertices, m.faces, codec.Settings(**options)).blob
        V, F = codec.decode(blob)
        out.append([hashlib.sha1(blob).hexdigest(), hashlib.sha1(V.tobytes() + F.tobytes()).hexdigest()])
print(json.dumps({"files": out, "compiled": _kernels.compiled(), "numba": "numba" in sys.modules}))
"""


def _code_in_a_process(tmp_path, env, python_seconds):
    paths = [str(SAMPLES / "suzanne.obj")]
    V, F = grid(12, 9)  # an open sheet: boundary loops, the hole-filling kernels
    paths.append(str(tmp_path / "sheet.obj"))
    spectralc.mesh_io.write(paths[-1], V, F)
    proc = subprocess.run([sys.executable, "-c", _CODE, str(python_seconds), *paths], capture_output=True, text=True,
                          env=dict(os.environ, PYTHONPATH=str(ROOT), **env), timeout=600)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


def test_files_are_the_same_bytes_with_python_or_compiled_kernels(tmp_path):
    python = _code_in_a_process(tmp_path, {}, 1e9)
    compiled = _code_in_a_process(tmp_path, {"SPECTRALC_COMPILED_KERNELS": "1"}, 1e9)
    assert not python["numba"] and not python["compiled"]
    assert compiled["compiled"]
    assert python["files"] == compiled["files"]


_CLI = """
import runpy, sys
sys.argv = ["spectralc"] + sys.argv[1:]
try:
    runpy.run_module("spectralc", run_name="__main__")
except SystemExit as exc:
    assert not exc.code, exc.code
print(sorted(m for m in ("numba", "scipy.linalg", "scipy.sparse", "scipy.spatial", "pymeshlab") if m in sys.modules))
"""


@pytest.mark.parametrize("mode", ["predictive", "spectral", "auto"])
def test_a_small_mesh_is_coded_without_numba_and_decoded_without_the_solvers_it_does_not_need(tmp_path, mode):
    V, F = grid(12, 9)
    source, spc = tmp_path / "sheet.obj", tmp_path / "sheet.spc"
    spectralc.mesh_io.write(source, V, F)
    env = dict(os.environ, PYTHONPATH=str(ROOT))

    def loaded(*args):
        proc = subprocess.run([sys.executable, "-c", _CLI, *args], capture_output=True, text=True, env=env,
                              timeout=300)
        assert proc.returncode == 0, proc.stderr
        return proc.stdout.strip()

    # No numba, and no pymeshlab or KD-trees for the verifying measurement; the predictive mode solves nothing;
    # no scipy.sparse (patch operators are built dense, components found in numpy: 0.03 s of start-up).
    solvers = "[]" if mode == "predictive" else "['scipy.linalg']"
    assert loaded("encode", str(source), "-o", str(spc), "--mode", mode, "-q") == solvers
    # auto (the default) tries both modes; its file decodes as the mode it chose
    decoded = ("[]", solvers) if mode == "auto" else (solvers,)
    assert loaded("decode", str(spc), "-o", str(tmp_path / "out.ply"), "-q") in decoded


def test_the_numpy_band_pivots_are_the_loops():
    from spectralc import _band, laplacian

    import meshgen

    rng = np.random.default_rng(5)
    cases = []
    for V, F in [meshgen.grid(9, 7), meshgen.sphere(1), meshgen.components()]:
        K = laplacian.kirchhoff_laplacian(F, len(V))
        _, band = _band.lower_band(K)
        lam = np.linalg.eigvalsh(K.toarray())
        cases += [(band, mu) for mu in (-0.1, float(np.median(lam)) + 1e-3, float(lam[-1]) + 1.0)]
    for _ in range(30):  # random band matrices, diagonal rows from 1 to 6
        n, b = int(rng.integers(1, 25)), int(rng.integers(0, 6))
        cases.append((np.asfortranarray(rng.standard_normal((b + 1, n))), 0.0))
    for band, mu in cases:
        loops, vectorised = band.copy(order="F"), band.copy(order="F")
        loops[0] -= mu
        vectorised[0] -= mu
        count = _band.negative_pivots.py_func(loops)
        assert _band._negative_pivots_numpy(vectorised) == count
        if count >= 0:  # a zero pivot stops each at its own point
            b, n = band.shape[0] - 1, band.shape[1]
            inside = np.arange(b + 1)[:, None] < n - np.arange(n)[None, :]
            assert np.array_equal(loops[inside], vectorised[inside])
